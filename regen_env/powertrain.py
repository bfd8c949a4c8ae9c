"""Powertrain equations of the model: electric machines, their maps, battery, allocator.

The machines' torque limits and efficiency (eq. 20-23), the battery's charging current
(eq. 24-26), the rate limit (eq. 27-28) and the allocator that turns a front torque level
and the driver's demand into EM and friction torques within the ECE R13-H band. Pure numba
functions of scalars, parameter rows and the packed ``tables`` (layout in
:mod:`regen_env.layout` and :meth:`regen_env.motor_map.EfficiencyMap.packed`).
"""

from __future__ import annotations

import math

import numpy as np

from regen_env.components import segment_index
from regen_env.jit import njit
from regen_env.layout import (
    P_F_GEAR,
    P_F_PMAX,
    P_F_TPEAK,
    P_F_WMAX,
    P_FMAP_NS,
    P_FMAP_NT,
    P_FMAP_OFF,
    P_IMAX,
    P_QAS,
    P_R_GEAR,
    P_R_PMAX,
    P_R_TPEAK,
    P_R_WMAX,
    P_RCHG,
    P_RMAP_NS,
    P_RMAP_NT,
    P_RMAP_OFF,
    P_SOC_N,
    P_SOC_OFF,
)
from regen_env.levels import feasible_range


# --- eq. 20-23: electric machines ----------------------------------------------------------
@njit(borrowed=True)
def motor_torque_limit(w_motor: float, t_peak: float, p_max: float, w_max: float) -> float:
    """Shaft torque limit [N m]: peak up to base speed, constant power above, 0 above max."""
    if w_motor >= w_max:
        return 0.0
    if w_motor * t_peak <= p_max:
        return t_peak
    return p_max / w_motor


@njit(borrowed=True)
def interp1_clipped(xs: np.ndarray, ys: np.ndarray, x: float) -> float:
    """Linear interpolation clipped to the table's ends."""
    n = xs.size
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    k = segment_index(xs, n, x)
    return ys[k] + (x - xs[k]) / (xs[k + 1] - xs[k]) * (ys[k + 1] - ys[k])


@njit(borrowed=True)
def _bilinear(tables: np.ndarray, k: int, nt: int, u: float, v: float) -> float:
    """Bilinear blend of the cell whose (i, j) corner is at tables[k] (rows of nt values)."""
    return ((1 - u) * (1 - v) * tables[k] + u * (1 - v) * tables[k + nt]
            + (1 - u) * v * tables[k + 1] + u * v * tables[k + nt + 1])


@njit(borrowed=True)
def map_efficiency(tables: np.ndarray, off: int, ns: int, nt: int, speed: float,
                   torque: float) -> float:
    """Efficiency of a map stored flat at ``off``, at a motor speed and torque.

    Layout (:meth:`regen_env.motor_map.EfficiencyMap.packed`): speed axis (ns), torque axis
    (nt), the efficiency table (ns, nt), the loss table (ns, nt) [W], then the map's
    smallest efficiency. The point is clipped to the grid. The *loss* is interpolated
    bilinearly and eta = 1 - loss / (T omega), clipped to [smallest, 1]: losses are smooth
    in torque and speed (copper ~ T^2, iron ~ omega, ...), eta is not (it falls steeply to
    the floor near zero torque), so interpolating eta misreads low torques. At the grid's
    points both give the table's value; where T omega = 0 (no power, so eta is moot) the
    efficiency table is interpolated.
    """
    oy, ot = off + ns, off + ns + nt
    x = min(max(speed, tables[off]), tables[off + ns - 1])
    y = min(max(torque, tables[oy]), tables[oy + nt - 1])
    i = segment_index(tables[off:oy], ns, x)
    j = segment_index(tables[oy:ot], nt, y)
    u = (x - tables[off + i]) / (tables[off + i + 1] - tables[off + i])
    v = (y - tables[oy + j]) / (tables[oy + j + 1] - tables[oy + j])
    k = ot + i * nt + j
    shaft = x * y
    if shaft <= 0.0:
        return _bilinear(tables, k, nt, u, v)
    loss = _bilinear(tables, k + ns * nt, nt, u, v)
    floor = tables[ot + 2 * ns * nt]
    return min(max(1.0 - loss / shaft, floor), 1.0)


@njit(borrowed=True)
def motor_efficiency(prm: np.ndarray, tables: np.ndarray, front: bool, t_wheel: float,
                     w_wheel: float) -> float:
    """Generating efficiency at a wheel-side torque and speed (motor side via the gear)."""
    if front:
        ns, nt, off, gear = prm[P_FMAP_NS], prm[P_FMAP_NT], prm[P_FMAP_OFF], prm[P_F_GEAR]
    else:
        ns, nt, off, gear = prm[P_RMAP_NS], prm[P_RMAP_NT], prm[P_RMAP_OFF], prm[P_R_GEAR]
    return map_efficiency(tables, int(off), int(ns), int(nt), w_wheel * gear, t_wheel / gear)


@njit(borrowed=True)
def wheel_torque_limits(prm: np.ndarray, wf: float, wr: float) -> tuple[float, float]:
    """Front and rear EM torque limits at the wheels [N m] at wheel speeds wf, wr."""
    gf, gr = prm[P_F_GEAR], prm[P_R_GEAR]
    lf = gf * motor_torque_limit(gf * wf, prm[P_F_TPEAK], prm[P_F_PMAX], prm[P_F_WMAX])
    lr = gr * motor_torque_limit(gr * wr, prm[P_R_TPEAK], prm[P_R_PMAX], prm[P_R_WMAX])
    return lf, lr


