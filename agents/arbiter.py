"""The rollout arbiter: a causal safeguard that improves a policy by simulated look-ahead.

A learned policy can fall below the simple rules it is compared with on pedal shapes it
never saw (a step down during a staircase, a hold before a late press). The arbiter runs
the policy alongside *base rules* and, at every control interval, applies the level whose
simulated future is best. It is the rollout algorithm of approximate dynamic programming
(Bertsekas, "Dynamic Programming and Optimal Control", vol. 1, ch. 6.4, and the parallel
rollout of Chang, Givan & Chong, 2004, "Parallel rollout for online solution of partially
observable Markov decision processes", Discrete Event Dyn. Syst. 14) on a causal model of
the pedal:

1. The *candidates* are the levels the rate limit allows from the applied one (all
   :math:`2D + 1` of them), or, without a limit, every :data:`FREE_LEVEL_STRIDE`-th level
   plus each base rule's and the policy's own choice.
2. The *scenarios* are pedal futures built from the observations only (so the arbiter
   never reads the future pedal): held, continued at its present rate, released to 0 in
   :data:`RELEASE_S`, pressed :data:`PRESS_MM` further in :data:`PRESS_S` and held
   (:func:`scenario_strokes`), over :data:`HORIZON_INTERVALS` control intervals, on the
   road's present μ. Where the stroke is more than :data:`PRESS_MM` below the deepest
   observed this episode (after a release, or easing off a deep press), the press goes
   back to that depth: a 20 mm press after a release to 0 rated the ramp of the levels
   too dear, and the arbiter stopped ramping where the driver then pressed to 31 and
   42 mm (docs/generalisation.md, fifteenth round). Where μ is below one observed
   earlier in the episode (an ice patch), each pedal future is also a scenario on that
   earlier μ: the grip coming back (:class:`agents.holds.EpisodeMemory`). On the patch
   every level brakes alike, and without it the arbiter followed score gaps of 10⁻⁴
   down a ramp it then lacked when the grip returned (docs/generalisation.md,
   fourteenth round).
3. Each candidate is simulated for one interval and then *continued* by each base rule
   (the policy itself, ``max_front``, fixed beta, the front alone carrying the present
   demand; :func:`base_rules`) for the rest of the horizon, on each scenario, all in one
   batched kernel run (:meth:`regen_env.model.VehicleModel.fork`). Its *share* in a
   scenario is its battery energy over the horizon over the best of any candidate and
   rule in that scenario, or over the held scenario's best where that is larger; its
   score under a rule is the mean share over the scenarios, and its score is the best
   over the rules. Shares, not joules: a press scenario stores ten times what a release
   does, and averaged joules let it outvote every other future (on the drive cycles' 1 s
   events that alone cost 4 points of the DP). But a future storing less than the held
   pedal counts in the held pedal's joules: with shares of its own best a release, which
   stores almost nothing, outvoted the press at a foot resting lightly on the pedal, and
   under D = 3 the arbiter held level 0 for seconds while the DP ramped for the press to
   come (the ``wander`` family: 97.96 % of the DP, 4 of 5 below fixed beta; with the
   floor 99.71 %, none; docs/generalisation.md, eighteenth round).
4. The candidate of highest score is applied; among scores within :data:`TIE_SHARE` of
   the best, the one nearest the policy's own choice, capped at the level with which the
   front alone carries the present demand (:func:`all_front`): the policy decides where
   the model cannot tell the candidates apart (e.g. at rest), but a level above that one
   brakes no differently now and only takes longer to come down.
5. Under a rate limit, while the pedal is in a hold, the hold planner
   (:class:`agents.holds.HoldPlanner`) may move that level: the look-ahead is too short
   for a long light hold, and the planner solves the DP on held pedals
   :data:`agents.holds.HORIZON_S` ahead.

What it guarantees, and what not: every decision reads the pedal only up to the present
(tested). In the model's own terms, outside the hold planner's holds, the applied level
scores at least as well as the level each base rule would apply, continued by that rule
(the rollout algorithm's improvement property; Bertsekas, Prop. 6.4.1); in them, the level
is the one the planner's held profiles rate best instead. The real pedal follows none of
the scenarios and the episode goes on past the horizon, so against real profiles "at least
as good as the rules" is *measured*, not guaranteed (docs/generalisation.md): under D = 3
it lifts BC to ``max_front`` or above on the shipped held-out families (not on every draw
of ``wander``, eighteenth round), and the hold planner lifts
it above fixed beta on the light holds where ``max_front`` falls below (twelfth round); on
the drive cycles it is above BC and ``max_front`` per event but 2 points below
``predictive``, whose one-interval greed suits their 1 s light events (eighteenth round);
without a rate limit it is worse than BC (the scenarios are a cruder forecast than BC's).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from agents.holds import EpisodeMemory, HoldPlanner
from dp_expert.baselines import FixedBeta
from dp_expert.rollout import Decider, decider_plan
from regen_env import kernel as K
from regen_env.levels import feasible_levels
from regen_env.model import Batch, VehicleModel
from regen_env.profiles import MAX_STROKE_MM, Profile

BatchController = Callable[[np.ndarray], np.ndarray]
"""Observations (B, N_OBS) -> commanded levels (B,); causal by construction (a learned
policy's: :func:`agents.network.policy_controller`)."""

HORIZON_INTERVALS = 6
"""Look-ahead of the rollouts [control intervals]: 3 s at the paper's 0.5 s, the length of
a typical press or hold (the families' steps and taps last 0.3-2.5 s)."""

RELEASE_S = 1.0
"""Time the release scenario takes to lift the foot to 0 [s]."""

PRESS_MM = 20.0
"""The least the press scenario pushes the pedal further [mm]: it goes back to the
deepest stroke of the episode where that is deeper (:func:`scenario_strokes`)."""

PRESS_S = 1.0
"""Time the press scenario takes to reach its stroke [s]."""

TIE_J = 1.0
"""A scenario in which no candidate stores more than this [J], nor any in the held
scenario, tells them nothing apart (e.g. the held pedal at rest): all candidates score 1
there. The forecast refiner's forecasts use the same threshold on their own best
(:mod:`agents.refiner`; they have no held scenario to floor it)."""

TIE_SHARE = 1e-5
"""Scores closer than this to the best are a tie [-] (a share of each scenario's best):
well under the 0.01 % that separates real choices, above the kernel's round-off."""

FREE_LEVEL_STRIDE = 8
"""Without a rate limit, the candidates are every 8th level (29 of 225) and the base
rules' and policy's own choices."""

N_SCENARIOS = 4
"""held, rate, release, press (:func:`scenario_strokes`)."""
HELD = 0
"""The held scenario's index (:func:`scenario_strokes`): its best energy floors every
scenario's share scale (module doc, step 3)."""


def scenario_strokes(obs: np.ndarray, t_s: np.ndarray, peak_mm: float = 0.0) -> np.ndarray:
    """The pedal strokes of the scenarios at times ``t_s`` from the present [mm].

    Built from the observation (``OBS_T``, ``OBS_PEDAL``, ``OBS_PEDAL_RATE``) and
    ``peak_mm``, the deepest stroke observed this episode
    (:attr:`agents.holds.EpisodeMemory.peak_mm`): the press goes :data:`PRESS_MM` further,
    or back to ``peak_mm`` where that is deeper. Clamped to the stroke. Shape:
    (N_SCENARIOS, t_s.size).
    """
    t0, x, rate = float(obs[K.OBS_T]), float(obs[K.OBS_PEDAL]), float(obs[K.OBS_PEDAL_RATE])
    tau = np.asarray(t_s, np.float64) - t0
    held = np.full_like(tau, x)
    extrapolated = x + rate * tau
    released = x * np.clip(1.0 - tau / RELEASE_S, 0.0, 1.0)
    pressed = x + max(PRESS_MM, peak_mm - x) * np.clip(tau / PRESS_S, 0.0, 1.0)
    return np.clip(np.stack([held, extrapolated, released, pressed]), 0.0, MAX_STROKE_MM)


def all_front(model: VehicleModel) -> BatchController:
    """The level with which the front alone carries the present demand (fixed beta = 1)."""
    return FixedBeta(model, 1.0).levels


def base_rules(model: VehicleModel) -> list[BatchController]:
    """The rules every policy is continued by besides itself.

    ``max_front`` (ramp on), fixed beta, and the front carrying the present demand alone
    (fixed beta = 1: the level follows the demand down as well as up, as ``predictive``
    does).
    """
    top = model.n_levels - 1
    return [lambda obs: np.full(obs.shape[0], top, np.int64), FixedBeta(model).levels,
            all_front(model)]


def arbitrated_plan(model: VehicleModel, profile: Profile, policy: BatchController,
                    initial_level: int = 0, rules: Sequence[BatchController] | None = None,
                    horizon: int = HORIZON_INTERVALS) -> np.ndarray:
    """Run ``policy`` in closed loop behind the arbiter; the applied levels (module doc).

    Args:
        model: the vehicle model (any rate limit).
        profile: the pedal the car drives (read only up to the present, through the car's
            observation; the rollouts drive the scenarios).
        policy: the policy being improved; it is also one of the base rules.
        initial_level: the level applied before the first interval.
        rules: the other base rules (default :func:`base_rules`).
        horizon: look-ahead in control intervals (>= 1).

    Returns:
        Applied level per control interval. Shape: (K,).

    Raises:
        ValueError: for a horizon below 1 or a policy level outside the model's levels.
    """
    return decider_plan(model, profile, arbiter_decider(model, profile, policy, rules, horizon),
                        initial_level)


def arbiter_decider(model: VehicleModel, profile: Profile, policy: BatchController,
                    rules: Sequence[BatchController] | None = None,
                    horizon: int = HORIZON_INTERVALS) -> Decider:
    """The arbiter's decision for the car of ``profile`` (:func:`arbitrated_plan`'s steps).

    A :data:`dp_expert.rollout.Decider`, so another safeguard can run it
    (:func:`agents.guard.guarded_decisions`).

    Raises:
        ValueError: for a horizon below 1; the decider raises for a policy level outside
            the model's levels.
    """
    if not (isinstance(horizon, int) and horizon >= 1):
        raise ValueError(f"horizon: must be an integer >= 1, got {horizon!r}")
    continuations = [policy, *(base_rules(model) if rules is None else rules)]
    demand_level = all_front(model)
    plan_holds = None if model.max_level_step is None else HoldPlanner(model, profile,
                                                                       TIE_SHARE)

    seen = EpisodeMemory()

    def decide(car: Batch) -> int:
        wanted = policy_level(model, profile, policy, car)
        levels = _candidates(model, car.obs, int(car.applied[0]), wanted, continuations)
        seen(car.obs[0])
        roads = [None] if seen.earlier_grip is None else [None, seen.earlier_grip]
        shares = np.concatenate([_shares(model, profile, car, levels, continuations, horizon,
                                         mu, seen.peak_mm) for mu in roads])
        value = shares.mean(axis=0).max(axis=0)  # (module doc, step 3)
        near = np.flatnonzero(value >= value.max() - TIE_SHARE)
        aim = min(wanted, int(demand_level(car.obs)[0]))
        level = int(levels[near[np.argmin(np.abs(levels[near] - aim))]])
        return level if plan_holds is None else plan_holds(car, level, seen)

    return decide


def policy_level(model: VehicleModel, profile: Profile, policy: BatchController,
                 car: Batch) -> int:
    """The policy's level for car 0 of ``car`` (driving ``profile``), checked.

    Raises:
        ValueError: for a level outside the model's levels, naming the time and profile.
    """
    return model.check_level(policy(car.obs)[0], f"policy at t = "
                             f"{float(car.obs[0, K.OBS_T]):.2f} s of {profile.name!r}")


def _candidates(model: VehicleModel, obs: np.ndarray, applied: int, wanted: int,
                continuations: Sequence[BatchController]) -> np.ndarray:
    """The levels the arbiter chooses among (module doc, step 1), sorted."""
    feasible = np.flatnonzero(feasible_levels(applied, model.n_levels, model.max_level_step))
    if model.max_level_step is not None:
        return feasible
    own = [int(c(obs)[0]) for c in continuations]
    return np.unique(np.r_[feasible[::FREE_LEVEL_STRIDE], feasible[-1], own, wanted])


def _shares(model: VehicleModel, profile: Profile, car: Batch, levels: np.ndarray,
            continuations: Sequence[BatchController], horizon: int,
            mu: float | None, peak_mm: float) -> np.ndarray:
    """Each candidate's share in each scenario under each continuation (module doc, step 3).

    On the road's present mu, or ``mu`` from the present on; ``peak_mm``: the deepest
    stroke observed this episode (:func:`scenario_strokes`). Shape: (N_SCENARIOS,
    continuations, L).
    """
    dt = model.preset.sim.control_interval_s
    obs = car.obs[0]
    t_pts = float(obs[K.OBS_T]) + dt * np.linspace(0.0, horizon, 4 * horizon + 1)
    strokes = scenario_strokes(obs, t_pts, peak_mm)
    n_lev, n_cont = levels.size, len(continuations)
    rows = N_SCENARIOS * n_cont * n_lev  # order: scenario, continuation, level
    pedal = (t_pts, np.repeat(strokes, n_cont * n_lev, axis=0))
    fork = model.fork(profile, np.repeat(car.state, rows, axis=0),
                      np.full(rows, car.applied[0]), pedal, mu)
    fork.command[:] = np.tile(levels, N_SCENARIOS * n_cont)
    energy = np.zeros(rows)
    who = np.tile(np.repeat(np.arange(n_cont), n_lev), N_SCENARIOS)
    for step in range(horizon):
        if step:
            for i, control in enumerate(continuations):
                mine = who == i
                fork.command[mine] = control(fork.obs[mine])
        model.step(fork)
        energy += fork.out[:, K.O_BATT]
    per = energy.reshape(N_SCENARIOS, n_cont, n_lev)
    best = per.max(axis=(1, 2), keepdims=True)
    scale = np.maximum(best, best[HELD])  # (module doc, step 3)
    return np.where(scale > TIE_J, per / np.maximum(scale, TIE_J), 1.0)
