"""Greedy planning: per interval, the rate-feasible level that stores the most in it.

:func:`greedy_plan` sees the coming interval's true pedal (a planner, not causal), or with a
:data:`Forecast` the pedal forecast from the car's observation (causal):
:func:`predictive_plan` extrapolates the stroke at its present rate (:func:`rate_forecast`).
Every candidate level is one row of one batched kernel call from the car's present state
(:meth:`regen_env.model.VehicleModel.branch`), so the physics is the env's own. The DP
replays greedy's plan as a rival when its own iteration does not settle
(:class:`dp_expert.dp.DPSolver`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dp_expert.rollout import n_stages
from regen_env import kernel as K
from regen_env.levels import feasible_levels
from regen_env.model import VehicleModel
from regen_env.profiles import Profile
from regen_env.state import Batch

Forecast = Callable[[np.ndarray, float], tuple[np.ndarray, np.ndarray]]
"""(the car's observation at the start of an interval, the interval's end time [s]) ->
breakpoints (t_s, pedal_mm) of the pedal the candidates are simulated on. Built from the
observation, a forecast is causal by construction."""


def rate_forecast(obs: np.ndarray, t_end_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The pedal extrapolated at its present rate until ``t_end_s``, clamped to [0, 80] mm.

    The stroke, its rate (the kernel's backward difference over the last control interval)
    and the time are the observation's own (``OBS_PEDAL``, ``OBS_PEDAL_RATE``, ``OBS_T``).
    """
    t_s, x_mm = float(obs[K.OBS_T]), float(obs[K.OBS_PEDAL])
    x_end = float(np.clip(x_mm + float(obs[K.OBS_PEDAL_RATE]) * (t_end_s - t_s), 0.0, 80.0))
    return np.array([t_s, t_end_s]), np.array([x_mm, x_end])


def hold_forecast(obs: np.ndarray, t_end_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The pedal held at its present stroke until ``t_end_s`` (the observation's own)."""
    return held_at(float(obs[K.OBS_PEDAL]))(obs, t_end_s)


def held_at(stroke_mm: float) -> Forecast:
    """The pedal held at ``stroke_mm``, a stroke already observed, until ``t_end_s``.

    :func:`hold_forecast` holds the present one; the forecast refiner holds the stroke
    before a tremor's dip (:func:`agents.refiner.reversal_peak`).
    """
    def forecast(obs: np.ndarray, t_end_s: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([float(obs[K.OBS_T]), t_end_s]), np.array([stroke_mm, stroke_mm])
    return forecast


def ramp_to(stroke_mm: float) -> Forecast:
    """The pedal moving at a constant rate from its present stroke to ``stroke_mm``.

    It reaches ``stroke_mm``, a stroke already observed, at ``t_end_s``: the forecast
    refiner's tremor forecasts in a hold (:func:`ramp_energies`).
    """
    def forecast(obs: np.ndarray, t_end_s: float) -> tuple[np.ndarray, np.ndarray]:
        return (np.array([float(obs[K.OBS_T]), t_end_s]),
                np.array([float(obs[K.OBS_PEDAL]), stroke_mm]))
    return forecast


def ramp_energies(model: VehicleModel, profile: Profile, car: Batch,
                  strokes_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Car 0's rate-feasible levels and their energies [J] on each pedal of :func:`ramp_to`.

    The same numbers as one :func:`interval_energies` call per stroke, in one batched
    kernel call. Shapes: (L,), (S, L) for S strokes.
    """
    strokes = np.asarray(strokes_mm, np.float64).ravel()
    levels = _levels(model, car)
    t_end = _forecast_end(model, profile, car)
    pedals = [ramp_to(float(s))(car.obs[0], t_end) for s in strokes]
    x_pts = np.stack([x for _, x in pedals])  # one row per stroke; the times are all alike
    rows = strokes.size * levels.size  # order: stroke, level
    energy, _ = model.branch(profile, np.repeat(car.state[:1], rows, axis=0),
                             np.tile(levels, strokes.size),
                             (pedals[0][0], np.repeat(x_pts, levels.size, axis=0)))
    return levels, energy.reshape(strokes.size, levels.size)


def _levels(model: VehicleModel, car: Batch) -> np.ndarray:
    """Car 0's rate-feasible levels, sorted."""
    return np.flatnonzero(feasible_levels(int(car.applied[0]), model.n_levels,
                                          model.max_level_step))


def _forecast_end(model: VehicleModel, profile: Profile, car: Batch) -> float:
    """Where a forecast of car 0's coming interval ends [s] (at the profile's end at most)."""
    t_s = float(car.obs[0, K.OBS_T])
    return min(t_s + model.preset.sim.control_interval_s, float(profile.t_s[-1]))


def interval_energies(model: VehicleModel, profile: Profile, car: Batch,
                      forecast: Forecast | None = None,
                      mu: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Car 0's rate-feasible levels and each one's battery energy [J] in the coming interval.

    One batched kernel call (:meth:`~regen_env.model.VehicleModel.branch`), on the true
    pedal of ``profile``, or with ``forecast`` on the pedal it forecasts from the car's
    observation (causal), on the road's present mu or, with ``mu`` (and a forecast), that
    one. Shapes: (L,), (L,).
    """
    levels = _levels(model, car)
    pedal = None
    if forecast is not None:
        pedal = forecast(car.obs[0], _forecast_end(model, profile, car))
    energy, _ = model.branch(profile, np.repeat(car.state[:1], levels.size, axis=0), levels, pedal,
                             mu)
    return levels, energy


def greedy_plan(model: VehicleModel, profile: Profile, initial_level: int = 0,
                forecast: Forecast | None = None, prefer_high: bool = False) -> np.ndarray:
    """Per interval, the rate-feasible level that stores the most energy in that interval.

    Every candidate is simulated from the current state in one batched kernel call
    (:meth:`regen_env.model.VehicleModel.branch`), on the true pedal or, with ``forecast``,
    on the forecast one (the car itself always drives the true pedal). Ties go to the
    lowest level, or the highest with ``prefer_high``. Shape: (K,).
    """
    car = model.new_batch(1, profile.t_s.size)
    model.load(car, 0, profile, initial_level)
    model.observe(car)
    plan = np.empty(n_stages(model, profile), dtype=np.int64)
    for k in range(plan.size):
        levels, energy = interval_energies(model, profile, car, forecast)
        best = levels.size - 1 - int(np.argmax(energy[::-1])) if prefer_high else int(
            np.argmax(energy))
        plan[k] = levels[best]
        car.command[0] = plan[k]
        model.step(car)
    return plan


def predictive_plan(model: VehicleModel, profile: Profile, initial_level: int = 0) -> np.ndarray:
    """Greedy on the pedal extrapolated at its present rate (:func:`rate_forecast`).

    Causal: each decision uses the car's present state and the pedal up to now, as a
    controller in the car could. Ties (levels the allocator cuts to the same torque) go to
    the highest level, ready for the press to go on. Shape: (K,).
    """
    return greedy_plan(model, profile, initial_level, forecast=rate_forecast,
                       prefer_high=True)
