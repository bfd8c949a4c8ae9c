"""One random profile's arrays in one compiled call: family, length, stroke, noise, conditions.

:func:`~regen_env.profiles.generator.random_profile` is the documented entry point; this is
its compiled body. Its NumPy predecessor spent ~55 µs a profile in small NumPy calls, which
dominated the env's resets (docs/speed.md); here it is one compiled call. The numbers
drawn, their order, and the arithmetic on them are those of the NumPy code
(``tests/test_generator.py`` pins the draws).

The generator reaches the compiled code as its bit generator's state and function pointers
(:func:`generator_pointers`, :func:`generator_at`): numba's own handover of a
``np.random.Generator`` costs a ``typeof`` and three ``ctypes`` casts per call (~4 µs on a
fast day, half a reset), the pointers nothing; inside, it is numba's very Generator type,
drawing with numba's implementation of NumPy's algorithms from NumPy's own state.

A config reaches the compiled code as :class:`DrawTables` (built once per config):
``setup`` holds its scalars (:data:`SETUP_FIELDS` order), ``codes`` the family codes it
draws from (their places in :data:`~.families.FAMILY_SPECS`), ``cdf`` their normalised
cumulative weights (empty: uniform) and ``family_table`` one row per family of every
family's length factor, noise override (NaN: none) and redrawn conditions.
"""

from __future__ import annotations

import ctypes
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from regen_env.jit import njit
from regen_env.profiles.families import (
    FAMILY_SPECS,
    NOISE_BOUND_STD,
    clean_stroke,
    knot_capacity,
)
from regen_env.profiles.profile import MAX_DURATION_S, MAX_STROKE_MM

CONDITIONS = ("v0_mps", "mu", "load_kg", "grade_rad")
"""The conditions in the order they are drawn (one uniform draw each)."""
SETUP_FIELDS = ("duration_lo_s", "duration_hi_s", "sample_dt_s", "noise_mm", "noise_width")
"""The config's scalars in ``DrawTables.setup``, then the conditions' lows and highs."""
_LOWS = len(SETUP_FIELDS)
_HIGHS = _LOWS + len(CONDITIONS)
_TABLE_FIXED = 3
"""Columns of a family row before its redraws: factor, noise override, redraw count."""
_PATCH_COLUMNS = 7
"""Columns of a family row after its redraws: :meth:`~.families.MuPatch.row` (0: none)."""


_GENERATOR = types.NumPyRandomGeneratorType("generator")
_BIT_GENERATOR = types.NumPyRandomBitGeneratorType("bit_generator")
_Key = TypeVar("_Key")
_Value = TypeVar("_Value")


class IdentityCache(Generic[_Key, _Value]):
    """``build(obj)`` computed once per object and looked up by identity at every reset.

    The object is kept with its value, so its id is not reused while cached (and a
    generator's state stays at its address); the cache is emptied when ``limit`` objects
    are held. Hashing by value (``functools.lru_cache``) would rehash a frozen config's
    fields at every call.
    """

    def __init__(self, build: Callable[[_Key], _Value], limit: int) -> None:
        """Keep ``build`` and the bound."""
        self._build, self._limit = build, limit
        self._entries: dict[int, tuple[_Key, _Value]] = {}

    def __call__(self, obj: _Key) -> _Value:
        """The value for ``obj``, built on its first call."""
        entry = self._entries.get(id(obj))
        if entry is not None and entry[0] is obj:
            return entry[1]
        if len(self._entries) >= self._limit:
            self._entries.clear()
        value = self._build(obj)
        self._entries[id(obj)] = (obj, value)
        return value


def _read_pointers(rng: np.random.Generator) -> np.ndarray:
    c = rng.bit_generator.ctypes
    return np.array([c.state_address,
                     *(ctypes.cast(f, ctypes.c_void_p).value
                       for f in (c.next_uint64, c.next_uint32, c.next_double))],
                    dtype=np.uint64)


generator_pointers = IdentityCache(_read_pointers, 4096)
"""(state, next_uint64, next_uint32, next_double) addresses of a generator's bit generator:
what numba's unboxing of a Generator reads (``numba.core.boxing``), read once per generator."""


