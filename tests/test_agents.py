"""Demonstrations, BC, PPO fine-tuning, the agent interface and `regen evaluate`."""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import regen_env
from agents.base import AGENT_NAMES, GUARDED, LEARNED, ROLLOUT, make_agent, run_episode
from agents.bc import _soft_target_loss
from agents.dataset import (
    FORMAT_VERSION,
    Q_UNREACHABLE_KJ,
    Demonstrations,
    build_dataset,
    load_dataset,
    record_episode,
    save_dataset,
)
from agents.diagnostics import neighbour_regrets
from agents.policy import (
    ActionCoding,
    BCConfig,
    bc_accuracy,
    bc_regret_kj,
    checkpoint_env,
    coded_action_values,
    coding_for,
    load_policy,
    make_policy,
    policy_config,
    save_policy,
    soft_targets,
    train_bc,
    visited_states,
)
from agents.ppo import AnchoredPPO, PPOConfig, finetune
from agents.selection import SelectionScore, SelectionSplit
from dp_expert.dp import DPSolver
from regen_env import kernel as K
from regen_env.config import MODEL_FIELDS, EnvConfig
from regen_env.env import RegenBrakingEnv
from regen_env.profiles import random_profiles, save_profiles
from train.figures import trace_profiles
from train.schema import validate_results

ENV = EnvConfig(max_level_step=3)
ENV_KWARGS = ENV.to_dict()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("ds") / "demos.npz"
    return build_dataset(path, 24, seed=11, env=ENV, workers=1)


@pytest.fixture(scope="module")
def bc(dataset: Path, tmp_path_factory: pytest.TempPathFactory):
    demos = load_dataset(dataset)
    policy, metrics = train_bc(demos, BCConfig(epochs=25, seed=0))
    out = save_policy(policy, tmp_path_factory.mktemp("bc") / "bc", demos.env,
                      BCConfig().policy)
    return policy, metrics, out


# --- dataset -------------------------------------------------------------------------------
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


# --- BC --------------------------------------------------------------------------------------
@pytest.mark.parametrize("delta", [True, False])
@pytest.mark.parametrize("max_step", [1, 3, None])
def test_action_coding_round_trip_and_masks(max_step: int | None, delta: bool) -> None:
    coding = ActionCoding(11, max_step, delta)
    rng = np.random.default_rng(0)
    obs = np.zeros((50, 14), np.float32)
    prev = rng.integers(0, 11, 50)
    obs[:, 5] = prev / 10  # applied_level_frac
    masks = coding.masks(obs)
    assert masks.shape == (50, coding.n_actions)
    for row in range(50):
        feasible = np.flatnonzero(masks[row])
        levels = coding.to_level(feasible, np.repeat(obs[row:row + 1], feasible.size, 0))
        # the feasible actions are exactly the rate-feasible levels, each once
        expect = np.arange(11) if max_step is None else np.arange(
            max(prev[row] - max_step, 0), min(prev[row] + max_step, 10) + 1)
        np.testing.assert_array_equal(np.sort(levels), expect)
        np.testing.assert_array_equal(coding.encode(levels, np.repeat(
            obs[row:row + 1], levels.size, 0)), feasible)
    if max_step is not None and delta:  # "ramp as fast as allowed" is one constant action
        assert np.all(coding.to_level(np.full(50, 2 * max_step), obs) == prev + max_step)


@pytest.mark.parametrize("delta", [True, False])
def test_soft_targets_by_hand(delta: bool) -> None:
    coding = ActionCoding(6, 1, delta)
    q = np.array([[0.0, 1.0, 1.0, 0.9, Q_UNREACHABLE_KJ, 0.0]], np.float32)
    obs = np.zeros((2, 14), np.float32)
    obs[:, 5] = [2 / 5, 4 / 5]  # previous levels 2 and 4
    p = soft_targets(q, np.array([0, 0]), obs, coding, 0.1)
    e = np.exp(-1.0)  # regret 0.1 kJ at temperature 0.1 kJ
    # from level 2: levels 1, 2, 3 feasible with values 1, 1, 0.9
    row0 = np.array([1, 1, e]) / (2 + e)
    # from level 4: levels 3 (0.9), 4 (unreachable), 5 (0.0)
    row1 = np.array([1, 0, np.exp(-9.0)]) / (1 + np.exp(-9.0))
    if delta:
        np.testing.assert_allclose(p, [row0, row1], rtol=1e-5)
    else:
        expect = np.zeros((2, 6))
        expect[0, 1:4], expect[1, 3:6] = row0, row1
        np.testing.assert_allclose(p, expect, rtol=1e-5, atol=1e-12)


