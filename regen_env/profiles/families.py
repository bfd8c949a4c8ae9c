"""The random generator's driver behaviour families: pedal shapes and conditions.

The four default families (:data:`FAMILIES`) are what the learned agents train on. The
shift families (:data:`SHIFT_FAMILIES`) are what new users tried on them (docs/
generalisation.md): staircases, repeated taps, late presses, easing presses, long
descents on grade, low friction, noisy human traces, heavy payloads, a patch of ice, a
pumping foot and a foot wandering on the pedal from the start. Each is a
documented distribution; a profile of one is drawn by the same
:func:`~regen_env.profiles.generator.random_profile`, so the default families' draws do
not change when the others exist.

A family is a :class:`FamilySpec`: its clean stroke (breakpoints drawn from the rng), a
factor on the profile length, a pedal noise std override, and conditions redrawn *after*
the standard ones and a stretch of other friction (:class:`MuPatch`) drawn after those (so
the standard draws keep their place in the rng stream).

The shapes are compiled (numba) so that a whole profile is drawn in one compiled call
(:mod:`.draw`): each writes its breakpoints into the arrays ``t`` [s] and ``x`` [mm] it is
given (at least :func:`knot_capacity` long) and returns how many it wrote. They draw from
the ``np.random.Generator`` the very numbers, in the very order, of the NumPy code they
replaced (``tests/test_generator.py`` pins the draws).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from regen_env.jit import njit
from regen_env.profiles.profile import MAX_STROKE_MM

Shape = Callable[[np.random.Generator, float, float, np.ndarray, np.ndarray], int]

NOISE_BOUND_STD = 3.0
"""The smoothed noise is clipped at this many standard deviations, so it stays a tremor."""
EMERGENCY_MIN_PEAK_MM = 55.0
"""Smallest stroke an emergency stop reaches [mm] (z >= 0.9 g by eq. 1)."""
NOISY_NOISE_MM = 3.0
"""Pedal noise std of the ``noisy`` family [mm]: five times the default foot tremor."""
DESCENT_GRADE_RAD = (-0.08, -0.04)
"""Grade range of the ``descent`` family [rad]: 4-8 % downhill, mountain-pass roads."""
DESCENT_DURATION_FACTOR = 2.0
"""The ``descent`` family's profiles are this many times the drawn length (12-28 s)."""
LOW_MU = (0.1, 0.3)
"""Friction range of the ``low_mu`` family [-]: ice to packed snow."""
PAYLOAD_KG = (300.0, 500.0)
"""Payload range of the ``payload`` family [kg]: up to the default car's 500 kg limit."""


@dataclass(frozen=True)
class MuPatch:
    """A stretch of road with another friction coefficient, drawn after the conditions.

    It starts at a uniform fraction of the profile, lasts a uniform time and has a uniform
    mu; the drawn mu holds before and after. On the sampled profile each edge is spread over
    one sample interval (0.1 s by default): about the time the wheelbase takes to cross it.
    """

    start_fraction: tuple[float, float]
    """When the patch starts, as a fraction of the profile length [-]."""
    length_s: tuple[float, float]
    """How long the car is on it [s] (it may run past the profile's end)."""
    mu: tuple[float, float]
    """Its friction coefficient [-]."""

    def row(self) -> tuple[float, ...]:
        """The draw table's patch columns: a flag, then the three ranges."""
        return (1.0, *self.start_fraction, *self.length_s, *self.mu)


ICE_PATCH = MuPatch(start_fraction=(0.2, 0.6), length_s=(1.0, 4.0), mu=(0.1, 0.2))
"""The ``ice_patch`` family's patch: black ice on a bridge or in a shaded bend."""


@dataclass(frozen=True)
class FamilySpec:
    """How one family draws a profile."""

    shape: Shape
    """(rng, duration_s, noise_mm, t, x) -> number of clean stroke breakpoints written."""
    duration_factor: float = 1.0
    """Factor on the drawn profile length."""
    noise_mm: float | None = None
    """Pedal noise std [mm] instead of the config's; None = the config's."""
    redraw: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    """Conditions redrawn uniformly from these ranges after the standard draws, in order."""
    mu_patch: MuPatch | None = None
    """A stretch of other friction, drawn after the redraws; None = mu constant."""


