"""What the env's ``reset`` and ``step`` accept beyond the spaces.

Reset options, the level a reset starts at, Box actions as levels: the single env and the
vector env check them with these same functions.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from regen_env.model import VehicleModel

RESET_OPTIONS = ("profile", "initial_level")
"""The keys ``reset(options=...)`` knows."""


def check_options(options: dict[str, Any] | None, known: tuple[str, ...]) -> dict[str, Any]:
    """``options`` (``{}`` for None); a misspelt key is an error, not silently ignored.

    Raises:
        ValueError: for a non-dict or a key outside ``known`` (the message lists them).
    """
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"options: must be a dict, got {type(options).__name__}")
    unknown = sorted(str(k) for k in options if k not in known)
    if unknown:
        raise ValueError(f"options: unknown key(s) {', '.join(map(repr, unknown))}; "
                         f"known: {', '.join(known)}")
    return options


def initial_level(model: VehicleModel, options: dict[str, Any]) -> int:
    """The level a reset starts at: ``options["initial_level"]``, else 0.

    Raises:
        ValueError: for a non-integer level or one outside ``[0, n_levels - 1]``.
    """
    if "initial_level" not in options:
        return 0
    return model.check_level(options["initial_level"], "options: initial_level")


def box_to_level(value: float, n_levels: int, what: str = "action") -> int:
    """Level of a Box action in [-1, 1]: linear, rounded; finite values outside are clipped.

    Clipping is Gymnasium's ``ClipAction`` convention for a policy's Gaussian samples; a
    NaN or an infinite value is a policy gone wrong, and is refused.

    Raises:
        ValueError: for NaN and +-inf, the message led by ``what``.
    """
    if not math.isfinite(value):
        raise ValueError(f"{what}: {value} is not a valid Box action (a finite number, "
                         f"clipped to [-1, 1])")
    return int(round((min(max(value, -1.0), 1.0) + 1.0) * 0.5 * (n_levels - 1)))


def box_action_level(action: Any, n_levels: int) -> int:
    """Level of one Box action: a number, or an array of shape () or (1,), in [-1, 1].

    Raises:
        ValueError: for anything but one real number (a string, None, a bool, two values,
            an array of another shape), and for NaN and +-inf.
    """
    if isinstance(action, numbers.Real) and not isinstance(action, bool | np.bool_):
        return box_to_level(float(action), n_levels)  # also a Fraction
    arr = np.asarray(action)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"action: a Box action must be a number in [-1, 1], got {action!r}")
    if arr.shape not in ((), (1,)):
        raise ValueError(f"action: a Box action is one value, of shape () or (1,), got "
                         f"shape {arr.shape}")
    return box_to_level(float(arr.reshape(-1)[0]), n_levels)
