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

from regen_env.components import (
    allocation_bounds,
    braking_intensity,
    contact_velocities,
    dugoff,
    dugoff_gain,
    normal_loads,
    planar_speed,
    profile_at,
    slip_denominator,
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
    O_TEM_F,
    O_TEM_R,
    O_TFR_F,
    O_TFR_R,
    O_TTOT,
    P_ABS_USE,
    P_CAF,
    P_CAR,
    P_COS_GRADE,
    P_CXF,
    P_CXR,
    P_FROLL,
    P_G,
    P_IZ,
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
    motor_efficiency,
    open_circuit_voltage,
    wheel_torque_limits,
)

MIDPOINT_PASSES = 3
"""Redos of a wheel whose slip velocity changes sign (each against the body's new mid-point
speed; the body's response to a wheel is ~J / (m r^2) = 0.7 % of it, so one usually
suffices)."""

LATERAL_ITERATIONS = 2
"""Fixed-point updates of the cornering gains at the mid-point slip angle (the first uses
the substep's start). Any gain >= 0 dissipates; the second update puts the lateral force
within a few percent of Dugoff's at the mid-point of a fast-growing slide."""


# --- wheel spin ---------------------------------------------------------------------------------
@njit()
def _spin_residual(prm: np.ndarray, x: float, w: float, tb: float, hstep: float,
                   v_eval: float, theta: float, tan_a: float, mu_fz: float, cx: float,
                   ca: float) -> tuple[float, float, float]:
    """Residual J (x - w) + h (T_b + r F_x(w + theta (x - w))), its slope in x, and F_x."""
    sig, dsig = wheel_slip(prm, w + theta * (x - w), v_eval)
    fx, _, dfx = dugoff(sig, tan_a, mu_fz, cx, ca)
    j, r = prm[P_JAXLE], prm[P_RW]
    return j * (x - w) + hstep * (tb + r * fx), j + hstep * r * max(dfx, 0.0) * dsig * theta, fx


@njit()
def solve_spin(prm: np.ndarray, w: float, tb: float, hstep: float, v_eval: float,
               theta: float, tan_a: float, mu_fz: float, cx: float, ca: float,
               w_guess: float) -> tuple[float, float, float]:
    """Wheel speed after a substep, J (x - w) = -h (T_b + r F_x(w + theta (x - w))).

    theta = 1 is backward Euler, theta = 1/2 the implicit mid-point rule; the tire force is
    evaluated against the ground speed ``v_eval`` (the end's, or the mid-point's). F_x grows
    monotonically with the wheel speed, so the residual has one root in [0, hi]; it is found
    by safeguarded Newton (a bisection step whenever Newton leaves the bracket or stops
    halving the residual), so it always converges. A brake never drives the wheel backwards:
    if the residual at 0 is >= 0 the wheel stops at 0 (locked) and takes another torque.

    Returns:
        (omega', F_x, brake torque applied) [rad/s, N, N m]. Unless locked, the torque is
        ``tb`` and F_x the force that closes the wheel equation (it differs from Dugoff's
        value by the solver tolerance). Locked, the torque is the one that stops the wheel,
        which is negative where the ground pulls the wheel backwards and the brake holds it.
    """
    j, r = prm[P_JAXLE], prm[P_RW]
    tol = 1e-9 * (j * w + hstep * tb) + 1e-12  # residual [N m s]: F_x error ~ tol / (h r)
    # g(hi) > 0: there the evaluated wheel speed exceeds the ground speed, so F_x >= 0
    lo, hi = 0.0, max(w, (2.0 * max(v_eval, 0.0) + 1.0) / (theta * r))
    x = min(max(w_guess, 0.0), hi) if w > 0.0 else 0.0
    g, dg, fx = _spin_residual(prm, x, w, tb, hstep, v_eval, theta, tan_a, mu_fz, cx, ca)
    lock_checked = x == 0.0  # then g is g(0) already
    if lock_checked and g >= 0.0:
        return 0.0, fx, j * w / hstep - r * fx
    g_prev = 2.0 * abs(g) + 1.0
    for _ in range(100):
        if abs(g) <= tol or hi - lo <= 1e-15 * (1.0 + hi):
            break
        if g > 0.0:
            hi = x
        else:
            lo = x
        x_new = x - g / dg
        if x_new <= 0.0 and not lock_checked:  # the root may be at or below 0: locked?
            lock_checked = True
            g0, _, fx0 = _spin_residual(prm, 0.0, w, tb, hstep, v_eval, theta, tan_a, mu_fz,
                                        cx, ca)
            if g0 >= 0.0:
                return 0.0, fx0, j * w / hstep - r * fx0
        if not lo < x_new < hi or abs(g) > 0.5 * g_prev:
            x_new = 0.5 * (lo + hi)  # Newton left the bracket or stalled: bisect
        g_prev = abs(g)
        x = x_new
        g, dg, fx = _spin_residual(prm, x, w, tb, hstep, v_eval, theta, tan_a, mu_fz, cx, ca)
    if x <= 1e-12 * (1.0 + w) and not lock_checked:  # converged onto 0 by bisection
        g0, _, fx0 = _spin_residual(prm, 0.0, w, tb, hstep, v_eval, theta, tan_a, mu_fz, cx, ca)
        if g0 >= 0.0:
            return 0.0, fx0, j * w / hstep - r * fx0
    return x, (j * (w - x) / hstep - tb) / r, tb


