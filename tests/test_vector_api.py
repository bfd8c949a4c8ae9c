"""The native vector env in other RL code: copies, seed sequences, time limits, reset options.

Each case is what Gymnasium's ``SyncVectorEnv`` over the single env (or SB3's
``DummyVecEnv``) does with the same call; the native env must do the same or refuse it
with a ``ValueError`` that names the argument.
"""

from __future__ import annotations

import copy
import json
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from env_helpers import N_LEVELS, same_vector_infos
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from regen_env import ENV_ID
from regen_env.env import RegenBrakingEnv
from regen_env.sb3 import RegenBrakingSB3VecEnv
from regen_env.vector_env import RegenBrakingVectorEnv


def _native(n: int = 3, **kw: object) -> RegenBrakingVectorEnv:
    return gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                        profile="random", **kw).unwrapped


def _first_speeds(venv: RegenBrakingVectorEnv, **reset: object) -> np.ndarray:
    return venv.reset(**reset)[0][:, 0].copy()


def test_a_copy_draws_from_its_own_generators() -> None:
    # the compiled draw reads each generator through its address: a copy that kept the
    # original's addresses would advance the original's generators, not its own
    ref = _native()
    ref.reset(seed=0)
    expected = [_first_speeds(ref) for _ in range(2)]
    for clone in (copy.deepcopy, lambda v: pickle.loads(pickle.dumps(v))):
        venv = _native()
        venv.reset(seed=0)
        twin = clone(venv)
        np.testing.assert_array_equal(_first_speeds(twin), expected[0])
        np.testing.assert_array_equal(_first_speeds(twin), expected[1])
        np.testing.assert_array_equal(_first_speeds(venv), expected[0])  # untouched


def test_a_pickled_env_resets_in_another_process() -> None:
    # the addresses of this process mean nothing in another one (it crashed there before)
    venv = _native(2)
    venv.reset(seed=5)
    expected = _first_speeds(copy.deepcopy(venv))
    code = ("import json, pickle, sys; v = pickle.loads(sys.stdin.buffer.read()); "
            "print(json.dumps(v.reset()[0][:, 0].tolist()))")
    done = subprocess.run([sys.executable, "-c", code], input=pickle.dumps(venv),
                          capture_output=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    np.testing.assert_array_equal(np.array(json.loads(done.stdout), np.float32), expected)


@pytest.mark.parametrize("seeds", [(3, 8, 1), range(3, 6), np.array([3, 8, 1]),
                                   np.array([3, 8, 1], np.uint32)])
def test_any_sequence_of_seeds_is_the_list(seeds: object) -> None:
    listed = _first_speeds(_native(), seed=[int(s) for s in seeds])  # type: ignore[attr-defined]
    np.testing.assert_array_equal(_first_speeds(_native(), seed=seeds), listed)
    np.testing.assert_array_equal(_first_speeds(_native(), seed=np.int64(3)),
                                  _first_speeds(_native(), seed=3))


@pytest.mark.parametrize("seed, message", [
    ([1, 2], "a sequence of 3 seeds"), (-1, "must be None, an integer >= 0"),
    ([1, -2, 3], "each entry must be None or an integer >= 0, got -2"),
    ([1, 2.5, 3], "got 2.5"), ([1, True, 3], "got True"), ("123", "got '123'"),
    (2.0, "got 2.0"), (True, "got True")])
def test_bad_seeds_are_refused(seed: object, message: str) -> None:
    with pytest.raises(ValueError, match=f"seed: .*{message}"):
        _native().reset(seed=seed)


def test_none_in_a_seed_sequence_leaves_that_sub_env_unseeded() -> None:
    a = _first_speeds(_native(), seed=[4, None, 6])
    b = _first_speeds(_native(), seed=[4, None, 6])
    assert a[0] == b[0] and a[2] == b[2]
    assert a[1] != b[1]  # fresh entropy, as the single env's reset(seed=None)


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_max_episode_steps_truncates_as_time_limit(mode: str) -> None:
    # gymnasium.make(max_episode_steps=k) wraps the single env in TimeLimit; make_vec hands
    # the native env the same argument
    n, k = 3, 7
    ours = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                        profile="random", autoreset_mode=mode, max_episode_steps=k)
    theirs = SyncVectorEnv([lambda: gym.make(ENV_ID, profile="random", max_episode_steps=k,
                                             disable_env_checker=True) for _ in range(n)],
                           autoreset_mode=AutoresetMode[mode.upper()])
    o1, i1 = ours.reset(seed=11)
    o2, i2 = theirs.reset(seed=11)
    np.testing.assert_array_equal(o1, o2)
    same_vector_infos(i1, i2, "reset")
    actions = np.random.default_rng(3).integers(0, N_LEVELS, (40, n))
    cut = 0
    for step, act in enumerate(actions):
        r1, r2 = ours.step(act), theirs.step(act)
        for a, b, name in zip(r1[:4], r2[:4], ("obs", "reward", "terminated", "truncated"),
                              strict=True):
            np.testing.assert_array_equal(a, b, err_msg=f"step {step} {name}")
        same_vector_infos(r1[4], r2[4], f"step {step}")
        cut += int(r1[3].sum())
    assert cut >= 2 * n  # the limit, not the profiles' ends, cut most episodes


