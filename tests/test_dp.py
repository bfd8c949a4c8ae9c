"""DP tests: the recursion on hand-made tables, the DP against brute-force enumeration (on
its own frozen stage rewards and in the env's kernel), replay parity, the baselines never
beating the DP, bad input, and the chunked evaluation of the stage rewards.

Expected numbers of the hand-made tables are worked out in comments and typed in, never
recomputed with the code under test. Brute force enumerates every rate-feasible level
sequence from level 0 on tiny grids (N = 6 levels, K = 5 stages).
"""

from __future__ import annotations

import functools
import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dp_expert.baselines import (
    FixedBeta,
    IdealBeta,
    best_fixed_beta,
    controller_plan,
    greedy_plan,
    n_stages,
    predictive_plan,
    rate_forecast,
    replay,
)
from dp_expert.dp import INFEASIBLE_J, DPSolver, backward, forward, reachable
from regen_env import kernel as K
from regen_env.model import BRANCH_CHUNK, Batch, VehicleModel
from regen_env.overrides import with_overrides
from regen_env.params import get_preset
from regen_env.profiles import FAMILIES, Profile, paper_profile, random_profile, random_profiles

PAPER = get_preset("paper")
N_PAPER = 225
"""The paper's number of front torque levels."""
FEASIBLE = INFEASIBLE_J / 2
"""Values above this are sums of real rewards only (no infeasible cell on the path)."""
REPLAY_REL = 2e-3
"""The replayed energy matches the DP's prediction within 0.2 %."""

# Tiny profiles of 2.5 s (K = 5 stages of 0.5 s) for brute-force enumeration.
P1_SHORT = Profile("paper_1_2.5s", np.array([0.0, 2.5]), np.array([0.0, 7.5]), v0_mps=28.0)
"""Paper scenario 1 (0 -> 30 mm over 10 s) cut at 2.5 s: 0 -> 7.5 mm."""
PRESS_RELEASE = Profile("press_release", np.array([0.0, 1.0, 2.5]),
                        np.array([0.0, 40.0, 0.0]), v0_mps=28.0)
LOW_MU = Profile("low_mu", np.array([0.0, 1.0, 2.5]), np.array([0.0, 40.0, 40.0]),
                 v0_mps=20.0, mu=0.4)
TINY_PROFILES = (P1_SHORT, PRESS_RELEASE, LOW_MU)
TINY_N = 6


@functools.cache
def _model(n_levels: int, max_step: int | None,
           overrides: tuple[tuple[str, float], ...] = ()) -> VehicleModel:
    preset = with_overrides(PAPER, dict(overrides)) if overrides else PAPER
    return VehicleModel(preset, n_levels, max_step)


def _feasible_sequences(n_levels: int, n_k: int, max_step: int | None,
                        initial_level: int = 0) -> np.ndarray:
    """Every level sequence that moves at most max_step per stage. Shape: (M, n_k)."""
    seqs = np.array(list(itertools.product(range(n_levels), repeat=n_k)), dtype=np.int64)
    if max_step is None:
        return seqs
    steps = np.diff(np.column_stack([np.full(len(seqs), initial_level), seqs]), axis=1)
    return seqs[np.all(np.abs(steps) <= max_step, axis=1)]


def _rate_feasible(plan: np.ndarray, max_step: int | None, initial_level: int = 0) -> bool:
    if max_step is None:
        return True
    return bool(np.all(np.abs(np.diff(np.concatenate([[initial_level], plan]))) <= max_step))


def _simulate_sequences(model: VehicleModel, profile: Profile, seqs: np.ndarray,
                        initial_level: int = 0) -> np.ndarray:
    """Battery energy [J] of each sequence, one batch row per sequence. Shape: (M,)."""
    batch = model.new_batch(len(seqs), profile.t_s.size)
    model.load_copies(batch, np.arange(len(seqs)), profile, initial_level)
    energy = np.zeros(len(seqs))
    for k in range(seqs.shape[1]):
        batch.command[:] = seqs[:, k]
        model.step(batch)
        energy += batch.out[:, K.O_BATT]
    return energy


