"""Chassis and tire equations of the model, one function each (eq. 1-19 of the paper).

Pedal map (eq. 1-2), the ECE R13-H bounds on the front share beta (eq. 9-19), the Dugoff
tire (eq. 6-8), the axle loads with load transfer, and the wheels' contact-point
kinematics. Pure numba functions of scalars and parameter rows (columns in
:mod:`regen_env.layout`); the integrator (:mod:`regen_env.integrator`) composes them.
"""

from __future__ import annotations

import math

import numpy as np

from regen_env.jit import njit
from regen_env.layout import (
    P_ABS_USE,
    P_COS_GRADE,
    P_G,
    P_H,
    P_IZ,
    P_JAXLE,
    P_LF,
    P_LR,
    P_MASS,
    P_MU,
    P_MU_VARIES,
    P_RW,
    P_SIN_GRADE,
    P_V_FLOOR,
    S_R,
    S_VX,
    S_VY,
    S_WF,
    S_WR,
    SLIP_MAX,
    SLIP_MIN,
)


# --- eq. 1-2: pedal ---------------------------------------------------------------------
@njit(borrowed=True)
def braking_intensity(pedal_mm: float) -> float:
    """Deceleration demand z [g] from the pedal stroke (eq. 1, 2); stroke clamped to [0, 80]."""
    x = min(max(pedal_mm, 0.0), 80.0)
    if x <= 20.0:
        return 0.01 * x
    return 0.02 * x - 0.2


SHORT_TABLE = 8
"""Tables of at most this many points are searched by walking from the start."""


@njit(borrowed=True)
def copy_into(dst: np.ndarray, src: np.ndarray) -> None:
    """dst[:] = src for 1-d arrays, element by element.

    A slice assignment may need a temporary copy, which a borrowed function cannot allocate.
    """
    for i in range(dst.size):
        dst[i] = src[i]


@njit(borrowed=True)
def segment_index(xs: np.ndarray, n: int, x: float) -> int:
    """Index k of the segment [xs[k], xs[k+1]) holding x, for sorted xs[:n] (n >= 2).

    ``np.searchsorted(xs[:n], x, side="right") - 1`` clamped to [0, n - 2], found from the
    guess that even spacing gives (exact for the generator's evenly sampled profiles and
    the generated efficiency maps' axes) and a walk from it: the physics looks the pedal up
    twice a substep and each map axis once, where a bisection's unpredictable branches cost
    more than the walk (docs/speed.md).
    """
    i = 0
    x0, x1 = xs[0], xs[n - 1]
    if n > SHORT_TABLE and x0 <= x <= x1 and x0 < x1:  # a short table is walked from 0
        i = min(max(int((x - x0) / (x1 - x0) * (n - 1)), 0), n - 2)
    while i > 0 and xs[i] > x:
        i -= 1
    while i < n - 2 and xs[i + 1] <= x:
        i += 1
    return i


@njit(borrowed=True)
def profile_at(profile: np.ndarray, n: int, row: int, t: float) -> float:
    """Linear interpolation of profile row ``row`` at time t, held beyond the ends."""
    ts = profile[0]
    if t <= ts[0]:
        return profile[row, 0]
    if t >= ts[n - 1]:
        return profile[row, n - 1]
    k = segment_index(ts, n, t)
    w = (t - ts[k]) / (ts[k + 1] - ts[k])
    return profile[row, k] + w * (profile[row, k + 1] - profile[row, k])


@njit(borrowed=True)
def road_mu(prm: np.ndarray, profile: np.ndarray, n: int, t: float) -> float:
    """The road's friction coefficient at time t: the profile's row 3 where it varies.

    A profile with a ``mu_points`` row sets ``P_MU_VARIES``; the integrator then writes
    this into ``P_MU`` at each substep's mid-point, so every equation reads the present mu.
    """
    return profile_at(profile, n, 3, t) if prm[P_MU_VARIES] != 0.0 else prm[P_MU]


# --- eq. 9-19: ECE R13-H bounds on beta ------------------------------------------------
@njit(borrowed=True)
def ece_band(z: float, mu: float, cos_grade: float, lf: float, lr: float,
             h: float) -> tuple[float, float]:
    """The band [lo, hi] of front shares eq. 9-19 allow at intensity z (lo > hi: empty).

    Adhesion use k_f = beta z L / (l_r cos a + z h), k_r = (1 - beta) z L / (l_f cos a - z h)
    (eq. 13-14).
    """
    lo, hi = 0.0, 1.0
    if z <= 0.0:
        return lo, hi
    wb = lf + lr
    c = cos_grade
    front = lr * c + z * h
    rear = lf * c - z * h
    if 0.15 <= z <= 0.8:  # eq. 9, k_f >= k_r; F_zf + F_zr = m g cos a, hence L cos a
        lo = max(lo, front / (wb * c))
    if 0.1 <= z <= 0.61:
        hi = min(hi, (z + 0.04) * front / (0.7 * z * wb))  # eq. 11
        lo = max(lo, 1.0 - (z + 0.04) * rear / (0.7 * z * wb))  # eq. 12
    hi = min(hi, mu * front / (z * wb))  # eq. 19, front adhesion below mu
    # Ours: eq. 19 mirrored for the rear axle (k_r <= mu). Without it, above z = 0.8 (where
    # eq. 9 ends) a low front command would put everything on the rear and lock it.
    lo = max(lo, 1.0 - mu * rear / (z * wb))
    return lo, hi


