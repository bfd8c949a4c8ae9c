"""Write the held-out family set: 5 profiles of every shift family, from seed 2026.

The file is regen_env.profiles.HELDOUT_FAMILIES_FILE, package data.

The set draws only the shift families (regen_env.profiles.families). Since 2026-12-15
``regen train`` learns from train.pipeline.TRAINING_FAMILIES, which include four of them
(staircase, taps, easing, late_press: held-out profiles, not held-out families); descent,
low_mu, noisy, payload, ice_patch, pumping and wander share no pedal shape, road or load
distribution with training (docs/generalisation.md reports them apart). A family added to
SHIFT_FAMILIES appends its profiles: the seed's children are taken in order, so the
profiles before them do not change. Regenerate with
``python scripts/make_heldout_families.py`` (the file is kept in the repo so results stay
comparable if the generator changes).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from regen_env.profiles import (
    HELDOUT_FAMILIES_FILE,
    SHIFT_FAMILIES,
    random_profile,
    save_profiles,
)

PER_FAMILY = 5
SEED = 2026


def main(path: str | Path = HELDOUT_FAMILIES_FILE) -> None:
    """Draw the set and write it to ``path``."""
    children = iter(np.random.SeedSequence(SEED).spawn(PER_FAMILY * len(SHIFT_FAMILIES)))
    profiles = [random_profile(np.random.default_rng(next(children)), family=fam,
                               name=f"{fam}_{k}")
                for fam in SHIFT_FAMILIES for k in range(PER_FAMILY)]
    save_profiles(Path(path), profiles)
    print(f"wrote {len(profiles)} profiles to {path}")


if __name__ == "__main__":
    main(*sys.argv[1:])