def _replayed_j(model: VehicleModel, profile: Profile, plan: np.ndarray,
                initial_level: int = 0) -> float:
    return float(replay(model, profile, plan, initial_level)[1].sum())


# --- 1. the recursion on hand-made tables ------------------------------------------------

# K = 3 stages, N = 4 levels, D = 1. Greedy from level 0 would take 4 J at stage 0 and end
# with 4 + 1 + 2 = 7 J; the DP climbs 1 -> 2 -> 3 for 1 + 9 + 6 = 16 J.
HAND_R = np.array([[4.0, 1.0, 0.0, 2.0],
                   [0.0, 1.0, 9.0, 0.0],
                   [1.0, 0.0, 2.0, 6.0]])
# By hand, w = R[k] + V[k + 1], V[k, i] = max w[j] over |j - i| <= 1:
#   k = 2: w = [1, 0, 2, 6]   -> V2 = [1, 2, 6, 6],     decisions [0, 2, 3, 3]
#   k = 1: w = [1, 3, 15, 6]  -> V1 = [3, 15, 15, 15],  decisions [1, 2, 2, 2]
#   k = 0: w = [7, 16, 15, 17] -> V0 = [16, 16, 17, 17], decisions [1, 1, 3, 3]
HAND_V = np.array([[16.0, 16.0, 17.0, 17.0],
                   [3.0, 15.0, 15.0, 15.0],
                   [1.0, 2.0, 6.0, 6.0],
                   [0.0, 0.0, 0.0, 0.0]])
HAND_DECISION = np.array([[1, 1, 3, 3], [1, 2, 2, 2], [0, 2, 3, 3]])


def test_backward_hand_example_rate_limited() -> None:
    value, decision = backward(HAND_R, 1)
    assert value.shape == (4, 4) and value.dtype == np.float64
    assert decision.shape == (3, 4) and decision.dtype == np.int16
    np.testing.assert_array_equal(value, HAND_V)
    np.testing.assert_array_equal(decision, HAND_DECISION)
    # From 0: 1 (stage 0), then decision[1, 1] = 2, then decision[2, 2] = 3: 1 + 9 + 6 = 16.
    np.testing.assert_array_equal(forward(decision, 0), [1, 2, 3])
    # From 3: decision[0, 3] = 3, decision[1, 3] = 2, decision[2, 2] = 3: 2 + 9 + 6 = 17.
    np.testing.assert_array_equal(forward(decision, 3), [3, 2, 3])


def test_backward_hand_example_without_limit() -> None:
    # No limit: each stage's best level, 4 (j = 0) + 9 (j = 2) + 6 (j = 3) = 19 from anywhere.
    value, decision = backward(HAND_R, -1)
    assert decision.dtype == np.int16
    np.testing.assert_array_equal(value, [[19.0] * 4, [15.0] * 4, [6.0] * 4, [0.0] * 4])
    np.testing.assert_array_equal(decision, [[0] * 4, [2] * 4, [3] * 4])
    np.testing.assert_array_equal(forward(decision, 1), [0, 2, 3])


def test_backward_without_limit_is_per_stage_argmax() -> None:
    rewards = np.random.default_rng(3).standard_normal((7, 9)) * 1e4
    value, decision = backward(rewards, -1)
    best = rewards.max(axis=1)
    for k in range(7):
        np.testing.assert_allclose(value[k], best[k:].sum(), rtol=1e-12)
        np.testing.assert_array_equal(decision[k], np.argmax(rewards[k]))
    np.testing.assert_array_equal(value[7], 0.0)
    # A limit that spans every level is the same as none.
    value_d, decision_d = backward(rewards, 8)
    np.testing.assert_allclose(value_d, value, rtol=1e-12)
    np.testing.assert_array_equal(decision_d, decision)


