"""Tests of RegenBraking-v0: the single env, the native vector env and the SB3 adapter.

They check the public contracts of docs/contracts.md: registration, keyword arguments, spaces,
info keys, determinism, single/vector/SB3 parity, the rate limit and action masks, and the
ValueErrors that bad input must raise.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from regen_env import ENV_ID
from regen_env.env import OBSERVATION_NAMES, RegenBrakingEnv
from regen_env.info import INFO_KEYS
from regen_env.sb3 import RegenBrakingSB3VecEnv
from regen_env.vector_env import RegenBrakingVectorEnv

N_LEVELS = 225
TOP = N_LEVELS - 1
STOP_SPEED_MPS = 0.3  # preset "paper", sim.stop_speed_mps
LEDGER_KEYS = ("kinetic_kj", "potential_kj", "battery_kj", "battery_loss_kj", "motor_loss_kj",
               "friction_kj", "aero_kj", "rolling_kj", "tire_slip_kj")
SINK_KEYS = LEDGER_KEYS[2:]
ALLOCATION_KEYS = ("front_em_nm", "front_friction_nm", "rear_em_nm", "rear_friction_nm")
EMERGENCY = {"name": "emergency", "t_s": [0.0, 10.0], "pedal_mm": [60.0, 60.0], "v0_mps": 5.0}
"""A hard stop from 5 m/s: the car stops within about a second, long before the profile ends."""
EXTREME = {"name": "extreme", "t_s": [0.0, 0.1, 4.0], "pedal_mm": [0.0, 80.0, 80.0],
           "v0_mps": 60.0, "mu": 1.5, "grade_rad": -0.3, "load_kg": 500.0}
"""Every condition at its accepted limit: fastest, heaviest, steepest downhill, full stroke."""
ICY = {"name": "icy", "t_s": [0.0, 0.5, 6.0], "pedal_mm": [0.0, 70.0, 70.0],
       "v0_mps": 30.0, "mu": 0.1}
"""Hard braking on ice: without an ABS the wheels slip deep."""


def _step_all(env: gym.Env, actions: list[Any]) -> list[tuple]:
    """Step through the actions, recording (obs, reward, terminated, truncated, info)."""
    return [env.step(a) for a in actions]


def _assert_same(a: Any, b: Any, where: str = "") -> None:
    """Recursive exact equality of obs/info structures (dicts, arrays, scalars)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


def _random_episode(env: RegenBrakingEnv, rng: np.random.Generator, max_steps: int = 200,
                    **reset_kw: Any) -> tuple[np.ndarray, dict, list[tuple]]:
    obs, info = env.reset(**reset_kw)
    info = info | {"profile_name": env.unwrapped.profile.name}  # (not an info key: a str)
    steps = []
    for _ in range(max_steps):
        step = env.step(int(rng.integers(0, env.n_levels)))
        steps.append(step)
        if step[2] or step[3]:
            return obs, info, steps
    raise AssertionError(f"episode did not end within {max_steps} steps")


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


# --- 4. parity: vector env and SB3 adapter against the single env ------------------------


def _compare_vector_to_singles(venv: RegenBrakingVectorEnv, singles: list[RegenBrakingEnv],
                               actions: np.ndarray) -> tuple[int, int, int]:
    """Step both side by side; returns (#terminated, #truncated, #autoreset steps)."""
    n = venv.num_envs
    pending = [False] * n
    counts = [0, 0, 0]
    for k, act in enumerate(actions):
        obs, rew, term, trunc, info = venv.step(act)
        assert obs.dtype == np.float32 and rew.shape == (n,)
        assert venv.observation_space.contains(obs)
        for i, env in enumerate(singles):
            where = f"step {k} env {i}"
            if pending[i]:  # NEXT_STEP: this step is the reset of sub-env i
                s_obs, _ = env.reset()
                np.testing.assert_array_equal(obs[i], s_obs, err_msg=where)
                assert rew[i] == 0.0 and not term[i] and not trunc[i], where
                pending[i] = False
                counts[2] += 1
                continue
            s_obs, s_rew, s_term, s_trunc, s_info = env.step(int(act[i]))
            np.testing.assert_array_equal(obs[i], s_obs, err_msg=where)
            assert rew[i] == s_rew, where
            assert (bool(term[i]), bool(trunc[i])) == (s_term, s_trunc), where
            assert set(s_info) == {k for k in info if not k.startswith("_")}, where
            for key in INFO_KEYS:
                assert info[key][i] == s_info[key], f"{where} {key}"
            pending[i] = s_term or s_trunc
            counts[0] += s_term
            counts[1] += s_trunc
    return counts[0], counts[1], counts[2]