@njit()
def spin_update(prm: np.ndarray, w: float, tb: float, hstep: float, v_wheel: float,
                tan_a: float, mu_fz: float, cx: float, ca: float,
                w_guess: float) -> tuple[float, float, float, bool]:
    """Backward-Euler wheel update with an ideal ABS (:func:`solve_spin`, theta = 1).

    The ABS keeps the end-of-substep slip at or above -s*, the slip at which the tire gives
    the share k = ``vehicle.abs_adhesion_use`` of mu F_z in pure braking: Dugoff's
    F_x = mu F_z (1 - lambda / 2) there, so lambda = 2 (1 - k), and
    s* = 1 / (1 + 4 C_x (1 - k) / (mu F_z)) (eq. 6, 8). If the commanded torque would take
    the wheel deeper, the torque is lowered to the one that ends exactly at slip -s* (the
    tire then gives Dugoff's force there), or to zero if even that is too much. Below the
    speed at which a locked wheel slips less than s*, there is nothing to release.

    ``w_guess`` starts Newton (the wheel keeping its slip at the new ground speed is within
    a step or two of the root); a wheel at rest starts from 0, which is the lock test.

    Returns:
        (omega', F_x, brake torque applied, ABS released torque) [rad/s, N, N m, -].
    """
    x, fx, tb_eff = solve_spin(prm, w, tb, hstep, v_wheel, 1.0, tan_a, mu_fz, cx, ca, w_guess)
    if mu_fz <= 0.0:
        return x, fx, tb_eff, False
    s_abs = 1.0 / (1.0 + 4.0 * cx * (1.0 - prm[P_ABS_USE]) / mu_fz)
    j, r = prm[P_JAXLE], prm[P_RW]
    den = slip_denominator(prm, v_wheel)
    x_abs = (v_wheel - s_abs * den) / r  # the wheel speed at slip -s*
    if (r * x - v_wheel) / den >= -s_abs or x_abs <= 0.0:
        return x, fx, tb_eff, False
    f_abs = dugoff(-s_abs, tan_a, mu_fz, cx, ca)[0]
    tb_abs = j * (w - x_abs) / hstep - r * f_abs  # closes the wheel equation at x_abs
    if tb_abs >= 0.0:
        return x_abs, f_abs, tb_abs, True
    x, fx, tb_eff = solve_spin(prm, w, 0.0, hstep, v_wheel, 1.0, tan_a, mu_fz, cx, ca, x_abs)
    return x, fx, tb_eff, True


@njit()
def slip_dissipation(fx: float, u_mid: float, w_mid: float, r: float) -> float:
    """Power the longitudinal tire force dissipates, -F_x (u_m - r omega_m) [W].

    u_m is the contact point's mid-point speed along the wheel, omega_m the wheel's
    mid-point spin (0 for a wheel at rest, see :func:`substep`).
    """
    return -fx * (u_mid - r * w_mid)