def _check_infeasible_handling(rewards: np.ndarray, max_step: int) -> None:
    """Decisions avoid infeasible cells whenever a feasible continuation exists; no NaN."""
    value, decision = backward(rewards, max_step)
    assert decision.dtype == np.int16
    assert np.all(np.isfinite(value)) and not np.any(np.isnan(value))
    n_k, n = rewards.shape
    for k in range(n_k):
        for i in range(n):
            lo, hi = (0, n - 1) if max_step < 0 else (max(i - max_step, 0),
                                                      min(i + max_step, n - 1))
            j = int(decision[k, i])
            assert lo <= j <= hi
            ok = [jj for jj in range(lo, hi + 1)
                  if rewards[k, jj] > FEASIBLE and value[k + 1, jj] > FEASIBLE]
            if ok:  # some feasible path exists from (k, i): the decision is on one
                assert rewards[k, j] > FEASIBLE and value[k + 1, j] > FEASIBLE
                assert value[k, i] > FEASIBLE
            else:
                assert value[k, i] <= FEASIBLE


@pytest.mark.parametrize("max_step", [1, 2, -1])
def test_backward_never_picks_infeasible_cells(max_step: int) -> None:
    rng = np.random.default_rng(11)
    rewards = rng.uniform(0.0, 5e4, (12, 15))
    # The DP's own reachability mask from level 0 ...
    reach = reachable(12, 15, None if max_step < 0 else max_step, 0)
    masked = np.where(reach, rewards, INFEASIBLE_J)
    _check_infeasible_handling(masked, max_step)
    value, decision = backward(masked, max_step)
    plan = forward(decision, 0)
    assert np.all(masked[np.arange(12), plan] > FEASIBLE)
    assert value[0, 0] > FEASIBLE
    # ... and a random scatter of infeasible cells (some states have no feasible path).
    scattered = np.where(rng.random((12, 15)) < 0.4, INFEASIBLE_J, rewards)
    _check_infeasible_handling(scattered, max_step)


@pytest.mark.parametrize("max_step", [1, -1])
def test_backward_all_infeasible_stays_finite(max_step: int) -> None:
    rewards = np.full((40, 10), INFEASIBLE_J)
    value, decision = backward(rewards, max_step)
    assert np.all(np.isfinite(value))
    # 40 infeasible stages sum to -4e19: large and negative, but a number.
    np.testing.assert_allclose(value[0], 40 * INFEASIBLE_J, rtol=1e-12)
    assert decision.dtype == np.int16
    assert np.all((decision >= 0) & (decision < 10))


# --- 2. the DP against enumeration on its own frozen stage rewards ------------------------


@pytest.mark.parametrize("profile", [P1_SHORT, PRESS_RELEASE], ids=lambda p: p.name)
@pytest.mark.parametrize("max_step", [1, 2, None])
def test_dp_matches_enumeration_of_frozen_rewards(profile: Profile,
                                                  max_step: int | None) -> None:
    model = _model(TINY_N, max_step)
    result = DPSolver(model).solve(profile)
    rewards = result.stage_rewards_j
    assert rewards.shape == (5, TINY_N)
    reach = reachable(5, TINY_N, max_step, 0)
    assert np.all(rewards[~reach] == INFEASIBLE_J) and np.all(rewards[reach] > FEASIBLE)
    seqs = _feasible_sequences(TINY_N, 5, max_step)
    totals = rewards[np.arange(5), seqs].sum(axis=1)
    best = totals.max()
    assert totals.max() - totals.min() > 1.0  # the rewards do depend on the levels
    assert result.value_j[0, 0] == pytest.approx(best, rel=1e-12)
    assert result.predicted_j == pytest.approx(best, rel=1e-12)
    assert rewards[np.arange(5), result.plan].sum() == pytest.approx(best, rel=1e-12)
    assert _rate_feasible(result.plan, max_step)


# --- 3. the DP against enumeration in the env ---------------------------------------------


