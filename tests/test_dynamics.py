"""Dynamics tests: analytic decelerations, the energy ledger, substep halving, random
episodes that stay physical, and the demand met where the road allows it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from physics_helpers import (
    J_W,
    N_LEVELS,
    NO_RESISTANCE,
    PAPER,
    PAPER_PROFILES,
    R_W,
    SINKS,
    TOP,
    Episode,
    G,
    M,
    assert_ledger_closes,
    given_up_kj,
    model_for,
    non_emergency_profiles,
    profile,
    run_episode,
    u_oc,
    z_peak,
)

from regen_env import kernel as K
from regen_env.env import observation_bounds
from regen_env.profiles import Profile, random_profile, random_profiles
from regen_env.profiles.generator import ALL_FAMILIES

# --- 7. analytic dynamics -----------------------------------------------------------------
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
        scale = K.cap_charging(prm, tables, em_f, em_r, w, w, u, soc, 0.05)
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
    # energy by under 0.1 % near the adhesion limit and in these 8 emergency stops too (it
    # moved by up to 1 % when the front axle was asked for mu F_z and locked; the emergency
    # family reaches 0.19 % on other draws: docs/model.md).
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


WIDER_HALVING = ("taps", "emergency", "press_release", "ice_patch")
"""The families whose battery energy halving from 50 ms moves by more than 0.1 %: under
0.3 % (docs/model.md; the worst measured, 0.245 %, is a taps profile of this test)."""


@pytest.mark.slow
def test_substep_halving_per_family_keeps_the_documented_bounds() -> None:
    # docs/model.md ("Per family the promise does not hold everywhere"): from 50 ms under
    # 0.1 % but in four families, under 0.3 % in those; from 25 ms under 0.1 % in all.
    # The first 4 of the 24 profiles per family of scripts/physics_checks.py
    # halving-families, and random levels (other draws than its: one batch here).
    per = 4
    profiles = [random_profile(np.random.default_rng([5, i]), family=family)
                for family in ALL_FAMILIES for i in range(per)]
    bound = np.repeat([3e-3 if f in WIDER_HALVING else 1e-3 for f in ALL_FAMILIES], per)
    commands = np.random.default_rng(1).integers(0, N_LEVELS, (80, len(profiles)))
    for max_level_step in (3, None):
        e50, e25, e12 = (_battery_kj(sub, max_level_step, profiles, commands)
                         for sub in (0.05, 0.025, 0.0125))
        coarse, fine = np.abs(e50 / e25 - 1), np.abs(e25 / e12 - 1)
        for rel, limit, step in ((coarse, bound, 50), (fine, 1e-3, 25)):
            worst = int(np.argmax(rel / limit))
            assert np.all(rel < limit), (
                f"D={max_level_step}, from {step} ms: {profiles[worst].name} moves by "
                f"{rel[worst]:.3%}")


def test_substeps_end_at_pedal_events_but_never_a_few_ulps_apart() -> None:
    # Hand case: 40 mm/s from 0 crosses the kink strokes 10 and 15 at 0.25 and 0.375 s.
    prof = np.zeros((3, 4))
    prof[0, :3], prof[1, :3] = [0.0, 1.0, 2.0], [0.0, 40.0, 40.0]
    assert K.next_event(prof, 3, 0.0, 0.5) == 0.25
    assert K.next_event(prof, 3, 0.25, 0.5) == 0.375
    # a breakpoint, or a kink crossing, a few ulps away is straddled, not a substep end
    assert K.next_event(prof, 3, 1.0 - 1e-13, 1.5) == 1.5  # the old rule: 1.0
    assert K.next_event(prof, 3, 0.0, 0.25 + 0.5 * K.MIN_SUBSTEP_S) == 0.25 + 0.5 * K.MIN_SUBSTEP_S
    # In episodes: every substep but a car's stopping one lasts at least MIN_SUBSTEP_S
    # (before, a kink crossing rounded just before a breakpoint made substeps of 4e-16 s,
    # whose wheel-closing force was rounding / h: about 1 in 7 000 substeps under 1e-5 s).
    model = model_for(None, None)
    profiles = random_profiles(512, seed=21)
    b = model.new_batch(len(profiles), max(p.t_s.size for p in profiles))
    for i, p in enumerate(profiles):
        model.load(b, i, p)
    rec = model.new_trace(len(profiles), 600)
    b.command[:] = TOP // 3
    for _ in range(60):
        model.step(b, rec)
    for i in range(len(profiles)):
        dt = rec.rows[i, :rec.length[i], K.T_DT]
        assert rec.length[i] < 600
        stopped = b.state[i, K.S_DONE] != 0.0
        assert np.all(dt[:-1 if stopped else None] >= K.MIN_SUBSTEP_S), profiles[i].name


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