def _aliased_demos() -> Demonstrations:
    """Two futures behind one observation: one wants level 4, the other ties everywhere
    (and its DP label is 0, twice as often)."""
    obs = np.zeros((3, 14), np.float32)
    obs[:, 0] = 20.0
    q = np.array([[0.0, 1.0, 2.0, 3.0, 6.0], [1.0] * 5, [1.0] * 5], np.float32)
    empty = np.zeros((0, 14), np.float32)
    return Demonstrations(
        obs=obs, actions=np.array([4, 0, 0]), rewards=np.ones(3, np.float32),
        terminations=np.array([True] * 3), truncations=np.array([False] * 3),
        episode_starts=np.arange(4), dp_kj=np.ones(3),
        final_obs=obs, q_kj=q, aug_obs=empty, aug_actions=np.zeros(0, np.int64),
        aug_rows=np.zeros(0, np.int64),
        env=EnvConfig(n_levels=5, max_level_step=None))


def test_dataset_regenerates_its_profiles(dataset: Path) -> None:
    demos = load_dataset(dataset)
    assert demos.profile_seed == 11
    assert [p.name for p in demos.profiles()] == [p.name for p in random_profiles(24, 11)]
    with pytest.raises(ValueError, match="does not regenerate"):
        dataclasses.replace(demos, profile_seed=12).profiles()
    with pytest.raises(ValueError, match="not recorded") as err:
        dataclasses.replace(demos, profile_seed=None).profiles()
    assert str(dataset) in str(err.value)


def test_visited_states_are_the_policys_own_with_their_stages_labels(dataset: Path,
                                                                     bc) -> None:
    demos = load_dataset(dataset)
    policy = bc[0]
    coding = coding_for(demos.env, BCConfig().policy)
    obs, rows = visited_states(policy, coding, demos, demos.profiles())
    assert np.unique(rows).size == rows.size <= demos.obs.shape[0]
    # each state is labelled by its own episode's stage: the same time as the DP's
    np.testing.assert_allclose(obs[:, K.OBS_T], demos.obs[rows, K.OBS_T], atol=1e-6)
    # before any action the policy's state is the DP's
    first = np.isin(rows, demos.episode_starts[:-1])
    assert first.sum() == demos.n_episodes
    np.testing.assert_array_equal(obs[first], demos.obs[rows[first]])
    # and after it, the level is the one the policy chose, not the DP's
    nxt = np.flatnonzero(np.isin(rows + 1, rows) & ~np.isin(rows + 1, demos.episode_starts))
    order = np.argsort(rows)
    after = order[np.searchsorted(rows[order], rows[nxt] + 1)]  # the same car, one stage on
    assert nxt.size > 0
    action, _ = policy.predict(obs[nxt], deterministic=True, action_masks=coding.masks(obs[nxt]))
    np.testing.assert_array_equal(coding.previous(obs[after]), coding.to_level(action, obs[nxt]))
    assert np.any(coding.previous(obs[after]) != demos.actions[rows[nxt]])


def test_bc_labelling_follows_the_rate_limit() -> None:
    limited = BCConfig().resolved(EnvConfig(max_level_step=3))
    free = BCConfig().resolved(EnvConfig(max_level_step=None))
    assert (limited.dagger_rounds, limited.off_path_weight) == (1, 0.0)
    assert (free.dagger_rounds, free.off_path_weight) == (0, 1 / 8)
    mine = BCConfig(dagger_rounds=2, off_path_weight=0.5).resolved(
        EnvConfig(max_level_step=None))
    assert (mine.dagger_rounds, mine.off_path_weight) == (2, 0.5)  # explicit values stay


def test_dagger_round_refits_and_needs_the_profiles(dataset: Path) -> None:
    demos = load_dataset(dataset)
    _, metrics = train_bc(demos, BCConfig(epochs=3, dagger_rounds=1))
    assert metrics["dagger_rounds"] == 1
    with pytest.raises(ValueError, match="not recorded"):
        train_bc(dataclasses.replace(demos, profile_seed=None),
                 BCConfig(epochs=1, dagger_rounds=1))
    with pytest.raises(ValueError, match="dagger_rounds"):
        train_bc(demos, BCConfig(dagger_rounds=-1))


