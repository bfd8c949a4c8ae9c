"""Every setting of a ``RegenBraking-v0`` env in one validated, frozen dataclass.

:class:`EnvConfig` is the one place the env's defaults live: the single env and the vector
env take its fields as keyword arguments (their signatures read the defaults from here), and
everything that records an env (datasets, ``policy.json``, ``regen train``'s configuration)
stores :meth:`EnvConfig.to_dict` and reads it back with :meth:`EnvConfig.from_dict`.
Comparing two configs (:meth:`EnvConfig.diff`) names the fields that differ, down to the
dotted parameter path::

    cfg = EnvConfig(max_level_step=None, params={"vehicle.mass_kg": 1800})
    env = gymnasium.make("regen_env/RegenBraking-v0", **cfg.to_dict())
    assert EnvConfig.from_dict(env.spec.kwargs) == cfg  # (without a render_mode passed)
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from regen_env.levels import check_levels
from regen_env.mappings import dataclass_kwargs
from regen_env.model import VehicleModel
from regen_env.overrides import with_overrides
from regen_env.params import Preset, get_preset
from regen_env.profiles import (
    Profile,
    ProfileSpec,
    RandomProfileConfig,
    profile_source,
    random_settings,
)

ACTION_TYPES = ("discrete", "box")
"""The env's action spaces: ``Discrete(n_levels)`` or ``Box(-1, 1, (1,))``."""

MODEL_FIELDS = ("preset", "params", "n_levels", "max_level_step")
"""The fields that make the car and its levels: a policy is valid only where they match."""