@pytest.mark.parametrize("value", [0, -3, 2.5, True, "7"])
def test_bad_max_episode_steps_are_refused(value: object) -> None:
    with pytest.raises(ValueError, match="max_episode_steps: must be None or an integer >= 1"):
        RegenBrakingVectorEnv(num_envs=2, max_episode_steps=value)  # type: ignore[arg-type]


def test_render_mode_is_refused_naming_the_sync_mode() -> None:
    with pytest.raises(ValueError, match="render_mode: .*vectorization_mode='sync'"):
        gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                     render_mode="rgb_array")
    assert _native(render_mode=None).render_mode is None


def test_initial_level_option_as_sync_vector_env() -> None:
    # every sub-env starts at the level; autoresets start at 0 (Gymnasium's autoreset
    # calls reset() without options)
    n = 3
    ours = _native(n, max_level_step=3)
    theirs = SyncVectorEnv([lambda: RegenBrakingEnv(profile="random") for _ in range(n)])
    o1, i1 = ours.reset(seed=2, options={"initial_level": 50})
    o2, i2 = theirs.reset(seed=2, options={"initial_level": 50})
    np.testing.assert_array_equal(o1, o2)
    same_vector_infos(i1, i2, "reset")
    assert ours.action_masks()[:, 47:54].all() and not ours.action_masks()[:, 46].any()
    ends = 0
    for step in range(45):
        act = np.full(n, 50 - min(step, 16) * 3)  # down the rate limit to 2, then held
        r1, r2 = ours.step(act), theirs.step(act)
        for a, b in zip(r1[:4], r2[:4], strict=True):
            np.testing.assert_array_equal(a, b, err_msg=f"step {step}")
        same_vector_infos(r1[4], r2[4], f"step {step}")
        ends += int((r1[2] | r1[3]).sum())
    assert ends >= 1
    with pytest.raises(ValueError, match=r"options: initial_level: level 225 outside \[0, 224\]"):
        ours.reset(options={"initial_level": 225})


def test_sb3_adapter_refuses_a_reset_mask() -> None:
    # SB3's reset() resets every car, and the adapter's episode counters with them
    venv = RegenBrakingSB3VecEnv(num_envs=2, seed=0, profile=1)
    venv.set_options({"reset_mask": np.array([True, False])})
    with pytest.raises(ValueError, match="set_options: reset_mask: SB3's reset"):
        venv.reset()


def test_sb3_adapter_passes_its_options_once() -> None:
    venv = RegenBrakingSB3VecEnv(num_envs=2, seed=0, profile=1)
    venv.set_options({"profile": 2})
    venv.reset()
    assert [p.name for p in venv.venv.profiles] == ["paper_2", "paper_2"]
    assert venv._options == [{}, {}]  # used once, as DummyVecEnv uses them
    venv.set_options([{"profile": 1}, {"profile": 3}])
    with pytest.raises(ValueError, match="set_options: the batched env takes one options"):
        venv.reset()


@pytest.mark.parametrize(("actions", "message"), [
    (np.array([3, 225, -1]), r"actions: sub-env 1: level 225 outside \[0, 224\]"),
    (np.array([-2, 0, 5]), r"actions: sub-env 0: level -2 outside \[0, 224\]"),
    (np.array([3.0, 1.0, 2.0]), r"actions: expected 3 integer levels, got shape \(3,\) dtype"),
    (np.array([3, 1]), r"actions: expected 3 integer levels, got shape \(2,\)")])
def test_bad_actions_are_refused_naming_the_sub_env(actions: np.ndarray, message: str) -> None:
    venv = _native(3)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        venv.step(actions)


def _sync(n: int = 3) -> SyncVectorEnv:
    return SyncVectorEnv([lambda: RegenBrakingEnv(profile="random") for _ in range(n)])


def _same_steps(ours: RegenBrakingVectorEnv, theirs: SyncVectorEnv, actions: np.ndarray,
                where: str) -> None:
    for step, act in enumerate(actions):
        r1, r2 = ours.step(act), theirs.step(act)
        for a, b in zip(r1[:4], r2[:4], strict=True):
            np.testing.assert_array_equal(a, b, err_msg=f"{where}, step {step}")
        same_vector_infos(r1[4], r2[4], f"{where}, step {step}")


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_reset_mask_resets_only_those_sub_envs_as_sync_vector_env(mode: str) -> None:
    # SyncVectorEnv resets the masked sub-envs only, with their entries of the seed list,
    # and its info holds only theirs; the others go on mid-episode
    ours = _native(3, autoreset_mode=mode)
    theirs = SyncVectorEnv([lambda: RegenBrakingEnv(profile="random") for _ in range(3)],
                           autoreset_mode=AutoresetMode[mode.upper()])
    ours.reset(seed=4)
    theirs.reset(seed=4)
    actions = np.random.default_rng(1).integers(0, 4, (30, 3))
    _same_steps(ours, theirs, actions[:5], "before")
    for seed, mask in ((None, [True, False, True]), ([7, 8, 9], [False, True, False])):
        mask_arr = np.array(mask)
        o1, i1 = ours.reset(seed=seed, options={"reset_mask": mask_arr})
        o2, i2 = theirs.reset(seed=seed, options={"reset_mask": mask_arr.copy()})
        np.testing.assert_array_equal(o1, o2)
        same_vector_infos(i1, i2, f"reset {mask}")
        np.testing.assert_array_equal(i1["_time_s"], mask)
        assert (o1[mask_arr, 0] != 0).all() and i1["time_s"][mask_arr].max() == 0.0
        _same_steps(ours, theirs, actions[5:15], f"after {mask}")


