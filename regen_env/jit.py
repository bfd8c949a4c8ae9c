"""numba's ``njit`` for the physics, with an on-disk cache keyed by all the physics' sources.

numba checks a cached function against its *own* source file only: after a change to
:mod:`regen_env.integrator`, the cached :func:`regen_env.kernel.simulate` (which inlines
it) would still be loaded, with the old physics. :func:`njit` therefore places the cache
in a directory named after a digest of every physics module, so any change to any of them
compiles afresh. The directory is ``$NUMBA_CACHE_DIR/regen_env/<digest>`` when numba's own
cache directory is set, else ``$XDG_CACHE_HOME/regen_env/numba/<digest>`` (``~/.cache``);
if it cannot be written, numba falls back to its usual places.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from numba import njit as _numba_njit
from numba.core import config

PHYSICS_MODULES = ("regen_env/layout.py", "regen_env/components.py",
                   "regen_env/powertrain.py", "regen_env/wheel.py", "regen_env/body.py",
                   "regen_env/integrator.py", "regen_env/levels.py", "regen_env/readout.py",
                   "regen_env/kernel.py", "regen_env/start.py", "regen_env/jit.py",
                   "regen_env/batched.py", "regen_env/schedule.py",
                   "dp_expert/dp.py",
                   "regen_env/profiles/families.py", "regen_env/profiles/draw.py")
"""The modules (relative to the packages' parent) whose compiled functions call each other,
hence share one cache key (the physics, the DP and the profile generator's draw)."""


def _cache_dir() -> str:
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for name in PHYSICS_MODULES:
        digest.update((root / name).read_bytes())
    key = digest.hexdigest()[:16]
    if os.environ.get("NUMBA_CACHE_DIR"):
        return str(Path(os.environ["NUMBA_CACHE_DIR"]) / "regen_env" / key)
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return str(base / "regen_env" / "numba" / key)


CACHE_DIR = _cache_dir()
"""Where the compiled physics is cached."""


def njit(*, borrowed: bool = False, **options: Any) -> Callable[[Callable], Callable]:
    """``numba.njit(cache=True, **options)``, cached in :data:`CACHE_DIR`.

    ``borrowed``: compile without numba's reference counting (its NRT), for a function that
    allocates nothing and only works on arrays its caller holds. numba otherwise counts a
    reference, with an atomic instruction, for every array argument of every call and
    every view; in the physics, whose functions pass the state, parameter and map arrays
    down at every substep and Newton iteration, that was about 40 % of the time of a
    car-step (docs/speed.md). A function that allocates must not be borrowed.
    """
    if borrowed:
        options["_nrt"] = False
    def decorate(fn: Callable) -> Callable:
        saved = config.CACHE_DIR  # type: ignore[attr-defined]
        # read when the dispatcher sets up its cache, i.e. now
        config.CACHE_DIR = CACHE_DIR  # type: ignore[attr-defined]
        try:
            return _numba_njit(cache=True, error_model="numpy", **options)(fn)
        finally:
            config.CACHE_DIR = saved  # type: ignore[attr-defined]
    return decorate