# --- body motion --------------------------------------------------------------------------------
@njit()
def body_midpoint(prm: np.ndarray, st: np.ndarray, cd: float, sd: float, fxf: float,
                  fxr: float, damping: tuple, hstep: float) -> tuple[float, float, float]:
    """Mid-point body velocities (v_x, v_y, r) of the implicit mid-point step.

    Solves [(2/h) M + D] V_m = (2/h) M V_0 + F_xf e_f + F_xr e_x - m g sin(a) e_x, with
    M = diag(m, m, I_z), e_f = (cos d, sin d, l_f sin d) and e_x = (1, 0, 0) the wheels'
    headings, g_f = (-sin d, cos d, l_f cos d) and g_r = (0, 1, -l_r) their lateral
    directions (e.g. w_f = g_f . V), and the damping
    D = c_f g_f g_f' + c_r g_r g_r' + k_f e_f e_f' + k_r e_x e_x' + c_x e_x e_x' of the
    lateral tire dampers, the longitudinal ones of locked wheels, and drag plus rolling
    resistance; ``damping`` = (c_f, c_r, k_f, k_r, c_x). D is symmetric positive
    semi-definite, so the system is positive definite at any step.
    """
    cf, cr, kf, kr, cxd = damping
    m, iz, lf, lr = prm[P_MASS], prm[P_IZ], prm[P_LF], prm[P_LR]
    km, ki = 2.0 * m / hstep, 2.0 * iz / hstep
    f_grade = m * prm[P_G] * prm[P_SIN_GRADE]
    b1 = km * st[S_VX] + fxf * cd + fxr - f_grade
    a11 = km + cf * sd * sd + kf * cd * cd + kr + cxd
    if sd == 0.0 and st[S_VY] == 0.0 and st[S_R] == 0.0:
        return b1 / a11, 0.0, 0.0  # straight-line braking: the lateral rows decouple, at 0
    b2 = km * st[S_VY] + fxf * sd
    b3 = ki * st[S_R] + fxf * lf * sd
    a12 = (kf - cf) * sd * cd
    a13 = (kf - cf) * sd * lf * cd
    a22 = km + cf * cd * cd + kf * sd * sd + cr
    a23 = (cf * cd * cd + kf * sd * sd) * lf - cr * lr
    a33 = ki + (cf * cd * cd + kf * sd * sd) * lf * lf + cr * lr * lr
    c11, c12, c13 = a22 * a33 - a23 * a23, a13 * a23 - a12 * a33, a12 * a23 - a13 * a22
    det = a11 * c11 + a12 * c12 + a13 * c13
    c22, c23, c33 = a11 * a33 - a13 * a13, a12 * a13 - a11 * a23, a11 * a22 - a12 * a12
    return ((c11 * b1 + c12 * b2 + c13 * b3) / det, (c12 * b1 + c22 * b2 + c23 * b3) / det,
            (c13 * b1 + c23 * b2 + c33 * b3) / det)


@njit()
def cornering_damping(prm: np.ndarray, sigma: float, w_lat: float, u: float, mu_fz: float,
                      cx: float, ca: float) -> float:
    """Secant cornering gain c >= 0 with Dugoff's F_y = -c w_lat (eq. 7) [N s/m]."""
    den = slip_denominator(prm, u)
    return ca * dugoff_gain(sigma, slip_tangent(prm, w_lat, u), mu_fz, cx, ca) / den


@njit()
def sliding_damping(prm: np.ndarray, u: float, tan_a: float, mu_fz: float, cx: float,
                    ca: float) -> float:
    """Secant gain k >= 0 with Dugoff's F_x = -k u for a wheel held at rest (eq. 6) [N s/m].

    A locked wheel's slip velocity is the contact point's own, so its force acts on the
    body alone; as a damper in the implicit step it cannot push the car past standstill.
    """
    den = slip_denominator(prm, u)
    sig = max(-u / den, -0.99)  # the kernel's slip clamp (SLIP_MIN)
    sig = min(sig, 1.0)
    g = dugoff_gain(sig, tan_a, mu_fz, cx, ca)
    return cx * g * (-sig / u) if u != 0.0 else cx * g / den


@njit()
def body_step(prm: np.ndarray, st: np.ndarray, cd: float, sd: float, fxf: float, fxr: float,
              slips: tuple, fzf: float, fzr: float, cxd: float,
              hstep: float) -> tuple[float, float, float, float, float, float, float, float,
                                     float]:
    """Mid-point velocities and tire forces of a substep, given the rolling wheels' F_x.

    ``slips`` = (sigma_f, sigma_r, locked_f, locked_r): the wheels' end slips, and whether
    each is held at rest; a locked wheel's F_x (``fxf``/``fxr`` ignored) is a damper on its
    contact point's mid-point velocity, like every lateral force.

    Returns:
        (v_x,m, v_y,m, r_m, F_xf, F_xr, F_yf, F_yr, w_f,m, w_r,m): forces on the body [N]
        and the mid-point lateral velocities w_m of the contact points [m/s].
    """
    sigf, sigr, locked_f, locked_r = slips
    vx, vy, r = st[S_VX], st[S_VY], st[S_R]
    lf, lr, mu = prm[P_LF], prm[P_LR], prm[P_MU]
    uf, wf, ur, wr = contact_velocities(vx, vy, r, cd, sd, lf, lr)
    cf = cr = kf = kr = 0.0
    fxf = 0.0 if locked_f else fxf
    fxr = 0.0 if locked_r else fxr
    lateral = not (sd == 0.0 and vy == 0.0 and r == 0.0)
    mx, my, mr = vx, vy, r
    for _ in range(LATERAL_ITERATIONS if lateral or locked_f or locked_r else 1):
        if lateral:
            cf = cornering_damping(prm, sigf, wf, uf, mu * fzf, prm[P_CXF], prm[P_CAF])
            cr = cornering_damping(prm, sigr, wr, ur, mu * fzr, prm[P_CXR], prm[P_CAR])
        if locked_f:
            kf = sliding_damping(prm, uf, slip_tangent(prm, wf, uf), mu * fzf, prm[P_CXF],
                                 prm[P_CAF])
        if locked_r:
            kr = sliding_damping(prm, ur, slip_tangent(prm, wr, ur), mu * fzr, prm[P_CXR],
                                 prm[P_CAR])
        mx, my, mr = body_midpoint(prm, st, cd, sd, fxf, fxr, (cf, cr, kf, kr, cxd), hstep)
        uf, wf, ur, wr = contact_velocities(mx, my, mr, cd, sd, lf, lr)
    return (mx, my, mr, fxf - kf * uf, fxr - kr * ur, -cf * wf, -cr * wr, wf, wr)


