"""One physics substep of one car: wheel spin, body motion, and the energy ledger.

Per substep (docs: "Integration and the energy ledger"):

1. The allocator (:mod:`regen_env.powertrain`) splits the driver's demand, limited to what
   the road allows (:func:`regen_env.components.allocation_bounds`), into EM and friction
   torques per axle within the ECE R13-H band.
2. Each wheel's spin is updated by backward Euler, J (w' - w) = -h (T_b + r F_x(w')), solved
   by bracketed Newton against the predicted end-of-substep ground speed: L-stable for the
   stiff slip dynamics at every speed. An ideal ABS keeps each wheel within the share
   ``vehicle.abs_adhesion_use`` of its friction by releasing brake torque (friction first).
3. The body velocities (v_x, v_y, r) take an implicit mid-point step in which every
   dissipative force is a damper on the mid-point velocity: the lateral tire forces
   F_y = -c w_m (c >= 0 Dugoff's secant cornering gain), aerodynamic drag and rolling
   resistance -c v_x,m. Then an exact rotation by r h applies the v_y r / -v_x r terms,
   which do no work.
4. Every sink is the work of the very forces the update applied, on the substep's
   mid-point velocities, so the discrete ledger closes to rounding error; and since each
   damper force opposes the mid-point velocity it acts on, each sink grows. The one
   exception backward Euler leaves, a longitudinal slip velocity changing sign inside the
   substep, is detected and that wheel redone with its force at the mid-point slip
   (implicit mid-point), which restores the sign.
"""

from __future__ import annotations

import math

import numpy as np

from regen_env.body import body_step
from regen_env.components import (
    allocation_bounds,
    braking_intensity,
    contact_velocities,
    normal_loads,
    planar_speed,
    profile_at,
    road_mu,
    slip_tangent,
    wheel_slip,
)
from regen_env.jit import njit
from regen_env.layout import (
    L_AERO,
    L_BATT,
    L_BATT_LOSS,
    L_CAP,
    L_FRIC_F,
    L_FRIC_R,
    L_MLOSS_F,
    L_MLOSS_R,
    L_POT,
    L_ROLL,
    L_SLIP_F,
    L_SLIP_R,
    O_ABS,
    O_APPLIED,
    O_BATT,
    O_CUT,
    O_EMF_PEAK,
    O_TEM_F,
    O_TEM_R,
    O_TFR_F,
    O_TFR_R,
    O_TTOT,
    P_CAF,
    P_CAR,
    P_COS_GRADE,
    P_CXF,
    P_CXR,
    P_FROLL,
    P_G,
    P_JAXLE,
    P_KAERO,
    P_LF,
    P_LR,
    P_MASS,
    P_MU,
    P_NPTS,
    P_QAS,
    P_RCHG,
    P_RW,
    P_SIN_GRADE,
    P_V_FLOOR,
    S_AX,
    S_PSI,
    S_R,
    S_SOC,
    S_T,
    S_VX,
    S_VY,
    S_WF,
    S_WR,
    S_X,
    S_Y,
    T_ABS,
    T_BETA,
    T_BETA_HI,
    T_BETA_LO,
    T_DEMAND,
    T_DT,
    T_SLIP_F,
    T_SLIP_R,
    T_SPEED,
    T_TEM_F,
    T_TEM_R,
    T_TFR_F,
    T_TFR_R,
    T_TIME,
    T_Z,
    T_Z_APPLIED,
)
from regen_env.powertrain import (
    allocate,
    cap_charging,
    charge_current,
    charge_room,
    motor_efficiency,
    open_circuit_voltage,
    wheel_torque_limits,
)
from regen_env.wheel import slip_dissipation, solve_spin, spin_update

MIDPOINT_PASSES = 3
"""Redos of a wheel whose slip velocity changes sign (each against the body's new mid-point
speed; the body's response to a wheel is ~J / (m r^2) = 0.7 % of it, so one usually
suffices)."""


