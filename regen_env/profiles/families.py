"""The generator's shift families: pedal shapes and conditions off the default mixture.

The four default families (:data:`regen_env.profiles.generator.FAMILIES`) are what the
learned agents train on. The families here are what new users tried on them (docs/
generalisation.md): staircases, repeated taps, late presses, easing presses, long
descents on grade, low friction, noisy human traces and heavy payloads. Each is a
documented distribution; a profile of one is drawn by the same
:func:`~regen_env.profiles.generator.random_profile`, so the default families' draws do
not change when these exist.

A family is a :class:`FamilySpec`: its clean stroke (breakpoints drawn from the rng), a
factor on the profile length, a pedal noise std override, and conditions redrawn *after*
the standard ones (so the standard draws keep their place in the rng stream). The default
families are FamilySpecs too, with only a shape.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

Breakpoints = tuple[list[float], list[float]]
Shape = Callable[[np.random.Generator, float, float], Breakpoints]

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
class FamilySpec:
    """How one family draws a profile."""

    shape: Shape
    """(rng, duration_s, noise_mm) -> clean stroke breakpoints (t [s], x [mm])."""
    duration_factor: float = 1.0
    """Factor on the drawn profile length."""
    noise_mm: float | None = None
    """Pedal noise std [mm] instead of the config's; None = the config's."""
    redraw: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    """Conditions redrawn uniformly from these ranges after the standard draws, in order."""


def press_and_hold(onset_s: float, t_peak_s: float, peak_mm: float,
                   duration_s: float) -> Breakpoints:
    """At rest until ``onset_s``, linear to ``peak_mm`` at ``t_peak_s``, held past the end."""
    t = [0.0, onset_s, t_peak_s, max(duration_s, t_peak_s) + 1.0]
    return t, [0.0, 0.0, peak_mm, peak_mm]


def _staircase(rng: np.random.Generator, duration_s: float, noise_mm: float) -> Breakpoints:
    """3-5 steps of +5-12 mm, each reached in 0.1-0.3 s and held 1-2.5 s; the last held."""
    t, x = [0.0, float(rng.uniform(0.2, 1.0))], [0.0, 0.0]
    for _ in range(int(rng.integers(3, 6))):
        level = x[-1] + float(rng.uniform(5.0, 12.0))
        t_level = t[-1] + float(rng.uniform(0.1, 0.3))
        t += [t_level, t_level + float(rng.uniform(1.0, 2.5))]
        x += [level, level]
    t[-1] = max(t[-1], duration_s)
    return t, x


def _taps(rng: np.random.Generator, duration_s: float, noise_mm: float) -> Breakpoints:
    """3-8 taps: press in 0.2-0.5 s to 8-30 mm, release in 0.1-0.3 s, 0.3-1.2 s at rest."""
    t, x = [0.0, float(rng.uniform(0.2, 1.0))], [0.0, 0.0]
    for _ in range(int(rng.integers(3, 9))):
        peak = float(rng.uniform(8.0, 30.0))
        t_peak = t[-1] + float(rng.uniform(0.2, 0.5))
        t_rest = t_peak + float(rng.uniform(0.1, 0.3))
        t += [t_peak, t_rest, t_rest + float(rng.uniform(0.3, 1.2))]
        x += [peak, 0.0, 0.0]
    return t, x


def _late_press(rng: np.random.Generator, duration_s: float, noise_mm: float) -> Breakpoints:
    """At rest for 40-70 % of the profile, then a press at 20-60 mm/s to 15-45 mm, held."""
    onset = duration_s * float(rng.uniform(0.4, 0.7))
    peak = float(rng.uniform(15.0, 45.0))
    return press_and_hold(onset, onset + peak / float(rng.uniform(20.0, 60.0)), peak,
                          duration_s)


def _easing(rng: np.random.Generator, duration_s: float, noise_mm: float) -> Breakpoints:
    """Press in 0.3-1 s to 30-50 mm, then ease linearly to 5-15 mm by the end."""
    onset, peak = float(rng.uniform(0.2, 1.0)), float(rng.uniform(30.0, 50.0))
    t_peak = onset + float(rng.uniform(0.3, 1.0))
    end = max(duration_s, t_peak + 1.0)
    return [0.0, onset, t_peak, end], [0.0, 0.0, peak, float(rng.uniform(5.0, 15.0))]


def _light_hold(rng: np.random.Generator, duration_s: float, noise_mm: float) -> Breakpoints:
    """Press in 0.5-2 s to 5-20 mm and hold to the end (speed kept on a descent)."""
    onset, peak = float(rng.uniform(0.2, 1.0)), float(rng.uniform(5.0, 20.0))
    return press_and_hold(onset, onset + float(rng.uniform(0.5, 2.0)), peak, duration_s)


def _hold_train(rng: np.random.Generator, duration_s: float, noise_mm: float) -> Breakpoints:
    """2-3 presses at 10-30 mm/s to 20-45 mm, each held 1-3 s, released to rest for 0.5-1.5 s."""
    t, x = [0.0, float(rng.uniform(0.2, 1.0))], [0.0, 0.0]
    for _ in range(int(rng.integers(2, 4))):
        peak = float(rng.uniform(20.0, 45.0))
        t.append(t[-1] + peak / float(rng.uniform(10.0, 30.0)))
        t.append(t[-1] + float(rng.uniform(1.0, 3.0)))
        t.append(t[-1] + peak / float(rng.uniform(20.0, 60.0)))
        t.append(t[-1] + float(rng.uniform(0.5, 1.5)))
        x += [peak, peak, 0.0, 0.0]
    return t, x


def _ramp(rng: np.random.Generator, duration_s: float, noise_mm: float) -> Breakpoints:
    """Press at 5-40 mm/s to 10-45 mm and hold to the end (the shape under new conditions)."""
    onset, peak = float(rng.uniform(0.2, 1.0)), float(rng.uniform(10.0, 45.0))
    return press_and_hold(onset, onset + peak / float(rng.uniform(5.0, 40.0)), peak,
                          duration_s)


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
}
"""The shift families by name, in documentation order (docs/generalisation.md)."""
