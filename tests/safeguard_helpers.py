"""Shared pieces of the safeguard tests (arbiter, refiner, grip rule): a constant policy and
the battery energy of a plan."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dp_expert.baselines import replay
from regen_env.model import VehicleModel
from regen_env.profiles import Profile


def const_policy(level: int) -> Callable[[np.ndarray], np.ndarray]:
    """A batch controller that commands ``level`` for every observation."""
    def control(obs: np.ndarray) -> np.ndarray:
        return np.full(np.atleast_2d(obs).shape[0], level, np.int64)
    return control


def plan_kj(model: VehicleModel, profile: Profile, plan: np.ndarray) -> float:
    """Battery energy of ``plan`` replayed on ``profile`` [kJ]."""
    return float(replay(model, profile, plan)[1].sum()) / 1e3
