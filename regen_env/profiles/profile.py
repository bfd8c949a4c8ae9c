"""The :class:`Profile` type: one driver's pedal over time and the episode's conditions.

Validation lives here (every field, with the bounds the env relies on); the paper's
scenarios, the random generator, files and the env's ``profile`` argument build on it
(:mod:`regen_env.profiles`).
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

MAX_STROKE_MM = 80.0
"""End of eq. 1's domain [mm]; larger strokes are clamped by the pedal map, not here."""
MAX_DURATION_S = 3600.0
"""Longest accepted profile [s]."""
MAX_SPEED_MPS = 60.0
"""Largest accepted initial speed v0 [m/s]."""
MAX_GRADE_RAD = 0.3
"""Largest accepted road grade magnitude [rad] (about 31 %)."""
MAX_MU = 1.5
"""Largest accepted road friction coefficient [-]."""
MAX_STEER_RAD = 0.5
"""Largest accepted front steer angle magnitude [rad]."""

_REQUIRED_KEYS = ("name", "t_s", "pedal_mm")
NAME_FORBIDDEN = frozenset("/\\" + "".join(map(chr, range(32))) + "\x7f")
"""Characters a profile name may not hold: it names files (``<name>_levels.png``)."""
_OPTIONAL_KEYS = ("v0_mps", "mu", "grade_rad", "steer_rad", "load_kg", "family", "mu_points")


# --- validation helpers -------------------------------------------------------------------


