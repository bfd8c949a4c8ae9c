"""Hand values at the edges of the model: a slow car stopping at the grip limit, a battery
that fills up mid-stop, a car braked past its tipping point (docs/model.md, "Battery",
"Stopping" and "Braking at the adhesion limit").
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from env_helpers import STOP_SPEED_MPS, TOP
from physics_helpers import (
    PAPER,
    SINKS,
    assert_ledger_closes,
    model_for,
    profile,
    run_episode,
    u_oc,
)

from regen_env import kernel as K
from regen_env.components import ece_beta_bounds
from regen_env.env import RegenBrakingEnv
from regen_env.profiles import paper_profile


def _hard_stop(v0: float, mu: float) -> RegenBrakingEnv:
    env = RegenBrakingEnv(profile={"name": "slow", "t_s": [0.0, 10.0], "pedal_mm": [80.0, 80.0],
                                   "v0_mps": v0, "mu": mu})
    env.reset()
    return env


@pytest.mark.parametrize("mu", [0.3, 0.9])
@pytest.mark.parametrize("v0", [0.35, 0.5, 0.62, 0.76])
def test_a_slow_car_at_the_grip_limit_stops_at_the_stop_speed(v0: float, mu: float) -> None:
    # The first substep predicts the end speed from the deceleration the car starts with.
    # Seeded from the pedal's 13.8 m/s2 at 80 mm instead of what the road gives (0.85 mu g),
    # the front wheel was solved against a negative end speed, locked, and the stop came
    # out at 0.243 m/s instead of 0.3 (v0 0.32-0.76 m/s).
    env = _hard_stop(v0, mu)
    for _ in range(4):
        _, _, terminated, _, info = env.step(0)
        if terminated:
            break
    assert terminated
    assert info["speed_mps"] == pytest.approx(STOP_SPEED_MPS, rel=1e-3)


@pytest.mark.parametrize("grade", [0.0, 0.1])
def test_the_first_deceleration_estimate_is_what_the_road_gives(grade: float) -> None:
    # hand value: 80 mm asks for more than mu = 0.3 gives; the allocator applies the ABS's
    # share of mu (0.85, vehicle.abs_adhesion_use) times cos a, so the estimate is
    # -(0.85 * 0.3 * g cos a + f_r g cos a + g sin a + k_aero v0^2 / m), the forces every
    # later substep's estimate holds (the grade and cos a were left out before 2026-12-22)
    env = RegenBrakingEnv(profile={"name": "slow", "t_s": [0.0, 10.0],
                                   "pedal_mm": [80.0, 80.0], "v0_mps": 20.0, "mu": 0.3,
                                   "grade_rad": grade})
    env.reset()
    st, prm = env._batch.state[0], env._batch.params[0]
    g, c, s = prm[K.P_G], math.cos(grade), math.sin(grade)
    expected = -(0.85 * 0.3 * g * c + prm[K.P_FROLL] * g * c + g * s
                 + prm[K.P_KAERO] * 20.0 ** 2 / prm[K.P_MASS])
    assert st[K.S_AX] == pytest.approx(expected, rel=1e-12)


def test_a_battery_that_fills_mid_stop_takes_only_what_it_can_hold() -> None:
    # From SoC 0.999999 the battery holds 1e-6 of its 600 000 A s: 0.6 A s, about 0.24 kJ at
    # its full open-circuit voltage. Capped only at SoC >= 1, a whole substep's 400 A went in
    # (20 A s, 7.8 kJ) and the SoC ended at 1.00003.
    soc0 = 0.999999
    env = RegenBrakingEnv(profile={"name": "full", "t_s": [0.0, 10.0],
                                   "pedal_mm": [40.0, 40.0], "v0_mps": 28.0},
                          params={"battery.initial_soc": soc0})
    env.reset()
    prm = env._batch.params[0]
    q_as = prm[K.P_QAS]
    u_full = K.open_circuit_voltage(prm, env.model.tables, 1.0)
    headroom_kj = (1.0 - soc0) * q_as * u_full * 1e-3
    stored = []
    for _ in range(3):
        _, _, _, _, info = env.step(TOP)
        stored.append(info["ledger_battery_kj"])
        assert env._batch.state[0, K.S_SOC] <= 1.0 + 1e-12
    assert 0.99 * headroom_kj <= stored[0] <= headroom_kj * (1 + 1e-9)
    assert stored[1] == stored[2] == stored[0]  # full: the rest goes to the friction brakes
    kinetic = info["ledger_kinetic_kj"] + info["ledger_potential_kj"]
    sinks = sum(info[f"ledger_{k}"] for k in ("battery_kj", "battery_loss_kj", "motor_loss_kj",
                                               "friction_kj", "aero_kj", "rolling_kj",
                                               "tire_slip_kj"))
    assert sinks == pytest.approx(kinetic, rel=1e-9)
    assert np.isfinite(kinetic)


@pytest.mark.parametrize("substep_s", [0.05, 0.0125])
def test_the_steady_sideslip_does_not_depend_on_the_substep(substep_s: float) -> None:
    # Steady cornering at 10 m/s, delta = 0.01 rad, no pedal: the bicycle's steady state is
    # v_y = l_r r - m v_x^2 r l_f / (L C_r) (about 0.0180 m/s here; Dugoff's secant stiffness
    # and the load transfer move it by a few tenths of a percent). With the whole rotation
    # after the forces the stored v_y was first order in the substep: 0.0082 at 50 ms.
    env = RegenBrakingEnv(profile={"name": "curve", "t_s": [0.0, 20.0], "pedal_mm": [0.0, 0.0],
                                   "v0_mps": 10.0, "steer_rad": [0.01, 0.01]},
                          params={"sim.substep_s": substep_s})
    env.reset()
    for _ in range(12):
        env.step(0)
    st, prm = env._batch.state[0], env._batch.params[0]
    lf, lr, vx, r = prm[K.P_LF], prm[K.P_LR], st[K.S_VX], st[K.S_R]
    bicycle = lr * r - prm[K.P_MASS] * vx * vx * r * lf / ((lf + lr) * prm[K.P_CAR])
    assert st[K.S_VY] == pytest.approx(bicycle, rel=0.01)


HARD_80MM = {"name": "hard", "t_s": [0.0, 0.3, 6.0], "pedal_mm": [0.0, 80.0, 80.0],
             "v0_mps": 30.0, "mu": 0.9}


@pytest.mark.parametrize(("params", "prof", "level"), [
    ({"sim.substep_s": 0.1}, {"name": "slow2", "t_s": [0.0, 3.0], "pedal_mm": [30.0, 30.0],
                              "v0_mps": 2.0, "mu": 0.9}, 0),
    ({"sim.substep_s": 0.1}, {"name": "slow5", "t_s": [0.0, 3.0], "pedal_mm": [30.0, 30.0],
                              "v0_mps": 5.0, "mu": 0.9}, TOP),
    ({"sim.substep_s": 0.1, "sim.slip_speed_floor_mps": 0.981, "sim.stop_speed_mps": 0.05},
     HARD_80MM, 112),
    ({"sim.substep_s": 0.05, "sim.slip_speed_floor_mps": 0.4905, "sim.stop_speed_mps": 0.01},
     HARD_80MM, 112),
    ({"sim.substep_s": 0.02, "sim.slip_speed_floor_mps": 0.1962, "sim.stop_speed_mps": 0.02},
     HARD_80MM, 112),
], ids=["substep-0.1-2mps", "substep-0.1-5mps", "both-0.1", "both-0.05", "both-0.02"])
def test_at_the_numerical_bounds_a_stop_stops_and_no_sink_falls(params, prof, level):
    # sim.substep_s and sim.slip_speed_floor_mps are refused past these bounds, where these
    # stops sped up again with the tire-slip sink falling (regen_env.params.MAX_SUBSTEP_S,
    # Preset: the floor at least g times the substep); at the bounds the car slows
    # monotonically and stops, also with both at their bounds and a low stop speed
    env = RegenBrakingEnv(profile=prof, params=params, max_level_step=None)
    env.reset()
    last, speeds = np.zeros(len(SINKS)), [prof["v0_mps"]]
    while True:
        *_, terminated, truncated, info = env.step(level)
        sinks = np.array([info[f"ledger_{k}"] for k in SINKS])
        assert np.all(sinks >= last - 1e-12), f"a sink fell at {info['time_s']} s"
        last = sinks
        speeds.append(info["speed_mps"])
        if terminated or truncated:
            break
    assert terminated and np.all(np.diff(speeds) <= 0.0)


@pytest.mark.parametrize(("path", "value", "message"), [
    ("sim.substep_s", 0.11, "must be at most 0.1 s"),
    ("sim.slip_speed_floor_mps", 0.48, r"must be at least vehicle.gravity_mps2 \* "
                                      r"sim.substep_s = 0.4905 m/s"),
    ("battery.nominal_voltage_v", 800.0, r"must lie within open_circuit_voltage_v \(320.0-395.0"),
    ("battery.nominal_voltage_v", 36.0, ".*scale the table with it")])
def test_numerical_settings_past_their_verified_bounds_are_refused(path, value, message):
    with pytest.raises(ValueError, match=f"{re.escape(path)}: {message}"):
        RegenBrakingEnv(params={path: value})


LIFT = {"vehicle.cg_to_front_axle_m": 0.75, "vehicle.cg_to_rear_axle_m": 1.41}
"""Weight forward (65 % on the front axle), the paper's CG height: tips at z = 1.196."""


