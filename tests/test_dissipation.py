"""Physics that never creates energy: steering, sliding, the adhesion limit, grade, stopping.

A closed ledger is necessary, not sufficient: here every sink must grow step by step, the
car's mechanical energy must never grow, and the edges (emergency stops at the grip limit,
the stop event, a grade) are checked against hand calculations. Geometry: the paper's
Table 1 (m = 1623 kg, l_f = 1.09 m, l_r = 1.07 m, h = 0.627 m, L = 2.16 m).
"""

from __future__ import annotations

import functools
import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from regen_env import kernel as K
from regen_env.info import ledger_dict
from regen_env.model import VehicleModel, state_view
from regen_env.overrides import with_overrides
from regen_env.params import get_preset
from regen_env.profiles import Profile, paper_profile, random_profiles

SINK_COLUMNS = tuple(range(2, 9)) + (9, 10, 11, 12, 13, 14, 15)
"""Ledger columns of every sink: the seven top-level ones and the front/rear details."""
G = 9.81


@functools.cache
def _model(overrides: tuple, n_levels: int, max_level_step: int | None) -> VehicleModel:
    return VehicleModel(with_overrides(get_preset("paper"), dict(overrides)), n_levels,
                        max_level_step)


def model_for(params: dict | None = None, n_levels: int = 225,
              max_level_step: int | None = 3) -> VehicleModel:
    return _model(tuple(sorted((params or {}).items())), n_levels, max_level_step)


def episode(model: VehicleModel, profile: Profile, levels, trace: bool = False,
            max_steps: int = 200):
    """Step one car until it ends; (ledgers (K + 1, N_LEDGER) from reset, outs, trace)."""
    b = model.new_batch(1, profile.t_s.size)
    model.load(b, 0, profile)
    rec = model.new_trace(1, 40000) if trace else None
    ledgers, outs = [np.zeros(K.N_LEDGER)], []
    levels = np.atleast_1d(levels)
    for k in range(max_steps):
        b.command[0] = levels[k % levels.size]
        model.step(b, rec)
        ledgers.append(b.out[0, K.O_LEDGER:].copy())
        outs.append(b.out[0].copy())
        if b.out[0, K.O_STOPPED] or b.out[0, K.O_TRUNC]:
            break
    return np.array(ledgers), np.array(outs), (rec.of(0) if rec is not None else None), b


def assert_sinks_grow(ledgers: np.ndarray) -> None:
    """Each sink non-decreasing step by step, and the mechanical energy never growing."""
    steps = np.diff(ledgers, axis=0)
    scale = 1e-9 * (1.0 + np.abs(ledgers[:, :2].sum(axis=1)).max())  # rounding, kJ
    names = list(K.LEDGER_KEYS) + list(K.LEDGER_DETAIL_KEYS)
    for col in SINK_COLUMNS:
        worst = steps[:, col].min()
        assert worst >= -scale, f"{names[col]} fell by {-worst:.3g} kJ in a step"
    given_up = ledgers[:, 0] + ledgers[:, 1]  # kinetic + potential energy given up
    assert np.all(np.diff(given_up) >= -scale), "the car gained mechanical energy"
    closure = ledgers[:, 16]
    assert np.all(np.abs(closure) <= 1e-9 * (1.0 + np.abs(given_up))), "ledger open"


# --- 1. energy from nothing under steering ---------------------------------------------------
ISSUE_CASE = {"name": "s", "t_s": [0, 5.69], "pedal_mm": [27.1, 2.0], "v0_mps": 45,
              "mu": 0.674, "grade_rad": -0.0719, "steer_rad": [0.413, 0.026]}
"""A heavy car braking out of a sharp steer on a downhill: it used to speed up from 45 to
63 m/s, with tire slip at -2 879 kJ."""


def test_the_steering_case_that_made_energy_now_dissipates() -> None:
    env = gym.make("regen_env/RegenBraking-v0", profile=ISSUE_CASE,
                   params={"vehicle.mass_kg": 2734}, n_levels=2, max_level_step=None)
    env.reset(seed=0)
    ledgers, speeds = [np.zeros(K.N_LEDGER)], []
    for action in [0, 1, 1, 1, 0, 1, 1, 0, 1, 0, 0, 0]:
        _, _, terminated, truncated, info = env.step(action)
        ledgers.append(np.array([info[f"ledger_{k}"] for k in K.LEDGER_KEYS
                                 + K.LEDGER_DETAIL_KEYS]))
        speeds.append(info["speed_mps"])
        if terminated or truncated:
            break
    ledgers_arr = np.array(ledgers)
    assert_sinks_grow(ledgers_arr)
    # 45 m/s to about 17 m/s; the 2.1 MJ it gives up go mostly into the sliding tires
    assert max(speeds) < 45.0 and speeds[-1] < 20.0
    assert ledgers_arr[-1, 8] > 1000.0 and ledgers_arr[-1, 0] > 2000.0


