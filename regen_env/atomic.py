"""Atomic file writes: a temporary file in the same folder, fsync, then a rename.

An interrupted write leaves the old file (or none), never a half-written file that loads as
valid. An exception removes the temporary file; a SIGKILL cannot, and the next write of the
same file removes such leftovers (:func:`remove_stale_temporaries`).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], object]) -> Path:
    """Call ``write`` on a binary temporary file, then move it to ``path``; return the path.

    Raises:
        ValueError: where ``path`` is a directory.
    """
    p = Path(path)
    if p.is_dir():  # else the rename's error would name the temporary file
        raise ValueError(f"{p}: is a directory, not a file to write")
    p.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(p)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; none of our files is secret
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return p


STALE_AFTER_S = 3600.0
"""A temporary file of an atomic write older than this [s] is a killed writer's leftover."""


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Delete the leftovers of killed atomic writes of ``path``; return what was deleted.

    A writer killed by SIGKILL cannot clean up: its ``.NAME.XXXX.tmp`` stays (never loaded:
    it is not ``NAME``). The next write of the same file removes the ones older than
    :data:`STALE_AFTER_S`, so a concurrent writer's file is left alone.
    """
    p = Path(path)
    removed = []
    now = time.time()
    for tmp in p.parent.glob(f".{p.name}.*.tmp"):
        with contextlib.suppress(FileNotFoundError):
            if now - tmp.stat().st_mtime > STALE_AFTER_S:
                tmp.unlink()
                removed.append(tmp)
    return removed


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Atomically write UTF-8 text."""
    return atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))
