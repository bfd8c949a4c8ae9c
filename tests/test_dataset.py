"""DP demonstrations: the dataset file round trip, its integrity checks, the Minari export."""

from __future__ import annotations

import dataclasses
import json
import os
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from agent_helpers import ENV, ENV_KWARGS

import regen_env
from agents.dataset import (
    FORMAT_VERSION,
    Q_UNREACHABLE_KJ,
    build_dataset,
    load_dataset,
    record_episode,
    save_dataset,
)
from agents.policy import (
    ActionCoding,
)
from dp_expert.dp import DPSolver
from regen_env.env import RegenBrakingEnv
from regen_env.profiles import random_profiles


# --- dataset -------------------------------------------------------------------------------
def test_fixed_profiles_are_recorded_after_the_random_ones(dataset: Path,
                                                           tmp_path: Path) -> None:
    from regen_env.params import get_preset
    from regen_env.profiles.cycles import SpeedTrace, cycle_profiles

    kmh = np.array([0, 30, 50, 50, 40, 25, 10, 0, 0, 20, 35, 35, 20, 5, 0], float)
    events = cycle_profiles(SpeedTrace("town", np.arange(kmh.size, dtype=float), kmh / 3.6),
                            get_preset("paper"))
    assert len(events) == 2
    path = build_dataset(tmp_path / "d.npz", 3, seed=11, env=ENV, workers=1,
                         extra_profiles=events)
    demos, base = load_dataset(path), load_dataset(dataset)
    assert demos.n_episodes == 5 and [p.name for p in demos.extra_profiles] == ["town_0",
                                                                               "town_1"]
    # the random episodes are the same draws as a dataset without extras (seed 11)
    n = base.episode_starts[3]
    np.testing.assert_array_equal(demos.actions[:n], base.actions[:n])
    np.testing.assert_array_equal(demos.obs[:n], base.obs[:n])
    # the profiles come back in order, the extras whole; their episodes are the DP's
    profiles = demos.profiles()
    assert [p.name for p in profiles[:3]] == [p.name for p in random_profiles(3, 11)]
    env = RegenBrakingEnv(**ENV_KWARGS)
    for e, prof in ((3, events[0]), (4, events[1])):
        assert profiles[e].to_dict() == prof.to_dict()
        a, b = demos.episode_starts[e], demos.episode_starts[e + 1]
        res = DPSolver(env.model).solve(prof)
        np.testing.assert_array_equal(demos.actions[a:b], res.plan[:b - a])
        assert demos.dp_kj[e] == pytest.approx(res.predicted_j * 1e-3, rel=1e-5)
    # a profile the env would refuse is refused before any DP is solved, by name
    heavy = dataclasses.replace(events[0], load_kg=900.0)  # over vehicle.max_payload_kg
    with pytest.raises(ValueError, match="'town_0': load_kg=900.0 exceeds"):
        build_dataset(tmp_path / "bad.npz", 1, seed=11, env=ENV, workers=1,
                      extra_profiles=[heavy])
    assert not (tmp_path / "bad.npz").exists()


def test_dataset_round_trip_is_what_was_recorded(dataset: Path) -> None:
    demos = load_dataset(dataset)
    assert demos.n_episodes == 24
    assert demos.env == ENV.replace(profile="random")
    env = RegenBrakingEnv(**ENV_KWARGS)
    levels_coding = ActionCoding(225, 3, delta=False)  # the masks BC derives from obs
    for e, prof in list(enumerate(random_profiles(24, 11)))[:4]:
        ep = record_episode(env, prof)
        a, b = demos.episode_starts[e], demos.episode_starts[e + 1]
        np.testing.assert_array_equal(demos.actions[a:b], ep["actions"])
        np.testing.assert_array_equal(demos.obs[a:b], ep["obs"].astype(np.float32))
        np.testing.assert_allclose(demos.rewards[a:b], ep["rewards"], rtol=1e-6)
        # the feasible levels derived from a recorded observation are the env's own masks
        env.reset(options={"profile": prof})
        for t in range(a, b):
            np.testing.assert_array_equal(levels_coding.masks(demos.obs[t]),
                                          env.action_masks())
            env.step(int(demos.actions[t]))
        assert demos.terminations[b - 1] or demos.truncations[b - 1]
        assert not (demos.terminations[a:b - 1] | demos.truncations[a:b - 1]).any()
        # the recorded actions are the DP's plan and score what the DP predicts
        res = DPSolver(env.model).solve(prof)
        np.testing.assert_array_equal(demos.actions[a:b], res.plan[:b - a])
        assert demos.dp_kj[e] == pytest.approx(res.predicted_j * 1e-3, rel=1e-5)
    # every recorded action is inside its own rate-limit mask
    masks = levels_coding.masks(demos.obs)
    assert masks[np.arange(demos.actions.size), demos.actions].all()
    # off-path labels: the DP's decision from that previous level, feasible under its mask
    assert demos.aug_obs.shape[0] >= 8 * 10
    aug_masks = levels_coding.masks(demos.aug_obs)
    assert aug_masks[np.arange(demos.aug_actions.size), demos.aug_actions].all()
    prof = random_profiles(24, 11)[0]
    res = DPSolver(env.model).solve(prof)
    ep = record_episode(env, prof, seed=11 * 100_003)
    levels = np.rint(ep["aug_obs"][:, 5] * 224).astype(int)
    per_stage = [min(8, 3 * k + 1) for k in range(res.plan.size)]  # reachable from 0
    stages = np.repeat(np.arange(res.plan.size), per_stage)[:levels.size]
    np.testing.assert_array_equal(ep["aug_actions"], res.decision[stages, levels])
    np.testing.assert_array_equal(demos.aug_actions[:levels.size], ep["aug_actions"])
    # action values: Q_k(j) = R_k(j) + V_{k+1}(j); the DP's own choice maximises Q among the
    # rate-feasible levels, and off-path rows point at their own stage's Q row
    n = ep["actions"].size
    q = (res.stage_rewards_j[:n] + res.value_j[1:n + 1]) * 1e-3
    reach = res.stage_rewards_j[:n] > -1e17
    np.testing.assert_allclose(ep["q_kj"][reach], q[reach], rtol=1e-6)
    assert (ep["q_kj"][~reach] == Q_UNREACHABLE_KJ).all()
    np.testing.assert_allclose(demos.q_kj[:n], ep["q_kj"])
    best = np.where(levels_coding.masks(ep["obs"]), ep["q_kj"], -np.inf).max(axis=1)
    np.testing.assert_allclose(ep["q_kj"][np.arange(n), ep["actions"]], best, rtol=1e-6)
    np.testing.assert_array_equal(demos.aug_rows[:levels.size], stages)
    aug_best = np.where(levels_coding.masks(ep["aug_obs"]), demos.q_kj[stages],
                        -np.inf).max(axis=1)
    np.testing.assert_allclose(demos.q_kj[stages, ep["aug_actions"]], aug_best, rtol=1e-6)