@njit(borrowed=True)
def ece_beta_bounds(z: float, mu: float, cos_grade: float, lf: float, lr: float,
                    h: float) -> tuple[float, float, float]:
    """Bounds [lo, hi] on the front share beta, and the intensity z_applied they hold for.

    Where the band of eq. 9-19 is not empty, it is returned with z_applied = z. It is empty
    exactly when z > mu cos a: no split keeps both axles within the road's friction (the
    two adhesion bounds cross there; eq. 9-12 alone always overlap for cos a >= 0.7), or
    when z h > l_f cos a, past the tipping point where the rear axle's load is gone. The
    demand is then limited to what the road allows, z_applied = min(mu cos a,
    l_f cos a / h) (ours, the second: a car with its weight forward and a high grip
    would otherwise be asked for more than its front axle can take, with beta > 1 and a
    negative rear torque), and the band is the single split that loads both axles
    equally, the ideal distribution beta = (l_r cos a + z h) / (L cos a) <= 1: it meets
    eq. 9 with equality and eq. 11-12 for cos a >= 0.7 (docs: "Braking at the adhesion
    limit").

    Returns:
        (lo, hi, z_applied), lo <= hi.
    """
    lo, hi = ece_band(z, mu, cos_grade, lf, lr, h)
    if lo <= hi:
        return lo, hi, z
    z_road = min(mu * cos_grade, z, lf * cos_grade / h)
    beta = (lr * cos_grade + z_road * h) / ((lf + lr) * cos_grade)
    return beta, beta, z_road


@njit(borrowed=True)
def allocation_bounds(prm: np.ndarray, z: float) -> tuple[float, float, float]:
    """The allocator's band and applied intensity at demand z (:func:`ece_beta_bounds`).

    The adhesion bounds (eq. 19 and its rear twin) use the friction a wheel may use, the
    ABS's share of mu (``vehicle.abs_adhesion_use``; mu itself without an ABS): a Dugoff
    tire gives the whole of mu F_z only locked, so a split the band allows never needs the
    ABS on a steady road, and a demand above what the road gives is limited to it.
    """
    return ece_beta_bounds(z, prm[P_MU] * prm[P_ABS_USE], prm[P_COS_GRADE], prm[P_LF],
                           prm[P_LR], prm[P_H])


# --- eq. 6-8: Dugoff tire --------------------------------------------------------------
@njit(borrowed=True)
def _dugoff_lambda(sigma: float, tan_alpha: float, mu_fz: float, cx: float,
                   ca: float) -> float:
    """Lambda of eq. 8 (infinite at zero slip: the linear range)."""
    s = math.sqrt((cx * sigma) ** 2 + (ca * tan_alpha) ** 2)
    return mu_fz * (1.0 + sigma) / (2.0 * s) if s >= 1e-12 else math.inf


@njit(borrowed=True)
def dugoff_gain(sigma: float, tan_alpha: float, mu_fz: float, cx: float,
                ca: float) -> float:
    """f(lambda) / (1 + sigma) of eq. 6-8: F_x = C_x sigma g, F_y = C_alpha tan(alpha) g."""
    if mu_fz <= 0.0:
        return 0.0  # no load, no grip
    lam = _dugoff_lambda(sigma, tan_alpha, mu_fz, cx, ca)
    return (1.0 if lam >= 1.0 else (2.0 - lam) * lam) / (1.0 + sigma)


