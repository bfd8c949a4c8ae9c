"""The baseline guard: a causal controller that never falls below fixed beta, by construction.

A conservative policy improvement in the sense of conservative bandits (Wu et al., 2016,
"Conservative Bandits", ICML) and conservative exploration (Garcelon et al., 2020,
AISTATS): the controller may leave the baseline's action only as far as the energy it has
already gained over the baseline covers the worst that can happen in the coming interval.

Without a rate limit (``max_level_step=None``), at every control interval:

1. A *shadow* car drives the same pedal under fixed beta (:class:`FixedBeta`). It is
   simulated one interval behind the decision, on the pedal that has already happened, so
   the *lead* (battery energy of the car minus the shadow's, so far) is exact and causal.
2. Every level between the controller's choice and fixed beta's, and the shadow's own
   action, are simulated over the coming interval on a set of pedal scenarios: the pedal
   held, the pedal continued at its present rate, and straight lines from the present
   stroke to every end point of :data:`PEDAL_ENDS_MM` (the whole stroke, 0 to 80 mm).
3. A level is *safe* if the lead covers its worst loss to the shadow across the scenarios,
   times :data:`LOSS_FACTOR` (a worst gain above zero adds to the lead), or if its worst
   case is no worse than that of fixed beta's level, which is therefore always safe (once
   the car's wheels differ from the shadow's, fixed beta's level itself can lose a
   fraction of a joule). A level other than fixed beta's must also be able to gain
   something in some scenario (a pointless deviation still changes the wheel slip, which
   costs joules later). The safe level nearest the controller's choice is applied.

What it guarantees, and what not: the guard bounds the loss of the coming interval over
the scenarios, not over every pedal path (a path that bends inside an interval, or the
wheel state a deviation leaves behind, can cost a few joules more; charging the car for
kinetic energy the shadow still has changed nothing measurable, so it is not done). On the
three held-out splits of docs/agents.md it keeps every profile at or above fixed beta (the closest
by 0.1 J), for the learned policies and for ``max_front``, which without it is below fixed
beta on 7 to 38 of them.

Under a rate limit the guard refuses to run: fixed beta's level is then not reachable in
one interval, so a one-interval worst case bounds nothing.
"""

from __future__ import annotations

import numpy as np

from dp_expert.baselines import FixedBeta
from dp_expert.rollout import Controller, n_stages
from regen_env import kernel as K
from regen_env.model import Batch, VehicleModel
from regen_env.profiles import Profile

PEDAL_ENDS_MM = tuple(float(x) for x in np.linspace(0.0, 80.0, 21))
"""End strokes of the straight-line pedal scenarios [mm], every 4 mm over the stroke
(besides the held pedal and its present rate). Denser grids change nothing measurable."""

LOSS_FACTOR = 1.1
"""Margin on the worst scenario loss [-]: a pedal path between the scenarios (or one that
bends inside the interval) can lose a little more than the worst of them."""


def scenario_ends_mm(obs: np.ndarray, dt_s: float) -> np.ndarray:
    """Pedal strokes at the end of the coming interval, one per scenario [mm].

    The held pedal, the pedal continued at its present rate (clamped to the stroke), then
    :data:`PEDAL_ENDS_MM`. Built from the observation only (``OBS_PEDAL``,
    ``OBS_PEDAL_RATE``), so causal by construction. Shape: (S,).
    """
    x_mm, rate = float(obs[K.OBS_PEDAL]), float(obs[K.OBS_PEDAL_RATE])
    return np.clip(np.r_[x_mm, x_mm + rate * dt_s, PEDAL_ENDS_MM], 0.0, 80.0)