def test_vector_env_matches_single_envs_fixed_profile_across_autoreset():
    venv = RegenBrakingVectorEnv(num_envs=3, profile=1)
    obs, _ = venv.reset(seed=0, options={"profile": 2})
    assert [p.name for p in venv.profiles] == ["paper_2"] * 3
    singles = [RegenBrakingEnv(profile=2) for _ in range(3)]
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=0)[0])
    rng = np.random.default_rng(3)
    actions = np.stack([np.zeros(26, np.int64), np.full(26, TOP),
                        rng.integers(0, N_LEVELS, 26)], axis=1)
    n_term, n_trunc, n_auto = _compare_vector_to_singles(venv, singles, actions)
    assert n_auto >= 3, "the 20-step paper profile must have autoreset every sub-env"
    assert n_term + n_trunc >= 3


def test_vector_env_matches_single_envs_random_profiles_across_autoreset():
    venv = RegenBrakingVectorEnv(num_envs=3, profile="random")
    obs, _ = venv.reset(seed=10)
    singles = [RegenBrakingEnv(profile="random") for _ in range(3)]
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=10 + i)[0])
        assert env.profile == venv.profiles[i]
    actions = np.random.default_rng(0).integers(0, N_LEVELS, (80, 3))
    n_term, n_trunc, n_auto = _compare_vector_to_singles(venv, singles, actions)
    assert n_term >= 1 and n_trunc >= 1 and n_auto >= 4, (n_term, n_trunc, n_auto)


def test_vector_env_emergency_stop_terminates_then_resets():
    venv = RegenBrakingVectorEnv(num_envs=3, profile=EMERGENCY)
    venv.reset(seed=0)
    singles = [RegenBrakingEnv(profile=EMERGENCY) for _ in range(3)]
    for env in singles:
        env.reset(seed=0)
    actions = np.tile(np.array([0, 100, TOP]), (8, 1))
    n_term, n_trunc, n_auto = _compare_vector_to_singles(venv, singles, actions)
    assert n_term >= 3 and n_trunc == 0 and n_auto >= 3


def test_sb3_adapter_matches_single_envs_with_same_step_autoreset():
    venv = RegenBrakingSB3VecEnv(3, seed=5, profile="random")
    obs = venv.reset()
    singles = [RegenBrakingEnv(profile="random") for _ in range(3)]
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=5 + i)[0])
    rng = np.random.default_rng(1)
    returns = np.zeros(3)
    lengths = np.zeros(3, np.int64)
    n_done = 0
    for k in range(70):
        act = rng.integers(0, N_LEVELS, 3)
        obs, rew, dones, infos = venv.step(act)
        assert obs.shape == (3, 14) and rew.dtype == np.float32 and dones.dtype == bool
        assert len(infos) == 3
        for i, env in enumerate(singles):
            where = f"step {k} env {i}"
            s_obs, s_rew, s_term, s_trunc, s_info = env.step(int(act[i]))
            returns[i] += s_rew
            lengths[i] += 1
            assert rew[i] == np.float32(s_rew), where
            assert bool(dones[i]) == (s_term or s_trunc), where
            if s_term or s_trunc:
                n_done += 1
                info = infos[i]
                np.testing.assert_array_equal(info["terminal_observation"], s_obs,
                                              err_msg=where)
                assert info["TimeLimit.truncated"] is s_trunc, where
                assert info["episode_battery_kj"] == pytest.approx(returns[i], rel=1e-12)
                # Monitor's episode info: return, length, a wall time
                assert info["episode"]["r"] == pytest.approx(returns[i], rel=1e-12), where
                assert info["episode"]["l"] == lengths[i], where
                assert info["episode"]["t"] >= 0.0
                _assert_same(info["ledger"], env.ledger(), f"{where} ledger")
                returns[i], lengths[i] = 0.0, 0
                s_obs, _ = env.reset()
            else:
                assert "terminal_observation" not in infos[i], where
            np.testing.assert_array_equal(obs[i], s_obs, err_msg=where)
    assert n_done >= 4


