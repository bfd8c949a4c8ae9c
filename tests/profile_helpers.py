"""Helpers of the profile tests: small breakpoint lists, press counting, family names."""

from __future__ import annotations

import numpy as np

from regen_env.profiles import FAMILIES, Profile, paper_profile, random_profile

T3 = [0.0, 1.0, 2.0]
X3 = [0.0, 10.0, 20.0]


def _count_presses(pedal_mm: np.ndarray, floor_mm: float = 5.0) -> int:
    """Count separate press episodes: maximal runs of samples above ``floor_mm``."""
    above = (pedal_mm > floor_mm).astype(int)
    return int(np.sum(np.diff(np.concatenate(([0], above))) == 1))


def _family(profile: Profile) -> str:
    """Return the family encoded in a generated profile's default name."""
    return next(f for f in FAMILIES if profile.name.startswith(f"random_{f}_"))


def _mixed() -> list[Profile]:
    """Return profiles without optional fields, with all of them, and a random one."""
    return [
        paper_profile(3),
        Profile("full", T3, X3, 20.0, 0.7, -0.02, [0.0, 0.05, 0.0], 120.0),
        random_profile(np.random.default_rng(0)),
    ]
