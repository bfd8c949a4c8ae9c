"""The seeded random driver generator: behaviour families, noise, road and load.

Every draw is a pure function of the ``np.random.Generator`` it is given, so a seed gives
the same profiles everywhere (env resets, datasets, held-out splits).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from regen_env.profiles.draw import (
    CONDITIONS,
    DrawTables,
    IdentityCache,
    draw_arrays,
    draw_batch,
    family_table,
    generator_pointers,
)
from regen_env.profiles.families import (
    DEFAULT_FAMILY_SPECS,
    EMERGENCY_MIN_PEAK_MM,
    FAMILY_SPECS,
    NOISE_BOUND_STD,
)
from regen_env.profiles.profile import (
    MAX_DURATION_S,
    MAX_GRADE_RAD,
    MAX_MU,
    MAX_SPEED_MPS,
    Profile,
    check_real,
)

FAMILIES = tuple(DEFAULT_FAMILY_SPECS)
"""The default driver behaviour families of the random generator (the training mixture)."""
ALL_FAMILIES = tuple(FAMILY_SPECS)
"""Every family the generator draws: the defaults, then the shift families (.families)."""
NOISE_SMOOTHING_S = 0.5
"""Moving-average window of the pedal noise [s]: a foot does not tremble faster than ~2 Hz."""
MAX_NOISE_MM = 5.0
"""Largest accepted pedal noise std [mm]; keeps emergency peaks above 55 mm after noise."""
__all__ = ["ALL_FAMILIES", "EMERGENCY_MIN_PEAK_MM", "FAMILIES", "MAX_NOISE_MM",
           "NOISE_BOUND_STD", "NOISE_SMOOTHING_S", "DrawnRows", "RandomProfileConfig",
           "draw_rows", "random_profile", "random_profiles"]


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


_FAMILY_TABLE = family_table()


def _build_tables(config: RandomProfileConfig) -> DrawTables:
    """The config as the compiled draw's arrays (docs of :mod:`.draw`)."""
    width = max(1, round(NOISE_SMOOTHING_S / config.sample_dt_s))
    lows, highs = zip(*(getattr(config, key) for key in CONDITIONS), strict=True)
    setup = np.array([*config.duration_s, config.sample_dt_s, config.noise_mm, width,
                      *lows, *highs])
    codes = np.array([ALL_FAMILIES.index(f) for f in config.families], dtype=np.int64)
    cdf = np.empty(0)
    if config.family_weights is not None:
        # Generator.choice's: the weights normalised, cumulated, the last entry made 1
        cdf = (np.asarray(config.family_weights) / sum(config.family_weights)).cumsum()
        cdf /= cdf[-1]
    return DrawTables(setup, codes, cdf, _FAMILY_TABLE)


_tables = IdentityCache(_build_tables, 256)
"""The draw tables of a config, built once per config object."""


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
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if family is not None and family not in ALL_FAMILIES:
        raise ValueError(f"family must be one of {ALL_FAMILIES}, got {family!r}")
    code = -1 if family is None else ALL_FAMILIES.index(family)
    tab = _tables(config)
    t_s, pedal_mm, values, code, tag, mu_pts = draw_arrays(
        generator_pointers(rng), code, name is None, tab.setup, tab.codes, tab.cdf,
        tab.family_table)
    return _profile(t_s, pedal_mm, values, code, tag, name, mu_pts if mu_pts.size else None)


def _profile(t_s: np.ndarray, pedal_mm: np.ndarray, values: np.ndarray, code: int, tag: int,
             name: str | None, mu_points: np.ndarray | None) -> Profile:
    """The Profile of one draw (its default name from the family and the drawn tag)."""
    family = ALL_FAMILIES[code]
    if name is None:
        name = f"random_{family}_{tag:08x}"
    conditions = dict(zip(CONDITIONS, values.tolist(), strict=True))
    return Profile.trusted(name, t_s, pedal_mm, family=family, mu_points=mu_points,
                           **conditions)


@dataclass(frozen=True)
class DrawnRows:
    """Profiles drawn for several generators in one compiled call (:func:`draw_rows`).

    Row j is what ``random_profile(rngs[j], config)`` returns, as arrays; :meth:`profile`
    builds it as a Profile (only when someone asks: a vector env's resets need the arrays).
    """

    t_s: np.ndarray
    """Sample times [s], row j valid up to ``sizes[j]``. Shape: (n, max_points)."""
    pedal_mm: np.ndarray
    """Pedal strokes [mm], as ``t_s``."""
    sizes: np.ndarray
    """Breakpoints of each row. Shape: (n,)."""
    conditions: np.ndarray
    """Conditions of each row in ``draw.CONDITIONS`` order. Shape: (n, 4)."""
    codes: np.ndarray
    """Family of each row (its place in ALL_FAMILIES). Shape: (n,)."""
    tags: np.ndarray
    """32-bit name tag of each row. Shape: (n,)."""
    mu_points: np.ndarray
    """mu at each breakpoint [-], as ``t_s``; read only where ``mu_varies``."""
    mu_varies: np.ndarray
    """Whether a row's mu varies (its family has a mu patch). Shape: (n,), bool."""

    def column(self, name: str) -> np.ndarray:
        """One condition of every row (a name of ``draw.CONDITIONS``). Shape: (n,)."""
        return self.conditions[:, CONDITIONS.index(name)]

    def profile(self, j: int) -> Profile:
        """Row j as the Profile ``random_profile`` would have returned."""
        n = int(self.sizes[j])
        mu = self.mu_points[j, :n].copy() if self.mu_varies[j] else None
        return _profile(self.t_s[j, :n].copy(), self.pedal_mm[j, :n].copy(),
                        self.conditions[j], int(self.codes[j]), int(self.tags[j]), None, mu)


def draw_rows(pointers: np.ndarray, config: RandomProfileConfig) -> DrawnRows:
    """One profile from each generator, in one compiled call.

    Args:
        pointers: each generator's :func:`~.draw.generator_pointers`, one row each
            (shape (n, 4), uint64); the Python generators must stay alive meanwhile.
        config: ranges and families to draw from.

    Returns:
        The draws: row j equals ``random_profile(rngs[j], config)`` and leaves generator j in
        the same state (``tests/test_generator.py``).
    """
    tab = _tables(config)
    n, width = pointers.shape[0], tab.max_points
    drawn = DrawnRows(np.empty((n, width)), np.empty((n, width)), np.empty(n, np.int64),
                      np.empty((n, len(CONDITIONS))), np.empty(n, np.int64),
                      np.empty(n, np.int64), np.empty((n, width)), np.empty(n, np.bool_))
    draw_batch(np.ascontiguousarray(pointers, np.uint64), tab.setup, tab.codes, tab.cdf,
               tab.family_table, drawn.t_s, drawn.pedal_mm, drawn.sizes, drawn.conditions,
               drawn.codes, drawn.tags, drawn.mu_points, drawn.mu_varies)
    return drawn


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
