"""Where the embarrassingly parallel work runs: a local process pool or a Ray cluster.

:func:`map_chunks` applies a function to chunks of work (lists of profiles) and returns
the results *in the chunks' order*, whatever order they finish in, so the files written
from them are the same bytes on every backend. ``"local"``: a process pool (spawned
workers) that die with their parent (:mod:`agents.workers`). ``"ray"``: Ray tasks (``pip install
'regen-env[ray]'``), on a local Ray instance started for the run (``address=None``, with
``workers`` CPUs) or an existing cluster (``address="auto"`` or ``"ray://host:10001"``); a
task that fails is retried by Ray (:data:`RAY_RETRIES`), and a chunk that keeps failing is
reported by the names of its profiles.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Sequence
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
    with ProcessPoolExecutor(max_workers=workers, initializer=die_with_parent,
                             initargs=(os.getpid(),),
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        return _collect(pool.map(fn, chunks), progress)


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
        task = ray.remote(max_retries=RAY_RETRIES, retry_exceptions=True)(fn)
        refs = [task.remote(chunk) for chunk in chunks]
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
