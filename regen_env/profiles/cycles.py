"""Braking events cut from a drive cycle's speed trace, as pedal profiles (inverse of eq. 1).

A drive cycle is a speed trace (time, speed). Over each of its segments the car decelerates
at ``a = -(v[i+1] - v[i]) / (t[i+1] - t[i])``; the brake must supply what the road does not.
On a flat road (cycles are flat), at the segment's mean speed v, the braking intensity the
driver asks for is, by eq. 2 (demand ``T = m z g r`` at the wheels):

    z = ((m + 4 J / r^2) a - k v^2 - f_r m g) / (m g)

with ``m`` the mass with payload, ``J`` the wheel spin inertia (the brake also slows the
four wheels), ``k`` the drag factor 1/2 rho C_d A and ``f_r`` the rolling resistance
coefficient: drag and rolling resistance slow the car for free, so only the rest is
braking. A segment brakes where z > 0; a *braking event* is a maximal run of braking
segments that starts above ``sim.stop_speed_mps`` (below it the env has already stopped).
The event's stroke is eq. 1 inverted (:func:`pedal_for_intensity`) at the segment mid-points,
held to the ends; its initial speed is the trace's at the event's start.

The car the env then simulates follows the cycle's speed only as closely as the kernel's
tires, ABS and load transfer let it: the pedal, not the speed, is what the agents see.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from regen_env.params import Preset
from regen_env.profiles.files import read_csv_columns, read_text_file
from regen_env.profiles.profile import MAX_SPEED_MPS, Profile

KMH_PER_MPS = 3.6
MPH_PER_MPS = 3.6 / 1.609344
_SPEED_COLUMNS = {"speed_mps": 1.0, "speed_kmh": KMH_PER_MPS, "speed_mph": MPH_PER_MPS}
STANDARD_CYCLES = ("udds", "hwfet")
"""The EPA cycles FASTSim ships as resources (``pip install 'regen-env[cycles]'``)."""


@dataclass(frozen=True)
class SpeedTrace:
    """A drive cycle: speed against time."""

    name: str
    """The cycle's name; its events are named ``{name}_{k}``."""
    t_s: np.ndarray
    """Sample times [s], strictly increasing. Shape: (L,), L >= 2."""
    speed_mps: np.ndarray
    """Speed at each sample [m/s], 0 <= v <= MAX_SPEED_MPS. Shape: (L,)."""

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float)
        v = np.asarray(self.speed_mps, dtype=float)
        where = f"speed trace {self.name!r}"
        if t.ndim != 1 or t.size < 2 or v.shape != t.shape:
            raise ValueError(f"{where}: t_s and speed_mps must be 1-D of the same length >= 2, "
                             f"got shapes {t.shape} and {v.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ValueError(f"{where}: t_s and speed_mps must be finite")
        bad = np.flatnonzero(np.diff(t) <= 0.0)
        if bad.size:
            raise ValueError(f"{where}: t_s must be strictly increasing (t_s[{bad[0] + 1}]="
                             f"{t[bad[0] + 1]} after {t[bad[0]]})")
        bad = np.flatnonzero((v < 0.0) | (v > MAX_SPEED_MPS))
        if bad.size:
            raise ValueError(f"{where}: speed must be in [0, {MAX_SPEED_MPS}] m/s "
                             f"(speed_mps[{bad[0]}]={v[bad[0]]})")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "speed_mps", v)


def load_speed_trace(path: str | os.PathLike) -> SpeedTrace:
    """Read a CSV with a ``t_s`` column and one of ``speed_mps``, ``speed_kmh``, ``speed_mph``.

    Raises:
        ValueError: for a missing file, another header, a bad cell or a bad trace; the message
            names the file.
    """
    p = Path(path)
    if not p.exists():
        raise ValueError(f"{p}: no such drive cycle file")
    text = read_text_file(p, "a drive cycle CSV")
    columns = read_csv_columns(p, text, ("t_s",), tuple(_SPEED_COLUMNS))
    units = [c for c in _SPEED_COLUMNS if c in columns]
    if len(units) != 1:
        raise ValueError(f"{p}: CSV header must be t_s and one of "
                         f"{', '.join(_SPEED_COLUMNS)}, got {', '.join(columns)}")
    unit = units[0]
    try:
        return SpeedTrace(p.stem, np.array(columns["t_s"]),
                          np.array(columns[unit]) / _SPEED_COLUMNS[unit])
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from exc


def standard_cycle(name: str) -> SpeedTrace:
    """The EPA cycle ``name`` (one of STANDARD_CYCLES) from FASTSim's resources.

    Raises:
        ValueError: for another name, or when FASTSim (the ``cycles`` extra) is missing.
    """
    if name not in STANDARD_CYCLES:
        raise ValueError(f"cycle must be one of {STANDARD_CYCLES} or a CSV file, got {name!r}")
    try:
        import fastsim
    except ImportError as exc:
        raise ValueError(f"cycle {name!r} needs FASTSim: pip install 'regen-env[cycles]' "
                         f"(fastsim==3.1.0), or give the cycle as a CSV file") from exc
    data = fastsim.Cycle.from_resource(f"{name}.csv").to_dict()
    return SpeedTrace(name, np.array(data["time_seconds"], dtype=float),
                      np.array(data["speed_meters_per_second"], dtype=float))


