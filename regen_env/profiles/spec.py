"""The env's ``profile`` argument: what it accepts and the profile it stands for."""

from __future__ import annotations

import dataclasses
import numbers
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from regen_env.mappings import dataclass_kwargs
from regen_env.profiles.files import load_profiles
from regen_env.profiles.generator import RandomProfileConfig, random_profile
from regen_env.profiles.paper import PAPER_SCENARIOS, paper_profile
from regen_env.profiles.profile import Profile

ProfileSpec = int | str | Mapping | Profile | os.PathLike
"""What the env accepts as a profile: see :func:`profile_source`."""

_ACCEPTED = (
    "1, 2 or 3 (the paper's scenarios), 'random' or {'random': {generator settings}}, a "
    "profile dict, a Profile, or the path of an existing .json/.csv profile file"
)


def profile_source(spec: ProfileSpec) -> Profile | RandomProfileConfig:
    """What the env's ``profile`` argument stands for: one profile, or a generator's settings.

    Args:
        spec: 1, 2 or 3 (paper scenarios); ``"random"`` (the generator with its default
            :class:`RandomProfileConfig`); ``{"random": {...}}``, the generator with those
            fields of :class:`RandomProfileConfig` changed (e.g. ``{"random": {"mu": [0.2,
            0.5], "families": ["emergency"]}}``); a mapping in the file form; a Profile; or
            the path of an existing profile file, of which the FIRST profile is used even if
            the file holds several.

    Raises:
        ValueError: ``spec`` is none of the accepted forms (the message lists them), or the
            profile or the generator settings are invalid (the message names the field).
    """
    if isinstance(spec, Profile):
        return spec
    if isinstance(spec, numbers.Integral) and not isinstance(spec, bool):
        if int(spec) in PAPER_SCENARIOS:
            return paper_profile(int(spec))
    elif isinstance(spec, Mapping) and set(spec) == {"random"}:
        return random_config(spec["random"])
    elif isinstance(spec, Mapping):
        return Profile.from_dict(spec, source="profile spec")
    elif isinstance(spec, str) and spec == "random":
        return RandomProfileConfig()
    elif isinstance(spec, str | os.PathLike) and Path(spec).is_file():
        return load_profiles(spec)[0]
    raise ValueError(
        f"unknown profile spec {spec!r} (not a paper scenario, not 'random', "
        f"not an existing file); accepted: {_ACCEPTED}"
    )


def random_config(settings: object) -> RandomProfileConfig:
    """The generator settings of a ``{"random": settings}`` spec (a mapping of fields).

    Raises:
        ValueError: for a non-mapping, an unknown field (the known ones are listed) or a
            value :class:`RandomProfileConfig` rejects.
    """
    return RandomProfileConfig(**dataclass_kwargs(RandomProfileConfig, settings,
                                                  "profile {'random': ...}", "setting"))


def random_settings(config: RandomProfileConfig) -> dict:
    """The JSON form of generator settings: only the fields that differ from the defaults."""
    default = RandomProfileConfig()
    return {f.name: list(v) if isinstance(v, tuple) else v
            for f in dataclasses.fields(config)
            if (v := getattr(config, f.name)) != getattr(default, f.name)}


def resolve_profile(spec: ProfileSpec, rng: np.random.Generator | None = None) -> Profile:
    """The profile of the env's ``profile`` argument; random ones are drawn with ``rng``.

    Raises:
        ValueError: as :func:`profile_source`, or a random spec without an rng.
    """
    source = profile_source(spec)
    if isinstance(source, Profile):
        return source
    if rng is None:
        raise ValueError("profile 'random' needs an rng (np.random.Generator)")
    return random_profile(rng, source)
