"""Brake pedal profiles: the paper's scenarios, a random driver generator, and profile files.

The package's parts: :mod:`.profile` (the type and its validation), :mod:`.paper`,
:mod:`.generator` (with its shift families, :mod:`.families`), :mod:`.files`, :mod:`.spec`
(the env's ``profile`` argument) and :mod:`.cycles` (braking events of drive cycles); the
public names of all but the last are here.

A :class:`Profile` is one driver's pedal stroke over time plus the road and vehicle
conditions of one episode. The physics kernel interpolates the stroke linearly between
breakpoints; eq. 1 of the paper clamps it to [0, 80] mm, so larger strokes are allowed here.

File format (docs/contracts.md):

* JSON: either one profile object or a non-empty list of them::

    {"name": "city_stop", "t_s": [0, 2, 10], "pedal_mm": [0, 25, 25],
     "v0_mps": 14.0, "mu": 0.8, "grade_rad": 0.02,
     "steer_rad": [0, 0, 0.01], "load_kg": 150.0}

  ``name``, ``t_s`` (s, strictly increasing, starting at 0) and ``pedal_mm`` (mm, >= 0,
  same length) are required. ``v0_mps`` (initial speed), ``mu`` (road friction),
  ``grade_rad`` (road grade, positive uphill) and ``steer_rad`` (front steer angle, same
  length as ``t_s``) are optional and take the preset's defaults when absent. ``load_kg``
  (extra payload at the centre of gravity, default 0) and ``family`` (a label such as
  ``"staircase"``, used by ``regen evaluate`` to group results) and ``mu_points`` (road
  friction at each breakpoint, same length as ``t_s``, interpolated like the pedal; ``mu``
  is then its value at t = 0) are our extensions of the format.
  Unknown keys are an error, so a misspelt key never silently falls back to a default.
* CSV: a header with the columns ``t_s`` and ``pedal_mm`` (any order) and optionally
  ``steer_rad`` and ``mu_points``, then one row per breakpoint. The file is one profile
  named after the file stem, with every other field at its default.

Files are written as JSON only, atomically (temporary file, fsync, rename).
"""

from __future__ import annotations

from regen_env.profiles.families import SHIFT_FAMILIES, FamilySpec
from regen_env.profiles.files import (
    HELDOUT_FAMILIES_FILE,
    HELDOUT_SET,
    load_profiles,
    save_profiles,
)
from regen_env.profiles.generator import (
    ALL_FAMILIES,
    EMERGENCY_MIN_PEAK_MM,
    FAMILIES,
    MAX_NOISE_MM,
    NOISE_BOUND_STD,
    NOISE_SMOOTHING_S,
    DrawnRows,
    RandomProfileConfig,
    draw_rows,
    random_profile,
    random_profiles,
)
from regen_env.profiles.paper import PAPER_SCENARIOS, PAPER_V0_MPS, paper_profile
from regen_env.profiles.profile import (
    MAX_DURATION_S,
    MAX_GRADE_RAD,
    MAX_MU,
    MAX_SPEED_MPS,
    MAX_STEER_RAD,
    MAX_STROKE_MM,
    Profile,
    profile_family,
)
from regen_env.profiles.spec import (
    ProfileSpec,
    profile_source,
    random_config,
    random_settings,
    resolve_profile,
)

__all__ = [
    "ALL_FAMILIES",
    "DrawnRows",
    "EMERGENCY_MIN_PEAK_MM",
    "FAMILIES",
    "FamilySpec",
    "HELDOUT_FAMILIES_FILE",
    "HELDOUT_SET",
    "MAX_DURATION_S",
    "MAX_GRADE_RAD",
    "MAX_MU",
    "MAX_NOISE_MM",
    "MAX_SPEED_MPS",
    "MAX_STEER_RAD",
    "MAX_STROKE_MM",
    "NOISE_BOUND_STD",
    "NOISE_SMOOTHING_S",
    "PAPER_SCENARIOS",
    "PAPER_V0_MPS",
    "Profile",
    "ProfileSpec",
    "RandomProfileConfig",
    "SHIFT_FAMILIES",
    "draw_rows",
    "load_profiles",
    "paper_profile",
    "profile_family",
    "profile_source",
    "random_config",
    "random_settings",
    "random_profile",
    "random_profiles",
    "resolve_profile",
    "save_profiles",
]