def speed_trace(source: str | os.PathLike) -> SpeedTrace:
    """A standard cycle by name (STANDARD_CYCLES) or a speed-trace CSV file."""
    if isinstance(source, str) and source in STANDARD_CYCLES:
        return standard_cycle(source)
    return load_speed_trace(source)


def pedal_for_intensity(z: np.ndarray) -> np.ndarray:
    """Eq. 1 inverted: the stroke [mm] that asks for braking intensity z [g], z in [0, 1.4].

    Eq. 1 is z = 0.01 x up to x = 20 mm and z = 0.02 x - 0.2 above, so x = 100 z up to
    z = 0.2 and x = 50 z + 10 above; z is clipped to [0, 1.4] (x in [0, 80] mm).
    """
    zc = np.clip(np.asarray(z, dtype=float), 0.0, 1.4)
    return np.where(zc <= 0.2, 100.0 * zc, 50.0 * zc + 10.0)


def braking_intensity_of_trace(trace: SpeedTrace, preset: Preset,
                               load_kg: float = 0.0) -> np.ndarray:
    """The braking intensity z [g] each segment asks of the brake (the module's equation)."""
    veh = preset.vehicle
    m, g, r = veh.mass_kg + load_kg, veh.gravity_mps2, veh.wheel_radius_m
    dt = np.diff(trace.t_s)
    decel = -np.diff(trace.speed_mps) / dt
    v_mid = 0.5 * (trace.speed_mps[1:] + trace.speed_mps[:-1])
    m_eff = m + 2.0 * veh.axle_inertia_kg_m2 / r**2
    resist = veh.aero_drag_n_per_mps2 * v_mid**2 + veh.rolling_resistance_coeff * m * g
    return (m_eff * decel - resist) / (m * g)


def braking_events(trace: SpeedTrace, preset: Preset, load_kg: float = 0.0
                   ) -> list[tuple[int, int]]:
    """The braking events as (first segment, one past the last), in order."""
    return _event_ranges(braking_intensity_of_trace(trace, preset, load_kg), trace.speed_mps,
                         preset.sim.stop_speed_mps)


def _event_ranges(z: np.ndarray, speed_mps: np.ndarray, stop_mps: float
                  ) -> list[tuple[int, int]]:
    """Maximal runs of segments with z > 0 that start above the stop speed."""
    braking = z > 0.0
    events, i, n = [], 0, z.size
    while i < n:
        if braking[i] and speed_mps[i] > stop_mps:
            j = i
            while j < n and braking[j]:
                j += 1
            events.append((i, j))
            i = j
        else:
            i += 1
    return events


def cycle_profiles(trace: SpeedTrace, preset: Preset, load_kg: float = 0.0,
                   mu: float | None = None) -> list[Profile]:
    """Every braking event of ``trace`` as a profile named ``{name}_{k}``, family the cycle.

    Args:
        trace: the drive cycle.
        preset: the car (its mass, inertia, drag and rolling resistance invert eq. 1).
        load_kg: payload during the cycle [kg].
        mu: road friction; None = the preset's.

    Returns:
        One profile per event: stroke at the segment mid-points (times from the event's
        start), held to the event's end; v0 the trace's speed at the start.
    """
    z = braking_intensity_of_trace(trace, preset, load_kg)
    out = []
    events = _event_ranges(z, trace.speed_mps, preset.sim.stop_speed_mps)
    for k, (i, j) in enumerate(events):
        t0 = trace.t_s[i]
        mids = 0.5 * (trace.t_s[i:j] + trace.t_s[i + 1:j + 1]) - t0
        t = np.concatenate(([0.0], mids, [trace.t_s[j] - t0]))
        x = pedal_for_intensity(z[i:j])
        pedal = np.concatenate(([x[0]], x, [x[-1]]))
        out.append(Profile(f"{trace.name}_{k}", t, pedal, v0_mps=float(trace.speed_mps[i]),
                           mu=mu, grade_rad=0.0, load_kg=load_kg or None,
                           family=trace.name))
    return out


def cycle_events(source: str | os.PathLike, preset: Preset) -> list[Profile]:
    """The braking events of a standard cycle or a speed-trace CSV (:func:`speed_trace`).

    Raises:
        ValueError: as :func:`speed_trace`, or naming a cycle with no braking event.
    """
    events = cycle_profiles(speed_trace(source), preset)
    if not events:
        raise ValueError(f"{source}: the drive cycle has no braking event")
    return events