# --- eq. 24-26: battery -------------------------------------------------------------------
@njit(borrowed=True)
def open_circuit_voltage(prm: np.ndarray, tables: np.ndarray, soc: float) -> float:
    """U_oc(SOC) from the table [V]."""
    n, o = int(prm[P_SOC_N]), int(prm[P_SOC_OFF])
    return interp1_clipped(tables[o:o + n], tables[o + n:o + 2 * n], soc)


@njit(borrowed=True)
def charge_current(p_w: float, u_oc: float, r_chg: float) -> float:
    """Charging current I_chg [A] for a charging power P >= 0 (eq. 24).

    I = (-U + sqrt(U^2 + 4 R P)) / (2 R), written as 2 P / (U + sqrt(U^2 + 4 R P)): the same
    root without cancellation; the square root sees U^2 + 4 R max(P, 0) > 0.
    """
    p = max(p_w, 0.0)
    return 2.0 * p / (u_oc + math.sqrt(u_oc * u_oc + 4.0 * r_chg * p))


# --- section 2.4: allocator ---------------------------------------------------------------
@njit(borrowed=True)
def command_torque(level: int, top_torque_nm: float, n_levels: int) -> float:
    """The front EM torque a level commands [N m]: N levels from 0 to the top level's."""
    return level * top_torque_nm / (n_levels - 1)


@njit(borrowed=True)
def rate_limit(command: int, previous: int, n_levels: int, max_step: int) -> int:
    """Applied level: the command clamped to what may follow ``previous`` (eq. 27-28).

    The rule is :func:`regen_env.levels.feasible_range`.
    """
    lo, hi = feasible_range(previous, n_levels, max_step)
    return min(max(command, lo), hi)


@njit(borrowed=True)
def allocate(t_cmd: float, t_tot: float, lo: float, hi: float, lim_f: float,
             lim_r: float) -> tuple[float, float, float, float]:
    """Split the demand T_tot into (front EM, front friction, rear EM, rear friction) [N m].

    Front EM = min(command, EM limit, demand); the front axle torque is
    that clipped into [lo, hi] * demand (EM cut above hi, friction added below lo); the rear
    axle takes the rest, its EM up to its limit, friction beyond.
    """
    em_f = min(t_cmd, lim_f, t_tot)
    axle_f = min(max(em_f, lo * t_tot), hi * t_tot)
    em_f = min(em_f, axle_f)
    axle_r = t_tot - axle_f
    em_r = min(axle_r, lim_r)
    return em_f, axle_f - em_f, em_r, axle_r - em_r


@njit(borrowed=True)
def charge_room(prm: np.ndarray, soc: float) -> float:
    """Charge the battery still takes before it is full [A s]."""
    return max(1.0 - soc, 0.0) * prm[P_QAS]


@njit(borrowed=True)
def cap_charging(prm: np.ndarray, tables: np.ndarray, em_f: float, em_r: float, wf: float,
                 wr: float, u_oc: float, soc: float, hstep: float) -> float:
    """Factor (<= 1) on both EM torques so the charging current stays below its limit.

    The limit is the battery's current limit, or less near full: what fills the battery in
    this substep (a full 50 ms substep at 400 A is 20 A s, about 3e-5 of the charge; capped
    only at SoC >= 1, it went in past full). The scaled torques change eta, so the factor
    solves P_e(scale) = P_cap: a fixed point, kept inside the bracket it has found and
    bisected where it leaves it. Near full, the cap is a few hundred watts, below the
    machine's fixed losses, and the fixed point alone diverges (2026-12-22: it returned a
    factor that let 22 A in where 1.2 A was left); the bracket's safe end is returned then.
    (A converged fixed point may end above the cap by its 1e-13 tolerance.)
    """
    i_max = prm[P_IMAX]
    room = charge_room(prm, soc)
    if room < i_max * hstep:  # near full only: no division in the usual substep
        i_max = room / hstep
    p_cap = u_oc * i_max + prm[P_RCHG] * i_max * i_max
    if em_f * wf + em_r * wr <= p_cap:  # eta <= 1: shaft power bounds electric power
        return 1.0
    if p_cap <= 0.0:  # full: no charging (the fixed point's answer too, in two steps)
        return 0.0
    lo, hi = 0.0, 1.0  # P_e(lo) <= P_cap; P_e(hi) > P_cap once evaluated
    scale = 1.0
    for _ in range(60):  # the fixed point contracts by ~dln(eta)/dln(T) where it converges
        pe = (em_f * scale * wf * motor_efficiency(prm, tables, True, em_f * scale, wf)
              + em_r * scale * wr * motor_efficiency(prm, tables, False, em_r * scale, wr))
        if pe <= p_cap:
            lo = scale
        else:
            hi = scale
        if pe <= 0.0:
            return scale
        new = min(scale * p_cap / pe, 1.0)
        if abs(new - scale) <= 1e-13 * scale:
            return new
        scale = new if lo < new < hi else 0.5 * (lo + hi)
        if hi - lo <= 1e-13 * hi:
            break
    return lo

