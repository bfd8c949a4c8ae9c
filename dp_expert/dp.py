"""The paper's dynamic programme (section "Dynamic Programming", eq. 27-29).

Stages k = 0 .. K-1 are the control intervals; the state is the applied front torque level
i at the end of the previous interval, the decision the next level j with |j - i| <= D, and
the stage reward the battery energy stored in interval k with level j applied. The rewards
come from the env's own kernel: all reachable (k, j) cells are simulated in one batched
kernel call, each from the state of the current vehicle trajectory at the start of stage k.
The backward recursion (numba, O(K N (2D + 1)), an int16 decision per cell) gives the
optimal decision per (k, i); the forward pass from the initial level gives the plan.

The vehicle trajectory depends slightly on the split (wheel slip, load transfer), so the
solver replays the plan, re-evaluates the rewards along the new trajectory and re-plans
until the plan it finds is the plan whose trajectory it evaluated. At that fixed point the
stage rewards of the plan are exactly the env's rewards on replay, so the predicted energy
is the replayed energy. Near-tied plans can creep or cycle (each looks 0.03 % better on the
other's trajectory); the solver then stops and returns the best plan it replayed, whose
prediction is again its own replayed energy.

Where the DP is exact, and where not. The recursion treats the trajectory as given while
it ranks the levels; the fixed point makes that exact for the plan it returns, but it
cannot see a plan whose *own* trajectory is much better. In straight-line braking the split
moves the car by a fraction of a percent and the fixed point is the optimum to within 2e-4
of the energy (brute force on tiny grids, docs/dp.md: a level also sets the state the next
stages start from). With steering it is not: braking the rear axle in a curve can make
the car slide, which changes every later stage. So after the iteration the solver replays
rival plans in one batched call: the constant front levels 0, N/2 and N - 1 (ramped to
under a rate limit). If one stores more, the iteration is restarted from its trajectory
and the best plan replayed on the way is returned (``converged=False``); if the rival won
by more than ``DOMINANCE_MARGIN``, also ``dominated=True``: the level-only DP is not the
optimum of that profile (docs/dp.md).

Unreachable cells get a finite penalty, never NaN; a profile without any feasible path
raises ``ValueError``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dp_expert.greedy import greedy_plan
from dp_expert.rollout import check_plans, n_stages, plan_energies, replay, replay_outputs_many
from regen_env import kernel as K
from regen_env.jit import njit
from regen_env.levels import feasible_range, kernel_max_step, reachable_levels
from regen_env.model import VehicleModel
from regen_env.powertrain import command_torque
from regen_env.profiles import Profile

INFEASIBLE_J = -1e18
"""Stage reward of an unreachable cell [J]: finite, so no NaN can arise."""

RIVAL_MARGIN = 1e-9
"""A rival plan must store this fraction more than the DP's plan to replace it (their
energies are replays of the same kernel, so only rounding separates equal plans)."""

DOMINANCE_MARGIN = 1e-3
"""A rival that beats the fixed point by more than this fraction marks the result
``dominated``: the level-only DP's assumption broke. Smaller wins are the near-ties the
iteration already knows (plans 0.01-0.03 % apart, e.g. under the ABS in an emergency stop);
the better plan is returned all the same."""


@dataclass(frozen=True)
class DPResult:
    """Outcome of a DP solve."""

    plan: np.ndarray
    """Applied level per stage. Shape: (K,), int64."""
    predicted_j: float
    """Battery energy the DP predicts for the plan [J]."""
    stage_rewards_j: np.ndarray
    """Stage rewards of the last evaluation [J]; INFEASIBLE_J where unreachable.
    Shape: (K, N)."""
    value_j: np.ndarray
    """Optimal value V[k, i] of the last recursion [J]. Shape: (K + 1, N)."""
    decision: np.ndarray
    """Optimal next level for every (stage, previous level) of the last recursion: the
    expert's answer off the plan's path too. Shape: (K, N), int16."""
    iterations: int
    """Evaluate-solve-replay rounds run."""
    converged: bool
    """Whether the plan is optimal on its own trajectory (the exact fixed point) and no
    rival plan stored more. If not (a cycle of near-tied plans, the iteration limit, or a
    rival that won), the result is the best replayed plan met on the way; its
    ``predicted_j`` is still exactly its replayed energy, and the stage rewards and values
    are those evaluated along its trajectory."""
    dominated: bool = False
    """Whether a rival plan (a constant front level) stored more than the DP's fixed point,
    by more than ``DOMINANCE_MARGIN``: the trajectory depends on the split so much (a car
    sliding in a curve) that the DP over levels is not the optimum here. The result is then
    the best of the restarted search."""


@njit()
def backward(rewards: np.ndarray, max_step: int) -> tuple[np.ndarray, np.ndarray]:
    """Backward recursion V[k, i] = max_{|j - i| <= D} R[k, j] + V[k + 1, j] (eq. 27-29).

    Args:
        rewards: stage rewards R. Shape: (K, N).
        max_step: D, or -1 for no rate limit.

    Returns:
        (V of shape (K + 1, N), decision table of shape (K, N), int16).
    """
    n_k, n = rewards.shape
    value = np.zeros((n_k + 1, n))
    decision = np.zeros((n_k, n), dtype=np.int16)
    w = np.empty(n)
    for k in range(n_k - 1, -1, -1):
        for j in range(n):
            w[j] = rewards[k, j] + value[k + 1, j]
        if max_step < 0:
            best = int(np.argmax(w))
            value[k, :] = w[best]
            decision[k, :] = best
            continue
        for i in range(n):
            lo, hi = feasible_range(i, n, max_step)
            best, w_best = lo, w[lo]  # the first of equal maxima: the lowest level
            for j in range(lo + 1, hi + 1):
                if w[j] > w_best:
                    best, w_best = j, w[j]
            value[k, i] = w_best
            decision[k, i] = best
    return value, decision


def forward(decision: np.ndarray, initial_level: int) -> np.ndarray:
    """Plan from the decision table, starting at ``initial_level``. Shape: (K,)."""
    plan = np.empty(decision.shape[0], dtype=np.int64)
    i = initial_level
    for k in range(decision.shape[0]):
        i = int(decision[k, i])
        plan[k] = i
    return plan


def reachable(n_k: int, n_levels: int, max_step: int | None,
              initial_level: int) -> np.ndarray:
    """Levels reachable after each of n_k stages from the initial level. Shape: (K, N)."""
    return reachable_levels(n_k, n_levels, max_step, initial_level)


class DPSolver:
    """Solves the DP for one model (preset, N, D) on any profile.

    Args:
        model: the env's model (the very same kernel and parameters).
        max_iterations: limit of evaluate-solve-replay rounds.
    """

    def __init__(self, model: VehicleModel, max_iterations: int = 30) -> None:
        """Keep the model; batches are allocated per solve."""
        if max_iterations < 1:
            raise ValueError(f"max_iterations: must be >= 1, got {max_iterations!r}")
        self.model = model
        self.max_iterations = max_iterations
        self._plans: dict[tuple[str, int, int], np.ndarray] = {}  # rival_plans, initial_guess
        row = model.base_row  # each level's command torque, as the kernel computes it
        self._command_nm = np.array([command_torque(j, row[K.P_TLEV], int(row[K.P_NLEV]))
                                     for j in range(model.n_levels)])

    def solve(self, profile: Profile, initial_level: int = 0,
              initial_plan: np.ndarray | None = None) -> DPResult:
        """Optimal rate-feasible level sequence for the profile.

        Raises:
            ValueError: for a profile the env rejects, an initial level that is not an
                integer in [0, N - 1] (:func:`regen_env.levels.check_level`),
                or when no stage has a feasible level (cannot happen with a valid model).
        """
        n = self.model.n_levels  # <= regen_env.levels.MAX_LEVELS: fits the int16 decisions
        initial_level = self.model.check_level(initial_level, "initial_level")
        n_stages_ = n_stages(self.model, profile)
        reach = reachable(n_stages_, n, self.model.max_level_step, initial_level)
        plan = np.asarray(self.initial_guess(n_stages_, initial_level) if initial_plan is None
                          else initial_plan)
        if plan.shape != (n_stages_,):
            raise ValueError(f"initial_plan: needs {n_stages_} levels, got shape {plan.shape}")
        plan = check_plans(self.model, profile, plan[None])[0].copy()  # the result owns it
        # the rivals and the first plan in one batched replay (the default first plan, the
        # fastest ramp up, is the top rival itself)
        rivals = self.rival_plans(n_stages_, initial_level)
        first = next((i for i, r in enumerate(rivals) if np.array_equal(r, plan)), None)
        plans = rivals if first is not None else np.vstack([rivals, plan[None]])
        replays = self._trajectories(profile, plans, initial_level)
        energies = plan_energies(replays[1])[:len(rivals)]
        result = self._iterate(profile, plan, initial_level, reach,
                               self._row(replays, len(rivals) if first is None else first))
        if not result.converged:
            result = self._greedy_restart(profile, initial_level, reach, result)
        best = int(np.argmax(energies))
        if energies[best] <= result.predicted_j * (1.0 + RIVAL_MARGIN):
            return result
        restarted = self._iterate(profile, rivals[best].copy(), initial_level, reach,
                                  self._row(replays, best), keep_best=True)
        top = restarted if restarted.predicted_j >= result.predicted_j else result
        dominated = energies[best] > result.predicted_j * (1.0 + DOMINANCE_MARGIN)
        return dataclasses.replace(top, converged=False, dominated=bool(dominated),
                                   iterations=result.iterations + restarted.iterations)

    def _greedy_restart(self, profile: Profile, initial_level: int, reach: np.ndarray,
                        result: DPResult) -> DPResult:
        """The iteration from greedy's plan if that stores more, else ``result``.

        Called after an iteration that did not settle: near-tied plans can cycle below a
        fixed point that greedy's plan is or leads to (without a rate limit, 40-46 J above
        the cycle's best on two held-out descents).
        """
        plan = greedy_plan(self.model, profile, initial_level)
        first = self._trajectory(profile, plan, initial_level)
        if first[1][1].sum() <= result.predicted_j * (1.0 + RIVAL_MARGIN):
            return result
        restarted = self._iterate(profile, plan, initial_level, reach, first, keep_best=True)
        return dataclasses.replace(restarted, iterations=result.iterations + restarted.iterations)

    def _iterate(self, profile: Profile, plan: np.ndarray, initial_level: int,
                 reach: np.ndarray, first: tuple[np.ndarray, tuple] | None = None,
                 keep_best: bool = False) -> DPResult:
        """Evaluate-solve-replay from ``plan`` to a fixed point (or a cycle, or the limit).

        ``first``: ``plan``'s replay (:meth:`_trajectory`'s form) if already simulated. A
        fixed point is returned as the answer; with ``keep_best``, the best plan replayed
        on the way if that stored more (a restart from a rival's trajectory must not end
        below the rival).
        """
        states, trajectory = first or self._trajectory(profile, plan, initial_level)
        energy = trajectory[1]
        best: DPResult | None = None
        seen: set[bytes] = {plan.tobytes()}
        for it in range(1, self.max_iterations + 1):
            # along `plan`'s trajectory, whose own cells the replay has simulated already
            rewards = self.stage_rewards(profile, states, reach, trajectory)
            value, decision = backward(rewards, kernel_max_step(self.model.max_level_step))
            if not np.isfinite(value[0, initial_level]) or value[0, initial_level] <= \
                    INFEASIBLE_J / 2:
                raise ValueError(f"profile {profile.name!r}: the DP found no feasible path")
            new_plan = forward(decision, initial_level)
            # `plan` replays to exactly its stage rewards on this table: a candidate answer
            if best is None or energy.sum() > best.predicted_j:
                best = DPResult(plan, float(energy.sum()), rewards, value, decision, it,
                                False)
            if np.array_equal(new_plan, plan):  # optimal on its own trajectory: done
                fixed = DPResult(plan, float(energy.sum()), rewards, value, decision, it, True)
                if keep_best and best.predicted_j > fixed.predicted_j:
                    return dataclasses.replace(best, iterations=it)
                return fixed
            if new_plan.tobytes() in seen:  # a cycle of near-tied plans: keep the best
                break
            seen.add(new_plan.tobytes())
            plan = new_plan
            states, trajectory = self._trajectory(profile, plan, initial_level)
            energy = trajectory[1]
        assert best is not None
        return dataclasses.replace(best, iterations=it)

    def _cached(self, name: str, n_k: int, initial_level: int,
                make: Callable[[int, int], np.ndarray]) -> np.ndarray:
        """``make(n_k, initial_level)``, built once per solver (read-only: solves share it)."""
        key = (name, n_k, initial_level)
        if key not in self._plans:
            plans = make(n_k, initial_level)
            plans.setflags(write=False)
            self._plans[key] = plans
        return self._plans[key]

    def rival_plans(self, n_k: int, initial_level: int) -> np.ndarray:
        """The plans the DP's answer is checked against, each once. Shape: (R, K), R <= 3.

        The constant levels 0, N/2 and N - 1, ramped from the initial level as fast as the
        rate limit allows. A ramp that cannot reach N/2 within the K stages is the ramp to
        N - 1 too (the paper's 20 stages under D = 3 reach level 60), and is replayed once.
        Read-only, built once per (K, initial level).
        """
        return self._cached("rivals", n_k, initial_level, self._rival_plans)

    def _rival_plans(self, n_k: int, initial_level: int) -> np.ndarray:
        top, d = self.model.n_levels - 1, self.model.max_level_step
        targets = np.array([0, top // 2, top])[:, None]
        if d is None:
            plans = np.repeat(targets, n_k, axis=1).astype(np.int64)
        else:
            reach = d * np.arange(1, n_k + 1)[None, :]
            plans = np.clip(targets, initial_level - reach,
                            initial_level + reach).astype(np.int64)
        keep = [i for i in range(len(plans))
                if not any(np.array_equal(plans[i], plans[j]) for j in range(i))]
        return plans[keep]

    def initial_guess(self, n_k: int, initial_level: int) -> np.ndarray:
        """First plan, whose trajectory the first round evaluates: the fastest ramp up.

        Any plan converges; this one is often the answer already under a tight rate limit
        (the front level is then worth raising as fast as allowed), which saves a round.
        Read-only, built once per (K, initial level).
        """
        return self._cached("guess", n_k, initial_level, self._initial_guess)

    def _initial_guess(self, n_k: int, initial_level: int) -> np.ndarray:
        d = self.model.max_level_step
        top = self.model.n_levels - 1
        if d is None:
            return np.full(n_k, top, np.int64)
        return np.minimum(initial_level + d * np.arange(1, n_k + 1), top).astype(np.int64)

    def replay(self, profile: Profile, plan: np.ndarray,
               initial_level: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Simulate a plan with the env's kernel (see :func:`dp_expert.rollout.replay`)."""
        return replay(self.model, profile, plan, initial_level)

    def _trajectory(self, profile: Profile, plan: np.ndarray, initial_level: int
                    ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The plan's states, and its cells: :meth:`stage_rewards`' ``trajectory``.

        Per stage the level applied, its battery energy [J] and front EM torque peak [N m].
        """
        return self._row(self._trajectories(profile, plan[None], initial_level), 0)

    def _trajectories(self, profile: Profile, plans: np.ndarray, initial_level: int
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Several plans replayed together (:func:`dp_expert.rollout.replay_outputs_many`)."""
        return replay_outputs_many(self.model, profile, plans, initial_level)

    @staticmethod
    def _row(replays: tuple[np.ndarray, np.ndarray, np.ndarray], i: int
             ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Plan i of :meth:`_trajectories` in :meth:`_trajectory`'s form."""
        states, outputs, applied = replays
        return states[i], (applied[i], outputs[i, :, K.O_BATT].copy(),
                           outputs[i, :, K.O_EMF_PEAK].copy())

    def stage_rewards(self, profile: Profile, states: np.ndarray, reach: np.ndarray,
                      trajectory: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                      ) -> np.ndarray:
        """R[k, j] for every reachable cell, batched over cells. Shape: (K, N).

        Every cell (k, j) is one branch (:meth:`regen_env.model.VehicleModel.branch`): level
        j applied from the trajectory's state at the start of stage k, the state rows
        gathered one chunk at a time (:meth:`~regen_env.model.VehicleModel.branch_energy`),
        so memory stays bounded on fine grids.

        Cells that cannot differ are not simulated. The level acts on the physics only
        through the allocator's front EM torque ``min(command, limits)``
        (:func:`regen_env.powertrain.allocate`): from one state, every level whose command
        is at least the largest front EM torque the stage's top reachable level got in any
        substep (``kernel.O_EMF_PEAK``) follows exactly that level's substeps, so its
        reward is the top level's, bit for bit (tested against simulating every cell).
        The top cells are simulated first, or taken from ``trajectory`` (the levels the
        replay that gave ``states`` applied, its energies and peaks per stage) where it
        applied the top level. Under a rate limit few cells reach that torque (none
        on the paper scenarios under D = 3); without one, 40-80 % do (docs/speed.md).
        """
        top = reach.shape[1] - 1 - np.argmax(reach[:, ::-1], axis=1)  # top reachable level
        top_kj, top_peak = np.empty(top.size), np.empty(top.size)
        known = np.zeros(top.size, bool)
        if trajectory is not None:
            applied, energy, peaks = trajectory
            known = applied == top
            top_kj[known], top_peak[known] = energy[known], peaks[known]
        todo = np.nonzero(~known)[0]
        if todo.size:
            top_kj[todo], top_peak[todo] = self.model.branch_outputs(profile, states, todo,
                                                                     top[todo])
        ks, js = np.nonzero(reach)
        same = self._command_nm[js] >= top_peak[ks]
        rewards = np.full(reach.shape, INFEASIBLE_J)
        rewards[ks[same], js[same]] = top_kj[ks[same]]
        rest = ~same
        rewards[ks[rest], js[rest]] = self.model.branch_energy(profile, states, ks[rest],
                                                               js[rest])
        return rewards