def test_sb3_adapter_seed_method_seeds_next_reset():
    venv = RegenBrakingSB3VecEnv(2, profile="random")
    venv.seed(7)
    obs = venv.reset()
    for i in range(2):
        single = RegenBrakingEnv(profile="random")
        np.testing.assert_array_equal(obs[i], single.reset(seed=7 + i)[0])
    assert not np.array_equal(obs[0], obs[1])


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


# --- 7. rate limit and action masks ------------------------------------------------------


def _band(center: int, d: int, n: int = N_LEVELS) -> np.ndarray:
    return np.abs(np.arange(n) - center) <= d


@pytest.mark.parametrize("d", [3, 5])
def test_rate_limit_and_action_masks(d):
    env = RegenBrakingEnv(profile=1, max_level_step=d)
    env.reset()
    mask = env.action_masks()
    assert mask.dtype == bool and mask.shape == (N_LEVELS,)
    np.testing.assert_array_equal(mask, _band(0, d))
    for k in range(1, 9):
        obs, _, _, _, info = env.step(TOP)
        assert info["applied_level"] == d * k
        assert obs[5] == pytest.approx(d * k / TOP, abs=1e-7)
        np.testing.assert_array_equal(env.action_masks(), _band(d * k, d))
    level = 8 * d
    _, _, _, _, info = env.step(0)
    assert info["applied_level"] == level - d
    _, _, _, _, info = env.step(level - d + d - 1)  # within reach: applied as commanded
    assert info["applied_level"] == level - 1


def test_no_rate_limit_applies_command_and_masks_all_true():
    env = RegenBrakingEnv(profile=1, max_level_step=None)
    env.reset()
    assert env.action_masks().all()
    for cmd in (200, 5, TOP, 0, 117):
        obs, _, _, _, info = env.step(cmd)
        assert info["applied_level"] == cmd
        assert obs[5] == pytest.approx(cmd / TOP, abs=1e-7)
        mask = env.action_masks()
        assert mask.shape == (N_LEVELS,) and mask.all()
    venv = RegenBrakingVectorEnv(2, profile=1, max_level_step=None)
    venv.reset()
    _, _, _, _, info = venv.step(np.array([200, 7]))
    np.testing.assert_array_equal(info["applied_level"], [200, 7])
    assert venv.action_masks().shape == (2, N_LEVELS) and venv.action_masks().all()


def test_vector_action_masks_match_single_envs():
    venv = RegenBrakingVectorEnv(3, profile=EMERGENCY)
    venv.reset()
    singles = [RegenBrakingEnv(profile=EMERGENCY) for _ in range(3)]
    for env in singles:
        env.reset()
    commands = np.array([TOP, 0, 50])
    np.testing.assert_array_equal(venv.action_masks(), np.stack([_band(0, 3)] * 3))
    pending = [False] * 3
    for _ in range(6):
        _, _, term, trunc, info = venv.step(commands)
        for i, env in enumerate(singles):
            if pending[i]:
                env.reset()
                pending[i] = False
            else:
                *_, s_term, s_trunc, _ = env.step(int(commands[i]))
                pending[i] = s_term or s_trunc
        masks = venv.action_masks()
        assert masks.shape == (3, N_LEVELS) and masks.dtype == bool
        for i, env in enumerate(singles):
            np.testing.assert_array_equal(masks[i], env.action_masks())
            np.testing.assert_array_equal(masks[i], _band(int(info["applied_level"][i]), 3))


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


def test_box_nan_raises_and_out_of_range_is_clipped():
    env = RegenBrakingEnv(action_type="box")
    env.reset()
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan], np.float32))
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


# --- 11. stable-baselines3 ----------------------------------------------------------------


def test_ppo_learns_a_few_steps_on_the_adapter():
    from stable_baselines3 import PPO

    venv = RegenBrakingSB3VecEnv(4, seed=0, profile="random")
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, device="cpu", seed=0)
    model.learn(64)
    assert model.num_timesteps >= 64
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (4,) and np.all((action >= 0) & (action < N_LEVELS))