def test_neighbour_regrets_by_hand() -> None:
    demos = _aliased_demos()
    obs = np.zeros((3, 14), np.float32)
    obs[:, K.OBS_PEDAL] = [0.0, 10.0, 30.0]
    q = np.array([[0, 1, 2, 3, 6], [1, 1, 1, 1, 1], [5, 0, 0, 0, 0]], np.float32)
    aug = np.zeros((1, 14), np.float32)
    aug[0, K.OBS_PEDAL] = 1.0
    demos = dataclasses.replace(demos, obs=obs, q_kj=q, aug_obs=aug, aug_rows=np.array([2]))
    query = aug[0]
    # transitions only: the nearest two are 0.2 and 1.8 units away (5 mm a unit); regrets
    # of levels 0 and 4: (6, 0) and (0, 0)
    mean, far = neighbour_regrets(demos, query, [0, 4], k=2, off_path=False)
    np.testing.assert_allclose(mean, [3.0, 0.0])
    assert far == pytest.approx(1.8)
    # with the off-path label (row 2's values, 0 away): (0, 5) and (6, 0)
    mean, far = neighbour_regrets(demos, query, [0, 4], k=2)
    np.testing.assert_allclose(mean, [3.0, 2.5])
    assert far == pytest.approx(0.2)
    # a rate limit of 1 from level 0: level 4 is out of reach, the best is over {0, 1}
    limited = dataclasses.replace(demos, env=EnvConfig(n_levels=5, max_level_step=1))
    mean, _ = neighbour_regrets(limited, query, [0, 1, 4], k=2)
    np.testing.assert_allclose(mean, [(0 + 1) / 2, (5 + 0) / 2, np.nan])


def test_cost_sensitive_bc_picks_what_is_good_in_every_future() -> None:
    demos = _aliased_demos()
    coding = coding_for(demos.env, BCConfig().policy)
    picks = {}
    for tau in (None, 0.3):
        policy, metrics = train_bc(demos, BCConfig(epochs=300, q_temperature_kj=tau))
        picks[tau] = int(policy.predict(demos.obs[:1], deterministic=True,
                                        action_masks=coding.masks(demos.obs[:1]))[0][0])
        # regret of the greedy action, averaged over the three rows
        assert metrics["regret_kj"] == pytest.approx(6.0 / 3 if picks[tau] == 0 else 0.0)
    assert picks == {None: 0, 0.3: 4}  # hard labels follow the majority, regrets do not
    with pytest.raises(ValueError, match="q_temperature_kj"):
        train_bc(demos, BCConfig(q_temperature_kj=0.0))


def test_soft_target_losses_by_hand() -> None:
    # pi = (1/4, 3/4, 0) with the third action masked; targets (1/2, 1/2, 0)
    logits = torch.tensor([[0.0, float(np.log(3.0)), -1e8]], requires_grad=True)
    log_q = torch.log(torch.tensor([[0.5, 0.5, 0.0]]))
    kl = _soft_target_loss(logits, log_q, "expected_regret")
    ce = _soft_target_loss(logits, log_q, "cross_entropy")
    assert kl.item() == pytest.approx(0.25 * np.log(0.5) + 0.75 * np.log(1.5), rel=1e-5)
    assert ce.item() == pytest.approx(-0.5 * (np.log(0.25) + np.log(0.75)), rel=1e-5)
    (kl + ce).sum().backward()
    assert logits.grad is not None and bool(torch.isfinite(logits.grad).all())


def test_cli_target_losses_are_the_policys() -> None:
    # The parser lists them itself, to keep torch out of its import; they must agree.
    from agents.policy import TARGET_LOSSES
    from train.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    bc = sub.choices["bc"]  # type: ignore[index]
    choices = next(a.choices for a in bc._actions if a.dest == "target_loss")
    assert tuple(choices) == TARGET_LOSSES


