"""DP tests: the recursion on hand-made tables, the DP against brute-force enumeration (on
its own frozen stage rewards and in the env's kernel), replay parity, bad input, and the
chunked evaluation of the stage rewards. The baselines against the DP:
tests/test_baselines.py; the skipped cells: tests/test_dp_cells.py.

Expected numbers of the hand-made tables are worked out in comments and typed in, never
recomputed with the code under test. Brute force enumerates every rate-feasible level
sequence from level 0 on tiny grids (N = 6 levels, K = 5 stages).
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from dp_helpers import (
    FEASIBLE,
    N_PAPER,
    P1_SHORT,
    PAPER,
    PRESS_RELEASE,
    REPLAY_REL,
    TINY_N,
    TINY_PROFILES,
    _feasible_sequences,
    _model,
    _rate_feasible,
    _replayed_j,
    _simulate_sequences,
)

from dp_expert.baselines import (
    n_stages,
    replay,
)
from dp_expert.dp import INFEASIBLE_J, DPSolver, backward, forward, reachable
from dp_expert.rollout import replay_many, replay_outputs, replay_outputs_many
from regen_env import kernel as K
from regen_env.model import VehicleModel
from regen_env.profiles import Profile, paper_profile, random_profile, random_profiles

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


def test_backward_equals_the_recursion_written_out_with_ties() -> None:
    # Integer rewards tie often: the decision must be the lowest of the levels that tie.
    rewards = np.random.default_rng(5).integers(0, 3, (9, 12)).astype(float)
    for max_step in (0, 1, 3, 20):
        value, decision = backward(rewards, max_step)
        v_ref = np.zeros((10, 12))
        for k in range(8, -1, -1):
            for i in range(12):
                lo, hi = max(i - max_step, 0), min(i + max_step, 11)
                w = [rewards[k, j] + v_ref[k + 1, j] for j in range(lo, hi + 1)]
                v_ref[k, i] = max(w)
                assert decision[k, i] == lo + w.index(max(w)), (max_step, k, i)
        np.testing.assert_array_equal(value, v_ref)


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


def test_the_fixed_point_is_within_its_documented_gap_of_every_sequence() -> None:
    # docs/dp.md: the DP over levels takes each stage's state from the plan's own
    # trajectory, so where a level changes the next stages' wheel and body state, a
    # sequence it does not rank can store a little more. Brute force over every level
    # sequence on 48 short presses (N = 3, 5 stages; a user's probe found the first):
    # 12 gaps above 1e-6, the largest 1.5e-4 (7.6 J of 49.4 kJ, flagged converged).
    import itertools

    gaps = []
    for max_step in (None, 1):
        model = _model(3, max_step)
        seqs = _feasible_sequences(3, 5, max_step)
        for v0, mu, peak, t_peak in itertools.product((15.0, 28.0), (0.3, 0.6, 0.9),
                                                      (10.0, 30.0), (0.5, 1.5)):
            prof = Profile("press", np.array([0.0, t_peak, 2.5]), np.array([0.0, peak, 0.0]),
                           v0_mps=v0, mu=mu)
            best = _simulate_sequences(model, prof, seqs).max()
            gaps.append((best - DPSolver(model).solve(prof).predicted_j) / best)
    assert max(gaps) <= 2e-4  # the bound docs/dp.md states
    assert min(gaps) >= -1e-12  # and the DP's plan is one of the sequences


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
    from regen_env.levels import MAX_LEVELS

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


def test_results_own_their_plans_and_the_cached_plans_are_read_only() -> None:
    # The first plan and the rivals are built once per solver and shared by its solves.
    solver = DPSolver(_model(N_PAPER, 3))
    first, second = (solver.solve(paper_profile(1)) for _ in range(2))
    first.plan[:] = 0
    assert second.plan.any() and second.plan.flags.writeable
    assert not solver.rival_plans(20, 0).flags.writeable
    assert not solver.initial_guess(20, 0).flags.writeable
    given = second.plan.copy()
    third = solver.solve(paper_profile(1), initial_plan=given)
    assert third.plan is not given


def test_initial_plan_of_wrong_length() -> None:
    with pytest.raises(ValueError, match="initial_plan"):
        DPSolver(_model(N_PAPER, 3)).solve(paper_profile(1), initial_plan=np.zeros(19, int))


def _curve_on_ice(pedal_rate_mm_s: float = 8.0, pedal_max_mm: float = 30.0,
                  v0_mps: float = 18.0) -> Profile:
    """A 6 s press in a curve whose road is ice (mu 0.2) from 2 to 4 s, else mu 0.9."""
    t = np.linspace(0.0, 6.0, 13)
    return Profile("curve_ice", t, np.clip(t * pedal_rate_mm_s, 0.0, pedal_max_mm),
                   v0_mps=v0_mps, steer_rad=0.04 * np.clip(t / 2.0, 0.0, 1.0),
                   mu_points=np.where((t > 2.0) & (t < 4.0), 0.2, 0.9))


def test_plans_replayed_together_are_each_replayed_alone_bit_for_bit() -> None:
    # The DP replays its first plan with the rivals in one batch; each car's rows must be
    # those of its own replay, whatever rides beside it (a curve on a road whose mu changes,
    # and plans that ask for more than the rate limit allows).
    model = _model(N_PAPER, 3)
    profile = _curve_on_ice()
    n_k = n_stages(model, profile)
    rng = np.random.default_rng(5)
    plans = np.vstack([np.zeros(n_k, np.int64), rng.integers(0, N_PAPER, n_k),
                       DPSolver(model).rival_plans(n_k, 0)])
    states, outputs, applied = replay_outputs_many(model, profile, plans)
    for i, plan in enumerate(plans):
        alone = replay_outputs(model, profile, plan)
        np.testing.assert_array_equal(states[i], alone[0])
        np.testing.assert_array_equal(outputs[i], alone[1])
        np.testing.assert_array_equal(applied[i], alone[2])
    assert (np.abs(np.diff(applied[1])) <= 3).all() and not np.array_equal(applied[1], plans[1])
    energies = replay_many(model, profile, plans)
    np.testing.assert_allclose(energies, [replay(model, profile, p)[1].sum() for p in plans],
                               rtol=1e-12)


@pytest.mark.parametrize("n_cars", [1, 5, K.PARALLEL_MIN_BATCH + 3])  # serial, parallel
def test_plans_stepped_in_one_call_equal_step_by_step_bit_for_bit(n_cars) -> None:
    # VehicleModel.step_plans runs a replay's intervals without returning to Python, serially
    # or one car per thread; every row must be what model.step gives interval by interval
    # (cars that stop mid-episode, curves, a road whose mu changes, plans the rate limit cuts).
    model = _model(N_PAPER, 3)
    rng = np.random.default_rng(8)
    curve = _curve_on_ice()
    stops = [random_profile(np.random.default_rng([9, i]), family="emergency") for i in (0, 1)]
    profiles = [curve, paper_profile(1), *stops,
                *random_profiles(max(n_cars - 4, 0), seed=8)][:n_cars]
    n_k = max(n_stages(model, p) for p in profiles)
    plans = rng.integers(0, N_PAPER, (n_cars, n_k))
    n_pts = max(p.t_s.size for p in profiles)
    batches = [model.new_batch(n_cars, n_pts) for _ in range(2)]
    for batch in batches:
        for i, p in enumerate(profiles):
            model.load(batch, i, p)
    states, outputs, applied = model.step_plans(batches[0], plans)
    for k in range(n_k):
        np.testing.assert_array_equal(states[:, k], batches[1].state)
        batches[1].command[:] = plans[:, k]
        model.step(batches[1])
        np.testing.assert_array_equal(outputs[:, k], batches[1].out)
        np.testing.assert_array_equal(applied[:, k], batches[1].applied)
    for name in ("state", "applied", "out", "obs"):
        np.testing.assert_array_equal(getattr(batches[0], name), getattr(batches[1], name))
    if n_cars > 1:
        assert outputs[:, :, K.O_STOPPED].any()  # the stop event inside an interval is hit
        assert (applied != plans).any()  # the rate limit cut some commands


@pytest.mark.parametrize("n_rows", [7, K.PARALLEL_MIN_BATCH + 5])
def test_branches_equal_copies_of_the_car_stepped_bit_for_bit(n_rows) -> None:
    # VehicleModel.branch runs every branch from one shared parameter row and profile
    # (regen_env.batched.branch), serially or one branch per thread; each must be what a
    # batch holding a copy of the car per branch gives with model.step (states from a
    # replay of a curve on ice that stops, levels the rate limit would not allow from them).
    model = _model(N_PAPER, 3)
    profile = _curve_on_ice(pedal_rate_mm_s=14.0, pedal_max_mm=60.0, v0_mps=12.0)
    rng = np.random.default_rng(3)
    plan = rng.integers(0, N_PAPER, n_stages(model, profile))
    states = replay(model, profile, plan)[0]
    rows = rng.integers(0, states.shape[0], n_rows)
    levels = rng.integers(0, N_PAPER, n_rows)
    energy, after = model.branch(profile, states[rows], levels)
    energy2, peak = model.branch_outputs(profile, states, rows, levels)
    batch = model.new_batch(n_rows, profile.t_s.size)
    model.load_copies(batch, np.arange(n_rows), profile)
    batch.state[:] = states[rows]
    batch.applied[:] = batch.command[:] = levels
    model.step(batch)
    np.testing.assert_array_equal(energy, batch.out[:, K.O_BATT])
    np.testing.assert_array_equal(energy2, energy)
    np.testing.assert_array_equal(peak, batch.out[:, K.O_EMF_PEAK])
    np.testing.assert_array_equal(after, batch.state)
    assert states[:, K.S_DONE].any() or batch.out[:, K.O_STOPPED].any()  # a stop is hit
    assert len(set(energy.tolist())) > n_rows // 2  # the branches differ


# --- 8. the stage rewards on a fine grid --------------------------------------------------


def test_stage_rewards_on_a_fine_grid_memory_and_cells() -> None:
    n, n_k = 2000, 5
    model = VehicleModel(PAPER, n, None)
    solver = DPSolver(model)
    plan = np.array([0, 700, 1400, 300, 1999])
    states, _ = replay(model, PRESS_RELEASE, plan)
    reach = reachable(n_k, n, None, 0)
    solver.stage_rewards(PRESS_RELEASE, states, reach)  # compiled before the trace

    tracemalloc.start()
    rewards = solver.stage_rewards(PRESS_RELEASE, states, reach)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    # The outputs and the cells' indices: (K, N) rewards, a few (K N,) index and mask
    # arrays; a batch of the cells (a state, parameter and output row each, 850 bytes)
    # would be 8.5 MB.
    assert peak < 80 * n * n_k, peak
    assert rewards.shape == (n_k, n) and np.all(np.isfinite(rewards))
    assert np.all(rewards > FEASIBLE)
    assert np.ptp(rewards[2]) > 1e3  # the level matters

    # Cells at the corners and inside (4, 191 | 192: where the cells were once split in
    # chunks of 8192), each as the last stage of a single-car replay that follows the plan
    # up to that stage.
    cells = [(0, 0), (1, n - 1), (2, 1000), (3, 7), (4, 191), (4, 192), (n_k - 1, n - 1)]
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


def test_dp_is_not_below_greedy_where_its_iteration_cycles() -> None:
    # Without a rate limit, on two held-out descents the iteration ran its 30 rounds among
    # near-tied plans and returned 40-46 J (0.007 %) below greedy's plan, which is itself a
    # fixed point. An iteration that does not settle now also tries greedy's plan.
    from dp_expert.baselines import greedy_plan
    from regen_env.profiles import load_profiles

    model = _model(N_PAPER, None)
    profiles = {p.name: p for p in load_profiles("heldout")}
    for name in ("descent_1", "descent_2"):
        profile = profiles[name]
        result = DPSolver(model).solve(profile)
        greedy = replay(model, profile, greedy_plan(model, profile))[1].sum()
        assert result.predicted_j >= greedy * (1 - 1e-12), name
        assert result.converged, name
        assert result.predicted_j == pytest.approx(
            replay(model, profile, result.plan)[1].sum(), rel=1e-12)