def check_real(prefix: str, name: str, value: object) -> float:
    """Return ``value`` as a finite float, or raise ValueError naming the field."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise ValueError(f"{prefix}: {name} must be a real number, got {type(value).__name__}")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{prefix}: {name} must be finite, got {out}")
    return out


def _check_optional(
    prefix: str, name: str, value: object, ok: Callable[[float], bool], rule: str
) -> float | None:
    """Validate an optional scalar field: None passes, else a real number obeying ``rule``."""
    if value is None:
        return None
    out = check_real(prefix, name, value)
    if not ok(out):
        raise ValueError(f"{prefix}: {name} must satisfy {rule}, got {out}")
    return out


def _check_array(prefix: str, name: str, value: object) -> np.ndarray:
    """Return ``value`` as a finite, read-only, 1-D float64 copy, or raise ValueError."""
    if value is None or isinstance(value, str | bytes | Mapping):
        raise ValueError(f"{prefix}: {name} must be a 1-D array of numbers, got {value!r}")
    if isinstance(value, list | tuple) and any(isinstance(v, bool | np.bool_) for v in value):
        raise ValueError(f"{prefix}: {name} must contain real numbers, not bool")
    try:
        raw = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{prefix}: {name} is not a 1-D array of numbers ({exc})") from exc
    if raw.dtype.kind not in "iuf" or raw.ndim != 1:
        raise ValueError(
            f"{prefix}: {name} must be a 1-D array of real numbers, "
            f"got dtype {raw.dtype} with shape {raw.shape}"
        )
    arr = raw.astype(np.float64, copy=True)
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"{prefix}: {name} must be finite ({name}[{bad[0]}]={arr[bad[0]]})")
    arr.flags.writeable = False
    return arr


def _readonly(values: np.ndarray) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    arr.flags.writeable = False
    return arr


def _check_time(prefix: str, t: np.ndarray) -> None:
    """Check the time axis: at least 2 points, starts at 0, strictly increasing, bounded."""
    if t.size < 2:
        raise ValueError(f"{prefix}: t_s needs at least 2 breakpoints, got {t.size}")
    if t[0] != 0.0:
        raise ValueError(f"{prefix}: t_s must start at 0, got t_s[0]={t[0]}")
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        i = bad[0] + 1
        raise ValueError(
            f"{prefix}: t_s must be strictly increasing "
            f"(t_s[{i}]={t[i]} <= t_s[{i - 1}]={t[i - 1]})"
        )
    if t[-1] > MAX_DURATION_S:
        raise ValueError(f"{prefix}: t_s must end at or before {MAX_DURATION_S} s, got {t[-1]}")


def _check_same_length(prefix: str, name: str, arr: np.ndarray, t: np.ndarray) -> None:
    if arr.size != t.size:
        raise ValueError(
            f"{prefix}: {name} has length {arr.size} but t_s has length {t.size}; they must match"
        )


# --- the profile --------------------------------------------------------------------------


@dataclass(frozen=True)
class Profile:
    """A driver's brake pedal profile plus the road/vehicle conditions of one episode.

    Arrays are stored as read-only float64 copies. Fields left at None take the preset's
    defaults in the environment (zero steering, zero extra load). Invalid values raise a
    ValueError whose message names the profile and the field.
    """

    name: str
    """Identifier used in results and plots."""
    t_s: np.ndarray
    """Breakpoint times [s], strictly increasing from 0. Shape: (L,), L >= 2."""
    pedal_mm: np.ndarray
    """Pedal stroke at each breakpoint [mm], >= 0 (eq. 1 clamps above 80). Shape: (L,)."""
    v0_mps: float | None = None
    """Initial speed [m/s], 0 < v0 <= MAX_SPEED_MPS; None = preset default."""
    mu: float | None = None
    """Road friction coefficient [-], 0 < mu <= MAX_MU; None = preset default."""
    grade_rad: float | None = None
    """Road grade [rad], positive uphill, |grade| <= MAX_GRADE_RAD; None = preset default."""
    steer_rad: np.ndarray | None = None
    """Front steer angle at each breakpoint [rad], |δ| <= MAX_STEER_RAD. Shape: (L,); None = 0."""
    load_kg: float | None = None
    """Extra payload at the CG [kg], >= 0 (upper bound checked by the env); None = 0."""
    family: str | None = None
    """Behaviour family the profile belongs to, for evaluation by family; None = none."""
    mu_points: np.ndarray | None = None
    """Road friction coefficient at each breakpoint [-], 0 < mu <= MAX_MU, linearly
    interpolated like the pedal (a patch of ice, a wet stretch). Shape: (L,); None = ``mu``
    throughout. ``mu`` is then mu at t = 0: left None it is set to ``mu_points[0]``."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"profile: name must be a non-empty str, got {self.name!r}")
        if any(c in self.name for c in NAME_FORBIDDEN) or self.name in (".", ".."):
            # names become file names (regen evaluate's figures): no path may escape --out
            raise ValueError(f"profile: name must not contain '/', '\\' or a control "
                             f"character, nor be '.' or '..', got {self.name!r}")
        prefix = f"profile {self.name!r}"
        self._validate_arrays(prefix)
        self._validate_scalars(prefix)
        if self.family is not None and (not isinstance(self.family, str) or not self.family):
            raise ValueError(f"{prefix}: family must be a non-empty str, got {self.family!r}")

    def _validate_arrays(self, prefix: str) -> None:
        t = _check_array(prefix, "t_s", self.t_s)
        _check_time(prefix, t)
        x = _check_array(prefix, "pedal_mm", self.pedal_mm)
        _check_same_length(prefix, "pedal_mm", x, t)
        bad = np.flatnonzero(x < 0.0)
        if bad.size:
            raise ValueError(f"{prefix}: pedal_mm must be >= 0 (pedal_mm[{bad[0]}]={x[bad[0]]})")
        steer = None
        if self.steer_rad is not None:
            steer = _check_array(prefix, "steer_rad", self.steer_rad)
            _check_same_length(prefix, "steer_rad", steer, t)
            bad = np.flatnonzero(np.abs(steer) > MAX_STEER_RAD)
            if bad.size:
                raise ValueError(
                    f"{prefix}: steer_rad must satisfy |steer_rad| <= {MAX_STEER_RAD} "
                    f"(steer_rad[{bad[0]}]={steer[bad[0]]})"
                )
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "pedal_mm", x)
        object.__setattr__(self, "steer_rad", steer)
        object.__setattr__(self, "mu_points", self._validate_mu_points(prefix, t))

    def _validate_mu_points(self, prefix: str, t: np.ndarray) -> np.ndarray | None:
        if self.mu_points is None:
            return None
        mu = _check_array(prefix, "mu_points", self.mu_points)
        _check_same_length(prefix, "mu_points", mu, t)
        bad = np.flatnonzero((mu <= 0.0) | (mu > MAX_MU))
        if bad.size:
            raise ValueError(f"{prefix}: mu_points must satisfy 0 < mu_points <= {MAX_MU} "
                             f"(mu_points[{bad[0]}]={mu[bad[0]]})")
        if self.mu is None:
            object.__setattr__(self, "mu", float(mu[0]))
        elif check_real(prefix, "mu", self.mu) != mu[0]:
            raise ValueError(f"{prefix}: mu ({self.mu}) is mu at t = 0 and must equal "
                             f"mu_points[0] ({mu[0]}); leave mu out to take it from mu_points")
        return mu

    def _validate_scalars(self, prefix: str) -> None:
        checks = {
            "v0_mps": (lambda v: 0.0 < v <= MAX_SPEED_MPS, f"0 < v0_mps <= {MAX_SPEED_MPS}"),
            "mu": (lambda v: 0.0 < v <= MAX_MU, f"0 < mu <= {MAX_MU}"),
            "grade_rad": (lambda v: abs(v) <= MAX_GRADE_RAD, f"|grade_rad| <= {MAX_GRADE_RAD}"),
            "load_kg": (lambda v: v >= 0.0, "load_kg >= 0"),
        }
        for name, (ok, rule) in checks.items():
            value = _check_optional(prefix, name, getattr(self, name), ok, rule)
            object.__setattr__(self, name, value)

    def _key(self) -> tuple:
        steer = None if self.steer_rad is None else tuple(self.steer_rad.tolist())
        return (
            self.name,
            tuple(self.t_s.tolist()),
            tuple(self.pedal_mm.tolist()),
            self.v0_mps,
            self.mu,
            self.grade_rad,
            steer,
            self.load_kg,
            self.family,
            None if self.mu_points is None else tuple(self.mu_points.tolist()),
        )

    @classmethod
    def trusted(cls, name: str, t_s: np.ndarray, pedal_mm: np.ndarray,
                **fields: float | str | np.ndarray | None) -> Profile:
        """A profile from values that are valid by construction, built without the checks.

        For the random generator, whose draws obey every rule of the checked constructor
        (``tests/test_generator.py`` checks that they pass it unchanged): the checks cost
        more than the draw itself at every reset. The arrays are made read-only float64 as
        the checked path makes them; ``fields`` are the optional scalar fields.
        """
        obj = object.__new__(cls)
        values: dict[str, object] = dict.fromkeys(_OPTIONAL_KEYS)
        values |= fields
        values |= {"name": name, "t_s": _readonly(t_s), "pedal_mm": _readonly(pedal_mm)}
        if values["mu_points"] is not None:
            values["mu_points"] = _readonly(values["mu_points"])  # type: ignore[arg-type]
        obj.__dict__.update(values)  # what the frozen dataclass's setattr bypass would do
        return obj

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Profile):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __setstate__(self, state: dict) -> None:
        # Unpickling (e.g. into a vector env's worker) would otherwise give writeable arrays.
        self.__dict__.update({"mu_points": None} | state)  # pickled before mu_points existed
        for arr in (self.t_s, self.pedal_mm, self.steer_rad, self.mu_points):
            if arr is not None:
                arr.flags.writeable = False

    @property
    def duration_s(self) -> float:
        """Time of the last breakpoint [s]."""
        return float(self.t_s[-1])

    def pedal_at(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """Pedal stroke [mm] at ``t_s``, linearly interpolated and held beyond the ends.

        Args:
            t_s: Time or array of times [s].

        Returns:
            A float for a scalar time, else an array of the same shape as ``t_s``.

        """
        out = np.interp(t_s, self.t_s, self.pedal_mm)
        return float(out) if np.ndim(t_s) == 0 else out

    def to_dict(self) -> dict:
        """Return the JSON-serialisable file form (docs/contracts.md); None fields are left out."""
        out: dict = {
            "name": self.name,
            "t_s": self.t_s.tolist(),
            "pedal_mm": self.pedal_mm.tolist(),
        }
        for key in _OPTIONAL_KEYS:
            value = getattr(self, key)
            if value is not None:
                out[key] = (value.tolist() if isinstance(value, np.ndarray)
                            else value if isinstance(value, str) else float(value))
        return out

    @classmethod
    def from_dict(cls, d: Mapping, source: str = "profile dict") -> Profile:
        """Build a profile from its file form.

        Args:
            d: Mapping with the keys of the file format (regen_env.profiles).
            source: Where ``d`` came from, used in error messages (e.g. ``"file.json[2]"``).

        Returns:
            The validated profile.

        Raises:
            ValueError: ``d`` is not a mapping, has an unknown or a missing key, or a value
                fails validation; the message names ``source`` and the key.

        """
        if not isinstance(d, Mapping):
            raise ValueError(f"{source}: a profile must be a JSON object, got {type(d).__name__}")
        unknown = sorted(str(k) for k in d if k not in _REQUIRED_KEYS + _OPTIONAL_KEYS)
        if unknown:
            raise ValueError(
                f"{source}: unknown key(s) {', '.join(map(repr, unknown))}; "
                f"allowed: {', '.join(_REQUIRED_KEYS + _OPTIONAL_KEYS)}"
            )
        missing = [k for k in _REQUIRED_KEYS if k not in d]
        if missing:
            raise ValueError(f"{source}: missing required key(s) {', '.join(map(repr, missing))}")
        try:
            return cls(**d)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from exc


_NUMBERED = re.compile(r"^(?P<family>.+?)[_-]?[0-9]+$")


def profile_family(profile: Profile) -> str:
    """A profile's family: its ``family`` field, else its name less a trailing number.

    ``"staircase_03"`` and ``"staircase-3"`` are family ``"staircase"``; a name without a
    trailing number is its own family.
    """
    if profile.family is not None:
        return profile.family
    match = _NUMBERED.match(profile.name)
    return match.group("family") if match else profile.name
