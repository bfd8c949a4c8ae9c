"""Tests of RegenBraking-v0's reset options and profile files (docs/contracts.md).

The rest of the single env: tests/test_env.py; shared helpers: tests/env_helpers.py.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from env_helpers import N_LEVELS, TOP, _assert_same, _band, _step_all

from regen_env.env import RegenBrakingEnv
from regen_env.vector_env import RegenBrakingVectorEnv

# --- 10. reset options and profile files --------------------------------------------------


def _rollout(env: RegenBrakingEnv, actions: list[int], **reset_kw: Any) -> list[tuple]:
    obs, _ = env.reset(**reset_kw)
    return [(obs, 0.0, False, False, {})] + _step_all(env, actions)


def test_reset_profile_option_switches_for_later_resets():
    env = RegenBrakingEnv(profile=1)
    env.reset(options={"profile": 2})
    assert env.profile.name == "paper_2"
    env.reset()
    assert env.profile.name == "paper_2"
    actions = [TOP] * 20
    got = _rollout(env, actions)
    want = _rollout(RegenBrakingEnv(profile=2), actions)
    for k, (a, b) in enumerate(zip(got, want, strict=True)):
        for xa, xb in zip(a, b, strict=True):
            _assert_same(xa, xb, f"step {k}")
    assert got[16][0][1] == pytest.approx(30.0)  # t = 8 s: scenario 2 holds 30 mm (1: 24 mm)


def test_reset_initial_level_option():
    env = RegenBrakingEnv(profile=1)
    obs, info = env.reset(options={"initial_level": 10})
    assert info["applied_level"] == 10
    assert obs[5] == pytest.approx(10 / TOP, abs=1e-7)
    np.testing.assert_array_equal(env.action_masks(), _band(10, 3))
    _, _, _, _, info = env.step(TOP)
    assert info["applied_level"] == 13
    obs, info = env.reset()
    assert info["applied_level"] == 0 and obs[5] == 0.0
    with pytest.raises(ValueError, match="level"):
        env.reset(options={"initial_level": N_LEVELS})


def _run_to_end(env: RegenBrakingEnv) -> int:
    for k in range(1, 200):
        _, _, term, trunc, _ = env.step(0)
        if term or trunc:
            assert trunc and not term
            return k
    raise AssertionError("no end")


def test_json_profile_file_path(tmp_path):
    path = tmp_path / "profiles.json"
    first = {"name": "city", "t_s": [0.0, 1.0, 3.0], "pedal_mm": [0.0, 20.0, 20.0],
             "v0_mps": 14.0, "mu": 0.7, "grade_rad": 0.02}
    second = {"name": "other", "t_s": [0.0, 8.0], "pedal_mm": [0.0, 10.0]}
    path.write_text(json.dumps([first, second]))
    for spec in (str(path), path):
        env = RegenBrakingEnv(profile=spec)
        obs, info = env.reset()
        assert env.profile.name == "city"
        assert obs[0] == pytest.approx(14.0) and obs[7] == pytest.approx(0.7)
        assert obs[11] == pytest.approx(0.02)
        assert _run_to_end(env) == 6
    env = RegenBrakingEnv(profile=1)
    env.reset(options={"profile": str(path)})
    assert env.profile.name == "city"
    env = RegenBrakingVectorEnv(2, profile=str(path))
    env.reset()
    assert [p.name for p in env.profiles] == ["city", "city"]


def test_csv_profile_file_path(tmp_path):
    path = tmp_path / "gentle.csv"
    path.write_text("t_s,pedal_mm\n0,0\n1.5,12\n4,12\n")
    env = RegenBrakingEnv(profile=str(path))
    obs, info = env.reset()
    assert env.profile.name == "gentle"
    assert obs[0] == pytest.approx(28.0) and obs[7] == pytest.approx(0.9)
    obs, *_ = env.step(0)
    obs, *_ = env.step(0)
    obs, *_ = env.step(0)
    assert obs[1] == pytest.approx(12.0)  # t = 1.5 s
    assert _run_to_end(env) + 3 == 8