@st.composite
def steering_scenarios(draw):
    n = draw(st.integers(2, 6))
    t = np.concatenate([[0.0], np.cumsum(draw(st.lists(st.floats(0.2, 3.0), min_size=n - 1,
                                                       max_size=n - 1)))])
    pedal = draw(st.lists(st.one_of(st.floats(0.0, 80.0), st.sampled_from([0.0, 20.0, 80.0])),
                          min_size=n, max_size=n))
    steer = draw(st.lists(st.floats(-0.45, 0.45), min_size=n, max_size=n))
    scale = draw(st.sampled_from([0.02, 0.2, 1.0]))
    prof = Profile("hypo", t, np.array(pedal), v0_mps=draw(st.floats(1.0, 55.0)),
                   mu=draw(st.floats(0.1, 1.2)), grade_rad=draw(st.floats(-0.2, 0.2)),
                   load_kg=draw(st.floats(0.0, 500.0)), steer_rad=np.array(steer) * scale)
    params = draw(st.sampled_from([(), (("vehicle.mass_kg", 2734.0),),
                                   (("vehicle.mass_kg", 1100.0),),
                                   (("vehicle.abs_adhesion_use", 1.0),)]))
    max_level_step = draw(st.sampled_from([None, 3]))
    levels = draw(st.lists(st.integers(0, 224), min_size=1, max_size=30))
    return prof, dict(params), max_level_step, levels


