"""Tests of RegenBraking-v0, the single env: checkers, registration, determinism, spaces,
reward and ledger, episode end, info keys, JSON keyword arguments.

They check the public contracts of docs/contracts.md. Reset options and profile files:
tests/test_env_reset.py; the vector env and the rate limit: tests/test_vector_env.py; bad
input: tests/test_env_input.py; the SB3 adapter: tests/test_sb3.py; shared helpers:
tests/env_helpers.py.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from env_helpers import (
    ALLOCATION_KEYS,
    EMERGENCY,
    EXTREME,
    ICY,
    LEDGER_KEYS,
    N_LEVELS,
    SINK_KEYS,
    STOP_SPEED_MPS,
    TOP,
    _assert_same,
    _random_episode,
)
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from regen_env import ENV_ID
from regen_env.env import OBSERVATION_NAMES, RegenBrakingEnv
from regen_env.info import INFO_KEYS
from regen_env.vector_env import RegenBrakingVectorEnv

# --- 1. API checkers ----------------------------------------------------------------------


CHECK_KWARGS = [{}, {"action_type": "box"}, {"profile": "random"},
                {"profile": "random", "action_type": "box"}]


@pytest.mark.parametrize("kwargs", CHECK_KWARGS, ids=["discrete", "box", "random", "random-box"])
@pytest.mark.parametrize("checker", [gym_check_env, sb3_check_env], ids=["gymnasium", "sb3"])
def test_env_checkers_pass_without_warnings(checker, kwargs):
    env = gym.make(ENV_ID, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        checker(env.unwrapped)


# --- 2. registration ----------------------------------------------------------------------


def test_make_with_module_prefix_in_fresh_interpreter(tmp_path):
    code = (
        "import sys\n"
        "import gymnasium as gym\n"
        "assert 'regen_env' not in sys.modules\n"
        "env = gym.make('regen_env:regen_env/RegenBraking-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "assert env.observation_space.contains(obs), obs\n"
        "obs, *_ = env.step(env.action_space.sample())\n"
        "assert env.observation_space.contains(obs), obs\n"
        "print('OK', type(env.unwrapped).__name__)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "OK RegenBrakingEnv" in res.stdout


def test_make_vec_uses_native_vector_env():
    venv = gym.make_vec(ENV_ID, num_envs=4, vectorization_mode="vector_entry_point", profile=2)
    assert isinstance(venv, RegenBrakingVectorEnv)
    assert venv.num_envs == 4
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (4, 14) and obs.dtype == np.float32
    assert venv.observation_space.contains(obs)
    assert [p.name for p in venv.profiles] == ["paper_2"] * 4
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP


# --- 3. determinism -----------------------------------------------------------------------


def test_same_seed_gives_identical_rollouts_over_several_episodes():
    envs = [RegenBrakingEnv(profile="random") for _ in range(2)]
    runs = []
    for env in envs:
        rng = np.random.default_rng(99)
        episodes = [_random_episode(env, rng, seed=123)]
        episodes += [_random_episode(env, rng) for _ in range(3)]
        runs.append(episodes)
    names = [ep[1]["profile_name"] for ep in runs[0]]
    assert len(set(names)) == len(names), "each reset should draw a new random profile"
    for ep_a, ep_b in zip(*runs, strict=True):
        _assert_same(ep_a[0], ep_b[0], "reset obs")
        _assert_same(ep_a[1], ep_b[1], "reset info")
        assert len(ep_a[2]) == len(ep_b[2])
        for k, (sa, sb) in enumerate(zip(ep_a[2], ep_b[2], strict=True)):
            for name, xa, xb in zip(("obs", "reward", "terminated", "truncated", "info"),
                                    sa, sb, strict=True):
                _assert_same(xa, xb, f"step {k} {name}")


def test_different_seeds_give_different_profiles():
    env = RegenBrakingEnv(profile="random")
    obs1, _ = env.reset(seed=1)
    prof1 = env.profile
    obs2, _ = env.reset(seed=2)
    prof2 = env.profile
    assert prof1 != prof2
    assert not np.array_equal(obs1, obs2)
    obs1b, _ = env.reset(seed=1)
    assert env.profile == prof1
    np.testing.assert_array_equal(obs1, obs1b)



# --- 5. observations ----------------------------------------------------------------------


@pytest.mark.parametrize("n_levels", [N_LEVELS, 11])
def test_observations_in_space_and_consistent_with_info(n_levels):
    assert OBSERVATION_NAMES[0] == "speed_mps" and OBSERVATION_NAMES[5] == "applied_level_frac"
    assert len(OBSERVATION_NAMES) == 14
    rng = np.random.default_rng(4)
    cases: list[tuple[Any, dict]] = [("random", {"seed": s}) for s in range(6)]
    cases += [(p, {}) for p in (1, 2, 3, EMERGENCY, EXTREME, ICY)]
    for profile, reset_kw in cases:
        env = RegenBrakingEnv(profile=profile, n_levels=n_levels)
        obs, info = env.reset(**reset_kw)
        assert env.observation_space.contains(obs), (profile, obs)
        v0 = env.profile.v0_mps if env.profile.v0_mps is not None else 28.0
        assert obs[0] == pytest.approx(v0, rel=1e-6)
        assert obs[5] == 0.0
        for _ in range(400):
            obs, _, term, trunc, info = env.step(int(rng.integers(0, n_levels)))
            assert isinstance(obs, np.ndarray) and obs.dtype == np.float32
            assert obs.shape == (14,)
            assert env.observation_space.contains(obs), (profile, obs)
            assert obs[0] == pytest.approx(info["speed_mps"], rel=1e-6, abs=1e-6)
            assert obs[5] == pytest.approx(info["applied_level"] / (n_levels - 1), abs=1e-7)
            assert obs[6] == pytest.approx(info["time_s"], rel=1e-6)
            assert not (term and trunc)
            if term or trunc:
                break
        else:
            raise AssertionError(f"{profile}: episode did not end")


def test_extreme_conditions_reach_observation_edges():
    """The extreme and icy profiles really exercise the corners the bounds must cover."""
    env = RegenBrakingEnv(profile=ICY, params={"vehicle.abs_adhesion_use": 1.0})  # no ABS
    env.reset()
    slips = [env.step(0)[0][8:10].min() for _ in range(6)]
    # the allocator asks for mu F_z, which a Dugoff tire gives only locked: the wheels slip
    # ever deeper (they would lock if the demand were not limited to the road's)
    assert min(slips) < -0.12
    env = RegenBrakingEnv(profile=ICY)  # the ABS keeps the wheels rolling
    env.reset()
    slips = [env.step(0)[0][8:10].min() for _ in range(6)]
    assert -0.2 < min(slips) < -0.005
    env = RegenBrakingEnv(profile=EXTREME)
    obs, _ = env.reset()
    obs, *_ = env.step(0)
    assert obs[1] == 80.0 and obs[4] == pytest.approx(1.4)
    assert obs[3] == pytest.approx((1623.0 + 500.0) * 1.4 * 9.81 * 0.327, rel=1e-6)
    assert env.observation_space.contains(obs)


# --- 6. reward, ledger, episode end -------------------------------------------------------


@pytest.mark.parametrize("profile", [1, 2, 3, "random", EMERGENCY])
def test_reward_is_battery_energy_and_sums_to_ledger(profile):
    env = RegenBrakingEnv(profile=profile)
    rng = np.random.default_rng(8)
    _, _, steps = _random_episode(env, rng, seed=3)
    rewards = [s[1] for s in steps]
    for _, rew, _, _, info in steps:
        assert type(rew) is float
        assert rew == info["battery_kj"]
        assert rew >= 0.0
    final = env.ledger()
    assert final["battery_kj"] == steps[-1][4]["ledger_battery_kj"]  # flat = nested
    assert sum(rewards) > 0.0
    assert sum(rewards) == pytest.approx(final["battery_kj"], rel=1e-9)
    given_up = final["kinetic_kj"] + final["potential_kj"]
    assert sum(final[k] for k in SINK_KEYS) == pytest.approx(given_up, rel=1e-3)


def test_terminated_when_car_stops():
    env = RegenBrakingEnv(profile=EMERGENCY)
    env.reset()
    for k in range(1, 5):  # noqa: B007 (k is used after the loop)
        obs, _, term, trunc, info = env.step(0)
        assert type(term) is bool and type(trunc) is bool
        assert not trunc
        if term:
            break
        assert info["speed_mps"] > STOP_SPEED_MPS
    else:
        raise AssertionError("a 1 g stop from 5 m/s did not terminate within 2 s")
    assert k <= 3
    assert info["time_s"] < 10.0
    # "stopped": at (numerically: within 10 % of) the stop speed, never far above it
    assert 0.0 <= info["speed_mps"] <= 1.1 * STOP_SPEED_MPS
    assert obs[0] <= 1.1 * STOP_SPEED_MPS


def test_truncated_exactly_at_paper_profile_end():
    env = RegenBrakingEnv(profile=1)
    env.reset()
    flags = []
    for k in range(1, 21):
        _, _, term, trunc, info = env.step(TOP)
        assert info["time_s"] == pytest.approx(0.5 * k, abs=1e-9)
        flags.append((term, trunc))
    assert flags == [(False, False)] * 19 + [(False, True)]



# --- 8. info contents ---------------------------------------------------------------------


def _check_info(info: dict, beta_from_allocation: bool = False) -> None:
    # one flat layout of numbers: the same keys at reset and at every step
    assert tuple(info) == INFO_KEYS
    assert type(info["applied_level"]) is int
    assert all(type(info[k]) is float for k in INFO_KEYS if k != "applied_level")
    assert -1e-9 <= info["beta"] <= 1.0 + 1e-9
    for key in ALLOCATION_KEYS:
        assert info[key] >= -1e-6, (key, info[key])
    total = sum(info[k] for k in ALLOCATION_KEYS)
    if beta_from_allocation and total > 1.0:
        front = info["front_em_nm"] + info["front_friction_nm"]
        assert info["beta"] == pytest.approx(front / total, rel=1e-6, abs=1e-9)
    assert {f"ledger_{k}" for k in LEDGER_KEYS} <= set(info)
    json.dumps(info, allow_nan=False)


@pytest.mark.parametrize("profile", [1, 2, 3, "random", EMERGENCY])
def test_info_has_spec_keys_and_is_json_serialisable(profile):
    env = RegenBrakingEnv(profile=profile)
    obs, reset_info = env.reset(seed=11)
    _check_info(reset_info)
    # at reset: an empty interval, the ledger at the start
    assert reset_info["battery_kj"] == reset_info["ledger_battery_kj"] == 0.0
    assert reset_info["demand_met"] == 1.0 and reset_info["time_s"] == 0.0
    assert reset_info["speed_mps"] == pytest.approx(float(obs[0]), rel=1e-6)
    _, _, steps = _random_episode(env, np.random.default_rng(2))
    for step in steps:
        # With no wheel locked (the paper's scenarios on dry road) the applied torques are
        # the allocated ones, so beta is the front share of the allocation. A locked wheel
        # transmits less than it was allotted; beta stays the allocator's share of demand.
        _check_info(step[4], beta_from_allocation=profile in (1, 2, 3))
    nested = env.ledger()  # the ledger nested, as results.json holds it
    last = steps[-1][4]
    assert all(last[f"ledger_{k}"] == nested[k] for k in LEDGER_KEYS)
    assert all(last[f"ledger_{k}"] == v for k, v in nested["detail"].items())
    venv_info = RegenBrakingVectorEnv(2, profile=profile)
    _, first = venv_info.reset(seed=11)
    info = venv_info.step(np.array([3, 3]))[4]
    # Gymnasium's vector layout: every key with its `_key` mask, the same keys at reset
    assert {k for k in info if not k.startswith("_")} == set(INFO_KEYS) == {
        k for k in first if not k.startswith("_")}
    assert all(info[f"_{k}"].all() for k in INFO_KEYS)



# --- 12. JSON-serialisable keyword arguments ----------------------------------------------


def test_all_kwargs_survive_json_round_trip():
    kwargs = {
        "preset": "paper_uncapped",
        "profile": {"name": "json", "t_s": [0.0, 6.0], "pedal_mm": [20.0, 20.0],
                    "v0_mps": 20.0},
        "n_levels": 51,
        "max_level_step": None,
        "params": {"vehicle.mass_kg": 1800, "front_motor.peak_torque_nm": 300.0},
    }
    env = gym.make(ENV_ID, **json.loads(json.dumps(kwargs)))
    inner = env.unwrapped
    assert isinstance(inner, RegenBrakingEnv)
    assert inner.n_levels == 51 and inner.model.max_level_step is None
    assert inner.model.preset.vehicle.mass_kg == 1800.0
    assert inner.model.top_level_torque_nm == pytest.approx(300.0 * 9.0)
    assert inner.model.preset.battery.max_charge_current_a > 1e5  # paper_uncapped
    obs, info = env.reset(seed=0)
    assert env.unwrapped.profile.name == "json" and env.observation_space.contains(obs)
    assert obs[3] == pytest.approx(1800.0 * 0.2 * 9.81 * 0.327, rel=1e-6)
    _, _, _, _, info = env.step(50)
    assert info["applied_level"] == 50  # no rate limit
    spec = EnvSpec.from_json(env.spec.to_json())
    again = gym.make(spec)
    obs2, _ = again.reset(seed=0)
    np.testing.assert_array_equal(obs, obs2)



def test_reward_scale_scales_the_reward_only() -> None:
    plain, scaled = RegenBrakingEnv(profile=2), RegenBrakingEnv(profile=2, reward_scale=0.01)
    plain.reset(seed=0)
    scaled.reset(seed=0)
    for _ in range(5):
        _, r1, _, _, i1 = plain.step(60)
        _, r2, _, _, i2 = scaled.step(60)
        assert r2 == pytest.approx(0.01 * r1, rel=1e-12) and r1 > 0
        assert i1 == i2  # the info stays in kJ
    venv = RegenBrakingVectorEnv(2, profile=2, reward_scale=0.01)
    venv.reset(seed=0)
    assert venv.step(np.array([3, 3]))[1][0] == pytest.approx(0.01 * _first_reward(),
                                                              rel=1e-12)
    for bad in (0.0, -1.0, float("nan"), True, "1"):
        with pytest.raises(ValueError, match="reward_scale: must be a finite number > 0"):
            RegenBrakingEnv(reward_scale=bad)


def _first_reward() -> float:
    venv = RegenBrakingVectorEnv(2, profile=2)
    venv.reset(seed=0)
    return float(venv.step(np.array([3, 3]))[1][0])
