"""Bad input to the env (actions, parameters, arguments, profiles, files) raises a
ValueError that names what is wrong."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest
from env_helpers import (
    TOP,
    _assert_same,
)

from regen_env.env import RegenBrakingEnv
from regen_env.vector_env import RegenBrakingVectorEnv

# --- 9. bad input -------------------------------------------------------------------------


@pytest.mark.parametrize("action", [225, -1, 3.5, True, "a", np.array([1, 2])],
                         ids=["225", "-1", "3.5", "True", "str", "array2"])
def test_bad_discrete_action_raises(action):
    env = RegenBrakingEnv()
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(action)
    *_, info = env.step(0)  # the failed call did not advance the car
    assert info["time_s"] == pytest.approx(0.5)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_box_non_finite_raises_naming_the_sub_env(bad):
    env = RegenBrakingEnv(action_type="box")
    env.reset()
    with pytest.raises(ValueError, match=r"action: -?(nan|inf) is not a valid Box action"):
        env.step(np.array([bad], np.float32))
    venv = RegenBrakingVectorEnv(2, action_type="box")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions: sub-env 1: -?(nan|inf) is not a valid"):
        venv.step(np.array([[0.0], [bad]]))


@pytest.mark.parametrize("action", [np.array([[3]]), np.zeros((1, 1, 1), np.int64)],
                         ids=["1x1", "1x1x1"])
def test_discrete_action_of_another_shape_raises(action):
    env = RegenBrakingEnv()
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(action)
    assert env.step(np.array([3]))[4]["applied_level"] == 3  # shape (1,) is one level
    assert env.step(np.array(3))[4]["applied_level"] == 3


@pytest.mark.parametrize("action", [[[0.5]], np.zeros((1, 1))], ids=["list", "array"])
def test_box_action_of_another_shape_raises(action):
    env = RegenBrakingEnv(action_type="box")
    env.reset()
    with pytest.raises(ValueError, match=r"shape \(\) or \(1,\), got shape \(1, 1\)"):
        env.step(action)


@pytest.mark.parametrize("shape", [(1, 2), (2, 1, 1), (2, 2)])
def test_vector_box_actions_of_another_shape_raise(shape):
    venv = RegenBrakingVectorEnv(2, action_type="box", max_level_step=None)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions: expected shape \(2, 1\) or \(2,\)"):
        venv.step(np.zeros(shape))
    flat = venv.step(np.array([1.0, -1.0]))[4]["applied_level"]  # (n,): one value each
    venv.reset(seed=0)
    np.testing.assert_array_equal(venv.step(np.array([[1.0], [-1.0]]))[4]["applied_level"],
                                  flat)
    np.testing.assert_array_equal(flat, [TOP, 0])


def test_box_out_of_range_is_clipped():
    runs = {}
    for value in (5.0, 1.0, -7.0, -1.0, 0.0):
        env = RegenBrakingEnv(action_type="box", max_level_step=None)
        env.reset()
        runs[value] = env.step(np.array([value], np.float32))
    assert runs[1.0][4]["applied_level"] == TOP
    assert runs[-1.0][4]["applied_level"] == 0
    assert runs[0.0][4]["applied_level"] == TOP // 2
    for a, b in ((5.0, 1.0), (-7.0, -1.0)):
        for name, xa, xb in zip(("obs", "reward", "term", "trunc", "info"), runs[a], runs[b],
                                strict=True):
            _assert_same(xa, xb, f"{a} vs {b} {name}")


def _make_vec2(**kwargs: Any) -> RegenBrakingVectorEnv:
    return RegenBrakingVectorEnv(2, **kwargs)


CONSTRUCTORS = pytest.mark.parametrize("make", [RegenBrakingEnv, _make_vec2],
                                       ids=["single", "vector"])


@CONSTRUCTORS
@pytest.mark.parametrize(("path", "value"), [
    ("vehicle.mas_kg", 1600.0),
    ("vehicle.wheelbase_m", 2.2),
    ("vehicle.mass_kg", -1.0),
    ("front_motor.efficiency_floor", 0.0),
    ("rear_motor.efficiency_floor", 1.5),
    ("vehicle.cg_to_front_axle_m", 0.0),
    ("vehicle.cg_to_front_axle_m", -0.5),
    ("vehicle.mass_kg", "heavy"),
    ("vehicle.mass_kg", True),
    ("scenario.mu", 5.0),  # the scenario defaults have the bounds of a profile's fields
    ("scenario.mu", 0.0),
    ("scenario.v0_mps", 500.0),
    ("scenario.grade_rad", 0.4),
    ("vehicle.abs_adhesion_use", 0.5),
    ("vehicle.abs_adhesion_use", 1.2),
    ("battery.open_circuit_voltage_v", [400.0, 380.0, 370.0, 395.0]),  # falls from 0 to 0.8
])
def test_bad_params_raise_naming_the_path(make, path, value):
    with pytest.raises(ValueError, match=re.escape(path)):
        make(params={path: value})


@CONSTRUCTORS
@pytest.mark.parametrize(("kwargs", "match"), [
    ({"preset": "nope"}, "preset"),
    ({"n_levels": 1}, "n_levels"),
    ({"n_levels": 2.5}, "n_levels"),
    ({"max_level_step": 0}, "max_level_step"),
    ({"action_type": "multi"}, "action_type"),
    ({"profile": 4}, "profile spec 4"),
    ({"profile": "nope"}, "'nope'"),
    ({"profile": {"name": "x", "t_s": [0.0, 1.0, 1.0], "pedal_mm": [0.0, 1.0, 2.0]}}, "t_s"),
    ({"profile": {"name": "x", "t_s": [0.0, 1.0, 2.0], "pedal_mm": [0.0, np.nan, 2.0]}},
     "pedal_mm"),
    ({"profile": {"name": "x", "t_s": [0.0, 1.0, 2.0], "pedal_mm": [0.0, -1.0, 2.0]}},
     "pedal_mm"),
    ({"profile": {"name": "x", "t_s": [0.0, 1.0, 2.0], "pedal_mm": [0.0, 1.0]}}, "pedal_mm"),
    ({"profile": {"name": "x", "t_s": [0.0, 1.0], "pedal_mm": [0.0, 1.0], "load_kg": 501.0}},
     "max_payload_kg"),
    # rejected when the env is made, not at its first reset
    ({"profile": {"name": "x", "t_s": [0.0, 1.0], "pedal_mm": [0.0, 1.0], "v0_mps": 0.2}},
     "stop_speed_mps"),
    ({"profile": "random", "params": {"sim.stop_speed_mps": 15.0}}, "stop_speed_mps"),
], ids=["preset", "n_levels1", "n_levels2.5", "max_level_step0", "action_type", "profile4",
        "profile_nope", "t_s", "nan_pedal", "negative_pedal", "lengths", "load", "slow_v0",
        "random_slow_v0"])
def test_bad_arguments_raise_naming_the_field(make, kwargs, match):
    with pytest.raises(ValueError, match=match):
        make(**kwargs)


def test_vector_env_takes_a_profile_longer_than_its_buffer():
    # 1000 breakpoints, more than the 512 the batch starts with: the buffer widens (at make
    # for a fixed profile, at reset for one given in the options), and every sub-env drives
    # the same episode as the single env.
    t = np.linspace(0.0, 5.0, 1000)
    long = {"name": "long", "t_s": t.tolist(), "pedal_mm": (30.0 * t / 5.0).tolist()}
    single = RegenBrakingEnv(profile=long)
    obs1, _ = single.reset()
    for venv in (RegenBrakingVectorEnv(3, profile=long), RegenBrakingVectorEnv(3)):
        obs, _ = venv.reset(options={"profile": long})
        np.testing.assert_array_equal(obs[2], obs1)
        for _ in range(4):
            o1, r1, *_ = single.step(TOP)
            o, r, *_ = venv.step(np.full(3, TOP))
            np.testing.assert_array_equal(o[1], o1)
            assert r[0] == r1
        single.reset()


def test_bad_profile_in_reset_options_raises():
    env = RegenBrakingEnv()
    env.reset()
    with pytest.raises(ValueError, match="pedal_mm"):
        env.reset(options={"profile": {"name": "x", "t_s": [0, 1], "pedal_mm": [0, -1]}})
    with pytest.raises(ValueError, match="load_kg"):
        env.reset(options={"profile": {"name": "x", "t_s": [0, 1], "pedal_mm": [0, 1],
                                       "load_kg": 900.0}})


@CONSTRUCTORS
def test_missing_profile_file_raises_naming_the_path(make, tmp_path):
    path = str(tmp_path / "no_such_profile.json")
    with pytest.raises(ValueError, match=re.escape(path)):
        make(profile=path)


@pytest.mark.parametrize("content", ["garbage\n1,2\n",
                                     "speed_rad_s\\torque_nm,0,100\n0,0.5,0.5\n100,0.9,1.5\n"],
                         ids=["bad_format", "eta_above_1"])
@pytest.mark.parametrize("motor", ["front_motor", "rear_motor"])
def test_malformed_efficiency_map_raises_naming_the_file(tmp_path, motor, content):
    path = tmp_path / "bad_map.csv"
    path.write_text(content)
    with pytest.raises(ValueError, match=re.escape(str(path))):
        RegenBrakingEnv(params={f"{motor}.efficiency_map_file": str(path)})