# derandomize: the same examples on every run, so a failure is reproducible in CI
@settings(max_examples=120, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(steering_scenarios())
def test_every_sink_grows_with_steering_grade_and_low_friction(scenario) -> None:
    prof, params, max_level_step, levels = scenario
    ledgers, outs, _, b = episode(model_for(params, max_level_step=max_level_step), prof,
                                  levels)
    assert_sinks_grow(ledgers)
    assert np.all(outs[:, K.O_SPEED] >= 0.0)


# --- 2. stopping on the planar speed -----------------------------------------------------------
def test_a_car_sliding_sideways_is_not_stopped() -> None:
    # 30 m/s with the front steered 0.1 rad and a light rear-only brake: the car spins, its
    # v_x passes through zero while it slides sideways at 17 m/s (that used to end the
    # episode, with a negative speed). It ends when its planar speed reaches the stop speed:
    # rolling backwards against the light brake (a 5 mm stroke cannot hold a wheel the
    # ground turns), after about 20 s (in under 6 s while both wheels were held at rest, until
    # 2026-12-25).
    model = model_for(max_level_step=None)
    prof = Profile("slide", np.array([0.0, 40.0]), np.array([5.0, 5.0]), v0_mps=30.0,
                   steer_rad=np.array([0.1, 0.1]))
    b = model.new_batch(1, 2)
    model.load(b, 0, prof)
    vx, speed, ledgers = [], [], [np.zeros(K.N_LEDGER)]
    while not (b.out[0, K.O_STOPPED] or b.out[0, K.O_TRUNC]):
        b.command[0] = 0
        model.step(b)
        vx.append(state_view(b.state[0]).vx_mps)
        speed.append(b.out[0, K.O_SPEED])
        ledgers.append(b.out[0, K.O_LEDGER:].copy())
    i = int(np.argmin(vx))
    assert vx[i] < -1.0 and speed[i] > 5.0  # backwards along its axis, still sliding
    assert b.out[0, K.O_STOPPED] == 1.0
    assert speed[-1] == pytest.approx(0.3, rel=0.05)
    assert min(speed[:-1]) > 0.3
    assert_sinks_grow(np.array(ledgers))


def test_a_car_spun_round_rolls_backwards_on_wheels_no_brake_holds() -> None:
    # No pedal, 0.2 rad of steer from 30 m/s: the car spins and slides backwards. No brake
    # torque holds the wheels, so they roll backwards (r omega = u_r = v_x at the rear once
    # the spin has settled) and nothing reaches the brakes or the machines. Until
    # 2026-12-25 both were held at rest for 1-1.5 s, the car skidding on them, and about
    # 2 J went to the friction brakes with the pedal at 0.
    model = model_for(max_level_step=None)
    prof = Profile("spin", np.array([0.0, 15.0]), np.array([0.0, 0.0]), v0_mps=30.0, mu=0.9,
                   steer_rad=np.array([0.2, 0.2]))
    b = model.new_batch(1, 2)
    model.load(b, 0, prof)
    ledgers, rolling = [np.zeros(K.N_LEDGER)], []
    rw = model.preset.vehicle.wheel_radius_m
    while not (b.out[0, K.O_STOPPED] or b.out[0, K.O_TRUNC]):
        b.command[0] = 0
        model.step(b)
        ledgers.append(b.out[0, K.O_LEDGER:].copy())
        s = state_view(b.state[0])
        if s.time_s >= 6.0:
            rolling.append((s.vx_mps, rw * s.wheel_rear_rad_s))
    arr = np.array(ledgers)
    assert_sinks_grow(arr)
    led = ledger_dict(arr[-1])
    assert led["friction_kj"] == 0.0 and led["battery_kj"] == 0.0 and led["motor_loss_kj"] == 0.0
    vx, rim = np.array(rolling).T
    assert np.all(vx < -5.0)  # still sliding backwards at the end of the 15 s
    np.testing.assert_allclose(rim, vx, rtol=0.01)  # rolling: rim speed = ground speed


@pytest.mark.parametrize("stop_speed", [0.3, 0.05, 0.01])
@pytest.mark.parametrize("case", ["emergency", "creep", "curve"])
def test_the_stop_event_lands_on_the_stop_speed(stop_speed: float, case: str) -> None:
    t = np.array([0.0, 0.2, 30.0])
    pedal, v0, steer = {"emergency": ([0.0, 80.0, 80.0], 28.0, None),
                        "creep": ([0.0, 12.0, 12.0], 6.0, None),
                        "curve": ([0.0, 30.0, 30.0], 15.0, [0.0, 0.05, 0.05])}[case]
    prof = Profile(case, t, np.array(pedal), v0_mps=v0,
                   steer_rad=None if steer is None else np.array(steer))
    model = model_for({"sim.stop_speed_mps": stop_speed})
    _, outs, _, _ = episode(model, prof, 224)
    assert outs[-1, K.O_STOPPED] == 1.0
    assert outs[-1, K.O_SPEED] == pytest.approx(stop_speed, rel=0.05)


# --- 3. braking at the adhesion limit ---------------------------------------------------------
def abs_slip(mu_fz: float, use: float = 0.85, cx: float = 1.5e5) -> float:
    """The ABS's slip limit s* = 1 / (1 + 4 C_x (1 - k) / (mu F_z)) (Dugoff, eq. 6, 8)."""
    return 1.0 / (1.0 + 4.0 * cx * (1.0 - use) / mu_fz)


@pytest.mark.parametrize("mu", [0.3, 0.6, 0.9])
@pytest.mark.parametrize("level", [0, 224])
def test_emergency_stop_brakes_at_the_grip_limit_with_rolling_wheels(mu: float,
                                                                     level: int) -> None:
    # 80 mm demands z = 1.4, more than any of these roads gives: the allocator applies
    # 0.85 mu g (the ABS's share), split ideally, and the ABS keeps every wheel rolling.
    # Operating slips: the front axle carries at most m g (l_r + mu h) / L (mu g braking),
    # 12 046 N at mu = 0.9: mu F_z = 10 842 N, s* = 1 / (1 + 90 000 / 10 842) = 0.1075;
    # tire slip then takes about s* of the braking work on that axle (under 10 % of the
    # kinetic energy), and the deceleration is about 0.85 mu g plus drag.
    model = model_for(max_level_step=None)
    prof = Profile("stop", np.array([0.0, 30.0]), np.array([80.0, 80.0]), v0_mps=28.0, mu=mu)
    ledgers, outs, trace, b = episode(model, prof, level, trace=True)
    t_stop = outs[:, K.O_DT].sum()
    assert outs[-1, K.O_STOPPED] == 1.0
    mean_decel = (28.0 - outs[-1, K.O_SPEED]) / t_stop
    assert mean_decel >= 0.80 * mu * G
    ke0 = 0.5 * (1623.0 + 4 * 0.563 / 0.327**2) * 28.0**2 * 1e-3
    assert ledgers[-1, 8] <= 0.10 * ke0
    front_limit = abs_slip(mu * 1623.0 * G * (1.07 + mu * 0.627) / 2.16)
    assert trace[:, [K.T_SLIP_F, K.T_SLIP_R]].min() >= -front_limit * (1 + 1e-6)
    rolling = trace[:-1]  # the wheels turn until the car has stopped
    assert np.all(rolling[:, K.T_SLIP_F] > -0.5) and np.all(rolling[:, K.T_SLIP_R] > -0.5)
    assert np.all(b.state[0, [K.S_WF, K.S_WR]] > 0.0)
    assert np.all(outs[:, K.O_DEMAND_MET] < 0.8)  # reported: 80 mm is more than the road
    assert_sinks_grow(ledgers)


def test_without_abs_the_road_limit_still_applies() -> None:
    # With the ABS off (use 1), the allocator asks each axle for mu F_z at z = mu: the demand
    # above the road's limit no longer loads the front axle alone (71-94 % of the torque
    # before), and the band holds at every substep.
    model = model_for({"vehicle.abs_adhesion_use": 1.0}, max_level_step=None)
    prof = Profile("stop", np.array([0.0, 30.0]), np.array([80.0, 80.0]), v0_mps=28.0, mu=0.9)
    _, _, trace, _ = episode(model, prof, 0, trace=True)
    braking = trace[trace[:, K.T_DEMAND] > 0]
    np.testing.assert_allclose(braking[:, K.T_Z_APPLIED], 0.9)
    assert np.all(braking[:, K.T_BETA] <= 0.77)  # the ideal split at mu: 0.7566


# --- 4. load transfer on a grade -----------------------------------------------------------------
@pytest.mark.parametrize(("grade", "front_n", "rear_n"), [
    # m = 1623 kg, a_x = -3 m/s^2: F_zf = m (g l_r cos a - (a_x + g sin a) h) / L
    # a = 0.1: cos 0.99500417, sin 0.09983342, (a_x + g sin a) h = -1.266938:
    #   F_zf = 1623 (10.444279 + 1.266938) / 2.16 = 8799.664, F_zr = 7042.424
    #   (without the grade term F_zf would be 9261.064: 5.2 % too heavy)
    (0.1, 8799.664, 7042.424),
    (-0.1, 9722.463, 6119.625),
    # a = 0.3: (a_x + g sin a) h = -0.063294: F_zf = 7582.396 (8948.201 without: 18 %)
    (0.3, 7582.396, 7628.118),
    (-0.3, 10314.005, 4896.509),
])
def test_load_transfer_on_a_grade(grade: float, front_n: float, rear_n: float) -> None:
    prof = Profile("g", np.array([0.0, 1.0]), np.array([0.0, 0.0]), grade_rad=grade)
    model = model_for()
    b = model.new_batch(1, 2)
    model.load(b, 0, prof)
    fzf, fzr = K.normal_loads(b.params[0], -3.0)
    assert fzf == pytest.approx(front_n, abs=1e-3)
    assert fzr == pytest.approx(rear_n, abs=1e-3)
    assert fzf + fzr == pytest.approx(1623.0 * G * math.cos(grade))  # no vertical force lost


# --- 5. the band holds where it is computed ----------------------------------------------------
def test_beta_stays_inside_the_band_at_every_substep() -> None:
    # The allocator clips the front axle into [lo, hi] of the substep's own intensity; the
    # applied share equals it wherever the ABS is idle (below the adhesion limit it always
    # is on these profiles). Interval means could leave the band when z crosses an ECE
    # range end inside the interval; the substep trace cannot.
    profiles = [paper_profile(i) for i in (1, 2, 3)] + random_profiles(12, seed=31)
    for max_level_step in (3, None):
        model = model_for(max_level_step=max_level_step)
        for prof in profiles:
            for levels in (0, 224, np.arange(0, 225, 17)):
                _, _, trace, _ = episode(model, prof, levels, trace=True)
                live = (trace[:, K.T_DEMAND] > 1.0) & (trace[:, K.T_ABS] == 0.0)
                beta, lo, hi = (trace[live, c] for c in (K.T_BETA, K.T_BETA_LO, K.T_BETA_HI))
                assert np.all(beta >= lo - 1e-9) and np.all(beta <= hi + 1e-9), prof.name
                assert live.sum() > 0.5 * (trace[:, K.T_DEMAND] > 1.0).sum()


def test_interval_outputs_are_the_substeps_means() -> None:
    # The interval's torques are time means of its substeps' (what the trace shows).
    model = model_for()
    prof = paper_profile(3)
    b = model.new_batch(1, prof.t_s.size)
    model.load(b, 0, prof)
    rec = model.new_trace(1, 400)
    for _ in range(9):
        start = int(rec.length[0])
        b.command[0] = 224
        model.step(b, rec)
        rows = rec.of(0)[start:]
        dt = rows[:, K.T_DT]
        assert dt.sum() == pytest.approx(b.out[0, K.O_DT])
        for t_col, o_col in ((K.T_TEM_F, K.O_TEM_F), (K.T_TFR_R, K.O_TFR_R),
                             (K.T_DEMAND, K.O_TTOT)):
            assert np.dot(rows[:, t_col], dt) / dt.sum() == pytest.approx(b.out[0, o_col])
    assert ledger_dict(b.out[0, K.O_LEDGER:])["battery_kj"] > 0.0


def test_the_named_state_view_reads_the_kernel_row() -> None:
    # A replayed state, read by name: its planar speed is what the env reports, the time
    # and the stop flag are the interval's end.
    from dp_expert.rollout import replay

    model = model_for(max_level_step=None)
    prof = Profile("c", np.array([0.0, 3.0]), np.array([20.0, 20.0]), v0_mps=15.0,
                   steer_rad=np.array([0.05, 0.05]))
    states, _ = replay(model, prof, np.full(6, 100))
    view = state_view(states[3])
    assert view.time_s == pytest.approx(1.5) and not view.stopped
    assert view.vy_mps != 0.0 and view.yaw_rate_rad_s != 0.0  # it turns
    b = model.new_batch(1, 2)
    model.load(b, 0, prof)
    for _ in range(4):
        b.command[0] = 100
        model.step(b)
    assert state_view(b.state[0]).speed_mps == b.out[0, K.O_SPEED]
    assert state_view(b.state[0]) == state_view(replay(model, prof, np.full(6, 100))[0][4])


def test_a_wheel_turning_backwards_solves_to_its_root_and_keeps_the_ledger_closed() -> None:
    # Edges of the backward-turning wheel (a review, 2026-12-25): a light brake does not
    # stop a wheel turning backwards at once; the mid-point rule's upper bracket holds for
    # a wheel that starts backwards; a braked wheel the ground turns forwards again stops
    # at rest first, with no ABS in between (the ABS had lifted it forwards there, the
    # brake's work changed sign and the ledger opened by 0.8 kJ in a step).
    from regen_env.wheel import _spin_residual, newton_spin, solve_spin

    model = model_for(max_level_step=None)
    prm = model.base_row.copy()
    cx, ca = prm[K.P_CXF], prm[K.P_CAF]
    for v in (0.0, 0.05, -0.5):  # a 1 N m brake on a wheel at -20 rad/s: it turns on
        x, _, tb = solve_spin(prm, -20.0, 1.0, 1e-3, v, 1.0, 0.0, 4500.0, cx, ca, -20.0)
        assert -20.0 < x < -18.0 and tb == 1.0
    x, fx, _ = newton_spin(prm, -20.0, 0.0, 0.05, 0.1, 0.5, 0.0, 4500.0, cx, ca, -20.0)
    g = _spin_residual(prm, x, -20.0, 0.0, 0.05, 0.1, 0.5, 0.0, 4500.0, cx, ca)[0]
    assert x > 0.0 and abs(g) < 1e-6  # the root, not the bracket's edge
    for w0 in (-20.0, -10.0, 0.0):
        prof = Profile("back", np.array([0.0, 10.0]), np.array([30.0, 30.0]), v0_mps=5.0)
        b = model.new_batch(1, 2)
        model.load(b, 0, prof)
        model.observe(b)
        b.state[0, [K.S_WF, K.S_WR]] = w0
        before = np.zeros((1, K.N_LEDGER))
        K.ledgers(b.state, b.params, before)
        b.command[0] = 0
        model.step(b)
        after = b.out[:, K.O_LEDGER:]
        closure = ledger_dict(after[0])["detail"]["closure_error_kj"]
        assert abs(closure - ledger_dict(before[0])["detail"]["closure_error_kj"]) < 1e-9
        assert ledger_dict(after[0])["friction_kj"] >= 0.0
