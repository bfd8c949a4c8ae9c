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


def interval_energies(model: VehicleModel, profile: Profile, car: Batch,
                      forecast: Forecast | None = None,
                      mu: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Car 0's rate-feasible levels and each one's battery energy [J] in the coming interval.

    One batched kernel call (:meth:`~regen_env.model.VehicleModel.branch`), on the true
    pedal of ``profile``, or with ``forecast`` on the pedal it forecasts from the car's
    observation (causal), on the road's present mu or, with ``mu`` (and a forecast), that
    one. Shapes: (L,), (L,).
    """
    levels = np.flatnonzero(feasible_levels(int(car.applied[0]), model.n_levels,
                                            model.max_level_step))
    pedal = None
    if forecast is not None:
        t_s = float(car.obs[0, K.OBS_T])
        dt = model.preset.sim.control_interval_s
        pedal = forecast(car.obs[0], min(t_s + dt, float(profile.t_s[-1])))
    energy, _ = model.branch(profile, np.repeat(car.state, levels.size, axis=0), levels, pedal,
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
