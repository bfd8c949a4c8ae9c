"""Helpers of the DP tests: the paper preset, tiny profiles, feasible-sequence enumeration."""

from __future__ import annotations

import functools
import itertools

import numpy as np

from dp_expert.baselines import (
    replay,
)
from dp_expert.dp import INFEASIBLE_J
from regen_env import kernel as K
from regen_env.model import VehicleModel
from regen_env.overrides import with_overrides
from regen_env.params import get_preset
from regen_env.profiles import Profile

PAPER = get_preset("paper")
N_PAPER = 225
"""The paper's number of front torque levels."""
FEASIBLE = INFEASIBLE_J / 2
"""Values above this are sums of real rewards only (no infeasible cell on the path)."""
REPLAY_REL = 2e-3
"""The replayed energy matches the DP's prediction within 0.2 %."""

# Tiny profiles of 2.5 s (K = 5 stages of 0.5 s) for brute-force enumeration.
P1_SHORT = Profile("paper_1_2.5s", np.array([0.0, 2.5]), np.array([0.0, 7.5]), v0_mps=28.0)
"""Paper scenario 1 (0 -> 30 mm over 10 s) cut at 2.5 s: 0 -> 7.5 mm."""
PRESS_RELEASE = Profile("press_release", np.array([0.0, 1.0, 2.5]),
                        np.array([0.0, 40.0, 0.0]), v0_mps=28.0)
LOW_MU = Profile("low_mu", np.array([0.0, 1.0, 2.5]), np.array([0.0, 40.0, 40.0]),
                 v0_mps=20.0, mu=0.4)
ICE_PATCH = Profile("ice_patch", np.array([0.0, 0.8, 1.0, 1.1, 1.9, 2.0, 2.5]),
                    np.array([0.0, 35.0, 35.0, 35.0, 35.0, 35.0, 35.0]), v0_mps=20.0,
                    mu_points=np.array([0.8, 0.8, 0.8, 0.15, 0.15, 0.8, 0.8]))
"""A held press that crosses a patch of ice from 1.0-1.1 s to 1.9-2.0 s (mu 0.8 -> 0.15)."""
TINY_PROFILES = (P1_SHORT, PRESS_RELEASE, LOW_MU, ICE_PATCH)
TINY_N = 6


@functools.cache
def _model(n_levels: int, max_step: int | None,
           overrides: tuple[tuple[str, float], ...] = ()) -> VehicleModel:
    preset = with_overrides(PAPER, dict(overrides)) if overrides else PAPER
    return VehicleModel(preset, n_levels, max_step)


def _feasible_sequences(n_levels: int, n_k: int, max_step: int | None,
                        initial_level: int = 0) -> np.ndarray:
    """Every level sequence that moves at most max_step per stage. Shape: (M, n_k)."""
    seqs = np.array(list(itertools.product(range(n_levels), repeat=n_k)), dtype=np.int64)
    if max_step is None:
        return seqs
    steps = np.diff(np.column_stack([np.full(len(seqs), initial_level), seqs]), axis=1)
    return seqs[np.all(np.abs(steps) <= max_step, axis=1)]


def _rate_feasible(plan: np.ndarray, max_step: int | None, initial_level: int = 0) -> bool:
    if max_step is None:
        return True
    return bool(np.all(np.abs(np.diff(np.concatenate([[initial_level], plan]))) <= max_step))


def _simulate_sequences(model: VehicleModel, profile: Profile, seqs: np.ndarray,
                        initial_level: int = 0) -> np.ndarray:
    """Battery energy [J] of each sequence, one batch row per sequence. Shape: (M,)."""
    batch = model.new_batch(len(seqs), profile.t_s.size)
    model.load_copies(batch, np.arange(len(seqs)), profile, initial_level)
    energy = np.zeros(len(seqs))
    for k in range(seqs.shape[1]):
        batch.command[:] = seqs[:, k]
        model.step(batch)
        energy += batch.out[:, K.O_BATT]
    return energy


def _replayed_j(model: VehicleModel, profile: Profile, plan: np.ndarray,
                initial_level: int = 0) -> float:
    return float(replay(model, profile, plan, initial_level)[1].sum())
