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

The last two, and the forecasts, live in :mod:`dp_expert.greedy` (the DP tries greedy's
plan too, and must not import this module's controllers); they are re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dp_expert.greedy import (
    Forecast,
    greedy_plan,
    held_at,
    hold_forecast,
    interval_energies,
    predictive_plan,
    ramp_energies,
    ramp_to,
    rate_forecast,
)
from dp_expert.rollout import controller_plan, n_stages, replay
from regen_env import kernel as K
from regen_env.components import ece_band
from regen_env.model import VehicleModel
from regen_env.params import VehicleParams
from regen_env.profiles import Profile

BETA_SWEEP = tuple(np.round(np.linspace(0.0, 1.0, 21), 2))
"""Betas tried by :func:`best_fixed_beta`."""

FIXED_BETA_UP_TO_Z = 0.35
"""The deceleration [g] up to which the fixed-beta baseline's share meets eq. 9."""


def fixed_beta_for(vehicle: VehicleParams) -> float:
    """The fixed-beta baseline's front share for a car [-].

    The smallest value of :data:`BETA_SWEEP` at or above the lower bound of the ECE band
    (:func:`regen_env.components.ece_band`) on a dry, level road up to
    z = :data:`FIXED_BETA_UP_TO_Z`, so the allocator rarely has to correct it with front
    friction: 0.6 for the paper's car, where eq. 9's beta_min = (l_r + z h) / L = 0.597 is
    the bound. A fixed 0.6 on a car whose weight sits further forward would sit below its
    band, and the baseline would throw energy away to friction (2026-12-25, a user's probe).
    """
    need = max(ece_band(float(z), 1.0, 1.0, vehicle.cg_to_front_axle_m,
                        vehicle.cg_to_rear_axle_m, vehicle.cg_height_m)[0]
               for z in np.linspace(0.1, FIXED_BETA_UP_TO_Z, 26))
    return float(next((b for b in BETA_SWEEP if b >= need - 1e-12), BETA_SWEEP[-1]))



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
    beta: float | None = None
    """Front share of the demanded brake torque [-]; None: the car's
    (:func:`fixed_beta_for`)."""

    def __post_init__(self) -> None:
        """Validate; raise ValueError naming the field."""
        if self.beta is None:
            object.__setattr__(self, "beta", fixed_beta_for(self.model.preset.vehicle))
        assert self.beta is not None
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"beta: must be in [0, 1], got {self.beta!r}")

    def __call__(self, obs: np.ndarray) -> int:
        """Commanded level for one observation."""
        return int(self.levels(np.asarray(obs)[None])[0])

    def levels(self, obs: np.ndarray) -> np.ndarray:
        """Commanded levels for a batch of observations, shape (B, N_OBS) -> (B,)."""
        assert self.beta is not None  # set by __post_init__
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
    """The fixed beta with the most battery energy on this profile (hindsight), and its plan.

    Raises:
        ValueError: for no betas (it returned a beta it never tried and an empty plan).
    """
    if len(betas) == 0:
        raise ValueError("betas: none given")
    best = (-math.inf, 0.0, np.zeros(0, np.int64))
    for beta in betas:
        plan = controller_plan(model, profile, FixedBeta(model, float(beta)))
        energy = float(replay(model, profile, plan)[1].sum())
        if energy > best[0]:
            best = (energy, float(beta), plan)
    return best[1], best[2]


__all__ = ["BETA_SWEEP", "FIXED_BETA_UP_TO_Z", "FixedBeta", "Forecast", "IdealBeta",
           "best_fixed_beta", "controller_plan", "greedy_plan", "held_at", "hold_forecast",
           "interval_energies", "n_stages", "predictive_plan", "ramp_energies", "ramp_to",
           "rate_forecast", "replay"]
