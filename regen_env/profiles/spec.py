"""The env's ``profile`` argument: what it accepts and the profile it stands for."""

from __future__ import annotations

import numbers
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from regen_env.profiles.files import load_profiles
from regen_env.profiles.generator import random_profile
from regen_env.profiles.paper import PAPER_SCENARIOS, paper_profile
from regen_env.profiles.profile import Profile

ProfileSpec = int | str | Mapping | Profile | os.PathLike
"""What the env accepts as a profile: see resolve_profile."""

_ACCEPTED = (
    "1, 2 or 3 (the paper's scenarios), 'random' (needs an rng), a profile dict, "
    "a Profile, or the path of an existing .json/.csv profile file"
)


def resolve_profile(spec: ProfileSpec, rng: np.random.Generator | None = None) -> Profile:
    """Turn the env's ``profile`` argument into a Profile.

    Args:
        spec: 1, 2 or 3 (paper scenarios); ``"random"`` (draw with ``rng`` and the default
            RandomProfileConfig); a mapping in the file form; a Profile (returned as is); or
            the path of an existing profile file, of which the FIRST profile is used even if
            the file holds several.
        rng: Required for ``"random"``, ignored otherwise.

    Returns:
        The profile.

    Raises:
        ValueError: ``spec`` is none of the accepted forms (the message lists them), or
            ``"random"`` without an rng, or the profile itself is invalid.

    """
    if isinstance(spec, Profile):
        return spec
    if isinstance(spec, numbers.Integral) and not isinstance(spec, bool):
        if int(spec) in PAPER_SCENARIOS:
            return paper_profile(int(spec))
    elif isinstance(spec, Mapping):
        return Profile.from_dict(spec, source="profile spec")
    elif isinstance(spec, str) and spec == "random":
        if rng is None:
            raise ValueError("profile 'random' needs an rng (np.random.Generator)")
        return random_profile(rng)
    elif isinstance(spec, str | os.PathLike) and Path(spec).is_file():
        return load_profiles(spec)[0]
    raise ValueError(
        f"unknown profile spec {spec!r} (not a paper scenario, not 'random', "
        f"not an existing file); accepted: {_ACCEPTED}"
    )