# --- one substep --------------------------------------------------------------------------------
@njit()
def substep(st: np.ndarray, prm: np.ndarray, profile: np.ndarray, tables: np.ndarray,
            t_cmd: float, hstep: float, acc: np.ndarray, sub: np.ndarray) -> None:
    """Advance one car by one substep; add interval sums to ``acc``, the trace row to ``sub``."""
    n = int(prm[P_NPTS])
    tm = st[S_T] + 0.5 * hstep
    z = braking_intensity(profile_at(profile, n, 1, tm))
    delta = profile_at(profile, n, 2, tm)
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
    u_oc = open_circuit_voltage(prm, tables, st[S_SOC])
    scale = cap_charging(prm, tables, em_f, em_r, wf_pred, wr_pred, u_oc, st[S_SOC])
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
    # brake (the torque J w / h over the substep, EM up to its own torque, friction the
    # rest); at rest, its tire acts on the body alone, as a damper on the contact point's
    # speed, and the brake holds it without work.
    j = prm[P_JAXLE]
    if lock_f:
        tbf = j * wf / hstep
    if lock_r:
        tbr = j * wr / hstep
    # The brake torque each wheel took: the ABS or a lock released friction first.
    bf, br = max(tbf, 0.0), max(tbr, 0.0)
    em_f, em_r = min(em_f, bf), min(em_r, br)
    fr_f, fr_r = bf - em_f, br - em_r
    cut_f, cut_r = min(cut_f, fr_f), min(cut_r, fr_r)
    wfm, wrm = 0.5 * (wf + wf1), 0.5 * (wr + wr1)

    f_grade = m * g * prm[P_SIN_GRADE]
    fx_body = fxf * cd - fyf * sd + fxr - cxd * mx - f_grade
    vx1, vy1, r1 = 2.0 * mx - vx, 2.0 * my - vy, 2.0 * mr - r
    th = mr * hstep  # exact rotation for the v_y r / -v_x r terms: keeps |v|
    if th != 0.0:
        ct, stt = math.cos(th), math.sin(th)
        vx1, vy1 = vx1 * ct + vy1 * stt, -vx1 * stt + vy1 * ct
    st[S_VX], st[S_VY], st[S_R] = vx1, vy1, r1
    st[S_WF], st[S_WR] = wf1, wr1
    st[S_AX] = fx_body / m
    psi_m = st[S_PSI] + 0.5 * th
    cp, sp = (math.cos(psi_m), math.sin(psi_m)) if psi_m != 0.0 else (1.0, 0.0)
    st[S_X] += hstep * (mx * cp - my * sp)
    st[S_Y] += hstep * (mx * sp + my * cp)
    st[S_PSI] += th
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


@njit()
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
    p_store = u_oc * cur  # eq. 25-26: eta_bat P = U_oc I
    st[S_SOC] += hstep * cur / prm[P_QAS]
    st[L_BATT] += hstep * p_store
    st[L_BATT_LOSS] += hstep * (pe_f + pe_r - p_store)
    st[L_MLOSS_F] += hstep * (pm_f - pe_f)
    st[L_MLOSS_R] += hstep * (pm_r - pe_r)
    st[L_FRIC_F] += hstep * fr_f * wfm
    st[L_FRIC_R] += hstep * fr_r * wrm
    st[L_CAP] += hstep * (cut_f * wfm + cut_r * wrm)
    acc[O_BATT] += hstep * p_store
    acc[O_TEM_F] += hstep * em_f
    acc[O_TFR_F] += hstep * fr_f
    acc[O_TEM_R] += hstep * em_r
    acc[O_TFR_R] += hstep * fr_r
    acc[O_APPLIED] += hstep * (em_f + fr_f + em_r + fr_r)
