"""The DP's skipped cells: a level at or above the stage's front torque peak is not simulated.

Every level whose command torque reaches the largest front EM torque its stage's top
level got (``kernel.O_EMF_PEAK``) follows the top level's physics exactly, so
``DPSolver.stage_rewards`` copies the top cell's reward there. Checked bit for bit against
simulating every cell, on profiles that reach the edges: grip limit and ABS (emergency,
low μ), the stop inside an interval (its rolled-back trial substeps), steering, grades.
"""

from __future__ import annotations

import numpy as np
import pytest

from dp_expert.dp import INFEASIBLE_J, DPSolver, reachable
from dp_expert.rollout import n_stages, replay, replay_outputs
from regen_env import kernel as K
from regen_env.config import EnvConfig
from regen_env.model import VehicleModel
from regen_env.profiles import (
    ALL_FAMILIES,
    Profile,
    RandomProfileConfig,
    paper_profile,
    random_profiles,
)

PROFILES = [paper_profile(1), paper_profile(3),
            *random_profiles(8, 41, RandomProfileConfig(families=tuple(ALL_FAMILIES))),
            *random_profiles(3, 42, RandomProfileConfig(families=("emergency",),
                                                        mu=(0.1, 0.3))),
            # steered, sliding near the grip limit (the front brakes decide the yaw)
            Profile("steered", np.array([0.0, 1.0, 4.0]), np.array([0.0, 30.0, 30.0]),
                    v0_mps=25.0, mu=0.5, steer_rad=np.array([0.0, 0.08, 0.08])),
            Profile("downhill", np.array([0.0, 0.5, 6.0]), np.array([0.0, 12.0, 12.0]),
                    v0_mps=20.0, grade_rad=-0.06)]


def _every_cell(model: VehicleModel, profile, states: np.ndarray,
                reach: np.ndarray) -> np.ndarray:
    ks, js = np.nonzero(reach)
    rewards = np.full(reach.shape, INFEASIBLE_J)
    rewards[ks, js] = model.branch_energy(profile, states, ks, js)
    return rewards


@pytest.mark.parametrize("max_level_step", [3, None])
def test_skipped_cells_are_bit_identical_to_simulating_every_cell(max_level_step) -> None:
    model = EnvConfig(max_level_step=max_level_step, n_levels=61).model
    solver = DPSolver(model)
    skipped = total = 0
    for profile in PROFILES:
        k = n_stages(model, profile)
        reach = reachable(k, model.n_levels, max_level_step, 0)
        rng = np.random.default_rng(k)  # a trajectory off the top levels, and the top one
        for plan in (solver.initial_guess(k, 0), solver.rival_plans(k, 0)[1],
                     np.minimum(rng.integers(0, 61, k), np.nonzero(reach)[1].max())):
            states, outputs, applied = replay_outputs(model, profile, plan)
            trajectory = (applied, outputs[:, K.O_BATT].copy(),
                          outputs[:, K.O_EMF_PEAK].copy())
            full = _every_cell(model, profile, states, reach)
            for given in (None, trajectory):
                assert np.array_equal(solver.stage_rewards(profile, states, reach, given),
                                      full), (profile.name, plan)
        top = full.max(axis=1, keepdims=True)
        skipped += int(((full == top) & reach).sum() - reach.shape[0])
        total += int(reach.sum())
    stops = [p.name for p in PROFILES
             if replay(model, p, solver.initial_guess(n_stages(model, p), 0))[0][-1, K.S_DONE]
             or replay_outputs(model, p, solver.initial_guess(n_stages(model, p), 0))[1][
                 :, K.O_STOPPED].any()]
    assert len(stops) >= 3  # the stop event inside an interval (its trial substeps) is hit
    if max_level_step is None:
        assert skipped > total // 3  # without a limit most high levels saturate


def test_the_peak_is_the_front_em_torque_and_bounds_the_command() -> None:
    model = EnvConfig(max_level_step=None, n_levels=61).model
    profile = paper_profile(1)
    plan = np.full(n_stages(model, profile), 60)
    _, outputs, _ = replay_outputs(model, profile, plan)
    peak, mean_em = outputs[:, K.O_EMF_PEAK], outputs[:, K.O_TEM_F]
    assert np.all(peak <= model.top_level_torque_nm)  # em_f = min(command, limits)
    assert np.all(peak[:-1] > 0.0) and np.all(peak >= mean_em - 1e-9)  # a peak, not a mean
    low = np.full_like(plan, 10)
    _, low_out, _ = replay_outputs(model, profile, low)
    assert np.all(low_out[:, K.O_EMF_PEAK] <= 10 * model.top_level_torque_nm / 60 + 1e-9)


def test_the_dp_is_unchanged_by_skipping(monkeypatch: pytest.MonkeyPatch) -> None:
    model = EnvConfig(max_level_step=None, n_levels=61).model
    profile = PROFILES[4]
    fast = DPSolver(model).solve(profile)
    slow_solver = DPSolver(model)
    monkeypatch.setattr(slow_solver, "stage_rewards",
                        lambda p, s, r, trajectory=None: _every_cell(model, p, s, r))
    slow = slow_solver.solve(profile)
    assert np.array_equal(fast.plan, slow.plan) and fast.predicted_j == slow.predicted_j
    assert fast.predicted_j == pytest.approx(replay(model, profile, fast.plan)[1].sum(),
                                             rel=1e-12)
