"""Preset overrides by dotted path, as the env's ``params`` keyword gives them.

::

    preset = with_overrides(get_preset("paper"), {"vehicle.mass_kg": 1800})

An unknown path, a derived quantity, a wrong type, a value outside the plausible range
(:data:`PLAUSIBLE_FACTOR`) or one the section's dataclass rejects raises a ``ValueError``
that names the field; a value far from the preset's (:data:`TESTED_FACTOR`) is accepted
with an :class:`OutsideTestedRangeWarning`.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from typing import Any

from regen_env.params import _SECTIONS, Preset, _check_real, _real_tuple


def with_overrides(preset: Preset, params: Mapping[str, Any] | None) -> Preset:
    """Return ``preset`` with dotted-path overrides applied (``{"vehicle.mass_kg": 1800}``).

    A positive value must lie within :data:`PLAUSIBLE_FACTOR` of the preset's (either way);
    beyond :data:`TESTED_FACTOR` it is accepted with an :class:`OutsideTestedRangeWarning`.

    Raises:
        ValueError: naming the path, for an unknown section or field, a derived quantity,
            a value of the wrong type, outside the plausible range, or one the dataclass
            rejects.
    """
    if not params:
        return preset
    if not isinstance(params, Mapping):
        raise ValueError(f"params: must be a dict of dotted paths to values, got {params!r}")
    grouped: dict[str, dict[str, Any]] = {}
    for path, value in params.items():
        section, _, name = str(path).partition(".")
        if section not in _SECTIONS or not name:
            raise ValueError(f"params: unknown path {path!r}; sections: {list(_SECTIONS)}")
        grouped.setdefault(section, {})[name] = _coerce(getattr(preset, section), path, value)
    changes = {}
    for section, kv in grouped.items():
        try:
            changes[section] = dataclasses.replace(getattr(preset, section), **kv)
        except ValueError as exc:  # "motor.x: ..." -> "front_motor.x: ...": name the path
            field_and_message = str(exc).split(".", 1)[-1]
            raise ValueError(f"params: {section}.{field_and_message}") from None
    return dataclasses.replace(preset, **changes)


PLAUSIBLE_FACTOR = 1e4
"""An override of a positive parameter must lie within this factor of the preset's value,
either way (a mass of 1e30 kg or a tire stiffness of 1e-9 N is a typo, not a car; the
near-rigid tires of 1e9 N that a DP test uses, 6 700 times the paper's, are a limit case)."""

TESTED_FACTOR = 100.0
"""Within this factor of the preset's value the physics is exercised by the tests; beyond
it (but inside :data:`PLAUSIBLE_FACTOR`) an :class:`OutsideTestedRangeWarning` is issued."""


class OutsideTestedRangeWarning(UserWarning):
    """A parameter override far from the preset's value: accepted, but untested there."""


def _check_scale(path: str, value: Any, reference: Any) -> None:
    """Apply :data:`PLAUSIBLE_FACTOR` and :data:`TESTED_FACTOR` to a positive override."""
    if not (isinstance(reference, float) and reference > 0.0 and isinstance(value, float)
            and value > 0.0):
        return  # zero-default, signed and non-float fields: their dataclass's rules only
    # a value at a stated bound is inside: the bounds are products that round either way
    # (1e-6 / 0.01 is 9.999999999999999e-05; 1.07 / 1e4 is 0.00010700000000000001)
    if not _within(value, reference, PLAUSIBLE_FACTOR):
        raise ValueError(f"params: {path}={value:g} is outside the plausible range "
                         f"[{reference / PLAUSIBLE_FACTOR:g}, {reference * PLAUSIBLE_FACTOR:g}]"
                         f" ({PLAUSIBLE_FACTOR:g} times the preset's {reference:g} either way)")
    if not _within(value, reference, TESTED_FACTOR):
        warnings.warn(f"params: {path}={value:g} is more than {TESTED_FACTOR:g} times from the "
                      f"preset's {reference:g}: outside the tested range",
                      OutsideTestedRangeWarning, stacklevel=4)


def _within(value: float, reference: float, factor: float) -> bool:
    """Whether ``value`` is within ``factor`` of ``reference`` either way, to rounding."""
    slack = 1.0 + 1e-12
    return reference / factor / slack <= value <= reference * factor * slack


def _coerce(section_obj: Any, path: str, value: Any) -> Any:
    names = {f.name: f for f in dataclasses.fields(section_obj)}
    name = path.split(".", 1)[1]
    if name not in names:
        if isinstance(getattr(type(section_obj), name, None), property):
            raise ValueError(f"params: {path!r} is derived from other fields and cannot be set")
        raise ValueError(f"params: unknown field {path!r}; fields: {sorted(names)}")
    current = getattr(section_obj, name)
    if isinstance(current, tuple):
        return _real_tuple("params", path, value)
    if names[name].type in ("float", float):
        out = _check_real("params", path, value)
        _check_scale(path, out, current)
        return out
    return value
