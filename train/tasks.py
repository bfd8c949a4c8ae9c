"""The units of work ``regen evaluate``, ``reproduce`` and ``sweep`` hand to a backend.

Each task is a plain tuple (picklable, so a spawned process or a Ray worker can run it):
the env as its config, the agents the driver built (a learned agent travels with its
weights, so a worker needs no models directory of its own) and a chunk of profiles. The
work runs the same on every backend and :func:`agents.backends.map_chunks` returns the
results in the tasks' order: the files written from them are the same bytes whichever
backend ran them (tested).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from agents.backends import map_chunks
from regen_env.config import EnvConfig
from regen_env.env import RegenBrakingEnv
from regen_env.profiles import Profile

EVALUATE_CHUNK = 4
"""Profiles per task of ``regen evaluate``/``sweep``: a task is a few DP solves and episodes
(0.05-1 s), large enough that Ray's per-task overhead (docs/cluster.md) stays small."""


def rate_limited_envs(env: EnvConfig) -> dict[bool, RegenBrakingEnv]:
    """The env and the env without a rate limit (where ``fixed_beta_free`` runs).

    The form :func:`train.scoring.evaluate_profile` takes.
    """
    return {True: RegenBrakingEnv(**env.to_dict()),
            False: RegenBrakingEnv(**env.replace(max_level_step=None).to_dict())}


EvaluateTask = tuple[dict[str, Any], tuple[Any, ...], list[dict[str, Any]], bool]
"""(env as ``EnvConfig.to_dict``, the agents, profiles as ``Profile.to_dict``, whether to
keep the traces)."""


def evaluate_chunk(task: EvaluateTask) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """Every agent on every profile of the task: (results.json entry, traces or {})."""
    from train.scoring import evaluate_profile

    env_dict, agents, profiles, keep_traces = task
    envs = rate_limited_envs(EnvConfig.from_dict(env_dict))
    out = []
    for data in profiles:
        entry, traces = evaluate_profile(envs, Profile.from_dict(data), list(agents))
        out.append((entry, traces if keep_traces else {}))
    return out


def evaluate_profiles(env: EnvConfig, profiles: Sequence[Profile], agents: Sequence[Any],
                      keep_traces: bool = True, backend: str = "local", workers: int = 1,
                      address: str | None = None,
                      progress: Callable[[int], None] | None = None
                      ) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """Every agent on every profile, in chunks of :data:`EVALUATE_CHUNK` on ``backend``.

    Returns (entry, traces) per profile, in the profiles' order; ``progress`` gets the
    number of profiles of each finished task.

    Raises:
        ValueError: from :func:`agents.backends.map_chunks` (a chunk that kept failing is
            named by its profiles), or an agent that cannot be sent to worker processes.
    """
    tasks = evaluate_tasks(env, profiles, agents, keep_traces)
    if backend == "local" and workers > 1:
        _check_picklable(agents)
    done = run_evaluate_tasks(tasks, backend, workers, address, progress)
    return [result for chunk in done for result in chunk]


def evaluate_tasks(env: EnvConfig, profiles: Sequence[Profile], agents: Sequence[Any],
                   keep_traces: bool = True) -> list[EvaluateTask]:
    """The profiles cut into tasks of :data:`EVALUATE_CHUNK`, for :func:`evaluate_chunk`."""
    return [(env.to_dict(), tuple(agents),
             [p.to_dict() for p in profiles[i:i + EVALUATE_CHUNK]], keep_traces)
            for i in range(0, len(profiles), EVALUATE_CHUNK)]


def run_evaluate_tasks(tasks: Sequence[EvaluateTask], backend: str = "local",
                       workers: int = 1, address: str | None = None,
                       progress: Callable[[int], None] | None = None
                       ) -> list[list[tuple[dict[str, Any], dict[str, Any]]]]:
    """:func:`evaluate_chunk` on every task, on ``backend``; results in the tasks' order."""
    return map_chunks(evaluate_chunk, tasks, backend, workers, address,
                      progress=(lambda chunk: progress(len(chunk))) if progress else None,
                      describe=lambda t: "profiles " + ", ".join(p["name"] for p in t[2]))


def _check_picklable(agents: Sequence[Any]) -> None:
    """Worker processes get the agents by pickle: say which one cannot travel."""
    import pickle

    for agent in agents:
        try:
            pickle.dumps(agent)
        except Exception as exc:  # pickle raises several types (PicklingError, TypeError)
            raise ValueError(f"agent {agent.name!r}: cannot be sent to worker processes "
                             f"({type(exc).__name__}: {exc}); use --workers 1, or "
                             f"--backend ray (which pickles closures too)") from None