@pytest.mark.parametrize("grade", [0.0, -0.1])
def test_a_car_past_its_tipping_point_brakes_at_it(grade: float) -> None:
    # Hand values: with l_f = 0.75 m and h = 0.627 m the rear axle's load is gone at
    # z = l_f cos a / h (1.196 on a level road), below the 1.275 that the ABS's share of
    # mu = 1.5 allows and the 1.4 that 80 mm asks for. Limited by mu alone, the ideal split
    # was beta = (l_r + z h) / L = 1.023: the rear motor drove its wheel (-150 N m and
    # below), its loss sink fell and the car gained 45 kJ it was not given.
    c = math.cos(grade)
    lo, hi, z = ece_beta_bounds(1.4, 0.85 * 1.5, c, 0.75, 1.41, 0.627)
    assert lo == pytest.approx(1.0, abs=1e-12) and hi == pytest.approx(1.0, abs=1e-12)
    assert z == pytest.approx(0.75 * c / 0.627, rel=1e-12)
    model = model_for(LIFT, None)
    tip = profile("tip", [0.0, 10.0], [80.0, 80.0], v0_mps=25.0, mu=1.5, grade_rad=grade)
    for level in (0, TOP):
        ep = run_episode(model, [tip], level)
        out = ep.out[:, 0]
        assert np.all(out[:, K.O_TEM_R] >= 0.0) and np.all(out[:, K.O_TFR_R] >= 0.0)
        assert np.all(out[:, K.O_BETA] <= 1.0 + 1e-12)
        ledgers = [ep.ledger(k) for k in range(len(ep.out))]
        for key in (*SINKS, "motor_loss_front_kj", "motor_loss_rear_kj"):
            values = [np.asarray(g[key] if key in g else g["detail"][key]).item()
                      for g in ledgers]
            assert np.all(np.diff(values) >= -1e-12), key
        assert_ledger_closes(ep.ledger())


