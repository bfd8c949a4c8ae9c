"""The baseline guard: a causal safeguard that keeps a controller at or above fixed beta.

A conservative policy improvement in the sense of conservative bandits (Wu et al., 2016,
"Conservative Bandits", ICML) and conservative exploration (Garcelon et al., 2020,
AISTATS): the controller may leave the baseline's action only as far as the energy it has
already gained over the baseline covers the worst that can happen until it is back on the
baseline's action.

At every control interval:

1. A *shadow* car drives the same pedal under fixed beta (:class:`FixedBeta`). It is
   simulated one interval behind the decision, on the pedal that has already happened, so
   the *lead* (battery energy of the car minus the shadow's, so far) is exact and causal.
2. Every level the rate limit allows between the controller's choice and fixed beta's is
   simulated on a set of pedal scenarios: the pedal held, continued at its present rate
   for the coming interval, or moved in a straight line to any end point of
   :data:`PEDAL_ENDS_MM` (the whole stroke, 0 to 80 mm) in the coming interval, and then
   held. Each level is simulated for the coming interval and then *returned* to fixed
   beta: the car commands fixed beta's level, which the rate limit lets it reach D levels
   an interval, until its applied level is the shadow's (in the same scenario). Under a
   rate limit the return may also start later: the car first goes on toward the
   controller's present choice for each number of intervals of :data:`EXIT_INTERVALS`,
   and the scenario counts its best exit (the scenarios part after the coming interval,
   so by then the car knows which one it is in). Without a rate limit the return takes no
   interval, so only the coming interval counts. The level's *gain* in a scenario is its
   battery energy minus the shadow's over the intervals until the two apply the same
   level.
3. A level is *safe* if the lead covers its worst loss across the scenarios, times
   :data:`LOSS_FACTOR` (a worst gain above zero adds to the lead), or if its worst case is
   no worse than that of fixed beta's level, which is therefore always safe (without a rate
   limit, once the car's wheels differ from the shadow's, fixed beta's level itself can lose
   a fraction of a joule; under one, in the middle of a deviation, fixed beta's level is the
   start of the return, which can lose hundreds of joules: a level whose worst case is no
   worse than the return's is then as safe as anything the car can do). A level other than
   fixed beta's must also be able to gain something in some scenario (a pointless deviation
   still changes the wheel slip, which costs joules later). The safe level nearest the
   controller's choice is applied.

Under a rate limit the return is what makes a deviation expensive: a car that ramped its
front motor far above fixed beta's level on a hard press needs many intervals to come down
if the driver then holds a light pedal, where the split of fixed beta stores more; the
guard lets the ramp go on only while the lead covers that descent. Under a rate limit its
price is high: at the start of a stop there is no lead, and some scenario loses by any
exit (from 30 m/s at mu = 0.58, an 8 mm hold), so the guard keeps the car on fixed
beta's levels there (measured in docs/generalisation.md).

What it guarantees, and what not: the guard reads the pedal only up to the present and not
where the profile ends (its rollouts run on whole intervals past it; tested). It bounds the
loss over the scenarios, not over every pedal path (a path that bends inside an interval or
wanders during a return, or the wheel state a deviation leaves behind, can cost a few joules
more; charging the car for kinetic energy the shadow still has changed nothing measurable,
so it is not done), and a rollout ends after 1 + 16 + (N - 1) / D intervals (92 under D = 3)
whether or not the car is back on fixed beta's level by then. Without a rate limit it kept
every profile of the held-out splits of docs/agents.md at or above fixed beta, and two of
the forty family profiles of docs/generalisation.md ended below it; under D = 3, three of
those forty, by 0.01 to 0.06 points.
Measured results: docs/agents.md (no rate limit) and docs/generalisation.md (both).
"""

from __future__ import annotations

import math

import numpy as np

from dp_expert.baselines import FixedBeta
from dp_expert.rollout import Controller, Decider, n_stages
from regen_env import kernel as K
from regen_env.levels import feasible_range, kernel_max_step
from regen_env.model import Batch, VehicleModel
from regen_env.profiles import Profile

