"""The physics kernel: every equation once, over a batch of cars, one control interval a call.

Everything that simulates the car (the single env with a batch of one, the vector env, the
DP with a batch of levels) calls :func:`simulate`. The arrays it works on:

- ``state`` (B, N_STATE) float64: the dynamic state of each car plus its cumulative energy
  ledger in joules (columns ``S_*`` and ``L_*``). Updated in place.
- ``applied`` (B,) int64: the applied front torque level; updated in place (rate limit).
- ``command`` (B,) int64: the commanded level of this control interval.
- ``params`` (B, N_PARAM) float64: one packed parameter row per car (columns ``P_*``,
  written by :mod:`regen_env.model`); rows may differ (mass, friction, grade).
- ``profile`` (B, 4, L) float64: pedal profile breakpoints, rows time [s], stroke [mm],
  steer [rad] and road mu [-], padded beyond ``params[b, P_NPTS]``.
- ``tables`` (M,) float64: the efficiency maps and the U_oc table, flattened; the offsets
  and sizes are parameter columns.
- ``out`` (B, N_OUT) float64: this interval's outputs (columns ``O_*``).
- ``obs`` (B, N_OBS) float32: the observation after the interval (columns ``OBS_*``).
- ``trace`` (B, T, N_TRACE) float64 and ``trace_len`` (B,) int64, optional: one row per
  substep (columns ``T_*``), appended from ``trace_len[b]`` while there is room; a trace
  with T = 0 records nothing.

The column layout is :mod:`regen_env.layout`, the equations :mod:`regen_env.components`
and :mod:`regen_env.powertrain`, one substep :mod:`regen_env.integrator`, a car put at the
start of a profile :mod:`regen_env.start`; this module runs
the control interval: substeps that never straddle a pedal kink, the stop event, the
observation and the ledger. Its names re-export all of them, so ``kernel.X`` is the one
place callers look.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from regen_env.components import (  # noqa: F401  (re-exported)
    allocation_bounds,
    braking_intensity,
    contact_velocities,
    copy_into,
    dugoff,
    ece_band,
    ece_beta_bounds,
    kinetic_energy,
    normal_loads,
    planar_speed,
    profile_at,
    segment_index,
    slip_tangent,
    wheel_slip,
)
from regen_env.integrator import substep
from regen_env.jit import njit
from regen_env.layout import *  # noqa: F403  (the column layout, re-exported)
from regen_env.layout import (
    N_OUT,
    N_STATE,
    N_TRACE,
    O_ABS,
    O_APPLIED,
    O_BETA,
    O_CUT,
    O_DEMAND_MET,
    O_DT,
    O_EMF_PEAK,
    O_LEDGER,
    O_SPEED,
    O_STOPPED,
    O_TEM_F,
    O_TEM_R,
    O_TFR_F,
    O_TFR_R,
    O_TRUNC,
    O_TTOT,
    P_COS_GRADE,
    P_DMAX,
    P_DT_CTRL,
    P_DT_SUB,
    P_FROLL,
    P_G,
    P_KAERO,
    P_MASS,
    P_MU_MAX,
    P_NLEV,
    P_NPTS,
    P_SIN_GRADE,
    P_TLEV,
    P_V_STOP,
    S_DONE,
    S_T,
)
from regen_env.powertrain import (  # noqa: F401  (re-exported)
    allocate,
    cap_charging,
    charge_current,
    command_torque,
    map_efficiency,
    motor_efficiency,
    motor_torque_limit,
    open_circuit_voltage,
    rate_limit,
    wheel_torque_limits,
)
from regen_env.readout import kinetic_energies, ledger_row, ledgers, observe, observe_row  # noqa: F401
from regen_env.schedule import CHUNK_ROWS, claim, workers
from regen_env.start import start_row, start_rows  # noqa: F401  (re-exported)
from regen_env.wheel import (  # noqa: F401  (re-exported)
    _spin_residual,
    closed_form_root,
    newton_spin,
    solve_spin,
    spin_update,
)

KINK_STROKES_MM = (0.0, 10.0, 15.0, 20.0, 40.5, 50.0, 80.0)
"""Strokes where the demand or the allocator is not smooth: the clamps of eq. 1 (0, 80),
its kink (20), and the z range ends of eq. 9 (0.15, 0.8) and eq. 11-12 (0.1, 0.61)."""

STOP_TOLERANCE = 1e-3
"""The substep that crosses ``sim.stop_speed_mps`` is shortened until it ends within this
fraction of that speed (regula falsi on its length)."""


MIN_SUBSTEP_S = 1e-5
"""Pedal events this close to a substep's start or its interval's end are straddled: a
substep of a few ulps divides the wheel equation's rounding by its length, and that force
set the next substep's load transfer (docs/model.md)."""


