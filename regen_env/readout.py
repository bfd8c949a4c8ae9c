"""What the kernel reports of a car: its observation and its cumulative energy ledger."""

from __future__ import annotations

import math

import numpy as np

from regen_env.components import (
    braking_intensity,
    contact_velocities,
    kinetic_energy,
    planar_speed,
    profile_at,
    road_mu,
    wheel_slip,
)
from regen_env.jit import njit
from regen_env.layout import (
    DETAIL_COLUMNS,
    L_POT,
    LG_CLOSURE,
    LG_DETAIL,
    LG_KINETIC,
    LG_POTENTIAL,
    LG_SINKS,
    OBS_DEMAND,
    OBS_GRADE,
    OBS_LEVEL,
    OBS_LIM_F,
    OBS_LIM_R,
    OBS_MU,
    OBS_PEDAL,
    OBS_PEDAL_RATE,
    OBS_SLIP_F,
    OBS_SLIP_R,
    OBS_SOC,
    OBS_T,
    OBS_V,
    OBS_Z,
    P_DT_CTRL,
    P_G,
    P_GRADE,
    P_LF,
    P_LR,
    P_MASS,
    P_NLEV,
    P_NPTS,
    P_RW,
    S_KE0,
    S_R,
    S_SOC,
    S_T,
    S_VX,
    S_VY,
    S_WF,
    S_WR,
    SINK_COLUMNS,
    V_MAX_OBS,
)
from regen_env.powertrain import wheel_torque_limits


@njit(borrowed=True)
def observe_row(st: np.ndarray, level: int, prm: np.ndarray, profile: np.ndarray,
                tables: np.ndarray, obs: np.ndarray) -> None:
    """Write the causal observation of one car (no future pedal)."""
    n = int(prm[P_NPTS])
    t = st[S_T]
    dtc = prm[P_DT_CTRL]
    x = min(max(profile_at(profile, n, 1, t), 0.0), 80.0)
    x_prev = min(max(profile_at(profile, n, 1, t - dtc), 0.0), 80.0)
    z = braking_intensity(x)
    delta = profile_at(profile, n, 2, t)
    cd, sd = (math.cos(delta), math.sin(delta)) if delta != 0.0 else (1.0, 0.0)
    uf, _, ur, _ = contact_velocities(st[S_VX], st[S_VY], st[S_R], cd, sd, prm[P_LF], prm[P_LR])
    lim_f, lim_r = wheel_torque_limits(prm, st[S_WF], st[S_WR])
    obs[OBS_V] = min(planar_speed(st), V_MAX_OBS)
    obs[OBS_PEDAL] = x
    obs[OBS_PEDAL_RATE] = (x - x_prev) / dtc  # backward difference: causal and bounded
    obs[OBS_DEMAND] = prm[P_MASS] * z * prm[P_G] * prm[P_RW]
    obs[OBS_Z] = z
    obs[OBS_LEVEL] = level / (prm[P_NLEV] - 1)
    obs[OBS_T] = t
    obs[OBS_MU] = road_mu(prm, profile, n, t)
    obs[OBS_SLIP_F] = wheel_slip(prm, st[S_WF], uf)[0]
    obs[OBS_SLIP_R] = wheel_slip(prm, st[S_WR], ur)[0]
    obs[OBS_SOC] = min(max(st[S_SOC], 0.0), 1.0)
    obs[OBS_GRADE] = prm[P_GRADE]
    obs[OBS_LIM_F] = lim_f
    obs[OBS_LIM_R] = lim_r


@njit(borrowed=True)
def ledger_row(st: np.ndarray, prm: np.ndarray, dest: np.ndarray) -> None:
    """Write the cumulative ledger of one car in kJ (LEDGER_KEYS, then LEDGER_DETAIL_KEYS).

    The energy given up comes from the state (kinetic energy at reset minus now, and the
    height change), the sinks from the integrated flows: so the closure error is a check.
    """
    kin = (st[S_KE0] - kinetic_energy(st, prm)) * 1e-3
    dest[LG_KINETIC] = kin
    dest[LG_POTENTIAL] = st[L_POT] * 1e-3
    total = 0.0
    for i in range(len(SINK_COLUMNS)):  # a sink's front and rear columns sum to it
        col, pair = SINK_COLUMNS[i]
        dest[LG_SINKS + i] = (st[col] + (st[pair] if pair >= 0 else 0.0)) * 1e-3
        total += dest[LG_SINKS + i]
    for i in range(len(DETAIL_COLUMNS)):
        dest[LG_DETAIL + i] = st[DETAIL_COLUMNS[i]] * 1e-3
    dest[LG_CLOSURE] = kin + dest[LG_POTENTIAL] - total


@njit(borrowed=True)
def ledgers(state: np.ndarray, params: np.ndarray, dest: np.ndarray) -> None:
    """Ledger rows of a batch into dest (B, N_LEDGER)."""
    for b in range(state.shape[0]):
        ledger_row(state[b], params[b], dest[b])


@njit()
def kinetic_energies(state: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Kinetic energy of every car of the batch [J]. Shape: (B,)."""
    out = np.empty(state.shape[0])
    for b in range(state.shape[0]):
        out[b] = kinetic_energy(state[b], params[b])
    return out


@njit(borrowed=True)
def observe(state: np.ndarray, applied: np.ndarray, params: np.ndarray, profile: np.ndarray,
            tables: np.ndarray, obs: np.ndarray) -> None:
    """Observation of every car of the batch (used at reset)."""
    for b in range(state.shape[0]):
        observe_row(state[b], applied[b], params[b], profile[b], tables, obs[b])
