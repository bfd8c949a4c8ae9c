"""The seeded random driver generator: behaviour families, noise, road and load.

Every draw is a pure function of the ``np.random.Generator`` it is given, so a seed gives
the same profiles everywhere (env resets, datasets, held-out splits).
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from regen_env.profiles.families import SHIFT_FAMILIES, FamilySpec, press_and_hold
from regen_env.profiles.profile import (
    MAX_DURATION_S,
    MAX_GRADE_RAD,
    MAX_MU,
    MAX_SPEED_MPS,
    MAX_STROKE_MM,
    Profile,
    check_real,
)

FAMILIES = ("ramp_hold", "press_release", "emergency", "creep")
"""The default driver behaviour families of the random generator (the training mixture)."""
ALL_FAMILIES = FAMILIES + tuple(SHIFT_FAMILIES)
"""Every family the generator draws: the defaults, then the shift families (.families)."""
NOISE_SMOOTHING_S = 0.5
"""Moving-average window of the pedal noise [s]: a foot does not tremble faster than ~2 Hz."""
NOISE_BOUND_STD = 3.0
"""The smoothed noise is clipped at this many standard deviations, so it stays a tremor."""
MAX_NOISE_MM = 5.0
"""Largest accepted pedal noise std [mm]; keeps emergency peaks above 55 mm after noise."""
EMERGENCY_MIN_PEAK_MM = 55.0
"""Smallest stroke an emergency stop reaches [mm] (z >= 0.9 g by eq. 1)."""


@dataclass(frozen=True)
class RandomProfileConfig:
    """Ranges of the random driver generator; each (low, high) is sampled uniformly."""

    duration_s: tuple[float, float] = (6.0, 14.0)
    """Profile length [s]: around the paper's 10 s horizon, room for up to 4 press cycles."""
    v0_mps: tuple[float, float] = (12.0, 36.0)
    """Initial speed [m/s]: urban arterial to motorway (about 43-130 km/h), paper's 28 inside."""
    mu: tuple[float, float] = (0.3, 1.0)
    """Road friction [-]: from snow or wet polished roads to dry asphalt."""
    load_kg: tuple[float, float] = (0.0, 400.0)
    """Extra payload [kg]: from the driver alone to full occupancy plus luggage."""
    grade_rad: tuple[float, float] = (-0.05, 0.05)
    """Road grade [rad]: about +-5 %, the usual range of main roads."""
    sample_dt_s: float = 0.1
    """Breakpoint spacing [s]: well below the 0.5 s control interval, so noise shows."""
    noise_mm: float = 0.6
    """Std of the smoothed pedal noise [mm]: a human foot's tremor of under a millimetre."""
    families: tuple[str, ...] = FAMILIES
    """Behaviour families to draw from, distinct names from ALL_FAMILIES."""
    family_weights: tuple[float, ...] | None = None
    """Relative probability of each entry of ``families``; None = uniform."""

    def __post_init__(self) -> None:
        limits = {
            "duration_s": (0.0, MAX_DURATION_S, True),
            "v0_mps": (0.0, MAX_SPEED_MPS, True),
            "mu": (0.0, MAX_MU, True),
            "load_kg": (0.0, math.inf, False),
            "grade_rad": (-MAX_GRADE_RAD, MAX_GRADE_RAD, False),
        }
        for name, (lo, hi, open_low) in limits.items():
            pair = _check_range(name, getattr(self, name), lo, hi, open_low)
            object.__setattr__(self, name, pair)
        dt = check_real("RandomProfileConfig", "sample_dt_s", self.sample_dt_s)
        if dt <= 0.0:
            raise ValueError(f"RandomProfileConfig: sample_dt_s must be > 0, got {dt}")
        noise = check_real("RandomProfileConfig", "noise_mm", self.noise_mm)
        if not 0.0 <= noise <= MAX_NOISE_MM:
            raise ValueError(
                f"RandomProfileConfig: noise_mm must be in [0, {MAX_NOISE_MM}], got {noise}"
            )
        object.__setattr__(self, "sample_dt_s", dt)
        object.__setattr__(self, "noise_mm", noise)
        self._validate_families()

    def _validate_families(self) -> None:
        fams = self.families
        if isinstance(fams, str) or not isinstance(fams, Sequence) or not fams:
            raise ValueError(
                f"RandomProfileConfig: families must be a non-empty sequence of "
                f"names from {ALL_FAMILIES}, got {fams!r}"
            )
        unknown = [f for f in fams if f not in ALL_FAMILIES]
        if unknown or len(set(fams)) != len(fams):
            raise ValueError(
                f"RandomProfileConfig: families must be distinct names from "
                f"{ALL_FAMILIES}, got {tuple(fams)!r}"
            )
        object.__setattr__(self, "families", tuple(fams))
        if self.family_weights is None:
            return
        weights = tuple(
            check_real("RandomProfileConfig", "family_weights", w) for w in self.family_weights
        )
        if len(weights) != len(fams) or min(weights) < 0.0 or sum(weights) <= 0.0:
            raise ValueError(
                f"RandomProfileConfig: family_weights must be {len(fams)} "
                f"non-negative numbers with a positive sum, got {weights!r}"
            )
        object.__setattr__(self, "family_weights", weights)


