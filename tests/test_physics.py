"""Physics tests: the kernel's component equations against hand calculations, and invariants.

Eq. 1 (pedal map), eq. 9-19 (ECE R13-H bounds), eq. 24 (charging current), eq. 6-8 (Dugoff
tire) and the implicit wheel-spin update with the ABS. Hand calculations are written out in
comments; the expected numbers are typed in, never recomputed with the code under test.
The powertrain's maps and allocator: tests/test_powertrain.py; the car's dynamics and
ledger: tests/test_dynamics.py; shared helpers: tests/physics_helpers.py.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from physics_helpers import (
    LF,
    LR,
    R_W,
    WB,
    H,
    model_for,
    profile,
    run_episode,
)

from regen_env import kernel as K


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


def test_closed_form_root_is_newtons_root() -> None:
    # Where Dugoff's force makes the wheel equation a quadratic (the linear range, and
    # saturated pure braking), its closed-form root must be the root bracketed Newton finds
    # (to Newton's tolerance, 1e-9 of J omega + h T_b), and the residual there must vanish
    # to rounding. Everywhere else (lateral slip on a saturated tire, a ground speed under
    # the slip floor, the slip clamp, a lock) solve_spin must give Newton's answer exactly.
    prm = model_for(NO_ABS).base_row
    rng = np.random.default_rng(5)
    counts = {"linear": 0, "saturated": 0, "newton": 0}
    for _ in range(4000):
        v = rng.uniform(0.0, 50.0) if rng.random() < 0.9 else rng.uniform(0.0, 0.6)
        w = v / R_W * (1.0 + rng.choice([rng.uniform(-0.1, 0.02), rng.uniform(-1.0, 0.05)]))
        mu_fz, cx, ca = rng.uniform(500.0, 12000.0), rng.uniform(5e4, 2e5), 1.0e5
        tb, h = rng.uniform(0.0, 1.2) * R_W * mu_fz, rng.choice([0.05, 0.01, 1.2e-3])
        theta, tan_a = rng.choice([1.0, 0.5]), rng.choice([0.0, rng.uniform(-0.05, 0.05)])
        args = (prm, w, tb, h, v, theta, tan_a, mu_fz, cx, ca)
        x = K.closed_form_root(*args)
        ref = K.newton_spin(*args, w)
        got = K.solve_spin(*args, w)
        where = f"w={w}, tb={tb}, h={h}, v={v}, theta={theta}, tan_a={tan_a}, mu_fz={mu_fz}"
        if x < 0.0:
            counts["newton"] += 1
            assert got == ref, where
            continue
        assert v >= prm[K.P_V_FLOOR] and got[0] == x and got[2] == tb, where
        scale = 1.126 * w + h * tb
        assert abs(x - ref[0]) * 1.126 <= 2e-9 * scale + 1e-11, where
        residual = K._spin_residual(prm, x, w, tb, h, v, theta, tan_a, mu_fz, cx, ca)[0]
        assert abs(residual) <= 1e-12 * scale + 1e-12, where
        sigma = (R_W * (w + theta * (x - w)) - v) / v
        lam = mu_fz * (1 + sigma) / (2 * np.hypot(cx * sigma, ca * tan_a))  # eq. 8
        counts["linear" if lam >= 1 else "saturated"] += 1
        assert lam >= 1 or (tan_a == 0 and sigma < 0), where
    assert min(counts.values()) > 400, counts  # every path exercised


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