@pytest.mark.parametrize("profile", TINY_PROFILES, ids=lambda p: p.name)
@pytest.mark.parametrize("max_step", [1, 2, None])
def test_dp_matches_enumeration_in_env(profile: Profile, max_step: int | None) -> None:
    model = _model(TINY_N, max_step)
    seqs = _feasible_sequences(TINY_N, 5, max_step)
    energy = _simulate_sequences(model, profile, seqs)
    best = energy.max()
    # The levels matter far beyond the tolerance below (on paper 1's first 2.5 s, with at
    # most 7.5 mm of pedal, only by some 8 J of 36.5 kJ: still 200 times the tolerance).
    assert best - energy.min() > 100 * 1e-6 * best
    result = DPSolver(model).solve(profile)
    assert _rate_feasible(result.plan, max_step)
    dp_energy = _replayed_j(model, profile, result.plan)
    assert dp_energy >= best * (1 - 1e-6)
    # The DP's plan is one of the sequences, so it cannot beat the best of them; and the
    # batched simulation of that row is the single-car replay.
    row = np.flatnonzero(np.all(seqs == result.plan, axis=1))
    assert row.size == 1
    assert energy[row[0]] == pytest.approx(dp_energy, rel=1e-12)
    assert dp_energy <= best * (1 + 1e-12)


# --- 4. replay parity ---------------------------------------------------------------------


@pytest.mark.parametrize("scenario", [1, 2, 3])
@pytest.mark.parametrize("max_step", [3, 10, None])
def test_replay_matches_prediction_paper(scenario: int, max_step: int | None) -> None:
    model = _model(N_PAPER, max_step)
    profile = paper_profile(scenario)
    result = DPSolver(model).solve(profile)
    assert result.converged
    assert result.plan.shape == (20,) and _rate_feasible(result.plan, max_step)
    replayed = _replayed_j(model, profile, result.plan)
    assert replayed > 0.0
    assert abs(result.predicted_j - replayed) <= REPLAY_REL * abs(replayed)
    # At the fixed point the plan's stage rewards are the replay's: exact up to rounding.
    assert result.predicted_j == pytest.approx(replayed, rel=1e-9)


RANDOM = random_profiles(10, 0)


@pytest.mark.parametrize("index", range(len(RANDOM)))
@pytest.mark.parametrize("max_step", [3, 10, None])
def test_replay_matches_prediction_random(index: int, max_step: int | None) -> None:
    model = _model(N_PAPER, max_step)
    profile = RANDOM[index]
    result = DPSolver(model).solve(profile)
    assert result.plan.shape == (n_stages(model, profile),)
    assert _rate_feasible(result.plan, max_step)
    replayed = _replayed_j(model, profile, result.plan)
    assert abs(result.predicted_j - replayed) <= REPLAY_REL * abs(replayed)
    if result.converged:
        assert result.predicted_j == pytest.approx(replayed, rel=1e-9)


@pytest.mark.parametrize("index", range(len(RANDOM)))
@pytest.mark.parametrize("max_step", [3, 10, None])
def test_dp_converges_on_random_profiles(index: int, max_step: int | None) -> None:
    # The DP re-plans until the plan stops changing; with the default iteration
    # limit it should get there on ordinary random drivers.
    result = DPSolver(_model(N_PAPER, max_step)).solve(RANDOM[index])
    assert result.converged, (
        f"{RANDOM[index].name}, D={max_step}: no fixed point after {result.iterations} "
        f"rounds")


def test_dp_cycle_of_near_tied_plans_returns_the_best_replayed_plan() -> None:
    # random_profiles(50, 0)[41] with D = 10: the iteration alternates between two plans
    # (a ramp, then all zeros) whose replays store the same energy; each looks 0.03 % better
    # on the other's trajectory, so there is no exact fixed point. The solver must notice the
    # cycle at once, not spin to the limit, and return the best plan it replayed, with a
    # prediction that is exactly that plan's replayed energy.
    model = _model(N_PAPER, 10)
    profile = random_profiles(42, 0)[41]
    result = DPSolver(model, max_iterations=30).solve(profile)
    assert not result.converged
    assert result.iterations <= 4
    _, energy = replay(model, profile, result.plan)
    assert result.predicted_j == pytest.approx(energy.sum(), rel=1e-12)
    rows = np.arange(result.plan.size)
    assert result.stage_rewards_j[rows, result.plan].sum() == pytest.approx(energy.sum(),
                                                                             rel=1e-12)
    zeros = replay(model, profile, np.zeros(result.plan.size, np.int64))[1].sum()
    assert energy.sum() >= zeros * (1 - 1e-12)