def guarded_plan(model: VehicleModel, profile: Profile, controller: Controller,
                 initial_level: int = 0, loss_factor: float = LOSS_FACTOR) -> np.ndarray:
    """Run ``controller`` in closed loop behind the baseline guard; the applied levels.

    Args:
        model: the vehicle model; it must have no rate limit.
        profile: the pedal the car drives (the guard reads it only up to the present, for
            the shadow car).
        controller: observation -> commanded level, the policy being guarded.
        initial_level: the level applied before the first interval.
        loss_factor: the worst scenario loss is multiplied by this (>= 1) before it is
            compared with the lead (:data:`LOSS_FACTOR`).

    Returns:
        Applied level per control interval. Shape: (K,).

    Raises:
        ValueError: under a rate limit (``model.max_level_step`` not None), for a
            ``loss_factor`` below 1 or a controller level outside the model's levels.
    """
    if not loss_factor >= 1.0:
        raise ValueError(f"loss_factor: must be >= 1 (below 1 a level could lose more than "
                         f"the lead), got {loss_factor!r}")
    if model.max_level_step is not None:
        raise ValueError(f"the baseline guard needs max_level_step=None, got "
                         f"{model.max_level_step}: under a rate limit fixed beta's level is "
                         "not reachable in one interval, so a one-interval bound means nothing")
    baseline = FixedBeta(model)
    cars = model.new_batch(2, profile.t_s.size)  # row 0: the car, row 1: its shadow
    model.load_copies(cars, np.arange(2), profile, initial_level)
    model.observe(cars)
    dt = model.preset.sim.control_interval_s
    plan = np.empty(n_stages(model, profile), dtype=np.int64)
    lead_j = 0.0
    for k in range(plan.size):
        obs = cars.obs[0]
        wanted, fallback, shadow = (int(controller(obs)), baseline(obs),
                                    baseline(cars.obs[1]))
        if not 0 <= wanted < model.n_levels:
            raise ValueError(f"controller: level {wanted} at t = {float(obs[K.OBS_T]):.2f} s "
                             f"of {profile.name!r} is outside [0, {model.n_levels - 1}]")
        levels = np.arange(min(wanted, fallback), max(wanted, fallback) + 1)
        gain = _scenario_gains(model, cars, levels, shadow, profile, dt)
        cars.command[:] = (levels[_safe_choice(levels, gain, lead_j, wanted, fallback,
                                               loss_factor)], shadow)
        model.step(cars)
        plan[k] = cars.applied[0]
        lead_j += float(cars.energy_j[0] - cars.energy_j[1])
    return plan


def _safe_choice(levels: np.ndarray, gain_j: np.ndarray, lead_j: float, wanted: int,
                 fallback: int, loss_factor: float) -> int:
    """Index into ``levels`` of the applied level (module docstring, step 3).

    ``gain_j`` has shape (S, len(levels)): energy over the shadow per scenario [J].
    """
    worst_gain = gain_j.min(axis=0)
    worst = lead_j + np.where(worst_gain < 0.0, loss_factor * worst_gain, worst_gain)
    is_fallback = levels == fallback
    floor = min(0.0, float(worst[is_fallback][0]))  # fixed beta's level is always safe
    useful = is_fallback | (gain_j.max(axis=0) > 0.0)
    safe = np.flatnonzero((worst >= floor) & useful)
    return int(safe[np.argmin(np.abs(levels[safe] - wanted))])


def _scenario_gains(model: VehicleModel, cars: Batch, levels: np.ndarray,
                    shadow_level: int, profile: Profile, dt_s: float) -> np.ndarray:
    """Battery energy of each level minus the shadow's over the coming interval [J].

    One batch of branches (:meth:`regen_env.model.VehicleModel.branch`): for each scenario,
    ``levels.size`` copies of the car and one of the shadow, all on a two-point pedal from
    the present stroke to the scenario's end (steering held at its present angle). One row
    per scenario. Shape: (S, levels.size).
    """
    obs = cars.obs[0]
    t0 = float(obs[K.OBS_T])
    t1 = min(t0 + dt_s, float(profile.t_s[-1]))
    ends = scenario_ends_mm(obs, t1 - t0)
    m, n_scen = levels.size, ends.size
    states = np.tile(np.concatenate([np.repeat(cars.state[:1], m, axis=0), cars.state[1:2]]),
                     (n_scen, 1))
    applied = np.tile(np.r_[levels, shadow_level], n_scen)
    strokes = np.column_stack([np.full(states.shape[0], float(obs[K.OBS_PEDAL])),
                               np.repeat(ends, m + 1)])
    energy, _ = model.branch(profile, states, applied, (np.array([t0, t1]), strokes))
    energy = energy.reshape(n_scen, m + 1)
    return energy[:, :m] - energy[:, m:]