@njit(borrowed=True)
def next_event(profile: np.ndarray, n: int, t: float, t_stop: float) -> float:
    """The end of a substep from t (at most t_stop).

    The first pedal breakpoint or kink stroke crossing after t + MIN_SUBSTEP_S, or t_stop if
    that is sooner or within MIN_SUBSTEP_S of it.
    """
    ts, xs = profile[0], profile[1]
    s, last = t + MIN_SUBSTEP_S, t_stop - MIN_SUBSTEP_S  # events outside (s, last): straddled
    if s >= ts[n - 1] or s >= last:
        return t_stop
    k = segment_index(ts, n, s)
    end = ts[k + 1] if ts[k + 1] < last else t_stop
    slope = (xs[k + 1] - xs[k]) / (ts[k + 1] - ts[k])
    if slope != 0.0:
        x = xs[k] + slope * (t - ts[k])
        for kink in KINK_STROKES_MM:
            tc = t + (kink - x) / slope
            if s < tc < min(end, last):
                end = tc
    return end


@njit(borrowed=True)
def _roll_back(st: np.ndarray, st0: np.ndarray, out: np.ndarray, out0: np.ndarray) -> None:
    """Restore the state and sums from before a trial substep, all but O_EMF_PEAK.

    The peak covers every substep evaluated, the rolled-back trials too (they steer the
    sweep, so a level that changes them changes the interval).
    """
    peak = out[O_EMF_PEAK]
    copy_into(st, st0)
    copy_into(out, out0)
    out[O_EMF_PEAK] = peak


@njit(borrowed=True)
def stop_sweep(st: np.ndarray, st0: np.ndarray, out: np.ndarray, out0: np.ndarray,
               prm: np.ndarray, profile: np.ndarray, tables: np.ndarray, t_cmd: float,
               h_full: float, sub: np.ndarray) -> None:
    """Redo the substep that crossed the stop speed so that it ends there (in place).

    ``st0`` and ``out0`` hold the state and sums before the substep, ``st`` the state after
    the full step of ``h_full``. The planar speed at the end of a substep falls with its
    length; the length is found by the Illinois variant of regula falsi.
    """
    v_stop = prm[P_V_STOP]
    lo, f_lo = 0.0, planar_speed(st0) - v_stop
    hi, f_hi = h_full, planar_speed(st) - v_stop
    side = 0
    for _ in range(60):
        if abs(f_hi) <= STOP_TOLERANCE * v_stop or hi - lo <= 1e-12:
            break
        h = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        _roll_back(st, st0, out, out0)
        substep(st, prm, profile, tables, t_cmd, h, out, sub)
        f = planar_speed(st) - v_stop
        if f > 0.0:
            lo, f_lo = h, f
            if side == -1:
                f_hi *= 0.5
            side = -1
        else:
            hi, f_hi = h, f
            if side == 1:
                f_lo *= 0.5
            side = 1
        if abs(f) <= STOP_TOLERANCE * v_stop:
            return
    if planar_speed(st) > v_stop or hi != h_full:  # end on the bracket's stopped side
        _roll_back(st, st0, out, out0)
        substep(st, prm, profile, tables, t_cmd, hi, out, sub)