def _check_range(
    name: str, value: object, lo: float, hi: float, open_low: bool
) -> tuple[float, float]:
    """Validate a (low, high) config range inside [lo, hi] ((lo, hi] when ``open_low``)."""
    prefix = "RandomProfileConfig"
    if isinstance(value, str) or not isinstance(value, Sequence) or len(value) != 2:
        raise ValueError(f"{prefix}: {name} must be a (low, high) pair, got {value!r}")
    low, high = (check_real(prefix, name, v) for v in value)
    low_ok = low > lo if open_low else low >= lo
    if not (low_ok and low <= high <= hi):
        bracket = "(" if open_low else "["
        raise ValueError(
            f"{prefix}: {name} must satisfy low <= high within {bracket}{lo}, {hi}], "
            f"got ({low}, {high})"
        )
    return low, high


_Breakpoints = tuple[list[float], list[float]]


def _ramp_hold(rng: np.random.Generator, duration_s: float, noise_mm: float) -> _Breakpoints:
    """Press at 5-40 mm/s to 10-45 mm, hold 1-6 s, then release (half the time) or keep."""
    onset, rate, peak = rng.uniform(0.2, 1.0), rng.uniform(5.0, 40.0), rng.uniform(10.0, 45.0)
    t_peak = onset + peak / rate
    t_end = t_peak + rng.uniform(1.0, 6.0)
    t, x = [0.0, onset, t_peak, t_end], [0.0, 0.0, peak, peak]
    if rng.random() < 0.5:
        t.append(t_end + peak / rng.uniform(10.0, 60.0))
        x.append(0.0)
    return t, x


def _press_release(rng: np.random.Generator, duration_s: float, noise_mm: float) -> _Breakpoints:
    """2-4 cycles of press, short hold and release, pressing longer than releasing."""
    onset, n_cycles = rng.uniform(0.2, 1.0), int(rng.integers(2, 5))
    cycle_s = (duration_s - onset) / n_cycles
    t, x = [0.0, onset], [0.0, 0.0]
    for k in range(n_cycles):
        # Press, hold and release fill at most 0.86 of the cycle, so the pedal is back at
        # rest for a while before the next press.
        used = cycle_s * rng.uniform(0.7, 0.9)
        press, hold = used * rng.uniform(0.35, 0.5), used * rng.uniform(0.0, 0.15)
        release = used * rng.uniform(0.2, 0.3)
        start, peak = onset + k * cycle_s, rng.uniform(10.0, 45.0)
        t += [start + press, start + press + hold, start + press + hold + release]
        x += [peak, peak, 0.0]
    return t, x


def _emergency(rng: np.random.Generator, duration_s: float, noise_mm: float) -> _Breakpoints:
    """Stamp at 150-400 mm/s to 55-80 mm and hold to the end."""
    # The peak keeps the noise bound clear of 55 mm so the noisy stroke still reaches it.
    low_peak = EMERGENCY_MIN_PEAK_MM + NOISE_BOUND_STD * noise_mm
    onset, peak = rng.uniform(0.2, 2.0), rng.uniform(low_peak, MAX_STROKE_MM)
    return press_and_hold(onset, onset + peak / rng.uniform(150.0, 400.0), peak, duration_s)


def _creep(rng: np.random.Generator, duration_s: float, noise_mm: float) -> _Breakpoints:
    """Light braking between 2 and 12 mm, changing level every 1.5-3 s."""
    t, x = [0.0, rng.uniform(0.2, 1.0)], [0.0, 0.0]
    while t[-1] < duration_s:
        t.append(t[-1] + (rng.uniform(0.5, 1.5) if len(t) == 2 else rng.uniform(1.5, 3.0)))
        x.append(rng.uniform(2.0, 12.0))
    return t, x


_FAMILY_SPECS: dict[str, FamilySpec] = {
    "ramp_hold": FamilySpec(_ramp_hold),
    "press_release": FamilySpec(_press_release),
    "emergency": FamilySpec(_emergency),
    "creep": FamilySpec(_creep),
} | SHIFT_FAMILIES


_CONDITIONS = ("v0_mps", "mu", "load_kg", "grade_rad")


def _draw_index(rng: np.random.Generator, n: int, weights: tuple[float, ...] | None) -> int:
    """``rng.choice(n, p=weights / sum(weights))``, drawing the very same numbers, faster.

    ``Generator.choice`` draws ``integers(0, n)`` without weights and one ``random()``
    searched in the normalised cumulative weights with them; it spends most of its time
    checking its arguments, which are valid here by construction.
    """
    if weights is None:
        return int(rng.integers(0, n, dtype=np.int64))
    return int(_cdf(weights).searchsorted(rng.random(), side="right"))


