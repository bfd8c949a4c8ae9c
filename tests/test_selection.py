"""Ranking by the worst family (agents.selection): aggregation by hand, the order, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.base import PolicyAgent, make_agent, run_episode
from agents.network import PolicyConfig, coding_for, greedy_rollout, make_policy
from agents.selection import SelectionScore, SelectionSplit
from regen_env.config import EnvConfig
from regen_env.env import RegenBrakingEnv
from regen_env.profiles import RandomProfileConfig, random_profiles

ENV = EnvConfig(max_level_step=3)
MIXTURE = RandomProfileConfig(families=("ramp_hold", "staircase", "taps"))


@pytest.fixture(scope="module")
def split() -> SelectionSplit:
    env = RegenBrakingEnv(**ENV.to_dict())
    return SelectionSplit.build(env, random_profiles(9, 5, MIXTURE))


def test_per_family_scores_are_the_profiles_aggregated_by_hand(split: SelectionSplit) -> None:
    agent = make_agent("max_front")
    score = split.score_agent(agent)
    kj = {p.name: run_episode(split.env, p, agent)[0]["battery_kj"] for p in split.profiles}
    dp = make_agent("dp")
    by_family: dict[str, list[float]] = {}
    for p in split.profiles:
        pct = 100.0 * kj[p.name] / run_episode(split.env, p, dp)[0]["battery_kj"]
        by_family.setdefault(p.family or "", []).append(pct)
    assert set(score.family_pct) == set(by_family) and len(by_family) >= 2
    for family, pcts in by_family.items():
        assert score.family_pct[family] == pytest.approx(np.mean(pcts), rel=1e-12)
    assert score.mean_pct == pytest.approx(np.mean(sum(by_family.values(), [])), rel=1e-12)
    assert score.mean_kj == pytest.approx(np.mean(list(kj.values())), rel=1e-12)
    assert score.worst_family_pct == min(score.family_pct.values())
    # the DP scores itself at 100 % in every family (the stored dp_kj are its energies)
    assert all(v == pytest.approx(100.0, abs=1e-9)
               for v in split.score_agent(dp).family_pct.values())


@pytest.mark.parametrize("max_step", [3, None])
def test_a_policys_batched_score_is_its_episodes_one_by_one(split: SelectionSplit, bc,
                                                            max_step: int | None) -> None:
    if max_step is None:  # untrained weights, no limit: decisions all over the levels
        env = EnvConfig(max_level_step=None, n_levels=41)
        split = SelectionSplit.build(RegenBrakingEnv(**env.to_dict()), list(split.profiles))
        torch.manual_seed(3)
        policy, coding = make_policy(env, PolicyConfig()), coding_for(env, PolicyConfig())
    else:
        policy, coding = bc[0], coding_for(ENV, PolicyConfig())
    agent = PolicyAgent("candidate", policy, coding)
    runs = [run_episode(split.env, p, agent) for p in split.profiles]
    kj = np.array([entry["battery_kj"] for entry, _ in runs])
    stopped = np.array([trace["speed_mps"][-1] <= 0.3 for _, trace in runs])
    assert stopped.any() and not stopped.all()  # episodes that stop and that run out
    batched = greedy_rollout(policy, coding, split.env.model, split.profiles)
    np.testing.assert_allclose(batched, kj, rtol=1e-12)
    assert split.score(policy, coding) == split.score_agent(agent)
    # and the episodes differ between the profiles (a copy of one car would not)
    assert np.unique(np.round(kj, 6)).size == kj.size


def test_the_worst_family_ranks_before_the_mean() -> None:
    even = SelectionScore({"a": 99.0, "b": 99.0}, mean_pct=99.0, mean_kj=1.0)
    lopsided = SelectionScore({"a": 100.0, "b": 98.5}, mean_pct=99.6, mean_kj=2.0)
    assert even.key() > lopsided.key() and even.beats(lopsided)
    assert not lopsided.beats(even)
    assert lopsided.worst_family == "b"
    tied = SelectionScore({"a": 99.0, "b": 99.5}, mean_pct=99.2, mean_kj=1.0)
    assert tied.beats(even) and not even.beats(tied)  # same worst family: the mean decides
    # min_gain is a fraction of the worst family's %
    better = SelectionScore({"a": 99.05, "b": 99.5}, mean_pct=99.3, mean_kj=1.0)
    assert better.beats(even, 0.0) and not better.beats(even, 0.001)
    assert SelectionScore.from_dict(lopsided.to_dict()) == lopsided


def test_head_keeps_the_solved_dp(split: SelectionSplit) -> None:
    head = split.head(4)
    assert head.profiles == split.profiles[:4]
    np.testing.assert_array_equal(head.dp_kj, split.dp_kj[:4])


@pytest.mark.parametrize(("families", "dp_kj", "match"), [
    (("a",), np.array([1.0, 2.0]), "2 profiles, 1 families"),
    (("a", "b"), np.array([1.0, 0.0]), "recovers nothing on"),
])
def test_bad_splits_are_refused(split: SelectionSplit, families, dp_kj, match) -> None:
    with pytest.raises(ValueError, match=match):
        SelectionSplit(split.env, split.profiles[:2], families, dp_kj)
    with pytest.raises(ValueError, match="at least one profile"):
        SelectionSplit(split.env, (), (), np.array([]))
