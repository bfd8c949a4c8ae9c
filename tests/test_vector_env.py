"""The native vector env against the single env and Gymnasium's SyncVectorEnv; the rate
limit and action masks in both."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from env_helpers import (
    EMERGENCY,
    N_LEVELS,
    TOP,
    _assert_same,
    _band,
    same_vector_infos,
)

from regen_env import ENV_ID
from regen_env.env import RegenBrakingEnv
from regen_env.info import INFO_KEYS
from regen_env.profiles import ALL_FAMILIES
from regen_env.sb3 import RegenBrakingSB3VecEnv
from regen_env.vector_env import RegenBrakingVectorEnv

# --- 4. parity: vector env and SB3 adapter against the single env ------------------------


def _compare_vector_to_singles(venv: RegenBrakingVectorEnv, singles: list[RegenBrakingEnv],
                               actions: np.ndarray,
                               pending: list[bool] | None = None) -> tuple[int, int, int]:
    """Step both side by side; returns (#terminated, #truncated, #autoreset steps).

    ``pending`` (updated in place) carries the sub-envs whose reset is due at the next
    step from one call to the next.
    """
    n = venv.num_envs
    pending = [False] * n if pending is None else pending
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


@pytest.mark.parametrize("built_on", ["random", 1])
def test_vector_env_matches_single_envs_random_profiles_across_autoreset(built_on):
    # Built on paper profile 1, the batch holds 2 breakpoints per car until the reset
    # switches it to random draws, which widen it.
    venv = RegenBrakingVectorEnv(num_envs=3, profile=built_on)
    obs, _ = venv.reset(seed=10, options=None if built_on == "random" else {"profile": "random"})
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



# --- 7. rate limit and action masks ------------------------------------------------------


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
    same_vector_infos(i1, i2, "reset")
    rng = np.random.default_rng(2)
    resets = 0
    for k in range(60):
        act = rng.integers(0, N_LEVELS, n)
        r1, r2 = ours.step(act), theirs.step(act)
        for a, b, name in zip(r1[:4], r2[:4], ("obs", "reward", "terminated", "truncated"),
                              strict=True):
            np.testing.assert_array_equal(a, b, err_msg=f"step {k} {name}")
        same_vector_infos(r1[4], r2[4], f"step {k}")
        resets += int(np.sum(r1[2] | r1[3]))
    assert resets >= 3


def test_info_masks_are_each_keys_own() -> None:
    # As SyncVectorEnv's: writing one key's mask (Gymnasium's _add_info merges infos in
    # place) must not change another's, nor the next step's.
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    _, info = venv.reset(seed=0)
    info["_beta"][0] = False
    assert info["_speed_mps"][0] and info["_ledger_battery_kj"][0]
    _, _, _, _, step_info = venv.step(np.zeros(3, np.int64))
    assert step_info["_beta"].all()


def test_native_vector_env_refuses_misuse() -> None:
    venv = RegenBrakingVectorEnv(num_envs=2)
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.array([3, 3]))
    with pytest.raises(ValueError, match="autoreset_mode: must be AutoresetMode"):
        RegenBrakingVectorEnv(num_envs=2, autoreset_mode="disabled")


def test_vector_env_matches_single_envs_on_a_family_mixture_across_autoresets():
    # the vector env draws and loads all resetting rows at once, and builds their Profiles
    # only when read: the cars, and the profiles read back, must be the single envs'
    mix = {"random": {"families": ["taps", "emergency", "descent", "low_mu", "creep",
                                   "ice_patch"],
                      "family_weights": [1, 2, 1, 1, 1, 2], "grade_rad": [-0.08, 0.08]}}
    venv = RegenBrakingVectorEnv(num_envs=12, profile=mix)
    obs, _ = venv.reset(seed=[100 + 7 * i for i in range(12)])
    singles = [RegenBrakingEnv(profile=mix) for _ in range(12)]
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=100 + 7 * i)[0])
    actions = np.random.default_rng(4).integers(0, N_LEVELS, (70, 12))
    pending = [False] * 12
    n_term, n_trunc, n_auto = _compare_vector_to_singles(venv, singles, actions[:35], pending)
    assert [env.profile for env in singles] == list(venv.profiles)
    n_auto += _compare_vector_to_singles(venv, singles, actions[35:], pending)[2]
    assert n_auto >= 12, n_auto
    assert [env.profile for env in singles] == venv.profiles[:]
    assert len({p.family for p in venv.profiles}) >= 3
    assert any(p.mu_points is not None for p in venv.profiles)  # an ice patch among them


@pytest.mark.parametrize(("n_levels", "max_level_step"), [(2, 3), (225, None)])
def test_the_interval_fractions_stay_in_0_1(n_levels: int, max_level_step: int | None) -> None:
    # cut_frac and abs_active_frac are sums over substeps divided by the interval: they read
    # 1 + 2 ulp before they were capped (the substeps' lengths sum to dt only to rounding)
    venv = gym.make_vec(ENV_ID, num_envs=64, vectorization_mode="vector_entry_point",
                        n_levels=n_levels, max_level_step=max_level_step,
                        profile={"random": {"families": list(ALL_FAMILIES)}})
    venv.reset(seed=1)
    seen = {"cut_frac": 0.0, "abs_active_frac": 0.0}
    for _ in range(300):
        _, _, _, _, info = venv.step(np.full(64, n_levels - 1))
        for key in seen:
            assert np.all((info[key] >= 0.0) & (info[key] <= 1.0)), (key, info[key].max())
            seen[key] = max(seen[key], float(info[key].max()))
        assert np.all((info["demand_met"] >= 0.0) & (info["demand_met"] <= 1.0))
    assert seen["cut_frac"] == 1.0 and seen["abs_active_frac"] > 0.5  # the edges were reached