@intrinsic
def generator_at(typingctx, ptrs):  # type: ignore[no-untyped-def]  # noqa: ANN001, ANN201
    """The numba Generator value over the bit generator at :func:`generator_pointers`' ``ptrs``.

    Fills numba's Generator and BitGenerator structs (``numba.np.random.generator_core``)
    as its unboxing does; no parent object and no reference count (the caller keeps the
    Python generator alive).
    """
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        state, next_u64, next_u32, next_double = (
            builder.load(cgutils.gep(builder, arr.data, i)) for i in range(4))
        bit_gen = cgutils.create_struct_proxy(_BIT_GENERATOR)(context, builder)
        bit_gen.state_address = bit_gen.state = state
        bit_gen.fnptr_next_uint64 = next_u64
        bit_gen.fnptr_next_uint32 = next_u32
        bit_gen.fnptr_next_double = next_double
        gen = cgutils.create_struct_proxy(_GENERATOR)(context, builder)
        gen.bit_generator = bit_gen._getvalue()
        return gen._getvalue()
    return _GENERATOR(ptrs), codegen


@dataclass(frozen=True)
class DrawTables:
    """A generator config as arrays for :func:`draw_arrays` (see the module docstring)."""

    setup: np.ndarray
    codes: np.ndarray
    cdf: np.ndarray
    family_table: np.ndarray

    @functools.cached_property
    def max_points(self) -> int:
        """The most breakpoints a draw can have: the longest family at the longest length."""
        factor = float(self.family_table[self.codes, 0].max())
        return n_points(min(float(self.setup[1]) * factor, MAX_DURATION_S),
                        float(self.setup[2]))


@njit()
def n_points(duration_s: float, dt_s: float) -> int:
    """Breakpoints of a profile of ``duration_s`` sampled every ``dt_s`` (at least 2)."""
    return max(2, math.ceil(duration_s / dt_s - 1e-9) + 1)


def family_table() -> np.ndarray:
    """Every family's length factor, noise override, redraws and mu patch, one row per code."""
    n_redraw = max(len(spec.redraw) for spec in FAMILY_SPECS.values())
    table = np.zeros((len(FAMILY_SPECS), _TABLE_FIXED + 3 * n_redraw + _PATCH_COLUMNS))
    for code, spec in enumerate(FAMILY_SPECS.values()):
        noise = math.nan if spec.noise_mm is None else spec.noise_mm
        table[code, :_TABLE_FIXED] = spec.duration_factor, noise, len(spec.redraw)
        for j, (key, (lo, hi)) in enumerate(spec.redraw.items()):
            table[code, _TABLE_FIXED + 3 * j:_TABLE_FIXED + 3 * j + 3] = (
                CONDITIONS.index(key), lo, hi)
        if spec.mu_patch is not None:
            table[code, -_PATCH_COLUMNS:] = spec.mu_patch.row()
    return table


@njit()
def _smoothed_noise(rng: np.random.Generator, n: int, width: int) -> np.ndarray:
    """Unit-std white noise through a ``width``-sample moving average, clipped at the bound.

    The sum runs in index order, as NumPy's ``convolve`` does for windows of under 16
    samples (the default's is 5); longer windows may differ from it in the last bits.
    """
    white = rng.standard_normal(n + width - 1)
    gain = 1.0 / math.sqrt(width)
    out = np.empty(n)
    for i in range(n):
        acc = 0.0
        for j in range(width):
            acc += white[i + j] * gain
        out[i] = min(max(acc, -NOISE_BOUND_STD), NOISE_BOUND_STD)
    return out


@njit()
def _draw_code(rng: np.random.Generator, codes: np.ndarray, cdf: np.ndarray) -> int:
    """``rng.choice(codes, p=weights)``: the same numbers as ``Generator.choice`` draws."""
    if cdf.size == 0:
        return codes[rng.integers(0, codes.size)]
    return codes[np.searchsorted(cdf, rng.random(), side="right")]


