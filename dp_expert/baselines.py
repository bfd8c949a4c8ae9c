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

from regen_env import kernel as K
from regen_env.model import Batch, VehicleModel
from regen_env.profiles import Profile

DEFAULT_FIXED_BETA = 0.6
"""Front share of the fixed-beta baseline [-]: the smallest round value that meets eq. 9 on
level ground up to z = 0.35 (beta_min = (l_r + z h) / L = 0.597 there), so the allocator
rarely has to correct it in the paper's scenarios."""

BETA_SWEEP = tuple(np.round(np.linspace(0.0, 1.0, 21), 2))
"""Betas tried by :func:`best_fixed_beta`."""

Controller = Callable[[np.ndarray], int]
"""Maps one observation (kernel OBS_* layout) to a commanded level."""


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


def n_stages(model: VehicleModel, profile: Profile) -> int:
    """Control intervals of a profile (the last one may be shorter)."""
    return int(math.ceil(profile.duration_s / model.preset.sim.control_interval_s - 1e-9))


def replay(model: VehicleModel, profile: Profile, plan: Sequence[int] | np.ndarray,
           initial_level: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Simulate a plan with the kernel (batch of one).

    Returns:
        (state rows at the start of each stage, shape (K, N_STATE); battery energy per
        stage [J], shape (K,)). Stages after the car stopped repeat its final state.
    """
    batch = model.new_batch(1, profile.t_s.size)
    model.load(batch, 0, profile, initial_level)
    states = np.empty((len(plan), K.N_STATE))
    energy = np.zeros(len(plan))
    for k, level in enumerate(plan):
        states[k] = batch.state[0]
        batch.command[0] = level
        model.step(batch)
        energy[k] = batch.out[0, K.O_BATT]
    return states, energy


def replay_many(model: VehicleModel, profile: Profile, plans: np.ndarray,
                initial_level: int = 0) -> np.ndarray:
    """Battery energy of several plans on one profile, simulated together [J]. Shape: (P,).

    Args:
        model: the env's model.
        profile: the profile every plan drives.
        plans: applied levels. Shape: (P, K).
        initial_level: the applied level at reset.
    """
    batch = model.new_batch(plans.shape[0], profile.t_s.size)
    model.load_copies(batch, np.arange(plans.shape[0]), profile, initial_level)
    energy = np.zeros(plans.shape[0])
    for k in range(plans.shape[1]):
        batch.command[:] = plans[:, k]
        model.step(batch)
        energy += batch.out[:, K.O_BATT]
    return energy


def controller_plan(model: VehicleModel, profile: Profile, controller: Controller,
                    initial_level: int = 0) -> np.ndarray:
    """Run a closed-loop controller in the kernel; return the applied levels. Shape: (K,)."""
    batch = model.new_batch(1, profile.t_s.size)
    model.load(batch, 0, profile, initial_level)
    model.observe(batch)
    plan = np.empty(n_stages(model, profile), dtype=np.int64)
    for k in range(plan.size):
        batch.command[0] = controller(batch.obs[0])
        model.step(batch)
        plan[k] = batch.applied[0]
    return plan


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


def greedy_plan(model: VehicleModel, profile: Profile, initial_level: int = 0,
                forecast: Forecast | None = None, prefer_high: bool = False) -> np.ndarray:
    """Per interval, the rate-feasible level that stores the most energy in that interval.

    Every candidate is simulated from the current state in one batched kernel call, on the
    true pedal or, with ``forecast``, on the forecast one (the car itself always drives
    the true pedal). Ties go to the lowest level, or the highest with ``prefer_high``.
    Shape: (K,).
    """
    n, d = model.n_levels, model.max_level_step
    car = model.new_batch(1, profile.t_s.size)
    model.load(car, 0, profile, initial_level)
    model.observe(car)
    cand = model.new_batch(n, max(profile.t_s.size, 2))
    model.load(cand, 0, profile)
    cand.params[:] = cand.params[0]
    cand.profile[:] = cand.profile[0]
    dt = model.preset.sim.control_interval_s
    plan = np.empty(n_stages(model, profile), dtype=np.int64)
    for k in range(plan.size):
        i = int(car.applied[0])
        lo, hi = (0, n - 1) if d is None else (max(i - d, 0), min(i + d, n - 1))
        levels = np.arange(lo, hi + 1)
        m = levels.size
        if forecast is not None:
            _forecast_into(cand, forecast, car.obs[0], profile, dt)
        cand.state[:m] = car.state[0]
        cand.state[m:, K.S_DONE] = 1.0
        cand.applied[:m] = levels
        cand.command[:m] = levels
        model.step(cand)
        energy = cand.out[:m, K.O_BATT]
        best = m - 1 - int(np.argmax(energy[::-1])) if prefer_high else int(np.argmax(energy))
        plan[k] = levels[best]
        car.command[0] = plan[k]
        model.step(car)
    return plan


def pedal_into(cand: Batch, profile: Profile, t_pts: np.ndarray, x_pts: np.ndarray) -> None:
    """Give the candidates a hypothetical pedal for the coming interval.

    Args:
        cand: the candidate batch (its profile arrays hold at least ``t_pts.size`` points).
        profile: the true profile, for the steering angle, held at its value at
            ``t_pts[0]`` (the present).
        t_pts: breakpoint times [s], shape (P,).
        x_pts: strokes [mm], shape (P,) for every candidate or (cand.size, P) per candidate.
    """
    x = np.broadcast_to(x_pts, (cand.size, t_pts.size))
    cand.profile[:, 0, :] = t_pts[-1]  # padding repeats the last point
    cand.profile[:, 1, :] = x[:, -1:]
    cand.profile[:, 0, :t_pts.size] = t_pts
    cand.profile[:, 1, :t_pts.size] = x
    cand.profile[:, 2, :] = 0.0 if profile.steer_rad is None else float(
        np.interp(t_pts[0], profile.t_s, profile.steer_rad))
    cand.params[:, K.P_NPTS] = t_pts.size


def _forecast_into(cand: Batch, forecast: Forecast, obs: np.ndarray, profile: Profile,
                   dt_s: float) -> None:
    """Give every candidate the forecast pedal of the coming interval (steering held)."""
    t_s = float(obs[K.OBS_T])
    pedal_into(cand, profile, *forecast(obs, min(t_s + dt_s, float(profile.t_s[-1]))))


def predictive_plan(model: VehicleModel, profile: Profile, initial_level: int = 0) -> np.ndarray:
    """Greedy on the pedal extrapolated at its present rate (:func:`rate_forecast`).

    Causal: each decision uses the car's present state and the pedal up to now, as a
    controller in the car could. Ties (levels the allocator cuts to the same torque) go to
    the highest level, ready for the press to go on. Shape: (K,).
    """
    return greedy_plan(model, profile, initial_level, forecast=rate_forecast,
                       prefer_high=True)