def test_expected_regret_loss_avoids_the_costly_gamble() -> None:
    """One observation, two futures: in 3 of 5 level 0 is best and level 1 costs 1 kJ; in
    2 of 5 level 1 is best and level 0 costs 3 kJ. Level 0 is near-best more often (what
    cross-entropy to the soft targets rewards); level 1 has the lower expected regret
    (0.6 kJ against 1.2 kJ), which is what a causal policy should pick."""
    obs = np.zeros((5, 14), np.float32)
    obs[:, 0] = 20.0
    q = np.array([[5.0, 4.0, -5.0, -5.0, -5.0]] * 3 + [[2.0, 5.0, -5.0, -5.0, -5.0]] * 2,
                 np.float32)
    demos = dataclasses.replace(
        _aliased_demos(), obs=obs, actions=np.array([0, 0, 0, 1, 1]), rewards=np.ones(5),
        terminations=np.array([True] * 5), truncations=np.array([False] * 5),
        episode_starts=np.arange(6), dp_kj=np.ones(5),
        final_obs=obs, q_kj=q)
    coding = coding_for(demos.env, BCConfig().policy)
    picks = {}
    for loss in ("cross_entropy", "expected_regret"):
        policy, metrics = train_bc(demos, BCConfig(epochs=300, target_loss=loss))
        picks[loss] = int(policy.predict(obs[:1], deterministic=True,
                                         action_masks=coding.masks(obs[:1]))[0][0])
        assert metrics["regret_kj"] == pytest.approx({0: 6.0 / 5, 1: 3.0 / 5}[picks[loss]])
    assert picks == {"cross_entropy": 0, "expected_regret": 1}
    with pytest.raises(ValueError, match="target_loss"):
        train_bc(demos, BCConfig(target_loss="mse"))


def test_bc_fits_the_dp_and_beats_a_random_policy(dataset: Path, bc) -> None:
    policy, metrics, _ = bc
    demos = load_dataset(dataset)
    coding = coding_for(ENV, BCConfig().policy)
    # Many DP decisions are ties (a level above what the front axle can use changes
    # nothing). Cloning the DP's labels reaches 0.6 exact accuracy (chance: 1/7 under the
    # D = 3 mask); the cost-sensitive default spreads over the ties, so it is held to picking
    # an action as good as the DP's (optimal rate) and to its regret.
    _, hard = train_bc(demos, BCConfig(epochs=25, q_temperature_kj=None))
    assert hard["accuracy"] >= 0.6
    assert metrics["optimal_rate"] >= 0.6 and metrics["accuracy"] >= 0.3
    assert bc_accuracy(policy, demos, coding) == metrics["accuracy"]
    # What the targets optimise: the one-step regret under the DP's action values, far
    # below that of a uniformly random feasible action.
    values, feasible = coded_action_values(demos.q_kj, np.arange(demos.obs.shape[0]),
                                           demos.obs, coding)
    best = np.where(feasible, values, -np.inf).max(axis=1, keepdims=True)
    random_regret = float(np.mean(np.where(feasible, best - values, 0.0).sum(axis=1)
                                  / feasible.sum(axis=1)))
    assert metrics["regret_kj"] == pytest.approx(bc_regret_kj(policy, demos, coding))
    assert metrics["regret_kj"] < 0.25 * random_regret
    env = RegenBrakingEnv(**ENV_KWARGS)
    profiles = random_profiles(24, 11)[:8]
    agent = make_agent("bc", Path(bc[2]).parent)
    bc_kj = [run_episode(env, p, agent)[0]["battery_kj"] for p in profiles]
    rng = np.random.default_rng(0)
    random_kj = []
    for p in profiles:
        env.reset(options={"profile": p})
        total, done = 0.0, False
        while not done:
            levels = np.flatnonzero(env.action_masks())
            _, r, term, trunc, _ = env.step(int(rng.choice(levels)))
            total, done = total + r, term or trunc
        random_kj.append(total)
    assert np.mean(bc_kj) > np.mean(random_kj)


def test_save_load_gives_identical_predictions(dataset: Path, bc) -> None:
    policy, _, path = bc
    loaded, meta = load_policy(path, ENV)
    demos = load_dataset(dataset)
    masks = coding_for(ENV, BCConfig().policy).masks(demos.obs)
    a, _ = policy.predict(demos.obs, deterministic=True, action_masks=masks)
    b, _ = loaded.predict(demos.obs, deterministic=True, action_masks=masks)
    np.testing.assert_array_equal(a, b)
    assert EnvConfig.from_dict(meta["env"]).diff(ENV, MODEL_FIELDS) == []