def test_duration_not_a_multiple_of_the_interval() -> None:
    model = _model(N_PAPER, 3)
    profile = Profile("odd_7.3s", np.array([0.0, 7.3]), np.array([0.0, 30.0]), v0_mps=28.0)
    result = DPSolver(model).solve(profile)
    assert result.plan.shape == (15,)  # ceil(7.3 / 0.5)
    assert result.stage_rewards_j.shape == (15, N_PAPER)
    assert result.value_j.shape == (16, N_PAPER)
    assert result.converged
    states, energy = replay(model, profile, result.plan)
    assert states[-1, K.S_T] == pytest.approx(7.0)
    assert states[-1, K.S_DONE] == 0.0 and energy[-1] > 0.0  # the short stage counts
    assert result.predicted_j == pytest.approx(energy.sum(), rel=1e-9)
    # The last stage lasts 0.3 s and ends the profile.
    batch = model.new_batch(1, profile.t_s.size)
    model.load(batch, 0, profile)
    for level in result.plan:
        batch.command[0] = level
        model.step(batch)
    assert batch.out[0, K.O_DT] == pytest.approx(0.3)
    assert batch.state[0, K.S_T] == pytest.approx(7.3)


# --- 5. no baseline beats the DP ------------------------------------------------------------


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), family=st.sampled_from(FAMILIES),
       max_step=st.sampled_from([3, None]))
def test_baselines_never_beat_the_dp(seed: int, family: str, max_step: int | None) -> None:
    model = _model(N_PAPER, max_step)
    rng = np.random.default_rng(seed)
    profile = random_profile(rng, family=family)
    result = DPSolver(model).solve(profile)
    dp_energy = _replayed_j(model, profile, result.plan)
    bound = dp_energy + REPLAY_REL * abs(dp_energy)

    plans = {
        "fixed_beta": controller_plan(model, profile, FixedBeta(model)),
        "ideal_beta": controller_plan(model, profile, IdealBeta(model)),
        "greedy": greedy_plan(model, profile),
        "best_fixed_beta": best_fixed_beta(model, profile)[1],
        "predictive": predictive_plan(model, profile),
    }
    for name, plan in plans.items():
        assert _rate_feasible(plan, max_step), name
        assert _replayed_j(model, profile, plan) <= bound, name

    # Random rate-feasible walks (or uniform levels without a limit), all in one batch.
    n_k = n_stages(model, profile)
    if max_step is None:
        walks = rng.integers(0, N_PAPER, (16, n_k))
    else:
        steps = rng.integers(-max_step, max_step + 1, (16, n_k))
        walks = np.clip(np.cumsum(steps, axis=1), 0, N_PAPER - 1)
        # Clipping a walk never lengthens a step, so every walk stays rate-feasible.
        assert all(_rate_feasible(w, max_step) for w in walks)
    energy = _simulate_sequences(model, profile, walks)
    assert np.all(energy <= bound)