class _MaskCheckingVecEnv(RegenBrakingSB3VecEnv):
    """Records whether every action given to step() was allowed by the current masks."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.checked = 0
        self.violations = 0

    def step_async(self, actions: np.ndarray) -> None:
        masks = self.action_masks()
        acts = np.asarray(actions).reshape(-1)
        self.violations += int((~masks[np.arange(self.num_envs), acts]).sum())
        self.checked += 1
        super().step_async(actions)


def test_maskable_ppo_respects_masks_from_env_method():
    from sb3_contrib import MaskablePPO
    from sb3_contrib.common.maskable.utils import get_action_masks

    venv = _MaskCheckingVecEnv(4, seed=0, profile="random")
    venv.reset()
    venv.step(np.array([TOP, 0, 10, 2]))
    assert venv.violations == 2  # the checker sees commands outside the band (TOP and 10)
    venv.checked = venv.violations = 0
    masks = venv.action_masks()
    assert masks.shape == (4, N_LEVELS)
    np.testing.assert_array_equal(np.stack(venv.env_method("action_masks")), masks)
    np.testing.assert_array_equal(get_action_masks(venv), masks)
    np.testing.assert_array_equal(venv.env_method("action_masks", indices=[2])[0], masks[2])
    assert not np.array_equal(masks[0], masks[1])
    model = MaskablePPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1,
                        device="cpu", seed=0)
    model.learn(64)
    assert model.num_timesteps >= 64
    assert venv.checked >= 16
    assert venv.violations == 0  # an unmasked policy over 225 levels would hit ~97 % outside


def test_vec_monitor_wraps_the_adapter():
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(RegenBrakingSB3VecEnv(2, seed=0, profile=EMERGENCY))
    venv.reset()
    lengths = np.zeros(2, int)
    episodes = []
    for _ in range(10):
        _, _, dones, infos = venv.step(np.array([TOP, 0]))
        lengths += 1
        for i in np.flatnonzero(dones):
            ep = infos[i]["episode"]
            assert ep["l"] == lengths[i]
            assert ep["r"] == pytest.approx(infos[i]["episode_battery_kj"], rel=1e-5)
            assert ep["r"] == pytest.approx(infos[i]["ledger"]["battery_kj"], rel=1e-5)
            episodes.append(ep)
            lengths[i] = 0
    assert len(episodes) >= 4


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


def _same_infos(ours: dict, theirs: dict, where: str) -> None:
    assert set(ours) == set(theirs), f"{where}: keys {sorted(set(ours) ^ set(theirs))}"
    for key, value in theirs.items():
        if isinstance(value, dict):
            _same_infos(ours[key], value, f"{where}.{key}")
        elif key == "final_obs":
            for a, b in zip(ours[key], value, strict=True):
                assert (a is None and b is None) or np.array_equal(a, b), where
        else:
            np.testing.assert_array_equal(ours[key], value, err_msg=f"{where}.{key}")
            assert np.asarray(ours[key]).dtype == np.asarray(value).dtype, f"{where}.{key}"


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_native_vector_env_equals_sync_vector_env(mode: str) -> None:
    # Gymnasium's own vectorisation of the single env is the reference: the same
    # observations, rewards, flags and infos (keys, `_key` masks, values, dtypes), resets
    # included, on the same seeds.
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    n = 3
    ours = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                        profile="random", autoreset_mode=mode)
    theirs = SyncVectorEnv([lambda: RegenBrakingEnv(profile="random") for _ in range(n)],
                           autoreset_mode=AutoresetMode[mode.upper()])
    assert ours.autoreset_mode == AutoresetMode[mode.upper()] == ours.metadata["autoreset_mode"]
    o1, i1 = ours.reset(seed=4)
    o2, i2 = theirs.reset(seed=4)
    np.testing.assert_array_equal(o1, o2)
    _same_infos(i1, i2, "reset")
    rng = np.random.default_rng(2)
    resets = 0
    for k in range(60):
        act = rng.integers(0, N_LEVELS, n)
        r1, r2 = ours.step(act), theirs.step(act)
        for a, b, name in zip(r1[:4], r2[:4], ("obs", "reward", "terminated", "truncated"),
                              strict=True):
            np.testing.assert_array_equal(a, b, err_msg=f"step {k} {name}")
        _same_infos(r1[4], r2[4], f"step {k}")
        resets += int(np.sum(r1[2] | r1[3]))
    assert resets >= 3


def test_native_vector_env_refuses_misuse() -> None:
    venv = RegenBrakingVectorEnv(num_envs=2)
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.array([3, 3]))
    with pytest.raises(ValueError, match="autoreset_mode: must be AutoresetMode"):
        RegenBrakingVectorEnv(num_envs=2, autoreset_mode="disabled")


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
