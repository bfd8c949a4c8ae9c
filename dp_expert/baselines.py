"""Rule-based controllers and the baseline planners that the DP is compared with.

Every baseline ends as a *plan* (the applied level per control interval), like the DP, so
all of them are scored the same way: replayed in the env's kernel (:func:`replay`).

- :class:`FixedBeta`: front EM commanded to a fixed share beta of the current demand
  (the paper's comparison), subject to whatever rate limit the model has.
- :class:`IdealBeta`: beta following the ideal (load-proportional) distribution,
  (l_r cos a + z h) / (L cos a), i.e. the eq. 9 line.
- :func:`best_fixed_beta`: the fixed beta that would have been best in hindsight (a sweep).
- :func:`greedy_plan`: per interval, the rate-feasible level with the most energy in that
  interval alone (it sees the current interval's pedal, not beyond).
- :func:`predictive_plan`: the same on a *forecast* of the interval's pedal, extrapolated
  at its present rate from what the driver has done so far (:func:`rate_forecast`): a
  causal, model-based controller, the non-learned reference for the learned agents.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dp_expert.rollout import controller_plan, n_stages, replay
from regen_env import kernel as K
from regen_env.levels import feasible_levels
from regen_env.model import VehicleModel
from regen_env.profiles import Profile
from regen_env.state import Batch

DEFAULT_FIXED_BETA = 0.6
"""Front share of the fixed-beta baseline [-]: the smallest round value that meets eq. 9 on
level ground up to z = 0.35 (beta_min = (l_r + z h) / L = 0.597 there), so the allocator
rarely has to correct it in the paper's scenarios."""

BETA_SWEEP = tuple(np.round(np.linspace(0.0, 1.0, 21), 2))
"""Betas tried by :func:`best_fixed_beta`."""



def _levels_for_share(share: float | np.ndarray, demand_nm: np.ndarray,
                      model: VehicleModel) -> np.ndarray:
    """The level nearest to ``share`` of the demanded torque (clipped to the levels)."""
    top = model.n_levels - 1
    i = np.rint(share * np.asarray(demand_nm, np.float64) / model.top_level_torque_nm * top)
    return np.clip(i, 0, top).astype(np.int64)


@dataclass(frozen=True)
class FixedBeta:
    """Command the front EM to carry a fixed share beta of the observed demand (eq. 15)."""

    model: VehicleModel
    """The model whose levels are commanded."""
    beta: float = DEFAULT_FIXED_BETA
    """Front share of the demanded brake torque [-]."""

    def __post_init__(self) -> None:
        """Validate; raise ValueError naming the field."""
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"beta: must be in [0, 1], got {self.beta!r}")

    def __call__(self, obs: np.ndarray) -> int:
        """Commanded level for one observation."""
        return int(self.levels(np.asarray(obs)[None])[0])

    def levels(self, obs: np.ndarray) -> np.ndarray:
        """Commanded levels for a batch of observations, shape (B, N_OBS) -> (B,)."""
        return _levels_for_share(self.beta, obs[:, K.OBS_DEMAND], self.model)


@dataclass(frozen=True)
class IdealBeta:
    """Command the ideal distribution's front share, (l_r cos a + z h) / (L cos a)."""

    model: VehicleModel
    """The model whose levels are commanded."""

    def __call__(self, obs: np.ndarray) -> int:
        """Commanded level for one observation."""
        v = self.model.preset.vehicle
        c = math.cos(float(obs[K.OBS_GRADE]))
        beta = (v.cg_to_rear_axle_m * c + float(obs[K.OBS_Z]) * v.cg_height_m) / (
            v.wheelbase_m * c)
        return int(_levels_for_share(min(beta, 1.0), np.array([obs[K.OBS_DEMAND]]),
                                     self.model)[0])


def best_fixed_beta(model: VehicleModel, profile: Profile,
                    betas: Sequence[float] = BETA_SWEEP) -> tuple[float, np.ndarray]:
    """The fixed beta with the most battery energy on this profile (hindsight), and its plan."""
    best = (-math.inf, 0.0, np.zeros(0, np.int64))
    for beta in betas:
        plan = controller_plan(model, profile, FixedBeta(model, float(beta)))
        energy = float(replay(model, profile, plan)[1].sum())
        if energy > best[0]:
            best = (energy, float(beta), plan)
    return best[1], best[2]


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
    t_s, x_mm = float(obs[K.OBS_T]), float(obs[K.OBS_PEDAL])
    return np.array([t_s, t_end_s]), np.array([x_mm, x_mm])


def interval_energies(model: VehicleModel, profile: Profile, car: Batch,
                      forecast: Forecast | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Car 0's rate-feasible levels and each one's battery energy [J] in the coming interval.

    One batched kernel call (:meth:`~regen_env.model.VehicleModel.branch`), on the true
    pedal of ``profile``, or with ``forecast`` on the pedal it forecasts from the car's
    observation (causal). Shapes: (L,), (L,).
    """
    levels = np.flatnonzero(feasible_levels(int(car.applied[0]), model.n_levels,
                                            model.max_level_step))
    pedal = None
    if forecast is not None:
        t_s = float(car.obs[0, K.OBS_T])
        dt = model.preset.sim.control_interval_s
        pedal = forecast(car.obs[0], min(t_s + dt, float(profile.t_s[-1])))
    energy, _ = model.branch(profile, np.repeat(car.state, levels.size, axis=0), levels, pedal)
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
