"""Where the embarrassingly parallel work runs: a local process pool or a Ray cluster.

:func:`map_chunks` applies a function to chunks of work (lists of profiles) and returns
the results *in the chunks' order*, whatever order they finish in, so the files written
from them are the same bytes on every backend. ``"local"``: a process pool (spawned
workers) that die with their parent (:mod:`agents.workers`). ``"ray"``: Ray tasks (``pip install
'regen-env[ray]'``), on a local Ray instance started for the run (``address=None``, with
``workers`` CPUs) or an existing cluster (``address="auto"`` or ``"ray://host:10001"``); a
task that fails is retried by Ray (:data:`RAY_RETRIES`), and a chunk that keeps failing is
reported by the names of its profiles.

Every worker (a pool process, a Ray task) runs its chunk on one thread
(:func:`one_thread`): the physics kernel is numba-parallel and torch multi-threaded, so
``workers`` processes each using every core would oversubscribe the machine (measured on 2
cores: two pool workers of two threads each took 2.5 times as long as one process; see
docs/cluster.md). The physics' results do not depend on the thread count (every car is
independent). torch's float32 arithmetic may, in its last bits: BC is fitted in the parent,
on its threads, but a learned agent evaluated in a worker runs on one, so a level its
logits tie on to the last bit could differ from a serial run's (not seen; measured only for
the planners and rules, ``tests/test_backends.py``).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from agents.workers import die_with_parent

T = TypeVar("T")
R = TypeVar("R")

BACKENDS = ("local", "ray")
"""The backends :func:`map_chunks` knows."""

RAY_RETRIES = 3
"""Retries of a failed Ray task (application errors included) before the run fails."""


def map_chunks(fn: Callable[[T], R], chunks: Sequence[T], backend: str = "local",
               workers: int = 2, address: str | None = None,
               progress: Callable[[R], None] | None = None,
               describe: Callable[[T], str] = repr) -> list[R]:
    """``[fn(c) for c in chunks]``, in parallel on ``backend``; ``progress`` per finished one.

    Raises:
        ValueError: for an unknown backend, Ray not installed, or a chunk that failed
            every retry (named by ``describe``).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: must be one of {BACKENDS}, got {backend!r}")
    if backend == "ray":
        return _map_ray(fn, chunks, workers, address, progress, describe)
    if workers <= 1 or len(chunks) <= 1:
        return _collect(map(fn, chunks), progress)
    # spawn, not fork: a parent that has run the kernel's threads (numba's parallel
    # layer) or torch's cannot be forked safely (the children crash)
    with ProcessPoolExecutor(max_workers=workers, initializer=_pool_worker,
                             initargs=(os.getpid(),),
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = []
        try:
            with _ctrl_c_blocked():  # the first submits start the workers, which inherit it
                for chunk in chunks:
                    futures.append(pool.submit(fn, chunk))
            return _collect((future.result() for future in futures), progress)
        except KeyboardInterrupt:
            _terminate(pool)
            raise
        except BaseException:
            for future in futures:  # the pool's exit then waits only for running chunks
                future.cancel()
            raise


@contextlib.contextmanager
def _ctrl_c_blocked() -> Iterator[None]:
    """Hold Ctrl-C back while the pool's processes start: they never see it, this run does.

    A terminal's Ctrl-C goes to every process of the foreground group. Workers that took it
    would each print a traceback from wherever their imports or chunk were, and a worker
    killed while starting breaks the pool. SIGINT is blocked in this thread while it starts
    them, and they inherit the block: in them it stays pending, never delivered. Here a
    SIGINT that comes meanwhile (to any thread) is only noted, so that no KeyboardInterrupt
    lands between a worker's start and the pool's record of it, and is raised again once
    the block ends: the parent alone gets it and ends the pool (:func:`_terminate`). Not on
    Windows (no signal masks), where the workers get it as before.
    """
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    noted: list[int] = []

    def note(signum: int, _frame: Any) -> None:
        noted.append(signum)

    main = threading.current_thread() is threading.main_thread()  # handlers: main only
    handler = signal.signal(signal.SIGINT, note) if main else None
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, ())  # read first: blocking may raise
    try:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a pending SIGINT is noted here
        if main:  # None: a handler not set from Python; Python's own is the nearest
            signal.signal(signal.SIGINT, signal.default_int_handler if handler is None
                          else handler)
    if noted:
        signal.raise_signal(signal.SIGINT)  # under the caller's own handler again