@njit()
def draw_arrays(ptrs: np.ndarray, code: int, draw_tag: bool, setup: np.ndarray,
                codes: np.ndarray, cdf: np.ndarray, table: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int, np.ndarray]:
    """One profile: (t_s, pedal_mm, conditions, family code, name tag, mu_points).

    Conditions in CONDITIONS order; mu_points empty where mu is constant. ``ptrs``: the
    generator's (:func:`generator_pointers`). ``code`` < 0 draws the family from ``codes``;
    the 32-bit name tag is drawn only when ``draw_tag`` (else 0).
    """
    rng: np.random.Generator = generator_at(ptrs)  # type: ignore[call-arg]  # numba typing
    if code < 0:
        code = _draw_code(rng, codes, cdf)
    row = table[code]
    duration_s = min(rng.uniform(setup[0], setup[1]) * row[0], MAX_DURATION_S)
    noise_mm = setup[3] if np.isnan(row[1]) else row[1]
    dt_s = setup[2]
    n = n_points(duration_s, dt_s)
    t_s = np.arange(n) * (duration_s / (n - 1))
    t_s[-1] = duration_s
    cap = knot_capacity(duration_s)
    t_knots, x_knots = np.empty(cap), np.empty(cap)
    m = clean_stroke(code, rng, duration_s, noise_mm, t_knots, x_knots)
    clean = np.interp(t_s, t_knots[:m], x_knots[:m])
    noise = _smoothed_noise(rng, n, int(setup[4]))
    pedal = np.zeros(n)
    for i in range(n):
        if clean[i] > 0.0:  # the pedal at rest stays at exactly 0
            pedal[i] = min(max(clean[i] + noise_mm * noise[i], 0.0), MAX_STROKE_MM)
    conditions = np.empty(4)
    for k in range(4):
        conditions[k] = rng.uniform(setup[_LOWS + k], setup[_HIGHS + k])
    for j in range(int(row[2])):
        col = _TABLE_FIXED + 3 * j
        conditions[int(row[col])] = rng.uniform(row[col + 1], row[col + 2])
    mu_pts = _mu_patch(rng, row[row.size - _PATCH_COLUMNS:], t_s, conditions[1])
    tag = int(rng.integers(0, 2**32)) if draw_tag else 0
    return t_s, pedal, conditions, code, tag, mu_pts


@njit()
def _mu_patch(rng: np.random.Generator, patch: np.ndarray, t_s: np.ndarray,
              mu: float) -> np.ndarray:
    """Mu at each sample time: ``mu``, and the patch's mu on the samples inside the patch.

    ``patch``: a family row's patch columns (:meth:`~.families.MuPatch.row`); a zero flag
    draws nothing and returns an empty array.
    """
    if patch[0] == 0.0:
        return np.empty(0)
    start = t_s[-1] * rng.uniform(patch[1], patch[2])
    end = start + rng.uniform(patch[3], patch[4])
    mu_patch = rng.uniform(patch[5], patch[6])
    out = np.full(t_s.size, mu)
    for i in range(t_s.size):
        if start <= t_s[i] < end:
            out[i] = mu_patch
    return out


@njit()
def draw_batch(ptrs: np.ndarray, setup: np.ndarray, codes: np.ndarray, cdf: np.ndarray,
              table: np.ndarray, t_s: np.ndarray, pedal_mm: np.ndarray, sizes: np.ndarray,
              conditions: np.ndarray, family_codes: np.ndarray, tags: np.ndarray,
              mu_pts: np.ndarray, mu_varies: np.ndarray) -> None:
    """One :func:`draw_arrays` per row of ``ptrs`` (one generator each), family and tag drawn.

    Row j's profile fills ``t_s[j, :sizes[j]]`` and ``pedal_mm[j, :sizes[j]]`` (the arrays
    have :attr:`DrawTables.max_points` columns), its conditions ``conditions[j]``
    (CONDITIONS order), its family code and name tag ``family_codes[j]``, ``tags[j]``, and
    where its mu varies (``mu_varies[j]``) its mu at each breakpoint ``mu_pts[j, :sizes[j]]``.
    """
    for j in range(ptrs.shape[0]):
        t, x, values, code, tag, mu = draw_arrays(ptrs[j], -1, True, setup, codes, cdf, table)
        n = t.size
        mu_varies[j] = mu.size > 0
        if mu.size:
            mu_pts[j, :n] = mu
        sizes[j] = n
        t_s[j, :n] = t
        pedal_mm[j, :n] = x
        conditions[j] = values
        family_codes[j] = code
        tags[j] = tag