PEDAL_ENDS_MM = tuple(float(x) for x in np.linspace(0.0, 80.0, 21))
"""End strokes of the straight-line pedal scenarios [mm], every 4 mm over the stroke
(besides the held pedal and its present rate). Denser grids change nothing measurable."""

LOSS_FACTOR = 1.1
"""Margin on the worst scenario loss [-]: a pedal path between the scenarios (or one that
bends inside the interval) can lose a little more than the worst of them."""

EXIT_INTERVALS = (0, 2, 4, 8, 16)
"""Under a rate limit, how many control intervals after the coming one a deviation may
go on toward the policy's present choice before it returns to fixed beta (module
docstring, step 2). With exit 0 alone most ramps above fixed beta's level are unsafe at
the start of a stop (a light hold loses joules in the first interval that a longer ramp
wins back), and the guard mostly applies fixed beta's levels; each exit time is one more
set of rollouts (docs/generalisation.md)."""

def scenario_ends_mm(obs: np.ndarray, dt_s: float) -> np.ndarray:
    """Pedal strokes at the end of the coming interval, one per scenario [mm].

    The held pedal, the pedal continued at its present rate (clamped to the stroke), then
    :data:`PEDAL_ENDS_MM`. Built from the observation only (``OBS_PEDAL``,
    ``OBS_PEDAL_RATE``), so causal by construction. The scenarios hold this stroke after
    the coming interval. Shape: (S,).
    """
    x_mm, rate = float(obs[K.OBS_PEDAL]), float(obs[K.OBS_PEDAL_RATE])
    return np.clip(np.r_[x_mm, x_mm + rate * dt_s, PEDAL_ENDS_MM], 0.0, 80.0)


def guarded_plan(model: VehicleModel, profile: Profile, controller: Controller,
                 initial_level: int = 0, loss_factor: float = LOSS_FACTOR) -> np.ndarray:
    """Run ``controller`` (observation -> level) in closed loop behind the baseline guard.

    :func:`guarded_decisions` for a policy that reads the observation only.
    """
    return guarded_decisions(model, profile, lambda car: controller(car.obs[0]),
                             initial_level, loss_factor, what="controller")


def guarded_decisions(model: VehicleModel, profile: Profile, decide: Decider,
                      initial_level: int = 0, loss_factor: float = LOSS_FACTOR,
                      what: str = "policy") -> np.ndarray:
    """Run ``decide`` in closed loop behind the baseline guard; the applied levels.

    Args:
        model: the vehicle model (any rate limit).
        profile: the pedal the car drives (the guard reads it only up to the present, for
            the shadow car).
        decide: the policy being guarded (:data:`Decider`).
        initial_level: the level applied before the first interval.
        loss_factor: the worst scenario loss is multiplied by this (>= 1) before it is
            compared with the lead (:data:`LOSS_FACTOR`).
        what: how errors name the policy.

    Returns:
        Applied level per control interval. Shape: (K,).

    Raises:
        ValueError: for a ``loss_factor`` below 1 or a policy level outside the model's
            levels.
    """
    if not loss_factor >= 1.0:
        raise ValueError(f"loss_factor: must be >= 1 (below 1 a level could lose more than "
                         f"the lead), got {loss_factor!r}")
    baseline = FixedBeta(model)
    car, shadow = model.new_batch(1, profile.t_s.size), model.new_batch(1, profile.t_s.size)
    for cars in (car, shadow):
        model.load(cars, 0, profile, initial_level)
        model.observe(cars)
    plan = np.empty(n_stages(model, profile), dtype=np.int64)
    lead_j = 0.0
    for k in range(plan.size):
        obs = car.obs[0]
        intent = model.check_level(decide(car), f"{what} at t = {float(obs[K.OBS_T]):.2f} s "
                                                f"of {profile.name!r}")
        lo, hi = feasible_range(int(car.applied[0]), model.n_levels,
                                kernel_max_step(model.max_level_step))
        wanted, fallback = (min(max(x, lo), hi) for x in (intent, baseline(obs)))
        levels = np.arange(min(wanted, fallback), max(wanted, fallback) + 1)
        gain = _scenario_gains(model, profile, car, shadow, levels, intent, baseline)
        car.command[0] = levels[_safe_choice(levels, gain, lead_j, wanted, fallback,
                                             loss_factor)]
        shadow.command[0] = baseline(shadow.obs[0])
        model.step(car)
        model.step(shadow)
        plan[k] = car.applied[0]
        lead_j += float(car.energy_j[0] - shadow.energy_j[0])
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