def test_policy_for_another_layout_is_refused(bc, tmp_path: Path) -> None:
    _, _, path = bc
    with pytest.raises(ValueError, match="n_levels"):
        load_policy(path, EnvConfig(n_levels=11))
    meta = json.loads((Path(path) / "policy.json").read_text())
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "policy.pt").write_bytes((Path(path) / "policy.pt").read_bytes())
    (foreign / "policy.json").write_text(json.dumps(
        meta | {"observation_names": ["speed_mps"]}))
    with pytest.raises(ValueError, match="foreign.*observation layout"):
        load_policy(foreign)
    (foreign / "policy.json").write_text(json.dumps(meta | {"env": EnvConfig(
        n_levels=11, max_level_step=None).to_dict()}))
    with pytest.raises(ValueError, match="foreign.*policy.pt"):
        load_policy(foreign)  # 7 level-change actions do not fit an 11-level head
    with pytest.raises(ValueError, match="nowhere"):
        load_policy(tmp_path / "nowhere")


# --- agents + evaluate -----------------------------------------------------------------------
def test_every_baseline_agent_runs_and_dp_is_best() -> None:
    env = RegenBrakingEnv(**ENV_KWARGS)
    free = RegenBrakingEnv(max_level_step=None)
    prof = random_profiles(3, 5)[2]
    scores = {}
    for name in AGENT_NAMES:
        if name.removesuffix("_guarded").removesuffix("_rollout") in LEARNED:
            with pytest.raises(ValueError, match="--models"):
                make_agent(name)
            continue
        agent = make_agent(name)
        guarded = name in GUARDED  # the guard runs without a rate limit only
        scores[name] = run_episode(env if agent.rate_limited and not guarded else free,
                                   prof, agent)[0]["battery_kj"]
    for name, kj in scores.items():
        if name != "fixed_beta_free" and name not in GUARDED:  # those have no limit
            assert kj <= scores["dp"] * (1 + 2e-3), name
    with pytest.raises(ValueError, match="unknown"):
        make_agent("nope")


def test_max_front_ramps_as_fast_as_the_limit_allows() -> None:
    prof = random_profiles(3, 5)[2]
    agent = make_agent("max_front")
    limited = run_episode(RegenBrakingEnv(**ENV_KWARGS), prof, agent)[0]["levels"]
    assert limited == [min(3 * (k + 1), 224) for k in range(len(limited))]
    free = run_episode(RegenBrakingEnv(max_level_step=None), prof, agent)[0]["levels"]
    assert free == [224] * len(free)


def _run_cli(*args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "train.cli", *args], capture_output=True,
                          text=True, timeout=timeout, check=False)


@pytest.fixture(scope="module")
def tiny_training(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("train")
    proc = _run_cli("train", "--out", str(out), "--config", "configs/tiny.yaml")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_train_writes_models_and_ppo_never_ends_below_bc(tiny_training: Path) -> None:
    report = json.loads((tiny_training / "report.json").read_text())
    for name in ("bc", "ppo", "ppo_scratch"):
        assert (tiny_training / name / "policy.pt").exists()
    # the kept checkpoint follows the rule: a later score replaces the best only if its
    # worst family is PPOConfig.min_gain higher; the saved weights score exactly that
    best = SelectionScore.from_dict(report["ppo"]["start_validation"])
    for _, entry in report["ppo"]["history"]:
        score = SelectionScore.from_dict(entry)
        best = score if score.beats(best, PPOConfig().min_gain) else best
    assert report["ppo"]["best_validation"] == best.to_dict()
    policy, meta = load_policy(tiny_training / "ppo")
    env = checkpoint_env(meta)
    validation = SelectionSplit.draw(env, 4, 2000)  # configs/tiny.yaml: 4, validation seed
    again = validation.score(policy, coding_for(env, policy_config(meta)))
    assert again.mean_kj == pytest.approx(report["ppo"]["best_validation_kj"], rel=1e-9)
    assert again.worst_family_pct == pytest.approx(best.worst_family_pct, rel=1e-9)
    # under the rate limit: one DAgger round, no off-path labels, level-change actions
    assert (report["bc"]["dagger_rounds"], report["bc"]["off_path_weight"]) == (1, 0.0)
    assert report["bc"]["delta_actions"] and len(report["bc"]["selection"]) == 2
    assert list((tiny_training / "ppo_run" / "checkpoints").glob("ppo_*_steps.zip"))
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(next((tiny_training / "ppo_run" / "tb").iterdir())))
    tags = set(events.Reload().Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "train/anchor_kl", "eval/validation_battery_kj"} <= tags
    # episode returns are logged in kJ, not in the critic's scaled units
    assert np.mean([e.value for e in events.Scalars("rollout/ep_rew_mean")]) > 20.0


