"""One wheel's spin over a substep: the implicit update and the ideal ABS.

J (w' - w) = -h (T_b + r F_x), solved by bracketed Newton with the Dugoff force evaluated at
the end (backward Euler, L-stable for the stiff slip dynamics at every speed) or at the
mid-point (where the slip velocity changes sign, :mod:`regen_env.integrator`). The ABS keeps
the wheel within ``vehicle.abs_adhesion_use`` of its friction (docs/model.md).
"""

from __future__ import annotations

import numpy as np

from regen_env.components import dugoff, slip_denominator, wheel_slip
from regen_env.jit import njit
from regen_env.layout import P_ABS_USE, P_JAXLE, P_RW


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


@njit(borrowed=True)
def slip_dissipation(fx: float, u_mid: float, w_mid: float, r: float) -> float:
    """Power the longitudinal tire force dissipates, -F_x (u_m - r omega_m) [W].

    u_m is the contact point's mid-point speed along the wheel, omega_m the wheel's
    mid-point spin (0 for a wheel at rest, see :func:`substep`).
    """
    return -fx * (u_mid - r * w_mid)