def test_the_first_reset_must_reset_every_sub_env() -> None:
    # SyncVectorEnv's never-reset sub-envs raise ResetNeeded on step; ours would step
    # made-up transitions of an empty batch row
    venv = _native(3)
    with pytest.raises(ValueError, match="reset_mask: the first reset must reset every"):
        venv.reset(seed=1, options={"reset_mask": np.array([True, False, False])})
    venv.reset(seed=1, options={"reset_mask": np.ones(3, bool)})
    venv.step(np.zeros(3, np.int64))
    venv.reset(options={"reset_mask": np.array([True, False, False])})  # now it may


def test_reseeding_a_shallow_copy_leaves_the_original_alone() -> None:
    a = _native(2)
    a.reset(seed=1)
    expected = _first_speeds(copy.deepcopy(a))
    b = copy.copy(a)
    b.reset(seed=5)
    assert a.np_random_seed == (1, 2) and b.np_random_seed == (5, 6)
    np.testing.assert_array_equal(_first_speeds(a), expected)


@pytest.mark.parametrize(("mask", "message"), [
    ([True, False, True], "a NumPy bool array"), (np.array([1, 0, 1]), "bool array"),
    (np.array([True, False]), r"of shape \(3,\)"), (np.zeros(3, bool), "at least one True")])
def test_bad_reset_masks_are_refused(mask: object, message: str) -> None:
    venv = _native(3)
    with pytest.raises(ValueError, match=f"options: reset_mask must be .*{message}"):
        venv.reset(options={"reset_mask": mask})
    with pytest.raises(ValueError, match="reset_mask with profile: .*vectorization_mode='sync'"):
        venv.reset(options={"reset_mask": np.ones(3, bool), "profile": 2})


def test_np_random_seed_is_each_sub_envs_seed() -> None:
    venv = _native(3)
    venv.reset(seed=5)
    theirs = _sync(3)
    theirs.reset(seed=5)
    assert venv.np_random_seed == theirs.np_random_seed == (5, 6, 7)
    # an unseeded sub-env reports the entropy its generator was drawn from: seeding another
    # env with it draws the same profiles
    unseeded = _native(3)
    drawn = [_first_speeds(unseeded, seed=[1, None, 3]), _first_speeds(unseeded)]
    seeds = unseeded.np_random_seed
    assert seeds[0] == 1 and seeds[2] == 3 and seeds[1] > 2**64
    replayed = _native(3)
    np.testing.assert_array_equal(_first_speeds(replayed, seed=list(seeds)), drawn[0])
    np.testing.assert_array_equal(_first_speeds(replayed), drawn[1])


@pytest.mark.parametrize("mode", ["SameStep", "NextStep", "same_step", "NEXT_STEP",
                                  AutoresetMode.SAME_STEP])
def test_autoreset_mode_by_gymnasium_value_name_or_enum(mode: object) -> None:
    venv = RegenBrakingVectorEnv(2, autoreset_mode=mode)  # type: ignore[arg-type]
    assert venv.autoreset_mode is AutoresetMode(venv.metadata["autoreset_mode"])
    assert venv.autoreset_mode.value in str(mode) or venv.autoreset_mode.name in str(
        mode).upper()


@pytest.mark.parametrize("mode", ["Disabled", AutoresetMode.DISABLED, "same", 1])
def test_other_autoreset_modes_are_refused(mode: object) -> None:
    with pytest.raises(ValueError, match="autoreset_mode: must be AutoresetMode.NEXT_STEP"):
        RegenBrakingVectorEnv(2, autoreset_mode=mode)  # type: ignore[arg-type]


def test_num_envs_may_be_a_numpy_integer() -> None:
    venv = gym.make_vec(ENV_ID, num_envs=np.int64(2), vectorization_mode="vector_entry_point")
    assert type(venv.num_envs) is int and venv.reset(seed=0)[0].shape[0] == 2
    for bad in (np.float64(2.0), np.int64(0), np.bool_(True)):
        with pytest.raises(ValueError, match="num_envs: must be an integer >= 1"):
            RegenBrakingVectorEnv(bad)  # type: ignore[arg-type]
