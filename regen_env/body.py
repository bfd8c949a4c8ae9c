"""The body's motion over a substep: an implicit mid-point step with damper forces.

Every dissipative force on the body (the lateral tire forces, drag, rolling resistance, the
tires of wheels held at rest) is a damper -c v on the mid-point velocity v of the point it
acts on, with c >= 0, so each dissipates c v^2 >= 0 however large the substep. The
longitudinal forces of rolling wheels come from their own implicit updates
(:mod:`regen_env.wheel`).
"""

from __future__ import annotations

import numpy as np

from regen_env.components import contact_velocities, dugoff_gain, slip_denominator, slip_tangent
from regen_env.jit import njit
from regen_env.layout import (
    P_CAF,
    P_CAR,
    P_CXF,
    P_CXR,
    P_G,
    P_IZ,
    P_LF,
    P_LR,
    P_MASS,
    P_MU,
    P_SIN_GRADE,
    S_R,
    S_VX,
    S_VY,
)

LATERAL_ITERATIONS = 2
"""Fixed-point updates of the cornering gains at the mid-point slip angle (the first uses
the substep's start). Any gain >= 0 dissipates; the second update puts the lateral force
within a few percent of Dugoff's at the mid-point of a fast-growing slide."""


@njit(borrowed=True)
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


@njit(borrowed=True)
def cornering_damping(prm: np.ndarray, sigma: float, w_lat: float, u: float, mu_fz: float,
                      cx: float, ca: float) -> float:
    """Secant cornering gain c >= 0 with Dugoff's F_y = -c w_lat (eq. 7) [N s/m]."""
    den = slip_denominator(prm, u)
    return ca * dugoff_gain(sigma, slip_tangent(prm, w_lat, u), mu_fz, cx, ca) / den


@njit(borrowed=True)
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


@njit(borrowed=True)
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