@njit(borrowed=True)
def dugoff(sigma: float, tan_alpha: float, mu_fz: float, cx: float,
           ca: float) -> tuple[float, float, float]:
    """Dugoff combined-slip forces of one axle (eq. 6-8).

    Args:
        sigma: longitudinal slip (r omega - v) / v, negative when braking, in (-1, 1].
        tan_alpha: tangent of the slip angle.
        mu_fz: friction times normal load [N].
        cx: longitudinal stiffness [N].
        ca: cornering stiffness [N/rad].

    Returns:
        (F_x, F_y, dF_x/dsigma) [N, N, N]; |F| <= mu F_z always, and each component has the
        sign of its slip, so the force opposes the contact patch's sliding velocity.
    """
    p = 1.0 + sigma
    a = cx * sigma
    b = ca * tan_alpha
    s = math.sqrt(a * a + b * b)
    if s < 1e-12 or mu_fz <= 0.0:  # zero slip: no force; zero load: no grip
        return 0.0, 0.0, cx if mu_fz > 0.0 else 0.0
    lam = mu_fz * p / (2.0 * s)  # eq. 8, as _dugoff_lambda (inline: the solver's hot path)
    if lam >= 1.0:
        return a / p, b / p, cx / (p * p)
    f = (2.0 - lam) * lam
    dlam = 0.5 * mu_fz * (s - p * cx * a / s) / (s * s)
    return a / p * f, b / p * f, cx / (p * p) * f + a / p * (2.0 - 2.0 * lam) * dlam


@njit(borrowed=True)
def slip_denominator(prm: np.ndarray, v_wheel: float) -> float:
    """|v| of a wheel's ground speed, floored at ``slip_speed_floor_mps`` [m/s].

    The magnitude keeps the slip's sign meaning "wheel faster than the ground" when the
    contact point moves backwards (a sliding or spinning car), so the tire force still
    opposes the sliding velocity.
    """
    return max(abs(v_wheel), prm[P_V_FLOOR])


@njit(borrowed=True)
def wheel_slip(prm: np.ndarray, w: float, v_wheel: float) -> tuple[float, float]:
    """Clamped slip (r omega - v) / max(|v|, floor) of a wheel, and d(slip)/d(omega).

    Outside the clamp [SLIP_MIN, SLIP_MAX] the derivative is zero.
    """
    den = slip_denominator(prm, v_wheel)
    raw = (prm[P_RW] * w - v_wheel) / den
    if raw < SLIP_MIN:
        return SLIP_MIN, 0.0
    if raw > SLIP_MAX:
        return SLIP_MAX, 0.0
    return raw, prm[P_RW] / den


@njit(borrowed=True)
def slip_tangent(prm: np.ndarray, v_lateral: float, v_wheel: float) -> float:
    """tan(alpha) of a wheel from its contact point's velocity in the wheel frame.

    alpha = -atan(v_lateral / |v_wheel|): the exact kinematic slip angle, folded into
    (-90, 90) degrees when the contact point moves backwards, with |v_wheel| floored as the
    slip's denominator is. (The small-angle form delta - (v_y + l_f r) / v_x changes sign
    beyond 90 degrees and then pushes a sliding car further sideways.)
    """
    return -v_lateral / slip_denominator(prm, v_wheel)


# --- kinematics and loads -------------------------------------------------------------------
@njit(borrowed=True)
def contact_velocities(vx: float, vy: float, r: float, cd: float, sd: float, lf: float,
                       lr: float) -> tuple[float, float, float, float]:
    """Contact-point velocities in each wheel's frame: (u_f, w_f, u_r, w_r) [m/s].

    u along the wheel's heading, w across it; the front wheel is steered by delta
    (cd = cos delta, sd = sin delta).
    """
    vyf = vy + lf * r
    return vx * cd + vyf * sd, -vx * sd + vyf * cd, vx, vy - lr * r


@njit(borrowed=True)
def planar_speed(st: np.ndarray) -> float:
    """Speed of the centre of gravity in the road plane, sqrt(v_x^2 + v_y^2) [m/s]."""
    return math.sqrt(st[S_VX] * st[S_VX] + st[S_VY] * st[S_VY])


@njit(borrowed=True)
def normal_loads(prm: np.ndarray, ax: float) -> tuple[float, float]:
    """Axle loads [N] with longitudinal load transfer, floored at zero.

    Moments about the contact patches (alpha > 0 uphill, a_x the acceleration along the
    body's x axis, negative when braking): F_zf = m (g l_r cos a - (a_x + g sin a) h) / L,
    F_zr = m (g l_f cos a + (a_x + g sin a) h) / L.
    """
    m, g, h, wb = prm[P_MASS], prm[P_G], prm[P_H], prm[P_LF] + prm[P_LR]
    transfer = (ax + g * prm[P_SIN_GRADE]) * h
    c = prm[P_COS_GRADE]
    return (max(m * (g * prm[P_LR] * c - transfer) / wb, 0.0),
            max(m * (g * prm[P_LF] * c + transfer) / wb, 0.0))


@njit(borrowed=True)
def kinetic_energy(st: np.ndarray, prm: np.ndarray) -> float:
    """Translational, yaw and wheel-spin kinetic energy [J]."""
    return 0.5 * (prm[P_MASS] * (st[S_VX] ** 2 + st[S_VY] ** 2) + prm[P_IZ] * st[S_R] ** 2
                  + prm[P_JAXLE] * (st[S_WF] ** 2 + st[S_WR] ** 2))
