"""Physics tests: every equation of the kernel against a hand calculation, and invariants.

Geometry is the paper's Table 1 (l_f = 1.09 m, l_r = 1.07 m, L = 2.16 m, h = 0.627 m,
m = 1623 kg, r = 0.327 m, J = 0.563 kg m^2 per wheel). Hand calculations are written out
in comments; the expected numbers are typed in, never recomputed with the code under test.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from regen_env import kernel as K
from regen_env.env import observation_bounds
from regen_env.model import SubstepTrace, VehicleModel, ledger_dict
from regen_env.motor_map import (
    CSV_CORNER,
    EfficiencyMap,
    load_efficiency_map,
    loss_model_map,
    save_efficiency_map,
)
from regen_env.overrides import with_overrides
from regen_env.params import MotorParams, get_preset
from regen_env.profiles import Profile, paper_profile, random_profile, random_profiles

LF, LR, H = 1.09, 1.07, 0.627
WB = LF + LR  # 2.16 m
N_LEVELS = 225
TOP = N_LEVELS - 1
SINKS = K.LEDGER_KEYS[2:]
PAPER = get_preset("paper")
NO_RESISTANCE = {"vehicle.drag_coefficient": 0.0, "vehicle.rolling_resistance_coeff": 0.0}
NON_EMERGENCY = ("ramp_hold", "press_release", "creep")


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


# --- 1. eq. 1: pedal map ------------------------------------------------------------------
@pytest.mark.parametrize(("stroke_mm", "z"), [
    (0.0, 0.0),
    (10.0, 0.10),  # 0.01 * 10
    (20.0, 0.20),  # both branches: 0.01 * 20 = 0.02 * 20 - 0.2
    (30.0, 0.40),  # 0.02 * 30 - 0.2
    (50.0, 0.80),  # 0.02 * 50 - 0.2
    (80.0, 1.40),  # 0.02 * 80 - 0.2
    (-5.0, 0.0),  # clamped to 0 mm
    (100.0, 1.40),  # clamped to 80 mm
])
def test_braking_intensity_eq1(stroke_mm: float, z: float) -> None:
    assert K.braking_intensity(stroke_mm) == pytest.approx(z, abs=1e-12)


def test_braking_intensity_is_continuous_and_monotone() -> None:
    x = np.linspace(-10.0, 100.0, 2201)
    zs = np.array([K.braking_intensity(v) for v in x])
    assert np.all(np.diff(zs) >= 0.0)
    assert np.max(np.abs(np.diff(zs))) <= 0.02 * 0.05 + 1e-12  # slope <= 0.02 / mm
    assert K.braking_intensity(20.0 - 1e-9) == pytest.approx(K.braking_intensity(20.0 + 1e-9))


# --- 2. eq. 9-19: ECE R13-H bounds --------------------------------------------------------
# Level ground (cos a = 1), z h and the axle terms:
#   z = 0.3: front = l_r + z h = 1.07 + 0.1881 = 1.2581, rear = l_f - z h = 0.9019
#     eq. 9:  1.2581 / 2.16 = 0.582454
#     eq. 11: 0.34 * 1.2581 / (0.7 * 0.3 * 2.16) = 0.427754 / 0.4536 = 0.943020
#     eq. 12: 1 - 0.34 * 0.9019 / 0.4536 = 1 - 0.676027 = 0.323973
#     eq. 19: mu 1.2581 / 0.648 -> 1.747361 (mu 0.9, no effect), 0.873681 (mu 0.45)
#   z = 0.5: front = 1.3835, rear = 0.7765
#     eq. 9:  1.3835 / 2.16 = 0.640509; eq. 11: 0.54 * 1.3835 / 0.756 = 0.988214
#     eq. 12: 1 - 0.54 * 0.7765 / 0.756 = 0.445357; eq. 19: 0.6 * 1.3835 / 1.08 = 0.768611
#   z = 0.7: front = 1.5089; eq. 9: 0.698565; eq. 19 (mu 0.9): 1.35801 / 1.512 = 0.898155
#     (eq. 11-12 out of range; eq. 12 would give 0.54477 < eq. 9, eq. 11 1.05497 > 1)
#   z = 0.9: front = 1.6343; eq. 19 (mu 1.0): 1.6343 / 1.944 = 0.840689; eq. 9 out of range
#     (it would give lo = 0.756620); rear adhesion (ours, k_r <= mu):
#     1 - 1.0 * (1.09 - 0.5643) / 1.944 = 0.729578
#   z = 0.12: eq. 9 out of range (it would give 1.14524 / 2.16 = 0.530204); rear = 1.01476
#     eq. 12: 1 - 0.16 * 1.01476 / 0.18144 = 0.105150; eq. 11: 1.009911 > 1 (clipped to 1)
#   z = 0.14: eq. 11: 0.18 * 1.15778 / 0.21168 = 0.984507; eq. 12: 1 - 0.18 * 1.00222 / 0.21168
#     = 0.147772
#   z = 0.15 (eq. 9 starts, inclusive): lo = 1.16405 / 2.16 = 0.538912 (eq. 12 gives only
#     1 - 0.19 * 0.99595 / 0.2268 = 0.165650), hi = eq. 11 = 0.19 * 1.16405 / 0.2268 = 0.975174;
#     just below, z = 0.1499: eq. 12 only, 1 - 0.1899 * 0.996013 / 0.226649 = 0.165481,
#     hi = 0.1899 * 1.163987 / 0.226649 = 0.975259
#   z = 0.05: only eq. 19 and the rear adhesion bound (ours, k_r <= mu: beta >= 1 - mu (l_f -
#     z h) / (z L)), neither active for mu 0.9 (9.18 and -7.82)
#   The rear adhesion bound stays below lo for every other case above (e.g. z = 0.3, mu 0.45:
#     1 - 0.45 * 0.9019 / 0.648 = 0.373681).
@pytest.mark.parametrize(("z", "mu", "lo", "hi"), [
    (0.0, 0.9, 0.0, 1.0),
    (0.05, 0.9, 0.0, 1.0),
    (0.12, 0.9, 0.105150, 1.0),
    (0.14, 0.9, 0.147772, 0.984507),
    (0.1499, 0.9, 0.165481, 0.975259),
    (0.15, 0.9, 0.538912, 0.975174),
    (0.3, 0.9, 0.582454, 0.943020),
    (0.3, 0.45, 0.582454, 0.873681),
    (0.5, 0.9, 0.640509, 0.988214),
    (0.5, 0.6, 0.640509, 0.768611),
    (0.7, 0.9, 0.698565, 0.898155),
    (0.9, 1.0, 0.729578, 0.840689),
])
def test_ece_bounds_level_ground(z: float, mu: float, lo: float, hi: float) -> None:
    got_lo, got_hi, z_applied = K.ece_beta_bounds(z, mu, 1.0, LF, LR, H)
    assert z_applied == z  # a band exists: the demand is applied as it is
    assert got_lo == pytest.approx(lo, abs=2e-6)
    assert got_hi == pytest.approx(hi, abs=2e-6)
    assert K.ece_band(z, mu, 1.0, LF, LR, H) == (got_lo, got_hi)


def _spec_bounds(z: float, mu: float, c: float) -> tuple[float, float]:
    """eq. 9-19 (docs/model.md) written out again, eq. 9 in the implemented /(L cos a) form."""
    front, rear = LR * c + z * H, LF * c - z * H
    lo, hi = 0.0, 1.0
    if 0.15 <= z <= 0.8:
        lo = max(lo, front / (WB * c))
    if 0.1 <= z <= 0.61:
        hi = min(hi, (z + 0.04) * front / (0.7 * z * WB))
        lo = max(lo, 1.0 - (z + 0.04) * rear / (0.7 * z * WB))
    if z > 0:
        hi = min(hi, mu * front / (z * WB))
        lo = max(lo, 1.0 - mu * rear / (z * WB))  # ours: rear adhesion, k_r <= mu
    return lo, hi


def test_ece_bounds_on_a_grade() -> None:
    # cos(0.05) = 0.99875026; z = 0.3: front = 1.07 c + 0.1881 = 1.25676278,
    # rear = 1.09 c - 0.1881 = 0.90053778.
    # eq. 9 as implemented: beta >= (l_r c + z h) / (L c) = 1.25676278 / 2.15730056 = 0.582563
    # (k_f = k_r with F_zf + F_zr = m g cos a); the paper's /L form would give 1.25676278 / 2.16
    # = 0.581835, identical only on level ground. We test the implemented (derived) form.
    # eq. 11: 0.34 * 1.25676278 / 0.4536 = 0.942018; eq. 12: 1 - 0.34 * 0.90053778 / 0.4536
    # = 0.324994 (below eq. 9); eq. 19 (mu 0.9): 1.7455, no effect.
    c = math.cos(0.05)
    lo, hi, z_applied = K.ece_beta_bounds(0.3, 0.9, c, LF, LR, H)
    assert z_applied == 0.3
    assert lo == pytest.approx(0.582563, abs=2e-6)
    assert abs(lo - 0.581835) > 5e-4  # not the /L form
    assert hi == pytest.approx(0.942018, abs=2e-6)
    for grade in (0.05, -0.3, 0.3):
        c = math.cos(grade)
        for z in np.linspace(0.01, 1.4, 140):
            for mu in (0.3, 0.6, 1.0):
                exp_lo, exp_hi = _spec_bounds(float(z), mu, c)
                got_lo, got_hi, z_app = K.ece_beta_bounds(float(z), mu, c, LF, LR, H)
                if exp_lo <= exp_hi:
                    assert z_app == z
                    assert got_lo == pytest.approx(exp_lo) and got_hi == pytest.approx(exp_hi)
                else:  # empty exactly above the road's limit; the ideal split at mu cos a
                    assert z > mu * c
                    assert z_app == pytest.approx(mu * c)
                    assert got_lo == got_hi == pytest.approx((LR * c + z_app * H) / (WB * c))


@pytest.mark.parametrize(("z", "mu", "beta"), [
    # z = 0.3 > mu = 0.2: eq. 19 would give hi = 0.2 * 1.2581 / 0.648 = 0.388302, the rear
    # adhesion bound lo = 1 - 0.2 * 0.9019 / 0.648 = 0.721636: no split keeps both axles
    # within mu. Applied: z = mu = 0.2, beta = (l_r + 0.2 h) / L = 1.1954 / 2.16 = 0.553426
    (0.3, 0.2, 0.553426),
    # z = 0.05 > mu = 0.04: beta = (1.07 + 0.04 * 0.627) / 2.16 = 1.09508 / 2.16 = 0.506981
    (0.05, 0.04, 0.506981),
    # emergency, z = 1.4 on mu = 0.9: beta = (1.07 + 0.5643) / 2.16 = 0.756620
    (1.4, 0.9, 0.756620),
])
def test_ece_bounds_above_the_road_limit_apply_the_road_limit(z: float, mu: float,
                                                              beta: float) -> None:
    # The band is empty (z > mu): the demand is limited to mu g and split ideally, where
    # both axles use exactly mu (k_f = k_r = mu, eq. 13-14) and eq. 9-12 hold.
    lo, hi, z_app = K.ece_beta_bounds(z, mu, 1.0, LF, LR, H)
    band_lo, band_hi = K.ece_band(z, mu, 1.0, LF, LR, H)
    assert band_lo > band_hi
    assert z_app == pytest.approx(mu)
    assert lo == hi == pytest.approx(beta, abs=2e-6)
    k_f = lo * z_app * WB / (LR + z_app * H)
    k_r = (1 - lo) * z_app * WB / (LF - z_app * H)
    assert k_f == pytest.approx(mu) and k_r == pytest.approx(mu)
    if 0.1 <= z_app <= 0.61:
        assert k_f <= (z_app + 0.04) / 0.7 and k_r <= (z_app + 0.04) / 0.7  # eq. 11-12
    # just inside the limit the band is the same point, so the rule is continuous
    lo2, hi2, z2 = K.ece_beta_bounds(mu * (1 - 1e-9), mu, 1.0, LF, LR, H)
    assert z2 == mu * (1 - 1e-9)
    assert lo2 == pytest.approx(beta, abs=1e-6) and hi2 == pytest.approx(beta, abs=1e-6)


# --- 3. eq. 24: battery charging current --------------------------------------------------
@pytest.mark.parametrize("p_w", [0.0, 1.0, 3.6e4, 1.5e5, 1e6, 1e9, 1e12])
@pytest.mark.parametrize(("u", "r"), [(360.0, 0.1), (320.0, 0.05), (395.0, 0.3)])
def test_charge_current_solves_quadratic(p_w: float, u: float, r: float) -> None:
    i = K.charge_current(p_w, u, r)
    assert math.isfinite(i) and i >= 0.0
    assert abs(r * i * i + u * i - p_w) <= 1e-12 * max(p_w, 1.0)  # R I^2 + U I = P
    assert u * i <= p_w + 1e-9  # eta_bat = U / (U + R I) <= 1: stored never exceeds P


def test_charge_current_hand_value_and_negative_power() -> None:
    # U = 360 V, R = 0.1 ohm, P = 36 kW: I = (-360 + sqrt(360^2 + 4 * 0.1 * 36000)) / 0.2
    # = (-360 + sqrt(144000)) / 0.2 = (379.473319 - 360) / 0.2 = 97.366596 A
    assert K.charge_current(36000.0, 360.0, 0.1) == pytest.approx(97.366596, abs=1e-5)
    for p in (-1.0, -1e5, -1e12, -math.inf):
        i = K.charge_current(p, 360.0, 0.1)
        assert i == 0.0 and not math.isnan(i)


# --- 4. eq. 6-8: Dugoff tire --------------------------------------------------------------
SIGMA = np.linspace(-0.99, 0.5, 299)
TAN_A = np.linspace(-0.3, 0.3, 25)  # holds 0.0 exactly: pure longitudinal slip included
TIRES = [(8000.0, 1.5e5, 1.0e5), (2500.0, 5e4, 2e5), (15000.0, 1.5e5, 1.1e5)]


@pytest.mark.parametrize(("mu_fz", "cx", "ca"), TIRES)
def test_dugoff_friction_circle_and_signs(mu_fz: float, cx: float, ca: float) -> None:
    for ta in TAN_A:
        forces = np.array([K.dugoff(s, ta, mu_fz, cx, ca) for s in SIGMA])
        fx, fy = forces[:, 0], forces[:, 1]
        assert np.all(np.hypot(fx, fy) <= mu_fz * (1 + 1e-12))
        assert np.all(fx[SIGMA < 0] < 0.0)
        assert np.all(fx[SIGMA > 0] > 0.0)
        assert np.all(np.sign(fy) == np.sign(ta))
        assert np.all(np.diff(fx) >= 0.0), "F_x must not decrease with slip"
    assert K.dugoff(0.0, 0.0, mu_fz, cx, ca)[:2] == (0.0, 0.0)
    assert K.dugoff(-0.2, 0.1, 0.0, cx, ca) == (0.0, 0.0, 0.0)  # no load, no grip


def test_dugoff_hand_values() -> None:
    # Linear range: sigma = -0.01, C_x = 1.5e5: a = -1500, lambda = 8000 * 0.99 / 3000 = 2.64
    # >= 1, so F_x = a / (1 + sigma) = -1500 / 0.99 = -1515.1515 N.
    fx, fy, _ = K.dugoff(-0.01, 0.0, 8000.0, 1.5e5, 1e5)
    assert fx == pytest.approx(-1515.1515, abs=1e-3) and fy == 0.0
    # Saturated: sigma = -0.2, a = -30000, lambda = 8000 * 0.8 / 60000 = 0.106667,
    # f = (2 - lambda) lambda = 0.201956; F_x = -30000 / 0.8 * f = -7573.33 N
    # (= mu F_z (1 - lambda / 2): inside the friction circle).
    fx, _, _ = K.dugoff(-0.2, 0.0, 8000.0, 1.5e5, 1e5)
    assert fx == pytest.approx(-7573.333, abs=1e-2)


@pytest.mark.parametrize(("mu_fz", "cx", "ca"), TIRES)
def test_dugoff_slip_derivative_matches_finite_difference(mu_fz: float, cx: float,
                                                           ca: float) -> None:
    h = 1e-6
    checked = 0
    for ta in TAN_A[::3]:
        b = ca * ta
        for s in SIGMA[1:-1:3]:
            lam = [mu_fz * (1 + x) / (2 * math.hypot(cx * x, b) + 1e-300) for x in (s - h, s + h)]
            if (lam[0] - 1.0) * (lam[1] - 1.0) <= 0.0:
                continue  # the kink of f(lambda) at lambda = 1 lies inside the stencil
            fd = (K.dugoff(s + h, ta, mu_fz, cx, ca)[0] - K.dugoff(s - h, ta, mu_fz, cx, ca)[0])
            fd /= 2 * h
            an = K.dugoff(s, ta, mu_fz, cx, ca)[2]
            assert an == pytest.approx(fd, rel=1e-5, abs=1e-6 * cx)
            checked += 1
    assert checked > 300


# --- the implicit wheel-spin update and the ABS -------------------------------------------
NO_ABS = {"vehicle.abs_adhesion_use": 1.0}


@pytest.mark.parametrize("theta", [1.0, 0.5])
def test_wheel_update_solves_its_implicit_equation(theta: float) -> None:
    # omega' solves J (omega' - omega) = -h (T_b + r F_x(omega + theta (omega' - omega))):
    # backward Euler (theta = 1) or the implicit mid-point rule (1/2). The brake torque the
    # update reports back must be the one applied (no lock here: omega' > 0), and with
    # T_b >= 0 backward Euler spins the wheel up towards, never beyond, its ground speed
    # (the mid-point rule may overshoot: it is only used where the slip changes sign).
    # A: a front wheel released from a lock on mu = 0.2 (captured from an episode): mu F_z
    # = 1776 N, omega = 19.6 rad/s, ground 14.18 m/s = 43.36 rad/s, no brake torque.
    # B: a rear wheel in a 1.24 ms substep ending at a pedal kink, at 0.97 m/s.
    prm = model_for(NO_ABS).base_row
    cases = [(19.6, 0.0, 0.05, 14.18, 1776.0, 1.5e5, 1.0e5),
             (3.0419822610156224, 499.2726474130991, 0.0012385670731707293,
              0.9701329891033484, 1575.7292602800255, 1.5e5, 1.1e5)]
    for (w, tb, h, v_wheel, mu_fz, cx, ca), guess in itertools.product(cases, (1.0, 0.5, 2.0)):
        w_new, fx, tb_applied = K.solve_spin(prm, w, tb, h, v_wheel, theta, 0.0, mu_fz, cx,
                                             ca, w * guess)  # any start must converge
        residual = K._spin_residual(prm, w_new, w, tb, h, v_wheel, theta, 0.0, mu_fz, cx,
                                    ca)[0]
        where = f"omega={w}, T_b={tb}: omega'={w_new:.4f}, residual {residual:.3g} N m s"
        assert w_new > 0.0
        assert abs(residual) <= 1e-6 * (1.126 * w + h * tb) + 1e-9, where
        assert tb_applied == tb, where
        if theta == 1.0:
            assert w_new * R_W <= v_wheel * (1 + 1e-9), where
        # F_x is the force that closes the wheel equation
        assert 1.126 * (w_new - w) == pytest.approx(-h * (tb + R_W * fx), abs=1e-9)
    # The same failure in an episode: a front wheel released on mu = 0.2 (the band of eq. 9
    # ends at z = 0.8) shows up as a negative (motoring) front EM torque with level 0.
    p = profile("release", [0, 1.04257744, 4.02355344, 5.02355344, 6.02355344],
                [10, 22.734375, 80, 0, 0], v0_mps=19.15625, mu=0.2)
    ep = run_episode(model_for(None, None), [p], 0)
    torques = ep.out[:, 0, [K.O_TEM_F, K.O_TFR_F, K.O_TEM_R, K.O_TFR_R]]
    assert np.all(torques >= -1e-6), f"min torque {torques.min():.1f} N m"


def test_locked_wheel_stays_locked_without_abs() -> None:
    # Regression: a wheel already at omega = 0 under a brake torque above r mu F_z must stay
    # locked and transmit the sliding force (|F_x| <= mu F_z), not the brake torque / r.
    # r mu F_z = 0.327 * 0.75 * 11252 = 2760 N m < 6652 N m commanded.
    prm = model_for(NO_ABS, None).base_row
    mu_fz = 0.75 * 11252.0
    w_new, fx, tb, released = K.spin_update(prm, 0.0, 6651.7, 0.05, 0.2857, 0.0, mu_fz,
                                            1.5e5, 1.0e5, 0.0)
    assert w_new == 0.0 and not released
    assert abs(fx) <= mu_fz * (1 + 1e-12)
    assert tb == pytest.approx(-R_W * fx)  # the brake holds the wheel with what the tire gives


def test_abs_keeps_the_wheel_at_its_slip_limit() -> None:
    # The ABS slip s* = 1 / (1 + 4 C_x (1 - k) / (mu F_z)): with k = 0.85, C_x = 1.5e5 N and
    # mu F_z = 0.9 * 11572 = 10414.8 N (a front axle at 0.8 g): 4 * 1.5e5 * 0.15 = 90000,
    # s* = 1 / (1 + 8.641574) = 0.103717, where Dugoff gives mu F_z (1 - lambda / 2) with
    # lambda = 10414.8 * 0.896283 / (2 * 1.5e5 * 0.103717) = 0.3 = 2 (1 - k): 0.85 mu F_z.
    # A wheel at 20 m/s commanded 6000 N m (far more than r * 0.85 mu F_z = 2895 N m) ends at
    # exactly that slip, with the torque that closes its equation there.
    prm = model_for().base_row
    mu_fz, h, w0, v = 10414.8, 0.05, 20.0 / R_W * 0.99, 20.0
    w_new, fx, tb, released = K.spin_update(prm, w0, 6000.0, h, v, 0.0, mu_fz, 1.5e5, 1.0e5,
                                            w0)
    assert released
    assert (R_W * w_new - v) / v == pytest.approx(-0.103717, abs=1e-6)
    assert fx == pytest.approx(-0.85 * mu_fz, rel=1e-6)
    assert 0.0 < tb < 6000.0
    assert 1.126 * (w_new - w0) == pytest.approx(-h * (tb + R_W * fx), abs=1e-6)
    # a torque the tire can take is left alone
    w_new, fx, tb, released = K.spin_update(prm, w0, 1000.0, h, v, 0.0, mu_fz, 1.5e5, 1.0e5,
                                            w0)
    assert not released and tb == 1000.0 and (R_W * w_new - v) / v > -0.103717


# --- 5. eq. 20-23: motor torque limit -----------------------------------------------------
def test_motor_torque_limit() -> None:
    t_peak, p_max, w_max = 250.0, 100e3, 1256.637  # base speed 100e3 / 250 = 400 rad/s
    lim = functools.partial(K.motor_torque_limit, t_peak=t_peak, p_max=p_max, w_max=w_max)
    assert lim(0.0) == 250.0
    assert lim(100.0) == 250.0
    assert lim(400.0) == 250.0
    assert lim(800.0) == pytest.approx(125.0)  # 100 kW / 800 rad/s
    assert lim(1000.0) == pytest.approx(100.0)
    assert lim(w_max) == 0.0 and lim(2000.0) == 0.0
    assert lim(400.0 * (1 - 1e-9)) == pytest.approx(lim(400.0 * (1 + 1e-9)), rel=1e-8)
    w = np.linspace(0.0, 1250.0, 501)
    assert np.all(np.diff([lim(x) for x in w]) <= 0.0)


def test_wheel_torque_limits_use_the_gear() -> None:
    # 28 m/s: wheel 28 / 0.327 = 85.6269 rad/s, motor 9 x = 770.642 rad/s > base 400 rad/s:
    # shaft 1e5 / 770.642 = 129.762 N m, wheel 9 x = 1167.86 N m. At 5 m/s (motor 137.6 rad/s)
    # the peak applies: 9 * 250 = 2250 N m.
    row = model_for().base_row
    w28, w5 = 28.0 / 0.327, 5.0 / 0.327
    lf, lr = K.wheel_torque_limits(row, w28, w5)
    assert lf == pytest.approx(1167.86, abs=0.01)
    assert lr == pytest.approx(2250.0)


# --- 6. eq. 21-22: efficiency maps --------------------------------------------------------
def test_loss_model_map_values() -> None:
    emap = loss_model_map(MotorParams())
    eta = emap.efficiency
    assert np.all(eta > 0.0) and np.all(eta <= 1.0)
    assert emap.speed_rad_s[-1] == pytest.approx(12000 * 2 * math.pi / 60)
    assert emap.torque_nm[-1] == 250.0
    # Grid point (24, 20): omega = 1256.637 * 24 / 48 = 628.3185 rad/s, T = 250 * 20 / 40
    # = 125 N m. Loss = 0.08 * 125^2 + 1.2 * 628.3185 + 2.5e-7 * 628.3185^3 + 200
    # = 1250 + 753.982 + 62.013 + 200 = 2265.995 W; shaft = 125 * 628.3185 = 78539.82 W;
    # eta = 1 - 2265.995 / 78539.82 = 0.971148.
    assert emap.speed_rad_s[24] == pytest.approx(628.3185, abs=1e-4)
    assert emap.torque_nm[20] == 125.0
    assert eta[24, 20] == pytest.approx(0.971148, abs=2e-6)
    # Zero torque or speed: the losses exceed the shaft power, so the floor applies.
    assert np.all(eta[0, :] == 0.05) and np.all(eta[:, 0] == 0.05)


SMALL_SPEED = [0.0, 50.0, 300.0, 400.0]  # uneven: the kernel's cell search must walk
SMALL_TORQUE = [0.0, 10.0, 100.0]
SMALL_ETA = [[0.5, 0.6, 0.7], [0.6, 0.8, 0.9], [0.7, 0.85, 0.95], [0.65, 0.8, 0.9]]


@pytest.mark.parametrize(("torque", "speed", "eta"), [
    # Losses P = T w (1 - eta) at the grid points; where T w = 0 extrapolated along torque:
    #   w = 50: T = 10: 500 * 0.2 = 100 W, T = 100: 5000 * 0.1 = 500 W -> T = 0: 55.5556 W
    #   w = 300: 3000 * 0.15 = 450 W, 30000 * 0.05 = 1500 W -> T = 0: 333.3333 W
    #   w = 400: 4000 * 0.2 = 800 W, 40000 * 0.1 = 4000 W
    # w = 250 in [50, 300]: u = 0.8; T = 40 in [10, 100]: v = 1/3:
    #   P = 0.2 * 2/3 * 100 + 0.8 * 2/3 * 450 + 0.2 / 3 * 500 + 0.8 / 3 * 1500 = 686.6667 W,
    #   eta = 1 - 686.6667 / 10000 = 0.931333 (eta itself interpolated: 0.873333)
    (40.0, 250.0, 0.931333),
    # w = 60: u = 10 / 250 = 0.04; T = 5 in [0, 10]: v = 0.5:
    #   P = 0.5 * (0.96 * 55.5556 + 0.04 * 333.3333) + 0.5 * (0.96 * 100 + 0.04 * 450)
    #   = 33.3333 + 57 = 90.3333 W, eta = 1 - 90.3333 / 300 = 0.698889
    (5.0, 60.0, 0.698889),
    (10.0, 300.0, 0.85),  # a grid point
    (150.0, 500.0, 0.9),  # clipped to the (400, 100) corner
    (-5.0, -1.0, 0.5),  # clipped to the (0, 0) corner: no power, the table's own value
    # w clipped to 400; T = 50: v = 40 / 90: P = 800 + 4 / 9 * 3200 = 2222.2222 W,
    #   eta = 1 - 2222.2222 / 20000 = 0.888889
    (50.0, 1000.0, 0.888889),
])
def test_efficiency_interpolates_losses_by_hand(torque: float, speed: float,
                                                eta: float) -> None:
    emap = EfficiencyMap(np.array(SMALL_SPEED), np.array(SMALL_TORQUE), np.array(SMALL_ETA))
    assert float(emap.efficiency_at(torque, speed)) == pytest.approx(eta, abs=1e-6)


def test_efficiency_map_reproduces_its_points_and_the_loss_model() -> None:
    # Every grid point of the generated map comes back exactly; between them, the losses
    # (copper ~ T^2, iron ~ w, windage ~ w^3) interpolate to within a fraction of a percent
    # of the loss model, also in the lowest torque cell, where eta falls steeply to its
    # floor and interpolating eta itself was 6 % off (5.6 N m at 770.6 rad/s: 0.670 vs 0.712).
    motor = MotorParams()
    emap = loss_model_map(motor)
    w, t = np.meshgrid(emap.speed_rad_s, emap.torque_nm, indexing="ij")
    np.testing.assert_array_equal(emap.efficiency_at(t, w), emap.efficiency)
    tq = np.linspace(2.0, 250.0, 300)
    for speed in (100.0, 400.0, 770.6, 1200.0):
        loss = (motor.copper_loss_w_per_nm2 * tq**2 + motor.iron_loss_w_per_rad_s * speed
                + motor.windage_loss_w_per_rad3_s3 * speed**3 + motor.constant_loss_w)
        exact = np.clip(1.0 - loss / (tq * speed), motor.efficiency_floor, 1.0)
        got = emap.efficiency_at(tq, speed)
        assert np.max(np.abs(got - exact)) < 5e-3, speed
    exact_56 = 1.0 - (0.08 * 5.6**2 + 1.2 * 770.6 + 2.5e-7 * 770.6**3 + 200) / (5.6 * 770.6)
    assert float(emap.efficiency_at(5.6, 770.6)) == pytest.approx(exact_56, abs=2e-3)


def test_efficiency_in_the_kernel_uses_the_gear() -> None:
    # The kernel looks the map up on the motor side: omega_m = G omega, T_m = T / G (G = 9).
    emap = loss_model_map(MotorParams())
    model = model_for()
    for torque, speed in ((100.0, 500.0), (5.6, 770.6), (240.0, 1100.0)):
        got = K.motor_efficiency(model.base_row, model.tables, True, torque * 9.0, speed / 9.0)
        assert got == float(emap.efficiency_at(torque, speed))


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_efficiency_map_round_trip(tmp_path: Path, suffix: str) -> None:
    emap = loss_model_map(MotorParams(), n_speed=7, n_torque=5)
    path = tmp_path / f"map{suffix}"
    save_efficiency_map(emap, path)
    back = load_efficiency_map(path)
    np.testing.assert_array_equal(back.speed_rad_s, emap.speed_rad_s)
    np.testing.assert_array_equal(back.torque_nm, emap.torque_nm)
    np.testing.assert_array_equal(back.efficiency, emap.efficiency)


def _csv(rows: list[list]) -> str:
    return "\n".join(",".join(str(c) for c in r) for r in rows) + "\n"


GOOD_ROWS = [[CSV_CORNER, 0, 10], [0, 0.5, 0.6], [100, 0.7, 0.9]]
BAD_FILES = {
    "bad_header.csv": _csv([["speed,torque", 0, 10], *GOOD_ROWS[1:]]),
    "non_numeric.csv": _csv([GOOD_ROWS[0], [0, 0.5, "abc"], GOOD_ROWS[2]]),
    "eta_above_one.csv": _csv([GOOD_ROWS[0], [0, 0.5, 1.2], GOOD_ROWS[2]]),
    "eta_zero.csv": _csv([GOOD_ROWS[0], [0, 0.0, 0.6], GOOD_ROWS[2]]),
    "speed_not_increasing.csv": _csv([GOOD_ROWS[0], [100, 0.5, 0.6], [100, 0.7, 0.9]]),
    "torque_not_increasing.csv": _csv([[CSV_CORNER, 10, 5], *GOOD_ROWS[1:]]),
    "ragged.csv": _csv([GOOD_ROWS[0], [0, 0.5], GOOD_ROWS[2]]),
    "map.txt": _csv(GOOD_ROWS),
    "corrupt.npz": "not a zip file",
}


@pytest.mark.parametrize("name", sorted(BAD_FILES) + ["wrong_shape.npz", "missing.npz",
                                                      "absent.csv"])
def test_malformed_efficiency_map_names_the_file(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    if name == "wrong_shape.npz":
        np.savez(path, speed_rad_s=np.array([0.0, 100.0]), torque_nm=np.array([0.0, 10.0]),
                 efficiency=np.full((3, 2), 0.9))
    elif name == "missing.npz":
        np.savez(path, speed_rad_s=np.array([0.0, 100.0]), torque_nm=np.array([0.0, 10.0]))
    elif name in BAD_FILES:
        path.write_text(BAD_FILES[name])
    with pytest.raises(ValueError) as err:
        load_efficiency_map(path)
    assert str(path) in str(err.value)


# --- 7. analytic dynamics -----------------------------------------------------------------
M, R_W, J_W, G = 1623.0, 0.327, 0.563, 9.81
M_EFF = M + 4 * J_W / R_W**2  # 1623 + 2.252 / 0.106929 = 1644.0607 kg (wheel spin inertia)
K_AERO = 0.5 * 1.225 * 0.29 * 2.2  # 0.390775 N/(m/s)^2


def test_coast_down_matches_closed_form_with_wheel_inertia() -> None:
    ep = run_episode(model_for(), [profile("coast", [0, 10], [0, 0], v0_mps=28.0)])
    assert ep.out.shape[0] == 20
    v_model = ep.state[1:, 0, K.S_VX]
    # m_eff dv/dt = -(k v^2 + f_r m g), fine explicit Euler (dt = 1e-4 s), sampled every 0.5 s
    v, dt, ref = 28.0, 1e-4, []
    for step in range(1, 100_001):
        v -= dt * (K_AERO * v * v + 0.010 * M * G) / M_EFF
        if step % 5000 == 0:
            ref.append(v)
    ref = np.array(ref)  # v(10 s) = 25.32 m/s
    np.testing.assert_allclose(v_model, ref, rtol=5e-4)
    # Without the wheel inertia the car would lose 1.2 % more speed: the test can tell.
    assert abs(v_model[-1] - ref[-1]) < 0.1 * abs((28.0 - ref[-1]) * (M_EFF / M - 1))


@pytest.mark.parametrize("level", [0, TOP])
def test_constant_demand_deceleration(level: int) -> None:
    # 30 mm: z = 0.4; demand m z g r at the wheels, wheel inertia: a = z g m / m_eff
    # = 0.4 * 9.81 * 1623 / 1644.0607 = 3.873733 m/s^2, whatever the split (the demand is met).
    ep = run_episode(model_for(NO_RESISTANCE, None),
                     [profile("hold", [0, 5], [30, 30], v0_mps=28.0)], level)
    t = ep.state[1:, 0, K.S_T]
    v = ep.state[1:, 0, K.S_VX]
    a_expected = 0.4 * G * M / M_EFF
    assert (28.0 - v[-1]) / t[-1] == pytest.approx(a_expected, rel=1e-2)
    # tighter than the 1.3 % gap to z g (no wheel inertia), after the initial slip transient
    a_later = -np.diff(v[1:]) / np.diff(t[1:])
    np.testing.assert_allclose(a_later, a_expected, rtol=3e-3)
    tt = ep.out[:, 0, K.O_TTOT]
    np.testing.assert_allclose(tt, M * 0.4 * G * R_W, rtol=1e-12)  # 2082.5492 N m


@pytest.mark.parametrize("grade", [0.05, -0.05])
def test_grade_deceleration(grade: float) -> None:
    # pedal 0, no aero or rolling: a = g sin(a) m / m_eff = 9.81 * 0.0499792 * 0.987190
    # = 0.484015 m/s^2 (uphill decelerates, downhill accelerates)
    ep = run_episode(model_for(NO_RESISTANCE),
                     [profile("grade", [0, 10], [0, 0], v0_mps=28.0, grade_rad=grade)])
    v_end, t_end = ep.state[-1, 0, K.S_VX], ep.state[-1, 0, K.S_T]
    assert t_end == pytest.approx(10.0)
    assert (28.0 - v_end) / t_end == pytest.approx(G * math.sin(grade) * M / M_EFF, rel=1e-3)
    led = ep.ledger()
    # height gained = X sin(a): potential energy given up = -m g sin(a) X
    assert led["potential_kj"] == pytest.approx(
        -M * G * math.sin(grade) * ep.state[-1, 0, K.S_X] * 1e-3, rel=1e-9)
    assert_ledger_closes(led)


# --- 8. energy ledger ---------------------------------------------------------------------
LEDGER_PROFILES = PAPER_PROFILES + random_profiles(20, seed=7)


def _kinetic_by_hand(ep: Episode, k: int) -> np.ndarray:
    s, p = ep.state[k], ep.params
    jax = 2 * J_W
    return 0.5 * (p[:, K.P_MASS] * (s[:, K.S_VX] ** 2 + s[:, K.S_VY] ** 2)
                  + 2166.0 * s[:, K.S_R] ** 2 + jax * (s[:, K.S_WF] ** 2 + s[:, K.S_WR] ** 2))


@pytest.mark.parametrize("max_level_step", [3, None])
@pytest.mark.parametrize("action", ["zero", "max", "random"])
def test_energy_ledger_closes(max_level_step: int | None, action: str) -> None:
    commands = {"zero": 0, "max": TOP,
                "random": np.random.default_rng(3).integers(0, N_LEVELS, (40, 23))}[action]
    ep = run_episode(model_for(None, max_level_step), LEDGER_PROFILES, commands)
    ke0 = _kinetic_by_hand(ep, 0)
    for k in range(ep.out.shape[0]):
        led = ep.ledger(k)
        assert_ledger_closes(led)
        # the energy given up is the state's: translational + yaw + wheel spin, and height
        ke = _kinetic_by_hand(ep, k + 1)
        np.testing.assert_allclose(led["kinetic_kj"], (ke0 - ke) * 1e-3, rtol=1e-9, atol=1e-9)
        mgs = ep.params[:, K.P_MASS] * G * np.sin(ep.params[:, K.P_GRADE])
        np.testing.assert_allclose(led["potential_kj"], -mgs * ep.state[k + 1, :, K.S_X] * 1e-3,
                                   rtol=1e-9, atol=1e-9)
    led, det = ep.ledger(), ep.ledger()["detail"]
    for total, front, rear in (("motor_loss_kj", "motor_loss_front_kj", "motor_loss_rear_kj"),
                               ("friction_kj", "friction_front_kj", "friction_rear_kj"),
                               ("tire_slip_kj", "tire_slip_front_kj", "tire_slip_rear_kj")):
        np.testing.assert_allclose(led[total], det[front] + det[rear], rtol=1e-12, atol=1e-12)
    assert np.all(given_up_kj(led) > 0.0)  # aero and rolling alone make it positive
    for key in ("battery_kj", "battery_loss_kj", "motor_loss_kj", "friction_kj", "aero_kj",
                "rolling_kj"):
        assert np.all(led[key] >= -1e-9), key
    # the battery stores what the ledger says: SOC gain * capacity * U_oc (U_oc moves < 0.1 V)
    dsoc = ep.state[-1, :, K.S_SOC] - ep.state[0, :, K.S_SOC]
    np.testing.assert_allclose(led["battery_kj"],
                               dsoc * PAPER.battery.capacity_as * u_oc(ep.state[0, :, K.S_SOC])
                               * 1e-3, rtol=1e-3, atol=1e-9)
    if action == "zero":
        assert np.all(np.abs(det["motor_loss_front_kj"]) <= 1e-9)  # level 0: front EM idle


def test_energy_ledger_with_binding_charge_limit() -> None:
    model = model_for({"battery.max_charge_current_a": 50.0}, None)
    ep = run_episode(model, PAPER_PROFILES, TOP)
    led = ep.ledger()
    assert_ledger_closes(led)
    assert np.all(np.asarray(led["detail"]["friction_from_charge_limit_kj"]) > 0.0)
    dt = ep.out[:, :, K.O_DT]
    live = dt > 0
    p_cap = u_oc(ep.state[1:, :, K.S_SOC]) * 50.0  # eq. 25-26: stored power U_oc I
    p_store = np.where(live, ep.out[:, :, K.O_BATT] / np.where(live, dt, 1.0), 0.0)
    assert np.all(p_store <= 1.01 * p_cap)
    # the mean current from the SOC change, too
    q = PAPER.battery.capacity_as
    current = np.where(live, np.diff(ep.state[:, :, K.S_SOC], axis=0) * q
                       / np.where(live, dt, 1.0), 0.0)
    assert np.all(current <= 1.01 * 50.0)
    assert np.max(current) > 0.9 * 50.0  # the limit is what binds


def test_charge_limit_scale_uses_the_whole_current_limit() -> None:
    # The charging cap (docs/model.md) limits regeneration to I_max; the excess, and only
    # the excess, goes to the friction brakes. cap_charging promises a fixed point (refined
    # twice), so the scaled torques must draw I_max, not less. At 20 m/s (61.16 rad/s) the
    # shaft power of these torques (>= 36.7 kW) is far above
    # U I + R I^2 = 363.33 * 50 + 0.1 * 2500 = 18.42 kW.
    model = model_for({"battery.max_charge_current_a": 50.0}, None)
    prm, tables = model.base_row, model.tables
    w, u, soc = 20.0 / R_W, 363.3333, 0.6
    for em_f, em_r in ((1000.0, 200.0), (600.0, 0.0), (2000.0, 500.0)):
        scale = K.cap_charging(prm, tables, em_f, em_r, w, w, u, soc)
        pe = (em_f * scale * w * K.motor_efficiency(prm, tables, True, em_f * scale, w)
              + em_r * scale * w * K.motor_efficiency(prm, tables, False, em_r * scale, w))
        current = K.charge_current(pe, u, prm[K.P_RCHG])
        assert current <= 50.0 * (1 + 1e-9)
        assert current >= 50.0 * (1 - 1e-3), (
            f"T_f={em_f}, T_r={em_r}: charges at {current:.2f} A of the 50 A allowed")


# --- 9. substep halving -------------------------------------------------------------------
def _battery_kj(substep_s: float, max_level_step: int | None, profiles: list[Profile],
                commands) -> np.ndarray:
    model = model_for({"sim.substep_s": substep_s}, max_level_step)
    return np.asarray(run_episode(model, profiles, commands).ledger()["battery_kj"])


def _assert_substep_halving(profiles: list[Profile]) -> None:
    rng = np.random.default_rng(5)
    for max_level_step in (3, None):
        for commands in (TOP, rng.integers(0, N_LEVELS, (40, len(profiles)))):
            coarse = _battery_kj(0.05, max_level_step, profiles, commands)
            fine = _battery_kj(0.025, max_level_step, profiles, commands)
            assert np.all(fine > 0.0)
            rel = np.abs(coarse - fine) / fine
            worst = int(np.argmax(rel))
            assert rel[worst] < 1e-3, (
                f"D={max_level_step}: {profiles[worst].name} (mu={profiles[worst].mu}, "
                f"z_peak={z_peak(profiles[worst]):.3f}) changes by {rel[worst]:.3%}")


def test_substep_halving_near_the_adhesion_limit_and_in_emergencies() -> None:
    # The allocator never asks an axle for more than the ABS's share of mu F_z and the ABS
    # keeps the wheels rolling, so no wheel locks: halving the substep moves the battery
    # energy by under 0.1 % near the adhesion limit and in emergency stops too (it moved by
    # up to 1 % when the front axle was asked for mu F_z and locked).
    pool = non_emergency_profiles(8, seed=2)
    near = [p for p in pool if 0.5 * p.mu < z_peak(p) < p.mu]
    assert len(near) >= 5
    emergency = [random_profile(np.random.default_rng([9, i]), family="emergency")
                 for i in range(8)]
    _assert_substep_halving(near + emergency)


def test_substep_halving_well_inside_adhesion() -> None:
    # Demand at most half the road's friction: eq. 19 cannot bind, no tire nears saturation.
    pool = non_emergency_profiles(12, seed=2)
    inside = [p for p in pool if z_peak(p) <= 0.5 * p.mu]
    assert len(inside) >= 10
    _assert_substep_halving(PAPER_PROFILES + inside)


@pytest.mark.parametrize("max_level_step", [3, None])
def test_emergency_stop_closes_ledger_without_nan(max_level_step: int | None) -> None:
    profiles = [random_profile(np.random.default_rng([9, i]), family="emergency")
                for i in range(8)]
    for commands in (0, TOP):
        ep = run_episode(model_for(None, max_level_step), profiles, commands)
        for arr in (ep.state, ep.out, ep.obs):
            assert np.all(np.isfinite(arr))
        assert np.all(ep.state[:, :, [K.S_WF, K.S_WR]] >= 0.0)
        for k in range(ep.out.shape[0]):
            assert_ledger_closes(ep.ledger(k))


# --- 10. property test --------------------------------------------------------------------
@st.composite
def scenarios(draw) -> tuple[Profile, int | None, list[int]]:
    stroke = st.one_of(st.sampled_from((*K.KINK_STROKES_MM, 95.0)),
                       st.floats(0.0, 100.0, allow_nan=False))
    if draw(st.booleans()):
        onset = draw(st.floats(0.05, 2.0))
        peak = draw(st.floats(55.0, 80.0))
        rise = peak / draw(st.floats(150.0, 400.0))
        hold = draw(st.floats(0.5, 8.0))
        t = [0.0, onset, onset + rise, onset + rise + hold]
        x = [draw(stroke), 0.0, peak, peak]
    else:
        n = draw(st.integers(2, 6))
        gaps = draw(st.lists(st.floats(0.05, 3.0), min_size=n - 1, max_size=n - 1))
        t = np.concatenate([[0.0], np.cumsum(gaps)])
        x = draw(st.lists(stroke, min_size=n, max_size=n))
    prof = profile("hypo", t, x, v0_mps=draw(st.floats(1.0, 40.0)),
                   mu=draw(st.floats(0.2, 1.0)), grade_rad=draw(st.floats(-0.1, 0.1)),
                   load_kg=draw(st.floats(0.0, 500.0)))
    max_level_step = draw(st.sampled_from([None, 1, 3, 50]))
    levels = draw(st.lists(st.one_of(st.integers(0, TOP), st.sampled_from([-5, 0, TOP, 400])),
                           min_size=1, max_size=40))
    return prof, max_level_step, levels


# derandomize: the same examples on every run, so a failure is reproducible in CI
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(scenarios())
def test_random_episodes_stay_physical(scenario) -> None:
    prof, max_level_step, levels = scenario
    model = model_for(None, max_level_step)
    ep = run_episode(model, [prof], np.array(levels), extra_steps=1)
    low, high = observation_bounds(model)
    assert np.all(np.isfinite(ep.state)) and np.all(np.isfinite(ep.out))
    assert np.all(np.isfinite(ep.obs))
    assert np.all(ep.obs >= low) and np.all(ep.obs <= high)
    s = ep.state[:, 0]
    assert np.all(s[:, [K.S_WF, K.S_WR]] >= 0.0)  # a brake never turns a wheel backwards
    assert np.all(s[:, K.S_VX] >= 0.0)
    assert np.all(np.diff(s[:, K.S_SOC]) >= 0.0)  # braking only charges
    assert np.all(s[:, K.S_T] <= prof.duration_s + 1e-9)
    applied = ep.applied[:, 0]
    assert np.all((applied >= 0) & (applied <= TOP))
    if max_level_step is not None:
        assert np.all(np.abs(np.diff(applied)) <= max_level_step)
    if prof.grade_rad >= 0.0:  # no drive torque, no downhill: nothing can speed the car up
        assert np.all(np.diff(s[:, K.S_VX]) <= 1e-9)
        ke = K.kinetic_energies(s, np.repeat(ep.params, s.shape[0], axis=0))
        assert np.all(np.diff(ke) <= 1e-9 * ke[0])
    out = ep.out[:, 0]
    assert np.all(out[:, [K.O_TEM_F, K.O_TFR_F, K.O_TEM_R, K.O_TFR_R]] >= -1e-6)
    # beta is a share; below 1 N m of demand see test_beta_is_a_share_for_a_tiny_demand
    braking = out[:, K.O_TTOT] >= 1.0
    assert np.all((out[braking, K.O_BETA] >= -1e-6) & (out[braking, K.O_BETA] <= 1 + 1e-6))
    ended = np.flatnonzero((out[:, K.O_STOPPED] > 0) | (out[:, K.O_TRUNC] > 0))
    assert ended.size and ended[0] < out.shape[0] - 1  # ended, and was stepped once more
    assert np.all(s[ended[0] + 1:] == s[ended[0] + 1])  # an ended car stays as it is
    assert np.all(out[ended[0] + 1:, K.O_BATT] == 0.0)
    previous = {key: 0.0 for key in SINKS}
    for k in range(out.shape[0]):
        led = ep.ledger(k)
        assert_ledger_closes(led)
        for key in SINKS:  # every sink grows in every step (tests/test_dissipation.py)
            assert led[key] >= previous[key] - 1e-9, key
            previous[key] = led[key]


# --- 11. rate limit -----------------------------------------------------------------------
@pytest.mark.parametrize(("command", "previous", "max_step", "level"), [
    (224, 0, 3, 3),
    (0, 100, 3, 97),
    (101, 100, 3, 101),
    (300, 223, 3, 224),  # clipped to N - 1 first
    (-5, 2, 3, 0),
    (-5, 100, 3, 97),
    (224, 0, -1, 224),  # no rate limit
    (400, 0, -1, 224),
    (-1, 50, -1, 0),
])
def test_rate_limit(command: int, previous: int, max_step: int, level: int) -> None:
    assert K.rate_limit(command, previous, N_LEVELS, max_step) == level


def test_rate_limit_in_the_model() -> None:
    # Constant 30 mm, z = 0.4: T_tot = 1623 * 0.4 * 9.81 * 0.327 = 2082.549 N m; beta >= eq. 9
    # (1.07 + 0.2508) / 2.16 = 0.611481, so the front axle takes >= 1273.44 N m and a small
    # front EM command is applied as is: level i gives i * 2250 / 224 = i * 10.044643 N m.
    hold = [profile("hold", [0, 10], [30, 30], v0_mps=28.0)]
    ep = run_episode(model_for(None, 3), hold, TOP, max_steps=6)
    np.testing.assert_array_equal(ep.applied[1:7, 0], [3, 6, 9, 12, 15, 18])
    np.testing.assert_allclose(ep.obs[1:7, 0, K.OBS_LEVEL], np.arange(3, 19, 3) / 224, rtol=1e-6)
    np.testing.assert_allclose(ep.out[:6, 0, K.O_TEM_F], np.arange(3, 19, 3) * 10.044643,
                               rtol=1e-6)
    np.testing.assert_allclose(ep.out[:6, 0, K.O_TEM_F] + ep.out[:6, 0, K.O_TFR_F],
                               0.611481 * 2082.549, rtol=1e-5)
    np.testing.assert_allclose(ep.out[:6, 0, K.O_BETA], 0.611481, atol=2e-6)
    free = run_episode(model_for(None, None), hold, TOP, max_steps=2)
    np.testing.assert_array_equal(free.applied[1:, 0], TOP)
    back = run_episode(model_for(None, 3), hold,
                       np.array([TOP] * 4 + [0] * 4), max_steps=8)
    np.testing.assert_array_equal(back.applied[1:9, 0], [3, 6, 9, 12, 9, 6, 3, 0])


# --- 12. allocator ------------------------------------------------------------------------
@pytest.mark.parametrize(("args", "expected"), [
    # em_f = min(500, 1000, 2000) = 500 < lo T = 1200: friction adds 700; rear 800 all EM
    ((500.0, 2000.0, 0.6, 0.95, 1000.0, 800.0), (500.0, 700.0, 800.0, 0.0)),
    # em_f = 2000 > hi T = 1800: EM cut to 1800; rear 200 = EM 100 + friction 100
    ((2000.0, 2000.0, 0.6, 0.9, 2500.0, 100.0), (1800.0, 0.0, 100.0, 100.0)),
    # command above the EM limit: em_f = 1000 (within [0.3, 1] T); rear EM limit 0
    ((1500.0, 2000.0, 0.3, 1.0, 1000.0, 0.0), (1000.0, 0.0, 0.0, 1000.0)),
    # command above the demand: em_f = T_tot = 1000, nothing left for the rear
    ((3000.0, 1000.0, 0.0, 1.0, 5000.0, 5000.0), (1000.0, 0.0, 0.0, 0.0)),
    ((700.0, 0.0, 0.5, 0.9, 1000.0, 1000.0), (0.0, 0.0, 0.0, 0.0)),  # no demand
    # lo == hi (infeasible band, beta fixed at 0.6): front 600 = EM 250 + friction 350
    ((250.0, 1000.0, 0.6, 0.6, 1000.0, 1000.0), (250.0, 350.0, 400.0, 0.0)),
])
def test_allocate_hand_cases(args: tuple, expected: tuple) -> None:
    assert K.allocate(*args) == pytest.approx(expected, abs=1e-9)


def test_allocate_invariants() -> None:
    rng = np.random.default_rng(0)
    for _ in range(3000):
        t_cmd, t_tot = rng.uniform(0, 2500), rng.choice([0.0, rng.uniform(0, 8000)])
        lo = rng.uniform(0, 1)
        hi = rng.choice([lo, rng.uniform(lo, 1)])
        lim_f, lim_r = rng.choice([0.0, rng.uniform(0, 2500)]), rng.uniform(0, 2500)
        em_f, fr_f, em_r, fr_r = K.allocate(t_cmd, t_tot, lo, hi, lim_f, lim_r)
        tol = 1e-9 * (t_tot + 1.0)
        assert min(em_f, fr_f, em_r, fr_r) >= -tol
        assert em_f + fr_f + em_r + fr_r == pytest.approx(t_tot, abs=tol)
        assert lo * t_tot - tol <= em_f + fr_f <= hi * t_tot + tol
        assert em_f <= min(t_cmd, lim_f) + tol and em_r <= lim_r + tol
        # the most regeneration the rules allow: front EM to its bound, rear EM to its limit
        assert em_f == pytest.approx(min(t_cmd, lim_f, hi * t_tot), abs=tol)
        assert em_r == pytest.approx(min(lim_r, t_tot - (em_f + fr_f)), abs=tol)


# --- 13. the demand is met ----------------------------------------------------------------
@pytest.mark.parametrize("params", [None, {"battery.max_charge_current_a": 50.0}])
@pytest.mark.parametrize("max_level_step", [3, None])
def test_demand_is_met_where_the_road_allows_it(params: dict | None,
                                                max_level_step: int | None) -> None:
    # Every substep applies the driver's demand, EM and friction together, unless it is more
    # than the road allows (z > mu cos a: the allocator applies mu cos a) or the ABS
    # releases torque; then less, never more.
    profiles = PAPER_PROFILES + random_profiles(16, seed=11)
    commands = np.random.default_rng(4).integers(0, N_LEVELS, (40, len(profiles)))
    ep = run_episode(model_for(params, max_level_step), profiles, commands, trace=True)
    assert ep.trace is not None
    met = limited = 0
    for b in range(len(profiles)):
        rows = ep.trace.of(b)
        applied = rows[:, [K.T_TEM_F, K.T_TFR_F, K.T_TEM_R, K.T_TFR_R]].sum(axis=1)
        demand = rows[:, K.T_DEMAND]
        free = (rows[:, K.T_ABS] == 0.0) & (rows[:, K.T_Z_APPLIED] == rows[:, K.T_Z])
        assert np.all(np.abs(applied - demand)[free] <= 1e-6 * demand[free] + 1e-6)
        assert np.all(applied <= demand * (1 + 1e-9) + 1e-9)
        met += np.count_nonzero(free & (demand > 500.0))
        limited += np.count_nonzero(~free)
    assert met > 500 and limited > 10  # the check saw real braking, and both cases
    out = ep.out
    braking = (out[..., K.O_DT] > 0.0) & (out[..., K.O_TTOT] > 0.0)
    np.testing.assert_allclose(out[..., K.O_DEMAND_MET][braking], np.minimum(
        out[..., K.O_APPLIED][braking] / out[..., K.O_TTOT][braking], 1.0))
    assert np.all(out[..., K.O_DEMAND_MET][~braking] == 1.0)  # nothing asked, nothing missed


def test_hard_braking_within_adhesion_meets_demand() -> None:
    # 52 / 55 mm: z = 0.84 / 0.9 on a mu = 1.2 road. The ideal split beta = (l_r + z h) / L
    # (0.739 / 0.757) puts both axles at k = z < mu, so no wheel needs to lock and the car
    # can decelerate at z g m / m_eff (eq. 2 with wheel inertia): 0.84 * 9.81 * 0.987190
    # = 8.135 and 0.9 * 9.81 * 0.987190 = 8.716 m/s^2, whatever the front level.
    for stroke_mm in (52.0, 55.0):
        z = K.braking_intensity(stroke_mm)
        for level in (0, TOP):
            ep = run_episode(model_for(NO_RESISTANCE, None),
                             [profile("hard", [0, 2], [stroke_mm] * 2, v0_mps=28.0, mu=1.2)],
                             level)
            v, t = ep.state[:, 0, K.S_VX], ep.state[:, 0, K.S_T]
            where = f"{stroke_mm} mm, level {level}, beta {ep.out[:, 0, K.O_BETA].round(3)}"
            assert np.all(ep.state[:, 0, [K.S_WF, K.S_WR]] > 0.0), f"wheel locked: {where}"
            assert (v[0] - v[-1]) / t[-1] == pytest.approx(z * G * M / M_EFF, rel=2e-2), where


def test_beta_is_a_share_for_a_tiny_demand() -> None:
    # A 1e-9 mm stroke: z = 1e-11, T_tot = 1623 * 1e-11 * 9.81 * 0.327 = 5.2064e-8 N m. The
    # allocation must still add up to it and beta = front / total must stay in [0, 1].
    for level in (0, TOP):
        ep = run_episode(model_for(None, 3), [profile("tiny", [0, 2], [1e-9, 1e-9])], level)
        out = ep.out[:, 0]
        np.testing.assert_allclose(out[:, K.O_TTOT], 5.2064e-8, rtol=1e-4)
        total = out[:, [K.O_TEM_F, K.O_TFR_F, K.O_TEM_R, K.O_TFR_R]].sum(axis=1)
        assert np.all((out[:, K.O_BETA] >= 0.0) & (out[:, K.O_BETA] <= 1.0 + 1e-6)), (
            f"level {level}: beta {out[:, K.O_BETA]}, applied {total} of {out[:, K.O_TTOT]} N m")