def _terminate(pool: ProcessPoolExecutor) -> None:
    """End an interrupted pool's workers now; the chunks not done fail as a broken pool.

    The workers never see Ctrl-C (:func:`_ctrl_c_blocked`), so without this the pool's
    exit would wait for every chunk. The futures are not cancelled first: on Python 3.11
    the pool's manager thread raises on a cancelled future when it finds its workers gone.
    ``_processes`` is private to concurrent.futures (CPython 3.8-3.13); without it the
    exit waits.
    """
    if not getattr(threading.excepthook, "quiets_resource_sharer", False):  # once only
        threading.excepthook = _quiet_resource_sharer(threading.excepthook)
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(OSError, ValueError):
            proc.terminate()


def _quiet_resource_sharer(previous: Callable[[Any], object]) -> Callable[[Any], None]:
    """``threading.excepthook`` that drops the errors of multiprocessing's fd-sharing thread.

    A worker killed by :func:`_terminate` may be mid-handshake with the parent's
    ``multiprocessing.resource_sharer`` thread, whose ``ConnectionResetError`` then printed
    a traceback under the interruption's one line (2 of 45 Ctrl-C's on ``regen evaluate
    --workers 2``). Every other thread's error goes to ``previous``.
    """
    def hook(args: Any) -> None:
        tb = args.exc_traceback
        while tb is not None:
            if tb.tb_frame.f_code.co_filename.endswith(
                    os.path.join("multiprocessing", "resource_sharer.py")):
                return
            tb = tb.tb_next
        previous(args)
    hook.quiets_resource_sharer = True  # type: ignore[attr-defined]
    return hook


def one_thread() -> None:
    """Make this process's numba and torch run on one thread (a worker of several)."""
    import numba

    numba.set_num_threads(1)
    os.environ["OMP_NUM_THREADS"] = "1"  # torch, if this process imports it later
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _pool_worker(parent: int) -> None:
    """Initializer of a local pool's worker: one thread, and exit with the parent."""
    die_with_parent(parent)
    one_thread()


def _on_one_thread(fn: Callable[[T], R], chunk: T) -> R:
    """A Ray task: ``fn(chunk)`` on one thread (a worker may have run other tasks before)."""
    one_thread()
    return fn(chunk)


def _collect(results: Iterable[R], progress: Callable[[R], None] | None) -> list[R]:
    """The results in order, ``progress`` called on each as it arrives."""
    out = []
    for result in results:
        out.append(result)
        if progress:
            progress(result)
    return out


def _map_ray(fn: Callable[[T], R], chunks: Sequence[T], workers: int, address: str | None,
             progress: Callable[[R], None] | None, describe: Callable[[T], str]) -> list[R]:
    try:
        import ray
    except ImportError as exc:
        raise ValueError("backend 'ray' needs Ray: pip install 'regen-env[ray]'") from exc
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"address": address, "include_dashboard": False,
                                  "log_to_driver": False}
        if address is None:
            kwargs["num_cpus"] = workers
        ray.init(**kwargs)
    try:
        task: Any = ray.remote(max_retries=RAY_RETRIES, retry_exceptions=True)(_on_one_thread)
        refs = [task.remote(fn, chunk) for chunk in chunks]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(refs)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            i = index[done[0]]
            try:
                results[i] = ray.get(done[0])
            except ray.exceptions.RayError as exc:
                cause = getattr(exc, "cause", None) or exc  # a task's own exception
                raise ValueError(f"{describe(chunks[i])}: failed {RAY_RETRIES + 1} times "
                                 f"on Ray ({type(cause).__name__}: "
                                 f"{str(cause).splitlines()[0]})") from None
            if progress:
                progress(results[i])
        return results
    finally:
        if started:
            ray.shutdown()
