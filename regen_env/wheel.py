"""One wheel's spin over a substep: the implicit update and the ideal ABS.

J (w' - w) = -h (T_b + r F_x), with the Dugoff force evaluated at the end (backward Euler,
L-stable for the stiff slip dynamics at every speed) or at the mid-point (where the slip
velocity changes sign, :mod:`regen_env.integrator`); solved as a quadratic in the tire's
linear range and in saturated pure braking, by bracketed Newton elsewhere. The ABS keeps
the wheel within ``vehicle.abs_adhesion_use`` of its friction (docs/model.md).
"""

from __future__ import annotations

import math

import numpy as np

from regen_env.components import dugoff, slip_denominator, wheel_slip
from regen_env.jit import njit
from regen_env.layout import P_ABS_USE, P_JAXLE, P_RW, P_V_FLOOR, SLIP_MAX, SLIP_MIN


@njit(borrowed=True)
def _spin_residual(prm: np.ndarray, x: float, w: float, tb: float, hstep: float,
                   v_eval: float, theta: float, tan_a: float, mu_fz: float, cx: float,
                   ca: float) -> tuple[float, float, float]:
    """Residual J (x - w) + h (T_b + r F_x(w + theta (x - w))), its slope in x, and F_x."""
    sig, dsig = wheel_slip(prm, w + theta * (x - w), v_eval)
    fx, _, dfx = dugoff(sig, tan_a, mu_fz, cx, ca)
    j, r = prm[P_JAXLE], prm[P_RW]
    return j * (x - w) + hstep * (tb + r * fx), j + hstep * r * max(dfx, 0.0) * dsig * theta, fx


@njit(borrowed=True)
def closed_form_root(prm: np.ndarray, w: float, tb: float, hstep: float, v_eval: float,
                     theta: float, tan_a: float, mu_fz: float, cx: float, ca: float) -> float:
    """:func:`solve_spin`'s root where Dugoff's force makes the equation a quadratic, or -1.

    Per unit of rim speed u = r y (y = w + theta (x - w) the evaluated wheel speed) the
    equation is a (u - r w) + h T_b / r + h F_x(u) = 0 with a = J / (theta r^2). For a
    ground speed v at or above the slip floor, sigma = (u - v) / v, and Dugoff's force
    (eq. 6-8) is F_x = C_x (u - v) / u in the linear range (lambda >= 1) and, in pure
    braking (tan alpha = 0, u < v) with the tire saturated (lambda < 1),
    F_x = -mu F_z (1 - lambda / 2) = -mu F_z + (mu F_z)^2 / (4 C_x) u / (v - u). Times the
    force's denominator either is a quadratic in u; its root is the equation's if that
    regime holds there (F_x grows with the wheel speed, so the root is unique). Elsewhere
    (a saturated tire with lateral slip, a ground speed under the floor, the slip clamp, a
    lock) this returns -1 and :func:`newton_spin` solves.
    """
    if mu_fz <= 0.0 or v_eval < prm[P_V_FLOOR]:
        return -1.0
    r = prm[P_RW]
    a, u0, tau = prm[P_JAXLE] / (theta * r * r), r * w, tb / r
    u = _linear_range_rim(a, u0, tau, hstep, v_eval, tan_a, mu_fz, cx, ca)
    if u < 0.0 and tan_a == 0.0:
        u = _saturated_braking_rim(a, u0, tau, hstep, v_eval, mu_fz, cx)
    if u < 0.0:
        return -1.0
    x = w + (u / r - w) / theta
    return x if x > 0.0 else -1.0


@njit(borrowed=True)
def _linear_range_rim(a: float, u0: float, tau: float, hstep: float, v: float, tan_a: float,
                      mu_fz: float, cx: float, ca: float) -> float:
    """Rim speed of a (u - u0) + h tau + h C_x (u - v) / u = 0, or -1 outside the range.

    Times u: a u^2 + b u - h C_x v = 0, b = h tau + h C_x - a u0; its positive root is
    taken in the form without cancellation.
    """
    b = hstep * (tau + cx) - a * u0
    c = hstep * cx * v
    root = math.sqrt(b * b + 4.0 * a * c)
    u = 2.0 * c / (b + root) if b >= 0.0 else (root - b) / (2.0 * a)
    sig = (u - v) / v
    if not SLIP_MIN <= sig <= SLIP_MAX:
        return -1.0
    grip = mu_fz * (1.0 + sig)  # lambda >= 1  <=>  (mu F_z (1 + sigma))^2 >= 4 s^2
    if grip * grip < 4.0 * ((cx * sig) ** 2 + (ca * tan_a) ** 2):
        return -1.0
    return u


