"""The kernel's row function on two more schedules: whole replays, and branches.

:func:`regen_env.kernel.simulate` advances a batch by one control interval, and Python loops
over the intervals. Two callers need many intervals or many cars at once, and here each
calls :func:`regen_env.kernel.simulate_row`, the very function a step runs, so every row is
bit for bit what the steps would give (``tests/test_dp.py``):

- :func:`replay`: every car of a batch through its own plan of K levels, without returning
  to Python between intervals (the DP's trajectories and rivals, the baselines' plans);
- :func:`branch`: one interval from each of many states of one car on one profile (the DP's
  cells, the greedy candidates, the guard's scenarios). The car's parameter row and profile
  are shared, and each thread copies the row into its own work space, instead of a batch
  holding one copy per branch; on hypothetical pedals (a forecast's), each row has its own
  profile, which :func:`pedal_into` writes into a batch.

A replay runs one car per thread from ``REPLAY_PARALLEL_MIN`` cars on (each is a whole
episode, far more work than starting a thread); branches, of one interval each, run
serially under ``kernel.PARALLEL_MIN_BATCH`` rows, else over all threads, which claim
chunks of rows as they go (:mod:`regen_env.schedule`).
"""

from __future__ import annotations

import numpy as np
from numba import prange

from regen_env.components import copy_into, profile_at
from regen_env.jit import njit
from regen_env.kernel import PARALLEL_MIN_BATCH, simulate_row
from regen_env.layout import (
    N_OBS,
    N_OUT,
    N_PARAM,
    N_STATE,
    N_TRACE,
    O_BATT,
    O_EMF_PEAK,
    P_MU,
    P_MU_MAX,
    P_MU_VARIES,
    P_NPTS,
)
from regen_env.profiles import Profile
from regen_env.profiles.profile import MAX_MU, check_real
from regen_env.schedule import CHUNK_ROWS, claim, padded_row, workers
from regen_env.state import Batch

REPLAY_PARALLEL_MIN = 2
"""Cars from which a replay runs in parallel: the DP's first plan and its rival (two cars of
20 intervals, 0.37 ms serial) already gain from both cores."""

WORK = N_STATE + N_PARAM + N_OUT + N_STATE + N_OUT + N_TRACE
"""Work space of one thread's branches, reused by each (a work row per branch was 0.9 MB to
zero for the DP's 630 cells): a branch's state, parameter and output rows, then
simulate_row's scratch."""

WORK_ROW = padded_row(WORK, 8)
"""A thread's row of work space: WORK and at least one cache line of gap before the next
thread's, so the two never write the same line (docs/speed.md)."""
OBS_ROW = padded_row(N_OBS, 4)
"""The same for a thread's observation row (float32)."""


# --- replays ------------------------------------------------------------------------------
@njit()
def _replay_serial(state, applied, plans, params, profile, tables, out, obs,  # noqa: ANN001
                   states_out, outputs_out, applied_out):  # noqa: ANN001
    scratch = np.zeros(N_STATE + N_OUT + N_TRACE)
    command = np.zeros(state.shape[0], np.int64)
    for b in range(state.shape[0]):
        _replay_row(state, applied, command, b, plans, params, profile, tables, out, obs,
                    states_out, outputs_out, applied_out, scratch)


@njit(borrowed=True, parallel=True)
def _replay_parallel(state, applied, command, plans, params, profile, tables,  # noqa: ANN001
                     out, obs, states_out, outputs_out, applied_out, scratch,  # noqa: ANN001
                     threads, counter):  # noqa: ANN001
    n = state.shape[0]
    for _ in prange(threads):  # each car's whole episode on one thread, claimed one by one
        b = claim(counter, 1, n)[0]
        while b < n:
            _replay_row(state, applied, command, b, plans, params, profile, tables, out, obs,
                        states_out, outputs_out, applied_out, scratch[b])
            b = claim(counter, 1, n)[0]