# --- one substep --------------------------------------------------------------------------------
@njit(borrowed=True)
def substep(st: np.ndarray, prm: np.ndarray, profile: np.ndarray, tables: np.ndarray,
            t_cmd: float, hstep: float, acc: np.ndarray, sub: np.ndarray) -> None:
    """Advance one car by one substep; add interval sums to ``acc``, the trace row to ``sub``."""
    n = int(prm[P_NPTS])
    tm = st[S_T] + 0.5 * hstep
    # The v_y r / -v_x r terms, which do no work, as an exact rotation split around the
    # forces (Strang): half by the start's r h here, half by the mid-point's after. All of
    # it after the forces, as before 2026-12-22, left the stored v_y a_y h / 2 low.
    th0 = 0.5 * st[S_R] * hstep
    if th0 != 0.0:
        rotate_velocity(st, th0)
    z = braking_intensity(profile_at(profile, n, 1, tm))
    delta = profile_at(profile, n, 2, tm)
    prm[P_MU] = road_mu(prm, profile, n, tm)  # every equation below reads the present mu
    m, g, rw, mu = prm[P_MASS], prm[P_G], prm[P_RW], prm[P_MU]
    lf, lr = prm[P_LF], prm[P_LR]
    t_tot = m * z * g * rw  # eq. 2: demand at the wheels, all four together
    lo, hi, z_app = allocation_bounds(prm, z)
    wf, wr = st[S_WF], st[S_WR]
    # Limits at the mid-point wheel speeds, predicted from the last deceleration: evaluating
    # them at the start would bias the constant-power region by O(substep).
    dw = 0.5 * hstep * st[S_AX] / rw
    wf_pred, wr_pred = max(wf + dw, 0.0), max(wr + dw, 0.0)
    lim_f, lim_r = wheel_torque_limits(prm, wf_pred, wr_pred)
    em_f, fr_f, em_r, fr_r = allocate(t_cmd, m * z_app * g * rw, lo, hi, lim_f, lim_r)
    acc[O_EMF_PEAK] = max(acc[O_EMF_PEAK], em_f)  # t_cmd acts only through em_f (and O_CUT)
    u_oc = open_circuit_voltage(prm, tables, st[S_SOC])
    scale = cap_charging(prm, tables, em_f, em_r, wf_pred, wr_pred, u_oc, st[S_SOC], hstep)
    cut_f, cut_r = em_f * (1.0 - scale), em_r * (1.0 - scale)
    em_f, em_r = em_f - cut_f, em_r - cut_r

    vx, vy, r = st[S_VX], st[S_VY], st[S_R]
    fzf, fzr = normal_loads(prm, st[S_AX])
    cd, sd = (math.cos(delta), math.sin(delta)) if delta != 0.0 else (1.0, 0.0)
    uf0, wlf0, ur0, wlr0 = contact_velocities(vx, vy, r, cd, sd, lf, lr)
    vx_end = vx + hstep * st[S_AX]  # predicted: the wheels solve against the end
    uf_end = vx_end * cd + (vy + lf * r) * sd
    ta_f, ta_r = slip_tangent(prm, wlf0, uf0), slip_tangent(prm, wlr0, ur0)
    gf = wf * uf_end / uf0 if uf0 > 0.0 else wf  # Newton's start: the wheel keeps its slip
    gr = wr * vx_end / ur0 if ur0 > 0.0 else wr
    tbf_cmd, tbr_cmd = em_f + fr_f + cut_f, em_r + fr_r + cut_r
    wf1, fxf, tbf, abs_f = spin_update(prm, wf, tbf_cmd, hstep, uf_end, ta_f, mu * fzf,
                                       prm[P_CXF], prm[P_CAF], gf)
    wr1, fxr, tbr, abs_r = spin_update(prm, wr, tbr_cmd, hstep, vx_end, ta_r, mu * fzr,
                                       prm[P_CXR], prm[P_CAR], gr)
    vref = abs(vx + 0.5 * hstep * st[S_AX])  # predicted mid-point speed
    c_aero = prm[P_KAERO] * vref  # drag k v |v| as a damper on the mid-point v_x
    # rolling resistance f_r m g cos(a) opposing v_x, faded out below the slip floor speed
    c_roll = prm[P_FROLL] * m * g * prm[P_COS_GRADE] / max(vref, prm[P_V_FLOOR])
    sigf = wheel_slip(prm, wf1, uf_end)[0]
    sigr = wheel_slip(prm, wr1, vx_end)[0]
    cxd = c_aero + c_roll
    # A slip velocity that changes sign inside the substep: backward Euler's end force can
    # then have the mid-point slip's sign and do work; that wheel is redone with its force
    # at the mid-point slip (implicit mid-point rule), against the body's mid-point speed.
    for attempt in range(MIDPOINT_PASSES + 1):
        lock_f, lock_r = wf1 == 0.0, wr1 == 0.0
        mx, my, mr, fxf, fxr, fyf, fyr, wlf, wlr = body_step(
            prm, st, cd, sd, fxf, fxr, (sigf, sigr, lock_f, lock_r), fzf, fzr, cxd, hstep)
        ufm, urm = mx * cd + (my + lf * mr) * sd, mx
        bad_f = not lock_f and slip_dissipation(fxf, ufm, 0.5 * (wf + wf1), rw) < 0.0
        bad_r = not lock_r and slip_dissipation(fxr, urm, 0.5 * (wr + wr1), rw) < 0.0
        if attempt == MIDPOINT_PASSES or not (bad_f or bad_r):
            break
        if bad_f:
            wf1, fxf, tbf = solve_spin(prm, wf, tbf if abs_f else tbf_cmd, hstep, ufm, 0.5,
                                       ta_f, mu * fzf, prm[P_CXF], prm[P_CAF], wf1)
        if bad_r:
            wr1, fxr, tbr = solve_spin(prm, wr, tbr if abs_r else tbr_cmd, hstep, urm, 0.5,
                                       ta_r, mu * fzr, prm[P_CXR], prm[P_CAR], wr1)
    # A wheel that comes to rest within the substep gives its spin energy J w^2 / 2 to its
    # brake (the torque J |w| / h over the substep, EM up to its own torque, friction the
    # rest), or, with no brake torque, to its tire, which stopped it; at rest, its tire acts
    # on the body alone, as a damper on the contact point's speed, and the brake holds it
    # without work.
    j = prm[P_JAXLE]
    if lock_f:
        tbf = j * abs(wf) / hstep if tbf_cmd > 0.0 else 0.0
        if tbf_cmd <= 0.0:
            st[L_SLIP_F] += 0.5 * j * wf * wf
    if lock_r:
        tbr = j * abs(wr) / hstep if tbr_cmd > 0.0 else 0.0
        if tbr_cmd <= 0.0:
            st[L_SLIP_R] += 0.5 * j * wr * wr
    # The brake torque each wheel took: the ABS or a lock released friction first.
    bf, br = max(tbf, 0.0), max(tbr, 0.0)
    wfm, wrm = 0.5 * (wf + wf1), 0.5 * (wr + wr1)
    # A wheel turning backwards (a car spun round) is braked by friction alone: the
    # machines' maps and limits are for wheels turning forwards (wheel.newton_spin).
    em_f, em_r = min(em_f, bf) if wfm >= 0.0 else 0.0, min(em_r, br) if wrm >= 0.0 else 0.0
    fr_f, fr_r = bf - em_f, br - em_r
    cut_f, cut_r = min(cut_f, fr_f), min(cut_r, fr_r)

    f_grade = m * g * prm[P_SIN_GRADE]
    fx_body = fxf * cd - fyf * sd + fxr - cxd * mx - f_grade
    st[S_VX], st[S_VY], st[S_R] = 2.0 * mx - vx, 2.0 * my - vy, 2.0 * mr - r
    th1 = 0.5 * mr * hstep  # the rotation's second half: keeps |v|
    if th1 != 0.0:
        rotate_velocity(st, th1)
    st[S_WF], st[S_WR] = wf1, wr1
    st[S_AX] = fx_body / m
    psi_m = st[S_PSI] + th0  # the mid-point velocities' frame
    cp, sp = (math.cos(psi_m), math.sin(psi_m)) if psi_m != 0.0 else (1.0, 0.0)
    st[S_X] += hstep * (mx * cp - my * sp)
    st[S_Y] += hstep * (mx * sp + my * cp)
    st[S_PSI] += th0 + th1
    st[S_T] += hstep
    st[L_SLIP_F] += hstep * (slip_dissipation(fxf, ufm, 0.0 if lock_f else wfm, rw) - fyf * wlf)
    st[L_SLIP_R] += hstep * (slip_dissipation(fxr, urm, 0.0 if lock_r else wrm, rw) - fyr * wlr)
    st[L_AERO] += hstep * c_aero * mx * mx
    st[L_ROLL] += hstep * c_roll * mx * mx
    st[L_POT] -= hstep * f_grade * mx  # height gained costs potential energy
    torques = (em_f, fr_f, em_r, fr_r, cut_f, cut_r)
    account(st, prm, tables, acc, hstep, u_oc, torques, wfm, wrm)
    absx = 1.0 if abs_f or abs_r else 0.0
    acc[O_TTOT] += hstep * t_tot
    acc[O_CUT] += hstep * max(t_cmd - em_f, 0.0)
    acc[O_ABS] += hstep * absx
    applied = bf + br
    sub[T_TIME], sub[T_DT], sub[T_Z], sub[T_Z_APPLIED] = tm, hstep, z, z_app
    sub[T_BETA_LO], sub[T_BETA_HI] = lo, hi
    sub[T_BETA] = bf / applied if applied > 0.0 else 0.0
    sub[T_TEM_F], sub[T_TFR_F], sub[T_TEM_R], sub[T_TFR_R] = em_f, fr_f, em_r, fr_r
    sub[T_DEMAND], sub[T_SPEED] = t_tot, planar_speed(st)
    sub[T_SLIP_F], sub[T_SLIP_R], sub[T_ABS] = sigf, sigr, absx