@njit(borrowed=True)
def _saturated_braking_rim(a: float, u0: float, tau: float, hstep: float, v: float,
                           mu_fz: float, cx: float) -> float:
    """Rim speed of a (u - u0) + h (tau - mu F_z) + h k u / (v - u) = 0, or -1.

    k = (mu F_z)^2 / (4 C_x). Times (v - u): a u^2 - B u - C = 0 with
    B = a (v + u0) - h (tau - mu F_z) + h k and C = v (h (tau - mu F_z) - a u0). The
    left side is -h k v < 0 at u = v, so one root lies below v; it is positive only if
    C < 0 (else the wheel locks), and then it is -2 C / (B + sqrt(B^2 + 4 a C)). -1 also
    where that root is outside the regime (slip clamp, lambda >= 1).
    """
    c1 = hstep * (tau - mu_fz)
    big_c = v * (c1 - a * u0)
    if big_c >= 0.0:
        return -1.0
    q = hstep * mu_fz * mu_fz / (4.0 * cx)
    big_b = a * (v + u0) - c1 + q
    u = -2.0 * big_c / (big_b + math.sqrt(big_b * big_b + 4.0 * a * big_c))
    sig = (u - v) / v
    if not SLIP_MIN <= sig < 0.0 or mu_fz * (1.0 + sig) >= -2.0 * cx * sig:  # lambda < 1
        return -1.0
    return u


@njit(borrowed=True)
def solve_spin(prm: np.ndarray, w: float, tb: float, hstep: float, v_eval: float,
               theta: float, tan_a: float, mu_fz: float, cx: float, ca: float,
               w_guess: float) -> tuple[float, float, float]:
    """Wheel speed after a substep, J (x - w) = -h (T_b + r F_x(w + theta (x - w))).

    theta = 1 is backward Euler, theta = 1/2 the implicit mid-point rule; the tire force is
    evaluated against the ground speed ``v_eval`` (the end's, or the mid-point's). In the
    tire's linear range and in saturated pure braking the root is a quadratic's
    (:func:`closed_form_root`: nearly every substep of straight-line braking above the
    slip floor); elsewhere it is :func:`newton_spin`'s.

    Returns:
        (omega', F_x, brake torque applied) [rad/s, N, N m]. Unless locked, the torque is
        ``tb`` and F_x the force that closes the wheel equation (it differs from Dugoff's
        value by the solver tolerance, or by rounding for the closed form); turning
        backwards (omega' < 0), ``tb`` opposes that turn. Locked, the torque is the one
        that stops the wheel, which is negative where the ground pulls the wheel backwards
        and the brake holds it.
    """
    # the closed form's roots turn forwards; a braked wheel turning backwards stops first
    x = closed_form_root(prm, w, tb, hstep, v_eval, theta, tan_a, mu_fz, cx, ca) \
        if w >= 0.0 or tb <= 0.0 else -1.0
    if x > 0.0:
        return x, (prm[P_JAXLE] * (w - x) / hstep - tb) / prm[P_RW], tb
    return newton_spin(prm, w, tb, hstep, v_eval, theta, tan_a, mu_fz, cx, ca, w_guess)


