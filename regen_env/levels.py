"""The rate limit's one rule: which front levels can follow an applied level.

The paper's eq. 27-28 read literally: from applied level i the next applied level j
satisfies |j - i| <= D, within [0, N - 1]; without a rate limit every level can follow.
:func:`feasible_range` is that rule; the kernel's rate limit, the DP's transitions, the
greedy baseline, every action mask and the off-path labels all call it (through
:func:`feasible_levels` and :func:`reachable_levels` in Python).

``None`` means "no rate limit" in Python; the kernel's parameter rows carry it as -1
(:func:`kernel_max_step`). :func:`check_levels` validates a grid (N, D) wherever one is
built, :func:`check_level` one level wherever one comes in (an action, a reset's initial
level, a policy's or a safeguard's choice), :func:`check_level_array` a vector env's
actions.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from regen_env.jit import njit


@njit()
def feasible_range(applied: int, n_levels: int, max_step: int) -> tuple[int, int]:
    """The levels [lo, hi] that may follow ``applied`` (``max_step`` < 0: no limit)."""
    if max_step < 0:
        return 0, n_levels - 1
    return max(applied - max_step, 0), min(applied + max_step, n_levels - 1)


def kernel_max_step(max_level_step: int | None) -> int:
    """The kernel's form of a rate limit: D, or -1 for none."""
    return -1 if max_level_step is None else int(max_level_step)


@njit()
def _fill_masks(applied: np.ndarray, n_levels: int, max_step: int, out: np.ndarray) -> None:
    for b in range(applied.size):
        lo, hi = feasible_range(int(applied[b]), n_levels, max_step)
        out[b, lo:hi + 1] = True


def feasible_levels(applied: int | np.ndarray, n_levels: int,
                    max_level_step: int | None) -> np.ndarray:
    """Which levels may follow each applied level. Shape: np.shape(applied) + (n_levels,)."""
    arr = np.asarray(applied, dtype=np.int64)
    out = np.zeros((arr.size, n_levels), dtype=bool)
    _fill_masks(arr.reshape(-1), n_levels, kernel_max_step(max_level_step), out)
    return out.reshape(arr.shape + (n_levels,))


def reachable_levels(n_stages: int, n_levels: int, max_level_step: int | None,
                     initial_level: int) -> np.ndarray:
    """Levels reachable after each of ``n_stages`` stages from ``initial_level``.

    The rule applied stage after stage to the reachable interval's ends. Shape: (K, N).
    """
    out = np.zeros((n_stages, n_levels), dtype=bool)
    _fill_reachable(int(initial_level), n_levels, kernel_max_step(max_level_step), out)
    return out


@njit()
def _fill_reachable(initial_level: int, n_levels: int, max_step: int,
                    out: np.ndarray) -> None:
    lo = hi = initial_level
    for k in range(out.shape[0]):
        lo, hi = feasible_range(lo, n_levels, max_step)[0], feasible_range(hi, n_levels,
                                                                           max_step)[1]
        out[k, lo:hi + 1] = True


MAX_LEVELS = 32767
"""Largest N: the DP's decision table is int16 (and 2 000 levels already resolve 0.05 % of
the front motor's torque)."""


def check_levels(n_levels: Any, max_level_step: Any) -> None:
    """Validate the level grid: N an integer in [2, MAX_LEVELS], D an integer >= 1 or None.

    Raises:
        ValueError: naming ``n_levels`` or ``max_level_step``.
    """
    if isinstance(n_levels, bool) or not isinstance(n_levels, (int, np.integer)) \
            or not 2 <= n_levels <= MAX_LEVELS:
        raise ValueError(f"n_levels: must be an integer in [2, {MAX_LEVELS}], "
                         f"got {n_levels!r}")
    if max_level_step is not None and (isinstance(max_level_step, bool) or not isinstance(
            max_level_step, (int, np.integer)) or max_level_step < 1):
        raise ValueError(f"max_level_step: must be an integer >= 1 or None, "
                         f"got {max_level_step!r}")


def check_level(level: Any, n_levels: int, what: str) -> int:
    """``level`` as an int, if it is an integer in ``[0, n_levels - 1]``.

    Args:
        level: the level (a Python or NumPy integer; a bool is refused).
        n_levels: the grid's N.
        what: what the level is, leading the message (``"action"``, ``"policy at
            t = 1.50 s of 'p'"``).

    Raises:
        ValueError: "<what>: must be an integer level in [0, N - 1], got ..." for a
            non-integer, "<what>: level L outside [0, N - 1]" for one out of range.
    """
    if type(level) is int and 0 <= level < n_levels:  # the usual case, at every step
        return level
    if isinstance(level, bool | np.bool_) or not isinstance(level, numbers.Integral):
        raise ValueError(f"{what}: must be an integer level in [0, {n_levels - 1}], "
                         f"got {level!r} ({type(level).__name__})")
    if not 0 <= int(level) < n_levels:
        raise ValueError(f"{what}: level {level} outside [0, {n_levels - 1}]")
    return int(level)


def check_level_array(levels: np.ndarray, n_levels: int, what: str) -> np.ndarray:
    """:func:`check_level` for an integer array of levels, one per sub-env (returned as is).

    Raises:
        ValueError: "<what>: sub-env i: level L outside [0, N - 1]" for the first one out
            of range (the array's shape and dtype are the caller's to check).
    """
    if levels.size and (levels.min() < 0 or levels.max() >= n_levels):
        bad = int(np.flatnonzero((levels < 0) | (levels >= n_levels))[0])
        raise ValueError(f"{what}: sub-env {bad}: level {int(levels[bad])} outside "
                         f"[0, {n_levels - 1}]")
    return levels