@njit(borrowed=True)
def rotate_velocity(st: np.ndarray, th: float) -> None:
    """Turn the body-frame velocity (v_x, v_y) by the frame's rotation ``th`` [rad]."""
    ct, stt = math.cos(th), math.sin(th)
    vx, vy = st[S_VX], st[S_VY]
    st[S_VX], st[S_VY] = vx * ct + vy * stt, -vx * stt + vy * ct


@njit(borrowed=True)
def account(st: np.ndarray, prm: np.ndarray, tables: np.ndarray, acc: np.ndarray,
            hstep: float, u_oc: float, torques: tuple, wfm: float, wrm: float) -> None:
    """Integrate the brakes, machines and battery of one substep into the ledger and sums.

    ``torques``: the applied (front EM, front friction, rear EM, rear friction, and the
    friction parts caused by the charging limit) [N m]; ``wfm``, ``wrm`` the mid-point
    wheel speeds [rad/s].
    """
    em_f, fr_f, em_r, fr_r, cut_f, cut_r = torques
    pm_f, pm_r = em_f * wfm, em_r * wrm  # shaft power into the machines (wheel side = motor side)
    pe_f = pm_f * motor_efficiency(prm, tables, True, em_f, wfm) if pm_f > 0.0 else 0.0
    pe_r = pm_r * motor_efficiency(prm, tables, False, em_r, wrm) if pm_r > 0.0 else 0.0
    cur = charge_current(pe_f + pe_r, u_oc, prm[P_RCHG])  # eq. 24
    # The cap (powertrain.cap_charging) sized the torques at the predicted wheel speeds;
    # at the mid-point ones the last substep before full may ask a little more. The
    # battery takes no more than its room, and the rest is lost in it (a sink that grows).
    room = charge_room(prm, st[S_SOC])
    if cur * hstep > room:  # near full only: no division in the usual substep
        cur = room / hstep
    p_store = u_oc * cur  # eq. 25-26: eta_bat P = U_oc I
    st[S_SOC] += hstep * cur / prm[P_QAS]
    st[L_BATT] += hstep * p_store
    st[L_BATT_LOSS] += hstep * (pe_f + pe_r - p_store)
    st[L_MLOSS_F] += hstep * (pm_f - pe_f)
    st[L_MLOSS_R] += hstep * (pm_r - pe_r)
    # a brake opposes its wheel's turn either way (wheel.newton_spin): its work is >= 0
    st[L_FRIC_F] += hstep * fr_f * abs(wfm)
    st[L_FRIC_R] += hstep * fr_r * abs(wrm)
    st[L_CAP] += hstep * (cut_f * abs(wfm) + cut_r * abs(wrm))
    acc[O_BATT] += hstep * p_store
    acc[O_TEM_F] += hstep * em_f
    acc[O_TFR_F] += hstep * fr_f
    acc[O_TEM_R] += hstep * em_r
    acc[O_TFR_R] += hstep * fr_r
    acc[O_APPLIED] += hstep * (em_f + fr_f + em_r + fr_r)
