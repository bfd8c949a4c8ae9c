"""Cars put at the start of a profile: parameter row, profile rows and the state at rest.

What :meth:`regen_env.model.VehicleModel.load` (one car, from a :class:`Profile`) and
:meth:`~regen_env.model.VehicleModel.load_drawn` (the rows of a batched random draw) run;
the column layout is :mod:`regen_env.layout`, the arrays are :mod:`regen_env.kernel`'s
(which re-exports these names).
"""

from __future__ import annotations

import numpy as np

from regen_env.components import (
    allocation_bounds,
    braking_intensity,
    copy_into,
    kinetic_energy,
)
from regen_env.jit import njit
from regen_env.layout import (
    P_COS_GRADE,
    P_FROLL,
    P_G,
    P_GRADE,
    P_KAERO,
    P_MASS,
    P_MU,
    P_MU_MAX,
    P_MU_VARIES,
    P_NPTS,
    P_RW,
    P_SIN_GRADE,
    S_AX,
    S_KE0,
    S_SOC,
    S_VX,
    S_WF,
    S_WR,
)


@njit(borrowed=True)
def start_row(st: np.ndarray, prm: np.ndarray, base: np.ndarray, prof: np.ndarray,
              t_s: np.ndarray, pedal_mm: np.ndarray, steer_rad: np.ndarray,
              mu_pts: np.ndarray, conditions: np.ndarray) -> None:
    """Put one car at rest on the pedal at the start of a profile (``VehicleModel.load``).

    ``conditions``: v0 [m/s], mu, grade [rad], payload [kg], cos and sin of the grade
    (NumPy's, as the parameter row always held), initial SoC. ``steer_rad`` empty: no
    steering; ``mu_pts`` empty: mu constant (else mu at each breakpoint, from
    ``conditions``' mu at t = 0).
    """
    v0, mu, grade, load = conditions[0], conditions[1], conditions[2], conditions[3]
    copy_into(prm, base)
    prm[P_MASS] += load  # payload at the CG: same l_f, l_r, h; yaw inertia unchanged
    n = t_s.size
    prm[P_MU], prm[P_GRADE], prm[P_NPTS] = mu, grade, n
    prm[P_COS_GRADE], prm[P_SIN_GRADE] = conditions[4], conditions[5]
    prm[P_MU_VARIES], prm[P_MU_MAX] = (1.0 if mu_pts.size else 0.0), mu
    for i in range(mu_pts.size):  # (no ndarray.max: a borrowed function cannot allocate)
        prm[P_MU_MAX] = max(prm[P_MU_MAX], mu_pts[i])
    for k in range(prof.shape[1]):  # the last breakpoint held beyond the end
        i = min(k, n - 1)
        prof[0, k], prof[1, k] = t_s[i], pedal_mm[i]
        prof[2, k] = steer_rad[i] if steer_rad.size else 0.0
        prof[3, k] = mu_pts[i] if mu_pts.size else mu
    st[:] = 0.0
    st[S_VX] = v0
    st[S_WF] = st[S_WR] = v0 / prm[P_RW]  # free rolling: zero slip
    st[S_SOC] = conditions[6]
    st[S_KE0] = kinetic_energy(st, prm)
    # Deceleration estimate for the first substep's predictions (later: the last one's
    # forces, integrator.substep): the intensity the allocator applies, not the pedal's,
    # and the same resistances and grade. Above the road's grip the pedal's would predict
    # an end speed the car cannot reach (at 80 mm, 13.8 against 7.5 m/s2 on mu 0.9), the
    # wheels would be solved against it, and a slow car's front wheel locked.
    g = prm[P_G]
    z0 = allocation_bounds(prm, braking_intensity(pedal_mm[0]))[2]
    st[S_AX] = -(z0 * g + prm[P_FROLL] * g * prm[P_COS_GRADE] + g * prm[P_SIN_GRADE]
                 + prm[P_KAERO] * v0 * v0 / prm[P_MASS])


@njit(borrowed=True)
def start_rows(state: np.ndarray, params: np.ndarray, base: np.ndarray, profile: np.ndarray,
               rows: np.ndarray, t_s: np.ndarray, pedal_mm: np.ndarray, sizes: np.ndarray,
               steer_rad: np.ndarray, mu_pts: np.ndarray, mu_varies: np.ndarray,
               conditions: np.ndarray) -> None:
    """:func:`start_row` for the cars ``rows`` (``VehicleModel.load_drawn``).

    Car ``rows[j]`` starts on the first ``sizes[j]`` breakpoints of row j of ``t_s``,
    ``pedal_mm`` and, where ``mu_varies[j]``, ``mu_pts``, with ``conditions[j]``.
    """
    for j in range(rows.size):
        b, n = rows[j], sizes[j]
        start_row(state[b], params[b], base, profile[b], t_s[j, :n], pedal_mm[j, :n],
                  steer_rad, mu_pts[j, :n if mu_varies[j] else 0], conditions[j])