def test_anchored_ppo_copies_the_installed_maskable_ppo_train() -> None:
    # AnchoredPPO.train is MaskablePPO.train with the anchor term added: when sb3-contrib's
    # own changes, the copy must be brought up to date (and this hash with it).
    import hashlib
    import inspect

    from sb3_contrib import MaskablePPO

    from agents.ppo import UPSTREAM_TRAIN_SHA256

    source = inspect.getsource(MaskablePPO.train)
    assert hashlib.sha256(source.encode()).hexdigest() == UPSTREAM_TRAIN_SHA256


def _kl_to(reference, policy, obs: np.ndarray, masks: np.ndarray) -> float:
    with torch.no_grad():
        p = reference.get_distribution(torch.as_tensor(obs), action_masks=masks).distribution
        q = policy.get_distribution(torch.as_tensor(obs), action_masks=masks).distribution
        log_ratio = torch.log_softmax(p.logits, 1) - torch.log_softmax(q.logits, 1)
        return float(torch.where(p.probs > 0, p.probs * log_ratio, 0.0).sum(1).mean())


def test_anchor_term_keeps_ppo_near_bc(dataset: Path, bc, tmp_path: Path) -> None:
    """Same aggressive PPO run with and without the KL term to the frozen BC policy: the
    anchored one ends much closer to BC; the term is 0 at the start and is not saved."""
    policy, _, _ = bc
    demos = load_dataset(dataset)
    pconf = BCConfig().policy
    masks = coding_for(ENV, pconf).masks(demos.obs)
    kl = {}
    for coef in (0.0, 30.0):
        cfg = PPOConfig(total_timesteps=4096, n_envs=8, n_steps=64, batch_size=128,
                        n_epochs=4, learning_rate=3e-3, clip_range=0.3, target_kl=None,
                        value_warmup_steps=0, eval_every=10**9, checkpoint_every=10**9,
                        anchor_coef=coef, min_gain=-1.0)  # -1: return the final policy
        state, _ = finetune(policy.state_dict(), ENV, pconf, cfg,
                            SelectionSplit.draw(ENV, 1, 7), tmp_path / str(coef),
                            progress_bar=False)
        tuned = make_policy(ENV, pconf)
        tuned.load_state_dict(state)
        kl[coef] = _kl_to(policy, tuned, demos.obs, masks)
    assert kl[30.0] < 0.5 * kl[0.0], kl
    ckpt = next((tmp_path / "30.0" / "checkpoints").glob("ppo_*_steps.zip"))
    model = AnchoredPPO.load(ckpt)
    assert model.anchor is None  # the checkpoint does not carry the anchor
    model.anchor = copy.deepcopy(model.policy)
    obs = torch.as_tensor(demos.obs[:64])
    assert model.anchor_kl(obs, torch.as_tensor(masks[:64])).item() == pytest.approx(0, abs=1e-6)


def test_ppo_resume_continues_from_the_checkpoint(tiny_training: Path, tmp_path: Path) -> None:
    out = tmp_path / "ppo"
    first = _run_cli("ppo", "--init", str(tiny_training / "bc"), "--out", str(out),
                     "--timesteps", "2048", "--validation-episodes", "2")
    assert first.returncode == 0, first.stderr[-3000:]
    steps_1 = json.loads((out / "policy.json").read_text())["report"]["timesteps"]
    again = _run_cli("ppo", "--init", str(tiny_training / "bc"), "--out", str(out),
                     "--timesteps", "4096", "--validation-episodes", "2", "--resume")
    assert again.returncode == 0, again.stderr[-3000:]
    report_2 = json.loads((out / "policy.json").read_text())["report"]
    steps_2 = report_2["timesteps"]
    assert steps_1 >= 2048 and steps_2 >= 4096
    # the fallback after a resume is still the BC policy, not the resumed checkpoint
    bc_kj = json.loads(first.stdout.strip().splitlines()[-1])["start_validation_kj"]
    assert report_2["start_validation_kj"] == pytest.approx(bc_kj, rel=1e-12)
    # resumed: the last checkpoint of the first run is still the oldest one there
    ckpts = sorted(int(p.stem.split("_")[-2]) for p in (out / "run" / "checkpoints").glob(
        "ppo_*_steps.zip"))
    assert ckpts[0] <= steps_1 < ckpts[-1]


