"""Worker processes that die with their parent.

A process pool's workers outlive a parent killed by SIGKILL (no cleanup runs in it): they
go on solving DPs for nobody, holding cores and memory. :func:`die_with_parent`, the pool's
initializer, makes each worker exit as soon as its parent is gone: on Linux through
``prctl(PR_SET_PDEATHSIG, SIGTERM)`` at once, everywhere through a watchdog thread that
polls the parent's PID every :data:`POLL_S`.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time

POLL_S = 0.5
"""How often the watchdog checks that the parent still lives [s]."""

_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent: int | None = None) -> None:
    """Initializer of a pool worker: exit when the process that started it dies.

    ``parent``: that process's PID (``os.getpid()`` in the parent, passed as the pool's
    ``initargs``). A spawned worker runs its initializer only after its imports, seconds
    later: if the parent died meanwhile, the worker has been re-parented already and exits
    at once instead of watching its new parent.
    """
    if parent is None:
        parent = os.getppid()
    elif os.getppid() != parent:
        os._exit(1)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != parent:  # died between the check and prctl: no signal comes
            os._exit(1)
    threading.Thread(target=_watch, args=(parent,), daemon=True,
                     name="die-with-parent").start()


def _watch(parent: int) -> None:
    while True:
        if os.getppid() != parent:  # re-parented: the parent has died
            os._exit(1)
        time.sleep(POLL_S)
