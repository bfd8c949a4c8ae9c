"""Shared pieces of the safeguard tests (arbiter, refiner, grip rule, guard, holds): the
paper's car with and without the rate limit, a constant policy, the battery energy of a
plan, and a bare observation."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dp_expert.baselines import replay
from regen_env import kernel as K
from regen_env.model import VehicleModel
from regen_env.params import get_preset
from regen_env.profiles import Profile

FREE = VehicleModel(get_preset("paper"), 225, None)
"""The paper's car and levels, without a rate limit."""
D3 = VehicleModel(get_preset("paper"), 225, 3)
"""The same under the paper's rate limit, D = 3."""


def const_policy(level: int) -> Callable[[np.ndarray], np.ndarray]:
    """A batch controller that commands ``level`` for every observation."""
    def control(obs: np.ndarray) -> np.ndarray:
        return np.full(np.atleast_2d(obs).shape[0], level, np.int64)
    return control


def plan_kj(model: VehicleModel, profile: Profile, plan: np.ndarray) -> float:
    """Battery energy of ``plan`` replayed on ``profile`` [kJ]."""
    return float(replay(model, profile, plan)[1].sum()) / 1e3


def observation(t_s: float, mu: float, pedal_mm: float = 0.0) -> np.ndarray:
    """One car's observation (N_OBS,) with only its time, μ and stroke set (the rest 0)."""
    obs = np.zeros(K.N_OBS, np.float32)
    obs[K.OBS_T], obs[K.OBS_MU], obs[K.OBS_PEDAL] = t_s, mu, pedal_mm
    return obs
