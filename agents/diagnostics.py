"""Diagnostics of a learned policy against the DP's demonstrations."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agents.bc_targets import coded_action_values
from agents.dataset import Demonstrations
from agents.network import ActionCoding
from regen_env import kernel as K

NEIGHBOUR_SCALES = {K.OBS_PEDAL: 5.0, K.OBS_PEDAL_RATE: 10.0, K.OBS_V: 5.0, K.OBS_MU: 0.1}
"""Distance scales of :func:`neighbour_regrets` per observation column: 5 mm of stroke,
10 mm/s of pedal rate, 5 m/s of speed and 0.1 of friction count as one unit each. Under a
rate limit the applied level joins them, 3 levels to a unit (one interval's reach with
D = 3); without one it is left out (it does not change what is feasible)."""


def neighbour_regrets(demos: Demonstrations, obs: np.ndarray, levels: Sequence[int],
                      k: int = 50, off_path: bool = True) -> tuple[np.ndarray, float]:
    """Mean regret [kJ] of commanding each level in the k labelled states nearest ``obs``.

    A diagnostic for a causal policy's choice at one observation: the labelled states near
    it stand for the futures it may be in, and their mean regret, max Q - Q(level) over the
    levels feasible there, is what expected-regret BC minimises (:mod:`agents.bc`). A
    level that is not feasible from a neighbour's applied level is left out of that
    neighbour's mean (NaN where no neighbour can reach it).

    Args:
        demos: the dataset.
        obs: one observation, shape (N_OBS,).
        levels: the levels to score.
        k: number of neighbours.
        off_path: whether the off-path labels count as states (else transitions only).

    Returns:
        (mean regret of each level [kJ], shape (len(levels),); the distance of the k-th
        neighbour, in units of ``NEIGHBOUR_SCALES``).
    """
    states = np.concatenate([demos.obs, demos.aug_obs]) if off_path else demos.obs
    rows = np.arange(demos.obs.shape[0])
    if off_path:
        rows = np.concatenate([rows, demos.aug_rows])
    d_max = demos.env.max_level_step
    n = demos.q_kj.shape[1]
    scales = dict(NEIGHBOUR_SCALES)
    if d_max is not None:
        scales[K.OBS_LEVEL] = 3.0 / (n - 1)
    cols = np.array(list(scales))
    dist = np.linalg.norm((states[:, cols] - np.asarray(obs)[cols]) / np.array(
        list(scales.values())), axis=1)
    near = np.argsort(dist, kind="stable")[:k]
    q, feasible = coded_action_values(demos.q_kj, rows[near], states[near],
                                      ActionCoding(n, d_max, delta=False))
    q = q.astype(np.float64)
    best = np.where(feasible, q, -np.inf).max(axis=1, keepdims=True)
    cols_l = list(levels)
    ok = feasible[:, cols_l]
    total = np.where(ok, (best - q)[:, cols_l], 0.0).sum(axis=0)
    with np.errstate(invalid="ignore"):  # a level no neighbour can reach: NaN
        return total / ok.sum(axis=0), float(dist[near[-1]])