@functools.lru_cache(maxsize=64)
def _cdf(weights: tuple[float, ...]) -> np.ndarray:
    p = np.asarray(weights) / sum(weights)
    cdf = p.cumsum()
    cdf /= cdf[-1]
    return cdf


def _linspace(stop: float, n: int) -> np.ndarray:
    """``np.linspace(0.0, stop, n)`` (the same values: i * step, the last one ``stop``)."""
    t = np.arange(n, dtype=np.float64) * (stop / (n - 1))
    t[-1] = stop
    return t


def _smoothed_noise(rng: np.random.Generator, n: int, dt_s: float) -> np.ndarray:
    """Unit-std white noise through a NOISE_SMOOTHING_S moving average, clipped at the bound."""
    width = max(1, round(NOISE_SMOOTHING_S / dt_s))
    white = rng.standard_normal(n + width - 1)
    smooth = np.convolve(white, np.full(width, 1.0 / math.sqrt(width)), mode="valid")
    return np.minimum(np.maximum(smooth, -NOISE_BOUND_STD), NOISE_BOUND_STD)


def random_profile(
    rng: np.random.Generator,
    config: RandomProfileConfig = RandomProfileConfig(),
    family: str | None = None,
    name: str | None = None,
) -> Profile:
    """Draw one random driver profile.

    The clean stroke of the family is sampled every ``sample_dt_s``; smoothed noise of std
    ``noise_mm`` is added wherever the foot is on the pedal (the pedal at rest stays at
    exactly 0), and the noisy stroke is clipped to [0, MAX_STROKE_MM]. Initial speed,
    friction, load and grade are drawn uniformly from the config's ranges. A shift family
    (:mod:`.families`) may then scale the length, replace the noise std and redraw some
    conditions, as its documentation says.

    Args:
        rng: Source of randomness; the profile is a pure function of its state.
        config: Ranges and families to draw from.
        family: Force one of ALL_FAMILIES (need not be in ``config.families``); None = draw
            it. The profile's ``family`` field records it.
        name: Profile name; None = ``"random_{family}_{8 hex digits}"`` drawn from ``rng``.

    Returns:
        The profile.

    """
    if family is None:
        family = config.families[_draw_index(rng, len(config.families), config.family_weights)]
    elif family not in ALL_FAMILIES:
        raise ValueError(f"family must be one of {ALL_FAMILIES}, got {family!r}")
    spec = _FAMILY_SPECS[family]
    duration_s = min(float(rng.uniform(*config.duration_s)) * spec.duration_factor,
                     MAX_DURATION_S)
    noise_mm = config.noise_mm if spec.noise_mm is None else spec.noise_mm
    n = max(2, math.ceil(duration_s / config.sample_dt_s - 1e-9) + 1)
    t_s = _linspace(duration_s, n)
    t_knots, x_knots = spec.shape(rng, duration_s, noise_mm)
    clean = np.interp(t_s, t_knots, x_knots)
    noisy = clean + noise_mm * _smoothed_noise(rng, n, config.sample_dt_s)
    pedal_mm = np.where(clean > 0.0, np.minimum(np.maximum(noisy, 0.0), MAX_STROKE_MM), 0.0)
    # one draw of the four conditions, in this order (the same numbers as four scalar draws)
    lows, highs = zip(config.v0_mps, config.mu, config.load_kg, config.grade_rad, strict=True)
    conditions = dict(zip(_CONDITIONS, rng.uniform(lows, highs).tolist(), strict=True))
    for key, bounds in spec.redraw.items():
        conditions[key] = float(rng.uniform(*bounds))
    if name is None:
        name = f"random_{family}_{int(rng.integers(2**32)):08x}"
    return Profile.trusted(name, t_s, pedal_mm, family=family, **conditions)


def random_profiles(
    n: int,
    seed: int,
    config: RandomProfileConfig = RandomProfileConfig(),
) -> list[Profile]:
    """Draw ``n`` reproducible random profiles named ``"random_{seed}_{i}"``.

    Profile i comes from its own child of ``SeedSequence(seed)``, so it does not depend on
    ``n``: the first k profiles of a longer list are those of a shorter one.

    Args:
        n: Number of profiles, >= 0.
        seed: Non-negative integer seed.
        config: Ranges and families to draw from.

    Returns:
        The profiles, in order.

    """
    for label, value in (("n", n), ("seed", seed)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
            raise ValueError(f"{label} must be a non-negative int, got {value!r}")
    children = np.random.SeedSequence(int(seed)).spawn(int(n))
    return [
        random_profile(np.random.default_rng(child), config, name=f"random_{seed}_{i}")
        for i, child in enumerate(children)
    ]