def test_trace_profiles_are_the_first_and_the_learned_agents_worst() -> None:
    def prof(name: str, bc_kj: float) -> dict:
        return {"name": name, "agents": {"dp": {"battery_kj": 10.0},
                                         "bc": {"battery_kj": bc_kj}}}

    results = {"profiles": [prof("a", 9.0), prof("b", 9.9), prof("c", 5.0), prof("d", 8.0)]}
    assert trace_profiles(results, 3) == ["a", "c", "d"]
    for p in results["profiles"]:
        del p["agents"]["bc"]
    assert trace_profiles(results, 3) == ["a", "b", "c"]  # no learned agent: the first ones


def test_evaluate_end_to_end_on_two_profiles(tiny_training: Path, tmp_path: Path) -> None:
    profiles = tmp_path / "two.json"
    save_profiles(profiles, random_profiles(2, 3000))
    out = tmp_path / "eval"
    proc = _run_cli("evaluate", "--profiles", str(profiles), "--agents",
                    "dp,fixed_beta,fixed_beta_free,greedy,bc,ppo,ppo_rollout", "--models",
                    str(tiny_training), "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads((out / "results.json").read_text())
    validate_results(data)
    assert len(data["profiles"]) == 2
    assert set(data["summary"]) == {"dp", "fixed_beta", "fixed_beta_free", "greedy", "bc",
                                    "ppo", "ppo_rollout"}
    assert set(ROLLOUT) == {"bc_rollout", "ppo_rollout"}
    assert data["summary"]["dp"]["pct_of_dp_min"] == pytest.approx(100.0)
    assert (out / "energy_pct_of_dp.png").exists() and (out / "energy_kj.png").exists()
    assert len(list(out.glob("*_levels.png"))) == 2
    assert "DP gain captured" in proc.stdout
    # Grouped by the generator's family field; the figure of the groups is drawn.
    drawn = [p.family for p in random_profiles(2, 3000)]
    assert [p["family"] for p in data["profiles"]] == drawn
    assert set(data["families"]) == set(drawn)
    assert (out / "family_pct_of_dp.png").exists()


def test_evaluate_rerun_replaces_its_own_stale_figures_only(tmp_path: Path) -> None:
    from train.evaluate import evaluate
    from train.figures import FIGURES_MANIFEST

    out = tmp_path / "eval"
    first, second = tmp_path / "first.json", tmp_path / "second.json"
    save_profiles(first, random_profiles(3, 3000))
    save_profiles(second, random_profiles(2, 3100))
    evaluate(first, ["dp", "fixed_beta"], out, log=lambda _: None)
    old = {p.name for p in out.glob("*_levels.png")}
    assert len(old) == 3
    (out / "mine.png").write_bytes(b"a user's own file")
    outside = tmp_path / "outside.png"
    outside.write_bytes(b"x")
    listed = json.loads((out / FIGURES_MANIFEST).read_text())
    (out / FIGURES_MANIFEST).write_text(json.dumps([*listed, "../outside.png"]))
    evaluate(second, ["dp", "fixed_beta"], out, log=lambda _: None)
    new = {p.name for p in out.glob("*_levels.png")}
    assert len(new) == 2 and not new & old  # the first run's traces are gone
    assert (out / "mine.png").exists() and outside.exists()  # nothing it did not write
    assert set(json.loads((out / FIGURES_MANIFEST).read_text())) == new | {
        "energy_pct_of_dp.png", "energy_kj.png", "family_pct_of_dp.png"}


def test_evaluate_rejects_bad_input_cleanly(tiny_training: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "x", "t_s": [0, 1, 1], "pedal_mm": [0, 1, 2]}))
    proc = _run_cli("evaluate", "--profiles", str(bad), "--agents", "dp", "--out",
                    str(tmp_path / "o"))
    assert proc.returncode == 2 and "bad.json" in proc.stderr and "t_s" in proc.stderr
    proc = _run_cli("evaluate", "--profiles", str(bad), "--agents", "bc", "--out",
                    str(tmp_path / "o"), "--no-rate-limit", "--models", str(tiny_training))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    two = tmp_path / "ok.json"
    save_profiles(two, random_profiles(1, 3000))
    proc = _run_cli("evaluate", "--profiles", str(two), "--agents", "bc", "--out",
                    str(tmp_path / "o"), "--no-rate-limit", "--models", str(tiny_training))
    assert proc.returncode == 2 and "max_level_step" in proc.stderr
    # trained on the paper car, evaluated on a heavier one: refused, naming the parameter
    proc = _run_cli("evaluate", "--profiles", str(two), "--agents", "dp,bc", "--out",
                    str(tmp_path / "o"), "--models", str(tiny_training),
                    "--param", "vehicle.mass_kg=1800")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "params.vehicle.mass_kg: None vs 1800" in proc.stderr
    proc = _run_cli("evaluate", "--profiles", str(two), "--agents", "dp", "--out",
                    str(tmp_path / "o"), "--param", "vehicle.mas_kg=1800")
    assert proc.returncode == 2 and "vehicle.mas_kg" in proc.stderr
    proc = _run_cli("evaluate", "--profiles", str(two), "--agents", "dp", "--out",
                    str(tmp_path / "o"), "--param", "vehicle.mass_kg")
    assert proc.returncode == 2 and "PATH=VALUE" in proc.stderr