def test_interrupted_or_altered_dataset_does_not_load(dataset: Path, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(dataset.read_bytes()[: dataset.stat().st_size // 2])
    with pytest.raises(ValueError, match="truncated.npz"):
        load_dataset(truncated)
    demos = load_dataset(dataset)
    episodes = [{"obs": demos.obs[:3], "actions": demos.actions[:3],
                 "rewards": demos.rewards[:3], "terminations": demos.terminations[:3],
                 "truncations": demos.truncations[:3],
                 "final_obs": demos.obs[3], "q_kj": demos.q_kj[:3],
                 "aug_obs": demos.aug_obs[:2], "aug_actions": demos.aug_actions[:2],
                 "aug_stages": np.zeros(2, np.int64)}]
    target = tmp_path / "interrupted.npz"

    def crash(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        save_dataset(target, episodes, ENV)
    monkeypatch.undo()
    assert not target.exists()
    assert not list(tmp_path.glob(".interrupted.npz.*"))  # no temp file left behind
    # altered arrays: the checksum catches them
    with np.load(dataset) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["actions"] = arrays["actions"].copy()
    arrays["actions"][0] += 1
    altered = tmp_path / "altered.npz"
    np.savez(altered, **arrays)
    with pytest.raises(ValueError, match="checksum"):
        load_dataset(altered)


def test_dataset_of_another_version_is_refused(dataset: Path, tmp_path: Path) -> None:
    with np.load(dataset) as data:
        arrays = {k: data[k] for k in data.files}
    header = json.loads(str(arrays["header"]))
    header["version"] = FORMAT_VERSION + 1
    arrays["header"] = np.array(json.dumps(header))
    other = tmp_path / "v2.npz"
    np.savez(other, **arrays)
    with pytest.raises(ValueError, match=r"v2\.npz.*version"):
        load_dataset(other)


def test_minari_export_round_trip(dataset: Path, tmp_path: Path,
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    minari = pytest.importorskip("minari")
    from agents.dataset import export_minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    demos = load_dataset(dataset)
    export_minari(demos, "regen/dp-test-v0")
    loaded = minari.load_dataset("regen/dp-test-v0")
    assert loaded.total_episodes == demos.n_episodes
    ep = next(loaded.iterate_episodes([0]))
    a, b = demos.episode_starts[0], demos.episode_starts[1]
    np.testing.assert_array_equal(ep.actions, demos.actions[a:b])
    np.testing.assert_allclose(ep.observations[:-1], demos.obs[a:b])
    np.testing.assert_allclose(ep.observations[-1], demos.final_obs[0])
    # the stored spec and each episode's options replay the episode bit for bit
    env = loaded.recover_environment()
    for ep, meta in zip(loaded.iterate_episodes([0, 1, 2]),
                        loaded.storage.get_episode_metadata([0, 1, 2]), strict=True):
        obs, _ = env.reset(options=meta["options"])
        replayed = [obs]
        for action in ep.actions:
            obs, reward, *_ = env.step(int(action))
            replayed.append(obs)
        np.testing.assert_array_equal(np.array(replayed), ep.observations)


def test_minari_data_collector_records_the_infos(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    # one info layout at reset and step: Minari's DataCollector(record_infos=True) stores it
    minari = pytest.importorskip("minari")
    pytest.importorskip("jax")  # minari[create]
    from regen_env.info import INFO_KEYS

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    env = minari.DataCollector(gym.make(regen_env.ENV_ID, profile="random"),
                               record_infos=True)
    lengths = []
    for seed in range(2):
        env.reset(seed=seed)
        done, n = False, 0
        while not done:
            _, _, terminated, truncated, _ = env.step(np.int64(60))
            done, n = terminated or truncated, n + 1
        lengths.append(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        dataset = env.create_dataset(dataset_id="regen/collected-v0", algorithm_name="test")
    for ep, n in zip(dataset.iterate_episodes(), lengths, strict=True):
        assert set(ep.infos) == set(INFO_KEYS)
        assert all(len(ep.infos[k]) == n + 1 for k in INFO_KEYS)  # the reset's and n steps'
        assert ep.infos["battery_kj"][0] == 0.0 and ep.infos["ledger_battery_kj"][-1] > 0