@njit(borrowed=True)
def deceleration_bound(v: float, prm: np.ndarray) -> float:
    """An upper bound on how fast the planar speed v can fall [m/s^2].

    The tires give at most mu F_z each (mu at most the profile's largest) and the loads
    sum to m g cos a; rolling resistance, the grade and drag add f_r g cos a, g |sin a|
    and k v^2 / m.
    """
    return (prm[P_G] * ((prm[P_MU_MAX] + prm[P_FROLL]) * prm[P_COS_GRADE] + abs(prm[P_SIN_GRADE]))
            + prm[P_KAERO] * v * v / prm[P_MASS])


@njit(borrowed=True)
def simulate_row(st: np.ndarray, applied: np.ndarray, command: np.ndarray, b: int,
                 prm: np.ndarray, profile: np.ndarray, tables: np.ndarray, out: np.ndarray,
                 obs: np.ndarray, trace: np.ndarray | None, trace_len: np.ndarray | None,
                 scratch: np.ndarray) -> None:
    """Advance car ``b`` by one control interval (or what is left of its profile).

    ``scratch`` (N_STATE + N_OUT + N_TRACE,) is work space: the state and sums before each
    substep (for the stop event) and the substep's trace row.
    """
    out[:] = 0.0
    if st[S_DONE] != 0.0:  # a stopped car stays as it is (and keeps its level)
        out[O_STOPPED] = 1.0
        _finish(st, prm, out, 0.0)
        observe_row(st, applied[b], prm, profile, tables, obs)
        return
    n_lev = int(prm[P_NLEV])
    level = rate_limit(command[b], applied[b], n_lev, int(prm[P_DMAX]))
    applied[b] = level
    t_cmd = command_torque(level, prm[P_TLEV], n_lev)
    t_end = profile[0, int(prm[P_NPTS]) - 1]
    t0 = st[S_T]
    t1 = t0 + min(prm[P_DT_CTRL], t_end - t0)
    st0, out0 = scratch[:N_STATE], scratch[N_STATE:N_STATE + N_OUT]
    sub = scratch[N_STATE + N_OUT:]
    v_now = planar_speed(st)
    t = t0
    while st[S_DONE] == 0.0 and t < t1 - 1e-12:
        # Substeps never straddle a pedal breakpoint or a stroke where eq. 1 or an ECE
        # range switches: those kinks would otherwise cost O(substep) accuracy.
        te = next_event(profile, int(prm[P_NPTS]), t, t1)
        n_sub = max(1, int(math.ceil((te - t) / prm[P_DT_SUB] - 1e-9)))
        hstep = (te - t) / n_sub
        for _ in range(n_sub):
            # Keep the state before the substep only if it can end at the stop speed.
            near = v_now - 2.0 * hstep * deceleration_bound(v_now, prm) <= prm[P_V_STOP]
            if near:
                copy_into(st0, st)
                copy_into(out0, out)
            substep(st, prm, profile, tables, t_cmd, hstep, out, sub)
            v_now = planar_speed(st)
            if v_now <= prm[P_V_STOP]:  # stopped: end the substep at the stop
                if near:
                    stop_sweep(st, st0, out, out0, prm, profile, tables, t_cmd, hstep, sub)
                st[S_DONE] = 1.0
            # None (the usual call) compiles a version without this branch
            if trace is not None and trace_len is not None and trace_len[b] < trace.shape[1]:
                copy_into(trace[b, trace_len[b]], sub)
                trace_len[b] += 1
            if st[S_DONE] != 0.0:
                break
        if st[S_DONE] == 0.0:
            st[S_T] = te  # no drift of the clock from summed substeps
        t = te
    dt = st[S_T] - t0
    out[O_STOPPED] = st[S_DONE]
    out[O_TRUNC] = 1.0 if st[S_T] >= t_end - 1e-9 else 0.0
    _finish(st, prm, out, dt)
    observe_row(st, level, prm, profile, tables, obs)


