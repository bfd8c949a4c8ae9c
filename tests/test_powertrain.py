"""Powertrain tests: motor limits (eq. 20-23), efficiency maps (eq. 21-22), the rate limit
(eq. 27-28) and the allocator, against hand calculations and invariants."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
from physics_helpers import (
    N_LEVELS,
    TOP,
    model_for,
    profile,
    run_episode,
)

from regen_env import kernel as K
from regen_env.motor_map import (
    CSV_CORNER,
    EfficiencyMap,
    load_efficiency_map,
    loss_model_map,
    save_efficiency_map,
)
from regen_env.params import MotorParams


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


@pytest.mark.parametrize("motor", ["front_motor", "rear_motor"])
def test_a_map_narrower_than_its_motor_warns_naming_the_file(tmp_path: Path, motor: str) -> None:
    # a map of 0-50 N m and 0-200 rad/s on a 250 N m motor that runs to 1257 rad/s: the
    # kernel holds the map's edge beyond it (module doc), which the user should be told
    import warnings

    from regen_env.motor_map import MapCoverageWarning, motor_efficiency_map

    full = loss_model_map(MotorParams(), n_speed=7, n_torque=5)
    narrow = EfficiencyMap(np.array([0.0, 100.0, 200.0]), np.array([0.0, 25.0, 50.0]),
                           np.full((3, 3), 0.9))
    for name, emap in (("full", full), ("narrow", narrow)):
        save_efficiency_map(emap, tmp_path / f"{name}.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the full map: no warning
        motor_efficiency_map(MotorParams(efficiency_map_file=str(tmp_path / "full.csv")))
    with pytest.warns(MapCoverageWarning, match=r"narrow\.csv: covers speeds up to 200 "
                      r"rad/s and torques up to 50 N m, but the motor reaches 1256\.6"):
        model_for({f"{motor}.efficiency_map_file": str(tmp_path / "narrow.csv")})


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