def test_cli_env_options_reach_every_command(tmp_path: Path) -> None:
    # --preset and --param set the env of reproduce, dataset and evaluate (train: the config)
    from train.cli import build_parser
    from train.cli_options import env_from_args

    for cmd in (["reproduce", "--out", "o"], ["dataset", "--out", "d.npz"],
                ["evaluate", "--profiles", "p.json", "--out", "o"], ["train", "--out", "o"]):
        args = build_parser().parse_args([*cmd, "--preset", "paper_uncapped", "--param",
                                          "vehicle.mass_kg=1800", "--param",
                                          "front_motor.efficiency_map_file=x.csv",
                                          "--no-rate-limit"])
        env = env_from_args(args, EnvConfig(params={"vehicle.mass_kg": 1700.0}))
        assert env.preset == "paper_uncapped" and env.max_level_step is None
        assert env.params == {"vehicle.mass_kg": 1800, "front_motor.efficiency_map_file":
                              "x.csv"}
    assert env_from_args(build_parser().parse_args(["reproduce", "--out", "o"])) == EnvConfig()


def test_a_policy_for_another_car_is_refused_naming_the_parameter(bc) -> None:
    _, _, path = bc
    heavy = ENV.replace(params={"vehicle.mass_kg": 1800.0})
    with pytest.raises(ValueError, match=re.escape("params.vehicle.mass_kg: None vs 1800.0")):
        load_policy(path, heavy)
    from train.evaluate import _check_models

    agent = make_agent("bc", Path(path).parent)
    _check_models([agent], ENV, "models")  # the same car: accepted
    with pytest.raises(ValueError, match=r"agent 'bc'.*params\.vehicle\.mass_kg"):
        _check_models([agent], heavy, "models")


def test_summary_table_by_hand() -> None:
    from train.evaluate import summary_table
    from train.reproduce import summarize

    def agent(kj: float) -> dict:
        return {"battery_kj": kj, "friction_kj": 0.0, "ledger": {}, "levels": [0]}

    profiles = [{"name": "a", "agents": {"dp": agent(10.0), "fixed_beta": agent(8.0),
                                         "x": agent(9.0)}},
                {"name": "b", "agents": {"dp": agent(20.0), "fixed_beta": agent(18.0),
                                         "x": agent(17.0)}}]
    table = summary_table({"profiles": profiles, "summary": summarize(profiles)})
    row = next(line.split() for line in table.splitlines() if line.split()[0] == "x")
    # mean 13 kJ; 90 % and 85 % of DP; (26 - 26) / (30 - 26) = 0 % of the DP's gain; one
    # profile below fixed beta
    assert row == ["x", "13.00", "87.50", "85.00", "0.0", "1"]
