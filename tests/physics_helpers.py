"""Helpers of the physics tests: the paper's car, batched episodes, ledger checks.

Geometry is the paper's Table 1 (l_f = 1.09 m, l_r = 1.07 m, L = 2.16 m, h = 0.627 m,
m = 1623 kg, r = 0.327 m, J = 0.563 kg m^2 per wheel).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from regen_env import kernel as K
from regen_env.info import ledger_dict
from regen_env.model import SubstepTrace, VehicleModel
from regen_env.overrides import with_overrides
from regen_env.params import get_preset
from regen_env.profiles import Profile, paper_profile, random_profile

LF, LR, H = 1.09, 1.07, 0.627
WB = LF + LR  # 2.16 m
N_LEVELS = 225
TOP = N_LEVELS - 1
SINKS = K.LEDGER_KEYS[2:]
PAPER = get_preset("paper")
NO_RESISTANCE = {"vehicle.drag_coefficient": 0.0, "vehicle.rolling_resistance_coeff": 0.0}
NON_EMERGENCY = ("ramp_hold", "press_release", "creep")
M, R_W, J_W, G = 1623.0, 0.327, 0.563, 9.81


# --- helpers ------------------------------------------------------------------------------
@functools.cache
def _model(overrides: tuple, max_level_step: int | None) -> VehicleModel:
    return VehicleModel(with_overrides(PAPER, dict(overrides)), N_LEVELS, max_level_step)


def model_for(params: dict | None = None, max_level_step: int | None = 3) -> VehicleModel:
    return _model(tuple(sorted((params or {}).items())), max_level_step)


@dataclass
class Episode:
    """Arrays of one batched episode; index 0 of state/obs/applied is the reset."""

    model: VehicleModel
    params: np.ndarray  # (B, N_PARAM)
    state: np.ndarray  # (K + 1, B, N_STATE)
    out: np.ndarray  # (K, B, N_OUT)
    obs: np.ndarray  # (K + 1, B, N_OBS)
    applied: np.ndarray  # (K + 1, B)
    trace: SubstepTrace | None = None  # every substep, if asked for

    def ledger(self, k: int = -1) -> dict:
        return ledger_dict(self.out[k, :, K.O_LEDGER:])


def run_episode(model: VehicleModel, profiles: list[Profile], commands=0,
                max_steps: int = 80, extra_steps: int = 0, trace: bool = False) -> Episode:
    """Step a batch until every car has stopped or reached the end of its profile.

    ``commands``: an int, or an array (K,) or (K, B) of levels, cycled if too short.
    ``max_steps`` caps the episode (a shorter one is not an error); ``extra_steps`` more
    steps follow the end, to see that an ended car stays as it is.
    """
    b = model.new_batch(len(profiles), max(p.t_s.size for p in profiles))
    for i, p in enumerate(profiles):
        model.load(b, i, p)
    model.observe(b)
    cmd = np.asarray(commands, dtype=np.int64)
    rec = model.new_trace(len(profiles), 20000) if trace else None
    states, outs, obs, applied = [b.state.copy()], [], [b.obs.copy()], [b.applied.copy()]
    k, left = 0, None
    while k < max_steps and left != 0:
        b.command[:] = cmd if cmd.ndim == 0 else cmd[k % cmd.shape[0]]
        model.step(b, rec)
        states.append(b.state.copy())
        outs.append(b.out.copy())
        obs.append(b.obs.copy())
        applied.append(b.applied.copy())
        k += 1
        if left is not None:
            left -= 1
        elif np.all((b.out[:, K.O_STOPPED] > 0) | (b.out[:, K.O_TRUNC] > 0)):
            left = extra_steps
    return Episode(model, b.params.copy(), np.array(states), np.array(outs), np.array(obs),
                   np.array(applied), rec)


def profile(name: str, t_s, pedal_mm, **kw) -> Profile:
    return Profile(name, np.asarray(t_s, float), np.asarray(pedal_mm, float), **kw)


def given_up_kj(ledger: dict) -> np.ndarray:
    return np.asarray(ledger["kinetic_kj"]) + np.asarray(ledger["potential_kj"])


def own_closure_kj(ledger: dict) -> np.ndarray:
    """Energy given up minus the 7 sinks, recomputed from the top-level keys."""
    return given_up_kj(ledger) - sum(np.asarray(ledger[k]) for k in SINKS)


def assert_ledger_closes(ledger: dict) -> None:
    given = given_up_kj(ledger)
    tol = 1e-3 * np.abs(given) + 1e-9  # docs/model.md: 0.1 % of the energy given up
    own = own_closure_kj(ledger)
    assert np.all(np.abs(own) <= tol), f"closure {own} vs given up {given}"
    reported = np.asarray(ledger["detail"]["closure_error_kj"])
    assert np.all(np.abs(reported) <= tol)
    assert np.allclose(reported, own, rtol=0, atol=1e-9)


def u_oc(soc: np.ndarray) -> np.ndarray:
    bat = PAPER.battery
    return np.interp(soc, bat.soc_points, bat.open_circuit_voltage_v)


def z_peak(p: Profile) -> float:
    return K.braking_intensity(float(np.max(p.pedal_mm)))


def non_emergency_profiles(per_family: int, seed: int) -> list[Profile]:
    return [random_profile(np.random.default_rng([seed, i]), family=f)
            for f in NON_EMERGENCY for i in range(per_family)]


PAPER_PROFILES = [paper_profile(i) for i in (1, 2, 3)]