def test_a_nearly_full_battery_on_the_rear_motor_ends_full() -> None:
    # From SoC 0.999 on paper profile 1 with the rear motor alone (level 0, no rate limit).
    # The last substep before full leaves about 1.2 A for its 50 ms, a cap of a few hundred
    # watts, below the machine's fixed losses; the charging cap's fixed point diverged there
    # and let 22 A in (SoC 1.0000017, 0.41 kJ more than the battery holds).
    soc0 = 0.999
    ep = run_episode(model_for({"battery.initial_soc": soc0}, None), [paper_profile(1)], 0)
    assert np.all(ep.state[:, 0, K.S_SOC] <= 1.0)
    soc = np.linspace(soc0, 1.0, 10_001)
    holds_kj = np.trapezoid(u_oc(soc), soc) * PAPER.battery.capacity_as * 1e-3
    stored = np.asarray(ep.ledger()["battery_kj"]).item()
    # P = U_oc(SoC at the substep's start) I is a left sum of the rising U_oc: at most the
    # integral, and it fills (profile 1 gives up about 600 kJ)
    assert 0.999 * holds_kj <= stored <= holds_kj


def test_the_charging_cap_holds_below_the_machine_s_fixed_losses() -> None:
    # the arguments of the substep above (rear EM 711 N m at 41.2 rad/s, 1.2 A left): the
    # factor must bring the electric power to the cap, not above it
    env = RegenBrakingEnv(profile=1, max_level_step=None)
    env.reset()
    prm, tables = env._batch.params[0], env.model.tables
    soc, hstep, em_r, wr = 0.9999999000628844, 0.05, 711.3441490034588, 41.22808232993028
    u = K.open_circuit_voltage(prm, tables, soc)
    scale = K.cap_charging(prm, tables, 0.0, em_r, 0.0, wr, u, soc, hstep)
    i_max = (1.0 - soc) * prm[K.P_QAS] / hstep
    p_cap = u * i_max + prm[K.P_RCHG] * i_max ** 2
    pe = em_r * scale * wr * K.motor_efficiency(prm, tables, False, em_r * scale, wr)
    assert 0.999 * p_cap <= pe <= p_cap * (1.0 + 1e-12)  # the fixed point ends within 1e-13


def test_the_battery_takes_no_more_than_its_room_at_the_mid_point_speeds() -> None:
    # The cap sizes the torques at predicted wheel speeds; if the mid-point ones are higher
    # on the last substep before full, the current asked for exceeds what is left. The
    # battery then takes exactly its room (SoC 1), and the rest is lost in it.
    from regen_env.integrator import account

    env = RegenBrakingEnv(profile=1, max_level_step=None)
    env.reset()
    st, prm, tables = env._batch.state[0].copy(), env._batch.params[0].copy(), env.model.tables
    soc, hstep, em_r, wrm = 1.0 - 1e-7, 0.05, 230.0, 41.2  # room 0.06 A s: 1.2 A for 50 ms
    st[K.S_SOC] = soc
    before = st.copy()
    u = K.open_circuit_voltage(prm, tables, soc)
    acc = np.zeros(K.N_OUT)
    account(st, prm, tables, acc, hstep, u, (0.0, 0.0, em_r, 0.0, 0.0, 0.0), 0.0, wrm)
    room_as = 1e-7 * prm[K.P_QAS]
    pe = em_r * wrm * K.motor_efficiency(prm, tables, False, em_r, wrm)
    assert st[K.S_SOC] == pytest.approx(1.0, abs=1e-15) and st[K.S_SOC] <= 1.0 + 1e-15
    assert st[K.L_BATT] - before[K.L_BATT] == pytest.approx(u * room_as, rel=1e-9)
    lost = st[K.L_BATT_LOSS] - before[K.L_BATT_LOSS]
    assert lost == pytest.approx(hstep * pe - u * room_as, rel=1e-9) and lost > 0.0