@njit(borrowed=True)
def _replay_row(state, applied, command, b, plans, params, profile, tables,  # noqa: ANN001
                out, obs, states_out, outputs_out, applied_out, scratch):  # noqa: ANN001
    """Car b's intervals of :func:`replay`, each :func:`simulate_row` as a step runs it."""
    for k in range(plans.shape[1]):
        copy_into(states_out[b, k], state[b])
        command[b] = plans[b, k]
        simulate_row(state[b], applied, command, b, params[b], profile[b], tables, out[b],
                     obs[b], None, None, scratch)
        copy_into(outputs_out[b, k], out[b])
        applied_out[b, k] = applied[b]


def replay(state: np.ndarray, applied: np.ndarray, plans: np.ndarray, params: np.ndarray,
           profile: np.ndarray, tables: np.ndarray, out: np.ndarray, obs: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step every car of the batch through its row of ``plans`` (B, K) in one call.

    Car b's interval k is what ``kernel.simulate`` does with ``command[b] = plans[b, k]``.
    The batch arrays (the kernel's, module doc of :mod:`regen_env.kernel`) end as after the
    K-th step.

    Returns:
        (state rows at the start of each interval (B, K, N_STATE); output rows
        (B, K, N_OUT); applied levels (B, K)).
    """
    n, n_k = plans.shape
    states_out, outputs_out = np.empty((n, n_k, N_STATE)), np.empty((n, n_k, N_OUT))
    applied_out = np.empty((n, n_k), np.int64)
    plans = np.ascontiguousarray(plans, np.int64)
    if n >= REPLAY_PARALLEL_MIN:
        _replay_parallel(state, applied, np.zeros(n, np.int64), plans, params, profile, tables,
                         out, obs, states_out, outputs_out, applied_out,
                         np.zeros((n, N_STATE + N_OUT + N_TRACE)), *workers())
    else:
        _replay_serial(state, applied, plans, params, profile, tables, out, obs, states_out,
                       outputs_out, applied_out)
    return states_out, outputs_out, applied_out


# --- branches -----------------------------------------------------------------------------
@njit(borrowed=True)
def _branch_row(i, states, index, levels, params, profile, tables, energy, peak,  # noqa: ANN001
                after, applied, obs, work):  # noqa: ANN001
    """Branch i: level ``levels[i]`` for one interval from ``states[index[i]]``.

    ``obs`` and ``work``: its thread's observation row and work space (each branch starts
    by copying its state and the parameter row into ``work``).
    """
    st, prm = work[:N_STATE], work[N_STATE:N_STATE + N_PARAM]
    out = work[N_STATE + N_PARAM:N_STATE + N_PARAM + N_OUT]
    copy_into(st, states[index[i]])
    copy_into(prm, params)  # the kernel writes the present mu into its row
    applied[i] = levels[i]
    simulate_row(st, applied, levels, i, prm, profile, tables, out, obs, None, None,
                 work[N_STATE + N_PARAM + N_OUT:])
    energy[i], peak[i] = out[O_BATT], out[O_EMF_PEAK]
    if after.shape[0]:
        copy_into(after[i], st)


@njit()
def _branch_serial(states, index, levels, params, profile, tables, energy, peak,  # noqa: ANN001
                   after):  # noqa: ANN001
    work, obs = np.zeros(WORK), np.zeros(N_OBS, np.float32)
    applied = np.zeros(levels.size, np.int64)
    for i in range(levels.size):
        _branch_row(i, states, index, levels, params, profile, tables, energy, peak, after,
                    applied, obs, work)


@njit(borrowed=True, parallel=True)
def _branch_parallel(states, index, levels, params, profile, tables, energy,  # noqa: ANN001
                     peak, after, applied, obs, work, counter):  # noqa: ANN001
    n = levels.size
    for w in prange(work.shape[0]):  # one worker per thread, its own work space
        first, last = claim(counter, CHUNK_ROWS, n)
        while first < n:
            for i in range(first, last):
                _branch_row(i, states, index, levels, params, profile, tables, energy, peak,
                            after, applied, obs[w, :N_OBS], work[w, :WORK])
            first, last = claim(counter, CHUNK_ROWS, n)


def branch(states: np.ndarray, index: np.ndarray, levels: np.ndarray, params: np.ndarray,
           profile: np.ndarray, tables: np.ndarray, keep: bool
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One interval of level ``levels[i]`` from state ``states[index[i]]``, for every i.

    Args:
        states: kernel state rows of one car. Shape: (S, N_STATE).
        index: the state row of each branch. Shape: (B,), int64.
        levels: the level each branch applies (as it is). Shape: (B,), int64.
        params: the car's parameter row. Shape: (N_PARAM,).
        profile: the car's profile rows. Shape: (4, L).
        tables: the maps (module doc of :mod:`regen_env.kernel`).
        keep: whether to return the states after the interval.

    Returns:
        (battery energy [J] (B,); front EM torque peak [N m] (B,); the states after,
        (B, N_STATE), or (0, N_STATE) without ``keep``).
    """
    n = levels.size
    energy, peak = np.empty(n), np.empty(n)
    after = np.empty((n if keep else 0, N_STATE))
    if n >= PARALLEL_MIN_BATCH:
        threads, counter = workers()
        _branch_parallel(states, index, levels, params, profile, tables, energy, peak, after,
                         np.zeros(n, np.int64), np.zeros((threads, OBS_ROW), np.float32),
                         np.zeros((threads, WORK_ROW)), counter)
    elif n:
        _branch_serial(states, index, levels, params, profile, tables, energy, peak, after)
    return energy, peak, after


# --- hypothetical pedals ------------------------------------------------------------------
def pedal_into(batch: Batch, profile: Profile, t_pts: np.ndarray, x_pts: np.ndarray,
               m: int, mu: float | None = None) -> None:
    """Give the first ``m`` rows a hypothetical pedal: breakpoints t_pts (P,), x_pts (m, P).

    The steering is held at the true profile's at t_pts[0] (the present), and so is the
    road's mu unless ``mu`` gives another, held from the present on: a forecast knows the
    road it is on, not the road ahead, and ``mu`` is a scenario of its own (e.g. the grip
    observed before an ice patch, :class:`agents.holds.EpisodeMemory`).

    Raises:
        ValueError: for a ``mu`` outside a profile's range: not a finite real number, or
            not 0 < mu <= MAX_MU.
    """
    if mu is not None and not 0.0 < check_real("pedal_into", "mu", mu) <= MAX_MU:
        raise ValueError(f"pedal_into: mu must satisfy 0 < mu <= {MAX_MU}, got {mu}")
    p = t_pts.size
    batch.profile[:m, 0, :] = t_pts[-1]  # the padding repeats the last point, as load does
    batch.profile[:m, 1, :] = x_pts[:, -1:]
    batch.profile[:m, 0, :p] = t_pts
    batch.profile[:m, 1, :p] = x_pts
    batch.profile[:m, 2, :] = 0.0 if profile.steer_rad is None else present_value(
        profile, profile.steer_rad, float(t_pts[0]))
    if mu is None and profile.mu_points is not None:
        mu = present_value(profile, profile.mu_points, float(t_pts[0]))
    if mu is not None:
        batch.profile[:m, 3, :] = mu
        batch.params[:m, P_MU] = batch.params[:m, P_MU_MAX] = mu
        batch.params[:m, P_MU_VARIES] = 0.0
    batch.params[:m, P_NPTS] = p


def present_value(profile: Profile, values: np.ndarray, t_s: float) -> float:
    """``values`` (one per breakpoint of ``profile``) at t_s, as the kernel interpolates."""
    return float(profile_at(np.vstack([profile.t_s, values]), profile.t_s.size,
                                       1, t_s))
