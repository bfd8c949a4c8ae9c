"""Hand values at two edges of the model: a slow car stopping at the grip limit, and a
battery that fills up mid-stop (docs/model.md, "Battery" and "Stopping").
"""

from __future__ import annotations

import numpy as np
import pytest
from env_helpers import STOP_SPEED_MPS, TOP

from regen_env import kernel as K
from regen_env.env import RegenBrakingEnv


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


def test_the_first_deceleration_estimate_is_what_the_road_gives() -> None:
    # hand value: 80 mm asks for more than mu = 0.3 gives; the allocator applies the ABS's
    # share of mu (0.85, vehicle.abs_adhesion_use) on a level road, so the estimate is
    # -(0.85 * 0.3 * g + f_r * g + k_aero v0^2 / m)
    env = _hard_stop(20.0, 0.3)
    st, prm = env._batch.state[0], env._batch.params[0]
    expected = -(0.85 * 0.3 * prm[K.P_G] + prm[K.P_FROLL] * prm[K.P_G]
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