@njit(borrowed=True)
def newton_spin(prm: np.ndarray, w: float, tb: float, hstep: float, v_eval: float,
                theta: float, tan_a: float, mu_fz: float, cx: float, ca: float,
                w_guess: float) -> tuple[float, float, float]:
    """:func:`solve_spin`'s root anywhere, by safeguarded Newton from ``w_guess``.

    F_x grows monotonically with the wheel speed, so the residual has one root in [0, hi];
    Newton takes a bisection step whenever it leaves the bracket or stops halving the
    residual, so it always converges. A brake never drives the wheel: if the residual at
    0 is >= 0, the ground would turn the wheel backwards against its brake. The brake
    holds it at rest (locked, taking another torque) where it can, i.e. where the residual
    at 0 with the brake torque reversed is <= 0, or, turning forwards or at rest, while
    the ground moves backwards slower than the slip floor speed; else the wheel turns
    backwards with the brake opposing that (a car spun past 90 degrees, sliding
    backwards: until 2026-12-25 every such wheel was held at rest, with no brake torque
    too). A braked wheel does not pass through rest within one substep: turning forwards
    it stops at rest first, turning backwards likewise, so the brake's work keeps one
    sign.
    """
    j, r = prm[P_JAXLE], prm[P_RW]
    tol = 1e-9 * (j * abs(w) + hstep * tb) + 1e-12  # residual [N m s]: F_x error ~ tol/(h r)
    # g(hi) > 0: there the evaluated wheel speed w + theta (hi - w) exceeds the ground
    # speed, so F_x >= 0 (the last term: a wheel turning backwards at the start, theta < 1)
    hi = max(w, (2.0 * max(v_eval, 0.0) + 1.0) / (theta * r)
             + (1.0 - theta) / theta * max(-w, 0.0))
    x = min(max(w_guess, 0.0), hi) if w > 0.0 else 0.0
    g, dg, fx = _spin_residual(prm, x, w, tb, hstep, v_eval, theta, tan_a, mu_fz, cx, ca)
    if x == 0.0 and (g >= 0.0 or (w < 0.0 and tb > 0.0)):  # g is g(0) already
        g0 = max(g, 0.0)  # a braked wheel turning backwards stops at rest before forwards
    else:
        x, fx, g0 = _bracketed_newton(prm, w, tb, hstep, v_eval, theta, tan_a, mu_fz, cx, ca,
                                      0.0, hi, x, g, dg, fx, tol, x == 0.0)
    if g0 < 0.0:
        return x, (j * (w - x) / hstep - tb) / r, tb
    # held at rest, by the torque that does: where the brake can; a braked wheel that
    # turned forwards; and a wheel that turned forwards or rested while the ground moves
    # backwards slower than the slip floor speed (a stopping car's predicted end speed
    # dips below 0 in its last substep; the mid-point rule would swing a wheel there to
    # minus its speed)
    if g0 - 2.0 * hstep * tb <= tol or (tb > 0.0 and w > 0.0) or (
            w >= 0.0 and v_eval > -prm[P_V_FLOOR]):
        return 0.0, fx, j * w / hstep - r * fx
    # turned backwards, the brake torque reversed: g(lo) < 0, as the evaluated wheel speed
    # w + theta (lo - w) is below -|v| / r there (theta >= 1/2)
    lo = -(abs(w) + (2.0 * abs(v_eval) + 1.0) / (theta * r))
    g, dg, fx = _spin_residual(prm, 0.0, w, -tb, hstep, v_eval, theta, tan_a, mu_fz, cx, ca)
    x, fx, _ = _bracketed_newton(prm, w, -tb, hstep, v_eval, theta, tan_a, mu_fz, cx, ca, lo,
                                 0.0, 0.0, g, dg, fx, tol, True)
    return x, (j * (w - x) / hstep + tb) / r, tb


@njit(borrowed=True)
def _bracketed_newton(prm: np.ndarray, w: float, tb: float, hstep: float, v_eval: float,
                      theta: float, tan_a: float, mu_fz: float, cx: float, ca: float,
                      lo: float, hi: float, x: float, g: float, dg: float, fx: float,
                      tol: float, lock_checked: bool) -> tuple[float, float, float]:
    """Newton's root in [lo, hi] from x (g, dg, fx: its residual, slope and force).

    Unless ``lock_checked``, the first step to or below 0 (and a root converged onto 0)
    evaluates the residual at 0: if that is >= 0, the root is at or below 0 and the search
    stops there. Returns (x, F_x, g(0)), g(0) = -1 where the root is the search's.
    """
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
                return 0.0, fx0, g0
        if not lo < x_new < hi or abs(g) > 0.5 * g_prev:
            x_new = 0.5 * (lo + hi)  # Newton left the bracket or stalled: bisect
        g_prev = abs(g)
        x = x_new
        g, dg, fx = _spin_residual(prm, x, w, tb, hstep, v_eval, theta, tan_a, mu_fz, cx, ca)
    if x <= 1e-12 * (1.0 + abs(w)) and not lock_checked:  # converged onto 0 by bisection
        g0, _, fx0 = _spin_residual(prm, 0.0, w, tb, hstep, v_eval, theta, tan_a, mu_fz, cx, ca)
        if g0 >= 0.0:
            return 0.0, fx0, g0
    return x, fx, -1.0


@njit(borrowed=True)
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
    if mu_fz <= 0.0 or w < 0.0:  # turning backwards: it stops at rest before the ABS acts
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


@njit(borrowed=True)
def slip_dissipation(fx: float, u_mid: float, w_mid: float, r: float) -> float:
    """Power the longitudinal tire force dissipates, -F_x (u_m - r omega_m) [W].

    u_m is the contact point's mid-point speed along the wheel, omega_m the wheel's
    mid-point spin (0 for a wheel at rest, see :func:`substep`).
    """
    return -fx * (u_mid - r * w_mid)