@njit()
def knot_capacity(duration_s: float) -> int:
    """Breakpoints any shape may write for a profile of ``duration_s``.

    Creep's are the most (one every 1.5 s or more); the others write at most 26 (taps).
    """
    return int(duration_s / 1.5) + 32


@njit()
def press_and_hold(onset_s: float, t_peak_s: float, peak_mm: float, duration_s: float,
                   t: np.ndarray, x: np.ndarray) -> int:
    """At rest until ``onset_s``, linear to ``peak_mm`` at ``t_peak_s``, held past the end."""
    t[0], t[1], t[2], t[3] = 0.0, onset_s, t_peak_s, max(duration_s, t_peak_s) + 1.0
    x[0], x[1], x[2], x[3] = 0.0, 0.0, peak_mm, peak_mm
    return 4


@njit()
def _at_rest(rng: np.random.Generator, t: np.ndarray, x: np.ndarray) -> int:
    """The foot at rest from 0 for 0.2-1 s: the first two breakpoints; returns 2.

    The shapes that start so draw this first, so their draws keep their order.
    """
    t[0], t[1], x[0], x[1] = 0.0, rng.uniform(0.2, 1.0), 0.0, 0.0
    return 2


@njit()
def _held_past_end(duration_s: float, t: np.ndarray, x: np.ndarray, n: int) -> int:
    """The last of ``n`` breakpoints held to 1 s past the end (or past itself); returns n + 1."""
    t[n], x[n] = max(duration_s, t[n - 1]) + 1.0, x[n - 1]
    return n + 1


