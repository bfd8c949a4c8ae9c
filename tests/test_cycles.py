"""Drive cycles: inverse eq. 1 by hand, events that cover the braking, files, the CLI total."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.base import make_agent, run_episode
from regen_env.components import braking_intensity
from regen_env.env import RegenBrakingEnv
from regen_env.params import get_preset
from regen_env.profiles.cycles import (
    SpeedTrace,
    braking_events,
    braking_intensity_of_trace,
    cycle_profiles,
    load_speed_trace,
    pedal_for_intensity,
    speed_trace,
)

PRESET = get_preset("paper")


@pytest.mark.parametrize(("z", "x"), [(0.0, 0.0), (0.1, 10.0), (0.2, 20.0), (0.5, 35.0),
                                      (1.0, 60.0), (1.4, 80.0), (2.0, 80.0), (-0.1, 0.0)])
def test_inverse_eq1_by_hand(z, x):
    assert pedal_for_intensity(np.array([z]))[0] == pytest.approx(x)


def test_inverse_eq1_inverts_eq1():
    x = np.linspace(0.0, 80.0, 161)
    z = np.array([braking_intensity(v) for v in x])
    np.testing.assert_allclose(pedal_for_intensity(z), x, atol=1e-9)


def test_segment_intensity_by_hand():
    # 20 -> 18 m/s in 1 s: a = 2 m/s^2 at v = 19 m/s. By hand with Table 1 and our drag:
    # m_eff = 1623 + 4 * 0.563 / 0.327^2 = 1644.06 kg; k v^2 = 0.5 * 1.225 * 0.29 * 2.2 * 361
    # = 141.07 N; f_r m g = 0.01 * 1623 * 9.81 = 159.22 N;
    # z = (1644.06 * 2 - 141.07 - 159.22) / (1623 * 9.81) = 0.18766.
    trace = SpeedTrace("t", np.array([0.0, 1.0]), np.array([20.0, 18.0]))
    assert braking_intensity_of_trace(trace, PRESET)[0] == pytest.approx(0.18766, abs=2e-5)
    # With 200 kg on board: m = 1823 kg, m_eff = 1844.06 kg, f_r m g = 178.84 N.
    z = braking_intensity_of_trace(trace, PRESET, load_kg=200.0)[0]
    assert z == pytest.approx((1844.06 * 2 - 141.07 - 178.84) / (1823 * 9.81), abs=2e-5)


def test_coasting_on_the_resistances_alone_is_not_braking():
    veh = PRESET.vehicle
    v_mid, m = 15.0, veh.mass_kg
    m_eff = m + 2 * veh.axle_inertia_kg_m2 / veh.wheel_radius_m**2
    a = (veh.aero_drag_n_per_mps2 * v_mid**2
         + veh.rolling_resistance_coeff * m * veh.gravity_mps2) / m_eff
    coast = SpeedTrace("c", np.array([0.0, 1.0]), np.array([v_mid + a / 2, v_mid - a / 2]))
    assert braking_intensity_of_trace(coast, PRESET)[0] == pytest.approx(0.0, abs=1e-12)
    assert braking_events(coast, PRESET) == []


def _random_trace(seed: int) -> SpeedTrace:
    rng = np.random.default_rng(seed)
    dv = rng.normal(0.0, 0.8, 300)
    v = np.clip(10.0 + np.cumsum(dv), 0.0, 40.0)
    return SpeedTrace(f"r{seed}", np.cumsum(rng.uniform(0.5, 1.5, 301)) - 0.5,
                      np.concatenate(([10.0], v)))


@pytest.mark.parametrize("seed", range(5))
def test_events_cover_every_braking_interval(seed):
    trace = _random_trace(seed)
    z = braking_intensity_of_trace(trace, PRESET)
    stop = PRESET.sim.stop_speed_mps
    covered = np.zeros(z.size, bool)
    for i, j in braking_events(trace, PRESET):
        assert not covered[i:j].any()  # disjoint
        covered[i:j] = True
        assert np.all(z[i:j] > 0.0) and trace.speed_mps[i] > stop
        assert i == 0 or z[i - 1] <= 0.0 or trace.speed_mps[i - 1] <= stop  # maximal
        assert j == z.size or z[j] <= 0.0
    # Every braking segment is in an event unless its run starts at or below the stop speed.
    for k in np.flatnonzero((z > 0.0) & ~covered):
        start = k
        while start > 0 and z[start - 1] > 0.0:
            start -= 1
        assert trace.speed_mps[start] <= stop


def test_event_profiles_start_at_the_trace_speed_and_carry_the_cycle():
    trace = _random_trace(1)
    events = braking_events(trace, PRESET)
    profiles = cycle_profiles(trace, PRESET)
    assert len(profiles) == len(events) > 3
    for prof, (i, j) in zip(profiles, events, strict=True):
        assert prof.v0_mps == trace.speed_mps[i] and prof.family == "r1"
        assert prof.duration_s == pytest.approx(trace.t_s[j] - trace.t_s[i])


def test_simulated_car_follows_the_cycle_it_was_cut_from():
    kmh = np.array([50, 48, 44, 38, 30, 22, 14, 7, 2, 0], float)
    trace = SpeedTrace("stop", np.arange(kmh.size, dtype=float), kmh / 3.6)
    (prof,) = cycle_profiles(trace, PRESET)
    run, tr = run_episode(RegenBrakingEnv(), prof, make_agent("max_front"))
    t, v = np.array(tr["time_s"]), np.array(tr["speed_mps"])
    ref = np.interp(t, trace.t_s, trace.speed_mps)
    fast = ref > 2.0  # below that the 0.5 s interval and the stop speed dominate
    assert fast.sum() >= 10
    assert np.max(np.abs(v[fast] - ref[fast])) < 0.3


def test_csv_round_trip_and_units(tmp_path: Path):
    t = np.arange(6.0)
    v = np.array([0.0, 5.0, 12.5, 10.0, 3.0, 0.0])
    for column, factor in (("speed_mps", 1.0), ("speed_kmh", 3.6), ("speed_mph", 3.6 / 1.609344)):
        path = tmp_path / f"c_{column}.csv"
        rows = "".join(f"{a},{float(b * factor)!r}\n" for a, b in zip(t, v, strict=True))
        path.write_text(f"t_s,{column}\n" + rows)
        trace = load_speed_trace(path)
        assert trace.name == path.stem
        np.testing.assert_allclose(trace.speed_mps, v, atol=1e-12)
        np.testing.assert_array_equal(trace.t_s, t)


@pytest.mark.parametrize(("text", "match"), [
    ("t_s,speed\n0,1\n1,2\n", "CSV header"),
    ("t_s,speed_mps,speed_kmh\n0,1,3.6\n1,0,0\n", "t_s and one of speed_mps"),
    ("t_s\n0\n1\n", "t_s and one of speed_mps"),
    ("t_s,speed_mps\n0,1\n0,2\n", "strictly increasing"),
    ("t_s,speed_mps\n0,1\n1,-2\n", r"speed must be in \[0"),
    ("t_s,speed_mps\n0,1\n1,x\n", "line 3, column speed_mps"),
    ("t_s,speed_mps\n0,1\n", "length >= 2"),
])
def test_bad_cycle_files_are_refused_by_name(tmp_path: Path, text: str, match: str):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_speed_trace(path)


def test_unknown_standard_cycle_is_refused():
    with pytest.raises(ValueError, match="nedc: no such drive cycle file"):
        speed_trace("nedc")


def test_standard_cycles_from_fastsim():
    pytest.importorskip("fastsim")
    for name in ("udds", "hwfet"):
        trace = speed_trace(name)
        assert trace.t_s.size > 700 and trace.speed_mps.max() > 20.0
        assert len(cycle_profiles(trace, PRESET)) > 10


def test_cli_cycle_total_is_the_sum_of_the_events(tmp_path: Path):
    kmh = [0, 20, 40, 50, 50, 45, 35, 20, 8, 0, 0, 15, 30, 30, 22, 12, 0]
    path = tmp_path / "city.csv"
    path.write_text("t_s,speed_kmh\n" + "".join(f"{i},{v}\n" for i, v in enumerate(kmh)))
    out = tmp_path / "eval"
    proc = subprocess.run([sys.executable, "-m", "train.cli", "evaluate", "--cycle", str(path),
                           "--agents", "dp,fixed_beta", "--out", str(out), "--no-figures"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = json.loads((out / "results.json").read_text())
    assert [p["family"] for p in data["profiles"]] == ["city"] * len(data["profiles"])
    assert len(data["profiles"]) == 2
    for agent in ("dp", "fixed_beta"):
        total = sum(p["agents"][agent]["battery_kj"] for p in data["profiles"])
        assert data["cycle_total"][agent]["battery_kj"] == pytest.approx(total)
    assert data["cycle_total"]["dp"]["pct_of_dp"] == pytest.approx(100.0)
    assert "whole cycle (2 braking events)" in proc.stdout
