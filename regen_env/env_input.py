"""What the envs accept beyond the spaces.

Reset options, the level a reset starts at, Box actions as levels: the single env and the
vector env check them with these same functions, and record their keyword arguments in
``spec`` as JSON (:class:`JsonSpec`). Then what only the native vector env
takes (:class:`regen_env.vector_env.RegenBrakingVectorEnv`): the sub-env count, the
autoreset mode, ``max_episode_steps``, a seed per sub-env and the reset mask.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.envs.registration import EnvSpec
from gymnasium.vector import AutoresetMode

from regen_env.config import json_kwargs
from regen_env.model import VehicleModel

RESET_OPTIONS = ("profile", "initial_level")
"""The keys ``reset(options=...)`` knows."""


class JsonSpec:
    """The envs' ``spec``, with the keyword arguments Gymnasium records as JSON values.

    ``gym.make`` and ``gym.make_vec`` store the keyword arguments as given in
    ``env.spec``: a NumPy number or a Profile there made ``spec.to_json()`` fail, and with
    it whatever saves the spec. They are recorded in their JSON form
    (:func:`regen_env.config.json_kwargs`), from which ``gym.make(env.spec)`` makes the
    same env.
    """

    _spec: EnvSpec | None = None

    @property
    def spec(self) -> EnvSpec | None:
        """The registry entry this env was made from, its keyword arguments JSON."""
        return self._spec

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        self._spec = None if value is None else dataclasses.replace(
            value, kwargs=json_kwargs(value.kwargs))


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


# --- the native vector env ---------------------------------------------------------------
RESET_MASK = "reset_mask"
"""The reset option only the vector env knows (as ``SyncVectorEnv``)."""


def is_int(value: Any, minimum: int) -> bool:
    """An integer (Python's or NumPy's; not a bool) >= ``minimum``.

    A seed of ``np.random.default_rng`` is one >= 0, a step count one >= 1.
    """
    return (isinstance(value, int | np.integer) and not isinstance(value, bool)
            and int(value) >= minimum)


def check_autoreset_mode(value: AutoresetMode | str) -> AutoresetMode:
    """The mode: the enum, its value (``"NextStep"``) or its name in any case (``"next_step"``).

    Raises:
        ValueError: for anything else, and for ``DISABLED`` (not supported).
    """
    modes = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
    if isinstance(value, AutoresetMode) and value in modes:
        return value
    if isinstance(value, str):
        for mode in modes:
            if value == mode.value or value.lower() == mode.name.lower():
                return mode
    raise ValueError(f"autoreset_mode: must be AutoresetMode.NEXT_STEP or SAME_STEP (or "
                     f"'next_step', 'same_step', 'NextStep', 'SameStep'), got {value!r}")


def check_max_steps(value: int | None) -> int | None:
    """``max_episode_steps``: None or an integer >= 1."""
    if value is not None and not is_int(value, 1):
        raise ValueError(f"max_episode_steps: must be None or an integer >= 1, got {value!r}")
    return None if value is None else int(value)


def seeds_per_env(seed: Any, num_envs: int) -> list[int | None]:
    """One seed per sub-env: ``seed + i`` for an integer, else the sequence's entries.

    Raises:
        ValueError: for anything but an integer >= 0 or a sequence of ``num_envs`` of them
            (or None).
    """
    if is_int(seed, 0):
        return [int(seed) + i for i in range(num_envs)]
    if isinstance(seed, str | bytes) or not isinstance(seed, Sequence | np.ndarray):
        raise ValueError(f"seed: must be None, an integer >= 0 or a sequence of "
                         f"{num_envs} of them, got {seed!r}")
    seeds = list(seed)
    if len(seeds) != num_envs:
        raise ValueError(f"seed: a sequence of {num_envs} seeds (one per sub-env), "
                         f"got {len(seeds)}")
    bad = [s for s in seeds if s is not None and not is_int(s, 0)]
    if bad:
        raise ValueError(f"seed: each entry must be None or an integer >= 0, got {bad[0]!r}")
    return [None if s is None else int(s) for s in seeds]


def reset_mask(options: dict[str, Any], num_envs: int, started: bool) -> np.ndarray:
    """The sub-envs a reset resets: ``options["reset_mask"]``, checked, else all.

    ``started``: whether every sub-env has been reset once.

    Raises:
        ValueError: for a mask that is not a bool array of one entry per sub-env with a
            True, one with ``profile``, and a partial one before the first full reset.
    """
    if RESET_MASK not in options:
        return np.ones(num_envs, dtype=bool)
    mask = options[RESET_MASK]
    if not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_
            and mask.shape == (num_envs,) and mask.any()):
        raise ValueError(f"options: reset_mask must be a NumPy bool array of shape "
                         f"({num_envs},) with at least one True, got {mask!r}")
    if "profile" in options:
        raise ValueError("options: reset_mask with profile: the native vector env's "
                         "sub-envs share one profile source; reset them all to switch "
                         "it, or use vectorization_mode='sync'")
    if not (started or mask.all()):
        raise ValueError("options: reset_mask: the first reset must reset every sub-env "
                         "(a sub-env never reset has no episode to step)")
    return mask.copy()