@dataclass(frozen=True)
class EnvConfig:
    """The settings of one ``RegenBraking-v0`` env; invalid values raise ``ValueError``.

    The single env's docstring (``regen_env.env.RegenBrakingEnv``) says what each does.
    """

    preset: str = "paper"
    """Named parameter set (``regen_env.params.PRESETS``)."""
    profile: ProfileSpec = 1
    """Pedal profile: 1, 2, 3 (the paper's scenarios), ``"random"`` (the generator, a new
    profile at every reset), ``{"random": {field: value}}`` (the generator with
    ``RandomProfileConfig`` fields changed), a profile dict, or a JSON/CSV file."""
    n_levels: int = 225
    """Front torque levels N (the paper's DP grid)."""
    max_level_step: int | None = 3
    """Rate limit D in levels per control interval (the paper's eq. 27-28); None: none."""
    params: Mapping[str, Any] = field(default_factory=dict)
    """Overrides of preset values by dotted path, e.g. ``{"vehicle.mass_kg": 1800}``."""
    action_type: str = "discrete"
    """``"discrete"`` (a level) or ``"box"`` (a value in [-1, 1] mapped onto the levels)."""
    reward_scale: float = 1.0
    """The reward is the battery energy of the step in kJ times this (> 0): about 17 kJ a
    step and 350 kJ an episode unscaled, so RL libraries' default value-function settings
    want ~0.01 (the ``info``'s ``battery_kj`` stays in kJ)."""

    def __post_init__(self) -> None:
        """Validate every field; raise ValueError naming it."""
        if not isinstance(self.preset, str):
            raise ValueError(f"preset: must be a preset name, got {self.preset!r}")
        if not isinstance(self.params, Mapping):
            raise ValueError(f"params: must be a dict of dotted paths to values, "
                             f"got {self.params!r}")
        # NumPy numbers are accepted and stored as Python's: to_dict() must stay JSON
        object.__setattr__(self, "params", {k: _plain(v) for k, v in self.params.items()})
        self.resolved_preset  # noqa: B018  (applying the overrides names a bad path or value)
        check_levels(self.n_levels, self.max_level_step)
        object.__setattr__(self, "n_levels", int(self.n_levels))
        if self.max_level_step is not None:
            object.__setattr__(self, "max_level_step", int(self.max_level_step))
        scale = self.reward_scale
        if isinstance(scale, bool) or not isinstance(scale, numbers.Real) or not (
                math.isfinite(float(scale)) and scale > 0):
            raise ValueError(f"reward_scale: must be a finite number > 0, got {scale!r}")
        object.__setattr__(self, "reward_scale", float(scale))
        if self.action_type not in ACTION_TYPES:
            raise ValueError(f"action_type: must be one of {ACTION_TYPES}, "
                             f"got {self.action_type!r}")
        self.source  # noqa: B018  (resolving the profile spec validates it)

    @functools.cached_property
    def source(self) -> Profile | RandomProfileConfig:
        """The profile this config drives, or the generator settings it draws from."""
        return profile_source(self.profile)

    @property
    def generator(self) -> RandomProfileConfig:
        """The random generator this config draws from; the default one for a fixed profile.

        Demonstrations, PPO and the selection split of ``regen train`` draw from it, so
        ``profile={"random": {"families": [...]}}`` trains on that mixture.
        """
        return self.source if isinstance(self.source, RandomProfileConfig) \
            else RandomProfileConfig()

    @property
    def reward_per_j(self) -> float:
        """The reward of a joule stored in the battery: kJ times :attr:`reward_scale`."""
        return 1e-3 * self.reward_scale

    def randomised(self) -> EnvConfig:
        """This config if it draws random profiles, else a copy with ``profile="random"``."""
        return self if isinstance(self.source, RandomProfileConfig) \
            else self.replace(profile="random")

    @functools.cached_property
    def resolved_preset(self) -> Preset:
        """The preset with :attr:`params` applied, once per config.

        Built once, so a warning about a value outside the tested range comes once.
        """
        return with_overrides(get_preset(self.preset), self.params)

    @functools.cached_property
    def model(self) -> VehicleModel:
        """The car and its levels (built once per config)."""
        return VehicleModel(self.resolved_preset, self.n_levels, self.max_level_step)

    def replace(self, **changes: Any) -> EnvConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form: every field, also those at their defaults (so a file says all)."""
        return {"preset": self.preset, "profile": _profile_json(self.profile, self.source),
                "n_levels": int(self.n_levels), "max_level_step": self.max_level_step,
                "params": dict(self.params), "action_type": self.action_type,
                "reward_scale": self.reward_scale}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "env config") -> EnvConfig:
        """Read a config back; missing fields take the defaults.

        Raises:
            ValueError: for a non-mapping or an unknown field (the known ones are listed),
                or an invalid value.
        """
        kwargs = dataclass_kwargs(cls, data, source)
        if isinstance(kwargs.get("params"), tuple):  # params is a mapping, not a list
            raise ValueError(f"{source}: params must be a mapping of dotted paths to values")
        try:
            return cls(**kwargs)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None

    def diff(self, other: EnvConfig, fields: tuple[str, ...] | None = None) -> list[str]:
        """The fields (and dotted parameter paths) whose values differ from ``other``'s.

        Args:
            other: the config to compare with.
            fields: the fields compared; all by default (``MODEL_FIELDS`` for a policy).
        """
        names = fields or tuple(f.name for f in dataclasses.fields(self))
        out = []
        for name in names:
            if name == "params":
                paths = sorted(set(self.params) | set(other.params))
                out += [f"params.{p}" for p in paths if self.params.get(p) != other.params.get(p)]
            elif name == "profile":
                if self.to_dict()["profile"] != other.to_dict()["profile"]:
                    out.append(name)
            elif getattr(self, name) != getattr(other, name):
                out.append(name)
        return out

    def describe_diff(self, other: EnvConfig, fields: tuple[str, ...] | None = None) -> str:
        """``field: mine vs theirs`` for every differing field, for error messages."""
        mine, theirs = _flat(self), _flat(other)
        return "; ".join(f"{k}: {mine.get(k)!r} vs {theirs.get(k)!r}"
                         for k in self.diff(other, fields))


def json_kwargs(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """An env's keyword arguments as JSON values, making the same env.

    The profile as :meth:`EnvConfig.to_dict` writes it (a Profile as its dict), every other
    value with NumPy scalars and arrays as Python's. What the envs' ``spec`` records
    (:class:`regen_env.env_input.JsonSpec`).
    """
    return {key: _profile_json(value, profile_source(value)) if key == "profile"
            else _plain(value) for key, value in kwargs.items()}


def _plain(value: Any) -> Any:
    """``value`` with NumPy scalars and arrays as Python's, also inside lists and dicts.

    A parameter value, or a profile dict (``to_dict()`` must stay JSON).
    """
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    if isinstance(value, list | tuple):
        return type(value)(_plain(v) for v in value)
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _flat(config: EnvConfig) -> dict[str, Any]:
    d = config.to_dict()
    return {k: v for k, v in d.items() if k != "params"} | {
        f"params.{k}": v for k, v in d["params"].items()}


def _profile_json(spec: ProfileSpec, source: Profile | RandomProfileConfig) -> Any:
    """The JSON form of a profile spec: as given where it is JSON already."""
    if isinstance(source, RandomProfileConfig):
        settings = random_settings(source)
        return {"random": settings} if settings else "random"
    if isinstance(spec, Profile):
        return spec.to_dict()
    if isinstance(spec, os.PathLike):
        return str(Path(spec))
    return _plain(spec)  # a profile dict may hold NumPy arrays and numbers