@njit()
def _ramp_hold(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """Press at 5-40 mm/s to 10-45 mm, hold 1-6 s, then release (half the time) or keep."""
    onset = rng.uniform(0.2, 1.0)
    rate = rng.uniform(5.0, 40.0)
    peak = rng.uniform(10.0, 45.0)
    t_peak = onset + peak / rate
    t_end = t_peak + rng.uniform(1.0, 6.0)
    t[0], t[1], t[2], t[3] = 0.0, onset, t_peak, t_end
    x[0], x[1], x[2], x[3] = 0.0, 0.0, peak, peak
    if rng.random() < 0.5:
        t[4], x[4] = t_end + peak / rng.uniform(10.0, 60.0), 0.0
        return 5
    return 4


@njit()
def _press_release(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """2-4 cycles of press, short hold and release, pressing longer than releasing."""
    onset = rng.uniform(0.2, 1.0)
    n_cycles = int(rng.integers(2, 5))
    cycle_s = (duration_s - onset) / n_cycles
    t[0], t[1], x[0], x[1] = 0.0, onset, 0.0, 0.0
    for k in range(n_cycles):
        # Press, hold and release fill at most 0.86 of the cycle, so the pedal is back at
        # rest for a while before the next press.
        used = cycle_s * rng.uniform(0.7, 0.9)
        press = used * rng.uniform(0.35, 0.5)
        hold = used * rng.uniform(0.0, 0.15)
        release = used * rng.uniform(0.2, 0.3)
        start, peak = onset + k * cycle_s, rng.uniform(10.0, 45.0)
        i = 2 + 3 * k
        t[i], t[i + 1] = start + press, start + press + hold
        t[i + 2] = start + press + hold + release
        x[i], x[i + 1], x[i + 2] = peak, peak, 0.0
    return 2 + 3 * n_cycles


@njit()
def _emergency(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """Stamp at 150-400 mm/s to 55-80 mm and hold to the end."""
    # The peak keeps the noise bound clear of 55 mm so the noisy stroke still reaches it.
    low_peak = EMERGENCY_MIN_PEAK_MM + NOISE_BOUND_STD * noise_mm
    onset = rng.uniform(0.2, 2.0)
    peak = rng.uniform(low_peak, MAX_STROKE_MM)
    return press_and_hold(onset, onset + peak / rng.uniform(150.0, 400.0), peak, duration_s,
                          t, x)


@njit()
def _creep(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """Light braking between 2 and 12 mm, changing level every 1.5-3 s."""
    n = _at_rest(rng, t, x)
    while t[n - 1] < duration_s:
        t[n] = t[n - 1] + (rng.uniform(0.5, 1.5) if n == 2 else rng.uniform(1.5, 3.0))
        x[n] = rng.uniform(2.0, 12.0)
        n += 1
    return n


@njit()
def _staircase(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """3-5 steps of +5-12 mm, each reached in 0.1-0.3 s and held 1-2.5 s; the last held."""
    n = _at_rest(rng, t, x)
    for _ in range(rng.integers(3, 6)):
        level = x[n - 1] + rng.uniform(5.0, 12.0)
        t_level = t[n - 1] + rng.uniform(0.1, 0.3)
        t[n], t[n + 1] = t_level, t_level + rng.uniform(1.0, 2.5)
        x[n], x[n + 1] = level, level
        n += 2
    t[n - 1] = max(t[n - 1], duration_s)
    return n


@njit()
def _taps(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """3-8 taps: press in 0.2-0.5 s to 8-30 mm, release in 0.1-0.3 s, 0.3-1.2 s at rest."""
    n = _at_rest(rng, t, x)
    for _ in range(rng.integers(3, 9)):
        peak = rng.uniform(8.0, 30.0)
        t_peak = t[n - 1] + rng.uniform(0.2, 0.5)
        t_rest = t_peak + rng.uniform(0.1, 0.3)
        t[n], t[n + 1], t[n + 2] = t_peak, t_rest, t_rest + rng.uniform(0.3, 1.2)
        x[n], x[n + 1], x[n + 2] = peak, 0.0, 0.0
        n += 3
    return n


@njit()
def _late_press(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """At rest for 40-70 % of the profile, then a press at 20-60 mm/s to 15-45 mm, held."""
    onset = duration_s * rng.uniform(0.4, 0.7)
    peak = rng.uniform(15.0, 45.0)
    return press_and_hold(onset, onset + peak / rng.uniform(20.0, 60.0), peak, duration_s,
                          t, x)


@njit()
def _easing(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """Press in 0.3-1 s to 30-50 mm, then ease linearly to 5-15 mm by the end."""
    onset = rng.uniform(0.2, 1.0)
    peak = rng.uniform(30.0, 50.0)
    t_peak = onset + rng.uniform(0.3, 1.0)
    t[0], t[1], t[2], t[3] = 0.0, onset, t_peak, max(duration_s, t_peak + 1.0)
    x[0], x[1], x[2], x[3] = 0.0, 0.0, peak, rng.uniform(5.0, 15.0)
    return 4


@njit()
def _light_hold(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """Press in 0.5-2 s to 5-20 mm and hold to the end (speed kept on a descent)."""
    onset = rng.uniform(0.2, 1.0)
    peak = rng.uniform(5.0, 20.0)
    return press_and_hold(onset, onset + rng.uniform(0.5, 2.0), peak, duration_s, t, x)


@njit()
def _hold_train(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """2-3 presses at 10-30 mm/s to 20-45 mm, each held 1-3 s, released to rest for 0.5-1.5 s."""
    n = _at_rest(rng, t, x)
    for _ in range(rng.integers(2, 4)):
        peak = rng.uniform(20.0, 45.0)
        t[n] = t[n - 1] + peak / rng.uniform(10.0, 30.0)
        t[n + 1] = t[n] + rng.uniform(1.0, 3.0)
        t[n + 2] = t[n + 1] + peak / rng.uniform(20.0, 60.0)
        t[n + 3] = t[n + 2] + rng.uniform(0.5, 1.5)
        x[n], x[n + 1], x[n + 2], x[n + 3] = peak, peak, 0.0, 0.0
        n += 4
    return n


@njit()
def _ramp(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """Press at 5-40 mm/s to 10-45 mm and hold to the end (the shape under new conditions)."""
    onset = rng.uniform(0.2, 1.0)
    peak = rng.uniform(10.0, 45.0)
    return press_and_hold(onset, onset + peak / rng.uniform(5.0, 40.0), peak, duration_s,
                          t, x)


@njit()
def _pumping(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """3-8 pumps: press in 0.5-1.25 s to 20-40 mm, ease in 0.5-1.25 s to 3-12 mm; then held."""
    n = _at_rest(rng, t, x)
    for _ in range(rng.integers(3, 9)):
        t[n], x[n] = t[n - 1] + rng.uniform(0.5, 1.25), rng.uniform(20.0, 40.0)
        t[n + 1], x[n + 1] = t[n] + rng.uniform(0.5, 1.25), rng.uniform(3.0, 12.0)
        n += 2
    return _held_past_end(duration_s, t, x, n)


@njit()
def _wander(rng: np.random.Generator, duration_s: float, noise_mm: float, t: np.ndarray,
        x: np.ndarray) -> int:
    """Foot on the pedal from the start: 0.5-3 mm, then 8-20 moves, one every 0.5-1 s.

    Each move is -2 to +6 mm (the stroke kept within 0.5-50 mm); the last stroke is held.
    """
    t[0], x[0] = 0.0, rng.uniform(0.5, 3.0)
    n = 1
    for _ in range(rng.integers(8, 21)):
        t[n] = t[n - 1] + rng.uniform(0.5, 1.0)
        x[n] = min(max(x[n - 1] + rng.uniform(-2.0, 6.0), 0.5), 50.0)
        n += 1
    return _held_past_end(duration_s, t, x, n)


DEFAULT_FAMILY_SPECS: dict[str, FamilySpec] = {
    "ramp_hold": FamilySpec(_ramp_hold),
    "press_release": FamilySpec(_press_release),
    "emergency": FamilySpec(_emergency),
    "creep": FamilySpec(_creep),
}
"""The default families by name: the generator's training mixture."""
SHIFT_FAMILIES: dict[str, FamilySpec] = {
    "staircase": FamilySpec(_staircase),
    "taps": FamilySpec(_taps),
    "late_press": FamilySpec(_late_press),
    "easing": FamilySpec(_easing),
    "descent": FamilySpec(_light_hold, DESCENT_DURATION_FACTOR,
                          redraw={"grade_rad": DESCENT_GRADE_RAD}),
    "low_mu": FamilySpec(_ramp, redraw={"mu": LOW_MU}),
    "noisy": FamilySpec(_hold_train, noise_mm=NOISY_NOISE_MM),
    "payload": FamilySpec(_ramp, redraw={"load_kg": PAYLOAD_KG}),
    "ice_patch": FamilySpec(_ramp, mu_patch=ICE_PATCH),
    "pumping": FamilySpec(_pumping),
    "wander": FamilySpec(_wander),
}
"""The shift families by name, in documentation order (docs/generalisation.md)."""
FAMILY_SPECS = DEFAULT_FAMILY_SPECS | SHIFT_FAMILIES
"""Every family, by name; a family's code (:func:`clean_stroke`) is its place here."""


@njit()
def clean_stroke(code: int, rng: np.random.Generator, duration_s: float, noise_mm: float,
                 t: np.ndarray, x: np.ndarray) -> int:
    """The shape of the family with this code (its index in :data:`FAMILY_SPECS`)."""
    # A compiled function cannot index a table of functions, hence the chain; the test
    # test_generator.test_codes_run_their_family_shapes ties it to FAMILY_SPECS.
    if code == 0:
        return _ramp_hold(rng, duration_s, noise_mm, t, x)
    if code == 1:
        return _press_release(rng, duration_s, noise_mm, t, x)
    if code == 2:
        return _emergency(rng, duration_s, noise_mm, t, x)
    if code == 3:
        return _creep(rng, duration_s, noise_mm, t, x)
    if code == 4:
        return _staircase(rng, duration_s, noise_mm, t, x)
    if code == 5:
        return _taps(rng, duration_s, noise_mm, t, x)
    if code == 6:
        return _late_press(rng, duration_s, noise_mm, t, x)
    if code == 7:
        return _easing(rng, duration_s, noise_mm, t, x)
    if code == 8:
        return _light_hold(rng, duration_s, noise_mm, t, x)
    if code in (9, 11, 12):
        return _ramp(rng, duration_s, noise_mm, t, x)
    if code == 13:
        return _pumping(rng, duration_s, noise_mm, t, x)
    if code == 14:
        return _wander(rng, duration_s, noise_mm, t, x)
    return _hold_train(rng, duration_s, noise_mm, t, x)


def breakpoints(shape: Shape, rng: np.random.Generator, duration_s: float,
                noise_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """A shape's clean stroke breakpoints (t [s], x [mm]), drawn from ``rng``."""
    cap = knot_capacity(duration_s)
    t, x = np.empty(cap), np.empty(cap)
    n = shape(rng, duration_s, noise_mm, t, x)
    return t[:n], x[:n]