@njit(borrowed=True)
def _finish(st: np.ndarray, prm: np.ndarray, out: np.ndarray, dt: float) -> None:
    """Turn the interval's sums into means and shares; write speed and ledger."""
    if dt > 0.0:
        for k in (O_TEM_F, O_TFR_F, O_TEM_R, O_TFR_R, O_TTOT, O_CUT, O_APPLIED, O_ABS):
            out[k] /= dt
    applied = out[O_APPLIED]
    out[O_BETA] = (out[O_TEM_F] + out[O_TFR_F]) / applied if applied > 0.0 else 0.0
    out[O_DEMAND_MET] = min(applied / out[O_TTOT], 1.0) if out[O_TTOT] > 0.0 else 1.0
    # the substeps' lengths sum to dt only to rounding: the two fractions could read 1 + ulp
    out[O_CUT] = min(out[O_CUT] / prm[P_TLEV], 1.0)
    out[O_ABS] = min(out[O_ABS], 1.0)
    out[O_DT] = dt
    out[O_SPEED] = planar_speed(st)
    ledger_row(st, prm, out[O_LEDGER:])


@njit(borrowed=True)
def empty_intervals(state: np.ndarray, params: np.ndarray, out: np.ndarray) -> None:
    """Output rows of an empty interval at these states, what a reset reports, into out.

    Zero torques and energy, ``demand_met`` 1, the planar speed and the ledger so far.
    """
    for b in range(state.shape[0]):
        out[b, :] = 0.0
        out[b, O_DEMAND_MET] = 1.0
        out[b, O_SPEED] = planar_speed(state[b])
        ledger_row(state[b], params[b], out[b, O_LEDGER:])


@njit()
def _simulate_serial(state, applied, command, params, profile, tables, out, obs,  # noqa: ANN001
                     trace, trace_len):  # noqa: ANN001
    scratch = np.zeros(N_STATE + N_OUT + N_TRACE)  # one allocation per call, not per car
    for b in range(state.shape[0]):
        simulate_row(state[b], applied, command, b, params[b], profile[b], tables, out[b],
                     obs[b], trace, trace_len, scratch)


@njit(borrowed=True, parallel=True)
def _simulate_parallel(state, applied, command, params, profile, tables, out, obs,  # noqa: ANN001
                       trace, trace_len, scratch, threads, counter):  # noqa: ANN001
    # Borrowed (no reference counts): each car's row views would otherwise count references
    # on the batch arrays' shared counters from both threads at once.
    n = state.shape[0]
    for _ in prange(threads):  # one worker per thread, claiming chunks of cars
        first, last = claim(counter, CHUNK_ROWS, n)
        while first < n:
            for b in range(first, last):  # the same row function: one physics, two schedules
                simulate_row(state[b], applied, command, b, params[b], profile[b], tables,
                             out[b], obs[b], trace, trace_len, scratch[b])
            first, last = claim(counter, CHUNK_ROWS, n)


PARALLEL_MIN_BATCH = 64
"""Batches at least this large run on all cores (numba prange); smaller ones serially,
where thread start-up would cost more than it saves."""

def simulate(state: np.ndarray, applied: np.ndarray, command: np.ndarray, params: np.ndarray,
             profile: np.ndarray, tables: np.ndarray, out: np.ndarray, obs: np.ndarray,
             trace: np.ndarray | None = None, trace_len: np.ndarray | None = None) -> None:
    """Advance every car of the batch by one control interval (arrays in the module doc)."""
    if (trace is None) != (trace_len is None):
        raise ValueError("simulate: trace and trace_len go together")
    if state.shape[0] >= PARALLEL_MIN_BATCH:
        scratch = np.zeros((state.shape[0], N_STATE + N_OUT + N_TRACE))
        _simulate_parallel(state, applied, command, params, profile, tables, out, obs, trace,
                           trace_len, scratch, *workers())
    else:
        _simulate_serial(state, applied, command, params, profile, tables, out, obs, trace,
                         trace_len)
