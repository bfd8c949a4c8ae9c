"""Behaviour cloning: action codings, cost-sensitive targets, DAgger, fit quality, checkpoints."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from agent_helpers import ENV, ENV_KWARGS

from agents import bc as bc_module
from agents.base import make_agent, run_episode
from agents.bc import epoch_order
from agents.bc_targets import soft_target_loss
from agents.dataset import (
    Q_UNREACHABLE_KJ,
    Demonstrations,
    load_dataset,
)
from agents.diagnostics import neighbour_regrets
from agents.policy import (
    ActionCoding,
    BCConfig,
    bc_accuracy,
    bc_regret_kj,
    coded_action_values,
    coding_for,
    load_policy,
    soft_targets,
    train_bc,
    visited_states,
)
from regen_env import kernel as K
from regen_env.config import MODEL_FIELDS, EnvConfig
from regen_env.env import RegenBrakingEnv
from regen_env.profiles import random_profiles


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
    assert (limited.dagger_rounds, limited.off_path_weight, limited.epochs) == (1, 0.0, 30)
    assert (free.dagger_rounds, free.off_path_weight, free.epochs) == (0, 1 / 8, 60)
    mine = BCConfig(dagger_rounds=2, off_path_weight=0.5, epochs=7).resolved(
        EnvConfig(max_level_step=None))
    assert (mine.dagger_rounds, mine.off_path_weight, mine.epochs) == (2, 0.5, 7)  # stay


def test_epoch_order_takes_every_state_and_a_fresh_share_of_the_drawn() -> None:
    always, drawn = torch.arange(0, 30), torch.arange(30, 110)
    gen = torch.Generator().manual_seed(0)
    draws = []
    for _ in range(3):
        order = epoch_order(always, drawn, 10, gen)
        assert order.numel() == 40 and torch.unique(order).numel() == 40  # no repeats
        assert set(range(30)) <= set(order.tolist())  # every state of always, once
        draws.append(set(order[order >= 30].tolist()))
        assert len(draws[-1]) == 10 and draws[-1] <= set(range(30, 110))
    assert draws[0] != draws[1] != draws[2]  # drawn afresh each epoch
    assert order.tolist() != sorted(order.tolist())  # shuffled, not appended
    # nothing drawn: the plain permutation BC used before it sampled (same seed, same order)
    np.testing.assert_array_equal(
        epoch_order(always, drawn[:0], 0, torch.Generator().manual_seed(5)),
        torch.randperm(30, generator=torch.Generator().manual_seed(5)))


@pytest.mark.parametrize(("weight", "drawn_per_epoch"), [(0.125, "eighth"), (2.0, "all")])
def test_off_path_labels_are_sampled_below_weight_one(dataset: Path, weight: float,
                                                      drawn_per_epoch: str,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    demos = load_dataset(dataset)
    seen: list[tuple[int, int]] = []  # per epoch: (transitions, off-path labels) in it
    order = bc_module.epoch_order

    def spy(always: torch.Tensor, drawn: torch.Tensor, n_drawn: int,
            gen: torch.Generator) -> torch.Tensor:
        out = order(always, drawn, n_drawn, gen)
        seen.append((int((out < demos.obs.shape[0]).sum()),
                     int((out >= demos.obs.shape[0]).sum())))
        return out

    monkeypatch.setattr(bc_module, "epoch_order", spy)
    train_bc(demos, BCConfig(epochs=3, off_path_weight=weight, dagger_rounds=0))
    n_aug = demos.aug_obs.shape[0]
    expect = round(n_aug / 8) if drawn_per_epoch == "eighth" else n_aug
    assert n_aug > 0 and seen == [(demos.obs.shape[0], expect)] * 3


def test_dagger_refit_goes_on_from_the_fit_before(dataset: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    demos = load_dataset(dataset)
    calls: list[tuple[int, object, object, int]] = []  # (epochs, warm, returned, states)
    fit = bc_module._fit

    def spy(demos, config, coding, states, epochs, warm, log):  # noqa: ANN001, ANN202
        policy, metrics = fit(demos, config, coding, states, epochs, warm, log)
        calls.append((epochs, warm, policy, states[0].shape[0]))
        return policy, metrics

    monkeypatch.setattr(bc_module, "_fit", spy)
    policy, _ = train_bc(demos, BCConfig(epochs=2, dagger_rounds=2, dagger_epochs=1))
    assert [c[0] for c in calls] == [2, 1, 1]
    assert calls[0][1] is None  # fresh weights first
    assert calls[1][1] is calls[0][2] and calls[2][1] is calls[1][2]  # then the last fit's
    assert calls[0][3] < calls[1][3] < calls[2][3]  # on every state so far
    assert policy is calls[2][2]
    # a fit of no epochs returns its start: the predecessor's weights, else fresh ones
    config = BCConfig().resolved(demos.env)
    coding = coding_for(demos.env, config.policy)
    n = demos.obs.shape[0]
    states = (demos.obs, np.arange(n), demos.actions, np.ones(n), np.zeros(n, bool))
    first = calls[0][2].state_dict()
    kept, _ = fit(demos, config, coding, states, 0, calls[0][2], None)
    fresh, _ = fit(demos, config, coding, states, 0, None, None)
    assert all(torch.equal(v, first[k]) for k, v in kept.state_dict().items())
    assert not all(torch.equal(v, first[k]) for k, v in fresh.state_dict().items())
    with pytest.raises(ValueError, match="dagger_epochs"):
        BCConfig(dagger_epochs=0)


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
    kl = soft_target_loss(logits, log_q, "expected_regret")
    ce = soft_target_loss(logits, log_q, "cross_entropy")
    assert kl.item() == pytest.approx(0.25 * np.log(0.5) + 0.75 * np.log(1.5), rel=1e-5)
    assert ce.item() == pytest.approx(-0.5 * (np.log(0.25) + np.log(0.75)), rel=1e-5)
    (kl + ce).sum().backward()
    assert logits.grad is not None and bool(torch.isfinite(logits.grad).all())


def test_bc_minibatch_path_is_sb3s_bit_for_bit() -> None:
    # BC's loop skips sb3-contrib's distribution objects (masked_log_probs) and runs Adam
    # with foreach kernels; both are speed-ups only: the same log-probabilities, the same
    # gradients and the same weights after several steps as the reference path.
    from agents.network import PolicyConfig, make_policy, masked_log_probs

    env = EnvConfig(n_levels=31, max_level_step=None)
    coding = coding_for(env, PolicyConfig(hidden=(32, 32), delta_actions=False))
    rng = np.random.default_rng(3)
    obs = torch.as_tensor(rng.uniform(0.0, 1.0, (64, K.N_OBS)).astype(np.float32))
    masks = torch.as_tensor(rng.random((64, coding.n_actions)) < 0.7)
    masks[:, 0] = True
    log_q = torch.as_tensor(np.where(masks.numpy(), rng.normal(size=masks.shape), -np.inf)
                            .astype(np.float32))
    params = []
    for fast in (False, True):
        torch.manual_seed(0)
        policy = make_policy(env, PolicyConfig(hidden=(32, 32), delta_actions=False))
        opt = torch.optim.Adam(policy.parameters(), lr=1e-2, foreach=fast)
        for _ in range(5):
            if fast:
                logits = masked_log_probs(policy, obs, masks)
                loss = soft_target_loss(logits, log_q, "expected_regret",
                                         torch.isfinite(log_q)).mean()
            else:
                dist = policy.get_distribution(obs, action_masks=masks.numpy())
                logits = dist.distribution.logits  # type: ignore[union-attr]
                loss = soft_target_loss(logits, log_q, "expected_regret").mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        params.append([v.detach().clone() for v in policy.state_dict().values()])
        if fast:  # the log-probabilities themselves, on the trained weights
            ref = policy.get_distribution(obs, action_masks=masks.numpy()).distribution
            assert torch.equal(masked_log_probs(policy, obs, masks),
                               ref.logits)  # type: ignore[union-attr]
    assert all(torch.equal(a, b) for a, b in zip(*params, strict=True))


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