def return_intervals(model: VehicleModel) -> int:
    """The most intervals a return to fixed beta's level can take [control intervals].

    (N - 1) / D rounded up; 0 without a rate limit, where any level follows any other.
    """
    d = model.max_level_step
    return 0 if d is None else math.ceil((model.n_levels - 1) / d)


def exit_intervals(model: VehicleModel) -> tuple[int, ...]:
    """When a deviation may start its return [control intervals after the coming one].

    :data:`EXIT_INTERVALS` under a rate limit; without one only 0 (the return is free, so
    waiting can only add the loss of the intervals waited).
    """
    return (0,) if model.max_level_step is None else EXIT_INTERVALS


def _scenario_gains(model: VehicleModel, profile: Profile, car: Batch, shadow: Batch,
                    levels: np.ndarray, intent: int, baseline: FixedBeta) -> np.ndarray:
    """Battery energy of each level minus the shadow's, until it is back on fixed beta [J].

    One batch of forks (:meth:`regen_env.model.VehicleModel.fork`): for each scenario and
    each exit time of :func:`exit_intervals`, ``levels.size`` copies of the car and one of
    the shadow, on the scenario's pedal (steering held at its present angle), stepped
    together (module docstring, step 2); before its exit a copy commands ``intent``, the
    policy's present choice. The scenarios run for whole intervals whenever the profile
    ends (its end is not in the observation, so the guard does not read it). A scenario's
    gain is that of its best exit time. One row per scenario. Shape: (S, levels.size).
    """
    obs = car.obs[0]
    dt = model.preset.sim.control_interval_s
    t0 = float(obs[K.OBS_T])
    ends = scenario_ends_mm(obs, dt)
    exits = np.array(exit_intervals(model))
    m, n_scen, n_exit = levels.size, ends.size, exits.size
    horizon = 1 + int(exits.max()) + return_intervals(model)
    t_pts = np.array([t0, t0 + dt] if horizon == 1 else [t0, t0 + dt, t0 + horizon * dt])
    strokes = np.column_stack([np.full(n_scen, float(obs[K.OBS_PEDAL])), ends]
                              + ([ends] if t_pts.size == 3 else []))
    # rows: scenario, exit time, then the candidates and the shadow
    n_block = n_scen * n_exit
    per_block = np.r_[np.zeros(m, np.int64), 1]  # 0: the car, 1: its shadow
    states = np.tile(np.concatenate([car.state, shadow.state])[per_block], (n_block, 1))
    applied = np.tile(np.r_[car.applied, shadow.applied][per_block], n_block)
    fork = model.fork(profile, states, applied,
                      (t_pts, np.repeat(strokes, n_exit * (m + 1), axis=0)))
    fork.command[:] = np.tile(np.r_[levels, baseline(shadow.obs[0])], n_block)
    waits = exits[None, :, None]  # each candidate's exit time, broadcast over (S, E, m)
    gain = np.zeros((n_scen, n_exit, m))
    counting = np.ones((n_scen, n_exit, m), bool)
    for step in range(1, horizon + 1):
        model.step(fork)
        energy = fork.out[:, K.O_BATT].reshape(n_scen, n_exit, m + 1)
        if step > 1:  # an interval on the shadow's level is no longer the deviation's
            now = fork.applied.reshape(n_scen, n_exit, m + 1)
            counting &= (now[..., :m] != now[..., m:]) | (waits >= step - 1)
            if not counting.any():
                break
        gain += np.where(counting, energy[..., :m] - energy[..., m:], 0.0)
        if fork.stopped.all():  # no car stores anything more
            break
        command = baseline.levels(fork.obs).reshape(n_scen, n_exit, m + 1)
        command[..., :m] = np.where(waits >= step, intent, command[..., :m])
        fork.command[:] = command.reshape(-1)
    return gain.max(axis=1)