def _curves(n: int, seed: int) -> list[Profile]:
    """Braking in a curve near the grip limit: v0 16-24 m/s, steer ramped to 0.03-0.08 rad
    with the pedal ramped to 18 mm, mu 0.3-1.0. Braking the rear axle there can make the
    car slide, which changes every later stage."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 8.0, 17)
    out = []
    for i in range(n):
        v0, steer, mu = rng.uniform(16, 24), rng.uniform(0.03, 0.08), rng.uniform(0.3, 1.0)
        ramp = np.clip(t / rng.uniform(1.0, 4.0), 0.0, 1.0)
        out.append(Profile(f"curve_{i}", t, 18.0 * ramp, v0_mps=v0, mu=mu,
                           steer_rad=steer * ramp))
    return out


@pytest.mark.parametrize("max_step", [3, None])
def test_dp_in_a_curve_is_at_or_above_every_rival_or_says_it_is_not(
        max_step: int | None) -> None:
    # The level-only DP assumes the trajectory barely depends on the split. In a curve it
    # does: without a rate limit, holding a middle level stored twice the DP's fixed point
    # on some of these. The solver now checks its fixed point against the constant levels
    # 0, N/2 and N - 1, restarts from a better one and reports it (dominated, not
    # converged); no baseline beats what it returns.
    model = _model(N_PAPER, max_step)
    solver = DPSolver(model)
    dominated = 0
    for profile in _curves(8, seed=0):
        result = solver.solve(profile)
        dp_j = _replayed_j(model, profile, result.plan)
        assert dp_j == pytest.approx(result.predicted_j, rel=1e-12)
        n_k = n_stages(model, profile)
        rivals = {f"const_{lvl}": controller_plan(model, profile, lambda obs, lvl=lvl: lvl)
                  for lvl in (0, N_PAPER // 2, N_PAPER - 1)}
        rivals |= {"fixed_beta": controller_plan(model, profile, FixedBeta(model)),
                   "ideal_beta": controller_plan(model, profile, IdealBeta(model)),
                   "greedy": greedy_plan(model, profile)}
        for name, plan in rivals.items():
            assert plan.shape == (n_k,)
            assert _replayed_j(model, profile, plan) <= dp_j * (1 + 1e-9), (profile.name, name)
        if result.dominated:
            dominated += 1
            assert not result.converged
    if max_step is None:
        assert dominated >= 4  # the check is what keeps the DP on top here
    else:
        assert dominated == 0  # the rate limit keeps the split from moving the car much


def test_evaluate_warns_where_the_dp_is_dominated() -> None:
    from train.evaluate import dp_warning

    def results(flags: list[bool]) -> dict:
        return {"profiles": [{"name": f"p{i}", "agents": {"dp": {"dp_dominated": flag}}}
                             for i, flag in enumerate(flags)]}

    assert dp_warning(results([False, False])) == ""
    warning = dp_warning(results([False, True, True]))
    assert "2 profile(s) (p1, p2)" in warning and "dp_dominated" in warning
    assert "and 2 more" in dp_warning(results([True] * 7))


@pytest.mark.parametrize("scenario", [1, 2, 3])
def test_dp_is_not_dominated_in_straight_line_braking(scenario: int) -> None:
    for max_step in (3, None):
        result = DPSolver(_model(N_PAPER, max_step)).solve(paper_profile(scenario))
        assert result.converged and not result.dominated


# --- 6. greedy is optimal when the trajectory does not depend on the split ----------------

STIFF = (("tire.long_stiffness_front_n", 1e9), ("tire.long_stiffness_rear_n", 1e9),
         ("vehicle.drag_coefficient", 0.0), ("vehicle.rolling_resistance_coeff", 0.0))


@pytest.mark.parametrize("scenario", [1, 2, 3])
def test_greedy_equals_dp_without_rate_limit_on_split_free_trajectory(scenario: int) -> None:
    # With rigid tires the wheels roll without slip, so the car's trajectory is fixed by the
    # total demanded torque alone and not by its front/rear split. Without a rate limit the
    # problem then separates into independent stages, and the per-stage best (greedy) is the
    # DP's optimum.
    model = _model(N_PAPER, None, STIFF)
    profile = paper_profile(scenario)
    result = DPSolver(model).solve(profile)
    assert result.converged
    greedy = greedy_plan(model, profile)
    dp_energy = _replayed_j(model, profile, result.plan)
    greedy_energy = _replayed_j(model, profile, greedy)
    if not np.array_equal(greedy, result.plan):
        # Plans may differ only at exact ties (e.g. stages where every level stores the
        # same energy); then the energies agree, and the DP's own rewards tie there.
        assert greedy_energy == pytest.approx(dp_energy, rel=1e-9)
        diff = np.flatnonzero(greedy != result.plan)
        r = result.stage_rewards_j
        np.testing.assert_allclose(r[diff, greedy[diff]], r[diff, result.plan[diff]],
                                   rtol=1e-9, atol=1e-6)
    assert greedy_energy == pytest.approx(dp_energy, rel=1e-9)


# --- 7. bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize("level", [-1, N_PAPER, N_PAPER + 10])
def test_initial_level_out_of_range(level: int) -> None:
    with pytest.raises(ValueError, match="initial_level"):
        DPSolver(_model(N_PAPER, 3)).solve(paper_profile(1), initial_level=level)


@pytest.mark.parametrize("iterations", [0, -3])
def test_max_iterations_must_be_positive(iterations: int) -> None:
    with pytest.raises(ValueError, match="max_iterations"):
        DPSolver(_model(N_PAPER, 3), max_iterations=iterations)


def test_too_many_levels_for_int16_decisions() -> None:
    # the model refuses a grid the DP's int16 decision table cannot hold
    from regen_env.model import MAX_LEVELS

    assert MAX_LEVELS == np.iinfo(np.int16).max
    with pytest.raises(ValueError, match=r"n_levels: must be an integer in \[2, 32767\]"):
        VehicleModel(PAPER, 40000, 3)


def test_nonzero_initial_level() -> None:
    model = _model(N_PAPER, 3)
    profile = paper_profile(2)
    result = DPSolver(model).solve(profile, initial_level=100)
    assert _rate_feasible(result.plan, 3, initial_level=100)
    assert result.converged
    replayed = _replayed_j(model, profile, result.plan, initial_level=100)
    assert result.predicted_j == pytest.approx(replayed, rel=1e-9)
    # Started from its own converged plan, the DP finds it again at once.
    again = DPSolver(model).solve(profile, initial_level=100, initial_plan=result.plan)
    assert again.converged and again.iterations <= 2
    np.testing.assert_array_equal(again.plan, result.plan)
    assert again.predicted_j == pytest.approx(result.predicted_j, rel=1e-12)


def test_initial_plan_of_wrong_length() -> None:
    with pytest.raises(ValueError, match="initial_plan"):
        DPSolver(_model(N_PAPER, 3)).solve(paper_profile(1), initial_plan=np.zeros(19, int))


# --- 8. chunked evaluation of the stage rewards -------------------------------------------


def test_stage_rewards_in_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    n, n_k = 2000, 5
    assert n * n_k > BRANCH_CHUNK  # at least two kernel calls
    model = VehicleModel(PAPER, n, None)
    solver = DPSolver(model)
    plan = np.array([0, 700, 1400, 300, 1999])
    states, _ = replay(model, PRESS_RELEASE, plan)

    sizes: list[int] = []
    new_batch = model.new_batch

    def recording_new_batch(size: int, max_points: int) -> Batch:
        sizes.append(size)
        return new_batch(size, max_points)

    monkeypatch.setattr(model, "new_batch", recording_new_batch)
    rewards = solver.stage_rewards(PRESS_RELEASE, states, reachable(n_k, n, None, 0))
    monkeypatch.undo()
    assert sizes and max(sizes) <= BRANCH_CHUNK  # memory bounded by the chunk
    assert rewards.shape == (n_k, n) and np.all(np.isfinite(rewards))
    assert np.all(rewards > FEASIBLE)
    assert np.ptp(rewards[2]) > 1e3  # the level matters

    # Cells around the chunk boundary and at the corners, each as the last stage of a
    # single-car replay that follows the plan up to that stage.
    k_edge, j_edge = divmod(BRANCH_CHUNK, n)
    cells = [(0, 0), (1, n - 1), (2, 1000), (3, 7), (k_edge, j_edge - 1), (k_edge, j_edge),
             (n_k - 1, n - 1)]
    for k, j in cells:
        energy = replay(model, PRESS_RELEASE, np.append(plan[:k], j))[1]
        assert rewards[k, j] == pytest.approx(energy[k], rel=1e-12), (k, j)

    # Every cell, one whole stage per batch (no chunking).
    for k in range(n_k):
        batch = model.new_batch(n, PRESS_RELEASE.t_s.size)
        model.load_copies(batch, np.arange(n), PRESS_RELEASE)
        batch.state[:] = states[k]
        batch.applied[:] = np.arange(n)
        batch.command[:] = np.arange(n)
        model.step(batch)
        np.testing.assert_allclose(rewards[k], batch.out[:, K.O_BATT], rtol=1e-12, atol=0)


# --- 7. the predictive baseline is causal, and greedy where its forecast is exact ---------

@pytest.mark.parametrize("max_step", [3, None])
def test_predictive_plan_never_reads_the_future_pedal(max_step: int | None) -> None:
    # Two drivers who do the same for 2 s, then one eases off to a light brake and the other
    # stamps on the pedal. Decisions at stages 0..4 (t = 0, 0.5, ..., 2 s) see only the
    # pedal up to 2 s.
    model = _model(N_PAPER, max_step)
    t = np.array([0.0, 1.0, 2.0, 3.0, 5.0])
    a = Profile("a", t, np.array([0.0, 10.0, 20.0, 2.0, 2.0]), v0_mps=25.0)
    b = Profile("b", t, np.array([0.0, 10.0, 20.0, 60.0, 60.0]), v0_mps=25.0)
    plan_a, plan_b = predictive_plan(model, a), predictive_plan(model, b)
    np.testing.assert_array_equal(plan_a[:5], plan_b[:5])
    if max_step is None:  # it does react once the pedals differ (with D = 3 both ramp on)
        assert not np.array_equal(plan_a, plan_b)
    assert _rate_feasible(plan_a, max_step) and _rate_feasible(plan_b, max_step)


def test_rate_forecast_by_hand() -> None:
    obs = np.zeros(K.N_OBS, np.float32)
    obs[[K.OBS_T, K.OBS_PEDAL, K.OBS_PEDAL_RATE]] = [1.0, 10.0, 10.0]
    # 10 mm now, rising 10 mm/s -> 15 mm at 1.5 s
    t, x = rate_forecast(obs, 1.5)
    np.testing.assert_allclose(t, [1.0, 1.5])
    np.testing.assert_allclose(x, [10.0, 15.0])
    # a release forecast below zero is clamped at a released pedal, a press at 80 mm
    obs[K.OBS_PEDAL_RATE] = -30.0
    np.testing.assert_allclose(rate_forecast(obs, 1.5)[1], [10.0, 0.0])
    obs[K.OBS_PEDAL_RATE] = 200.0
    np.testing.assert_allclose(rate_forecast(obs, 1.5)[1], [10.0, 80.0])
    # the kernel's observation carries the backward difference the forecast extrapolates
    model = _model(N_PAPER, 3)
    ramp = Profile("ramp", np.array([0.0, 1.0, 2.0]), np.array([0.0, 10.0, 10.0]),
                   v0_mps=20.0)
    batch = model.new_batch(1, 3)
    model.load(batch, 0, ramp)
    model.observe(batch)
    for _ in range(2):
        model.step(batch)
    assert batch.obs[0, K.OBS_T] == pytest.approx(1.0)
    assert batch.obs[0, K.OBS_PEDAL_RATE] == pytest.approx(10.0)  # (10 - 5) mm / 0.5 s


@pytest.mark.parametrize("max_step", [3, None])
def test_predictive_equals_greedy_on_a_held_pedal(max_step: int | None) -> None:
    # A pedal held from t = 0: the rate forecast is the truth in every interval, so the
    # causal controller makes the greedy choice (with the same tie rule) at every stage.
    model = _model(N_PAPER, max_step)
    held = Profile("held", np.array([0.0, 6.0]), np.array([16.0, 16.0]), v0_mps=25.0)
    plan = predictive_plan(model, held)
    np.testing.assert_array_equal(plan, greedy_plan(model, held, prefer_high=True))
    if max_step is None:
        assert 0 < plan[0] < N_PAPER - 1  # an interior split, not a tie at the top
        # and it does not simply copy greedy: when a press starts, the pedal is still at 0
        # (every level ties: the top one), while greedy knows how far it will go
        press = Profile("press", np.array([0.0, 0.5, 6.0]), np.array([0.0, 25.0, 25.0]),
                        v0_mps=25.0)
        assert predictive_plan(model, press)[0] == N_PAPER - 1
        assert greedy_plan(model, press, prefer_high=True)[0] < N_PAPER - 1
