"""``regen bench --scaling``: how the backends scale, to predict a cluster's throughput.

One workload, DP demonstrations (``regen dataset``'s tasks: 8 episodes each), timed serially
in this process, on the local process pool and on Ray with 1 and 2 workers, plus Ray's
start-up and its per-task overhead (no-op tasks). A cluster of ``n`` CPUs then runs
``E`` episodes in about ``start + E / 8 * (t_task + overhead) / n`` (docs/cluster.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from agents.dataset import build_dataset
from regen_env.config import EnvConfig
from train.scoring import format_table

SIZES = (64, 512)
"""Episodes of the two timed datasets (8 and 64 tasks): the fit of time against episodes
gives each backend's fixed cost per run and its marginal cost per episode."""


def _timed(fn: Callable[[], Any]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _noop(_: int) -> int:
    return 0


def ray_overhead_ms(n_tasks: int = 400) -> float:
    """Wall time per no-op Ray task [ms] (submit, schedule, run, fetch) on the running Ray."""
    import ray

    task = ray.remote(_noop)
    ray.get([task.remote(i) for i in range(20)])  # warm the workers
    t0 = time.perf_counter()
    ray.get([task.remote(i) for i in range(n_tasks)])
    return (time.perf_counter() - t0) / n_tasks * 1e3


def _fit(times: tuple[float, float]) -> tuple[float, float]:
    """(fixed s per run, marginal s per episode) of the line through the two sizes."""
    per_episode = (times[1] - times[0]) / (SIZES[1] - SIZES[0])
    return times[0] - SIZES[0] * per_episode, per_episode


def run_scaling(folder: str = ".") -> dict[str, float]:
    """Fixed and per-episode cost of DP demonstrations on each backend, Ray's start and overhead.

    Keys ``{case}_fixed_s`` and ``{case}_episode_ms`` for each case of :data:`CASES`.
    """
    import numba
    import ray

    env = EnvConfig().randomised()
    out: dict[str, float] = {}

    def fit(case: str, **kw: Any) -> None:
        def run(episodes: int) -> float:
            return _timed(lambda: build_dataset(f"{folder}/scaling.npz", episodes, 1, env,
                                                **kw))

        fixed, per_episode = _fit((run(SIZES[0]), run(SIZES[1])))
        out[f"{case}_fixed_s"], out[f"{case}_episode_ms"] = fixed, per_episode * 1e3

    build_dataset(f"{folder}/scaling.npz", 8, 1, env, workers=1)  # numba compiled here
    threads = numba.get_num_threads()
    out["threads"] = float(threads)
    fit("serial", workers=1)
    numba.set_num_threads(1)
    fit("serial_1thread", workers=1)
    numba.set_num_threads(threads)
    fit("local_2", workers=2)
    for n in (1, 2):
        t0 = time.perf_counter()
        ray.init(num_cpus=n, include_dashboard=False, log_to_driver=False)
        out[f"ray_start_{n}_s"] = time.perf_counter() - t0
        out[f"ray_overhead_{n}_ms"] = ray_overhead_ms()
        build_dataset(f"{folder}/scaling.npz", 8 * n, 1, env, workers=n,
                      backend="ray")  # the workers load numba's cache
        fit(f"ray_{n}", workers=n, backend="ray")
        ray.shutdown()
    return out


CASES = (("serial, all threads", "serial", 1), ("serial, 1 thread", "serial_1thread", 1),
         ("local pool", "local_2", 2), ("ray", "ray_1", 1), ("ray", "ray_2", 2))


def format_scaling(res: dict[str, float]) -> str:
    """The scaling table: fixed cost per run, marginal cost per episode, speed-up."""
    rows = [["backend", "workers", "fixed s per run", "ms per episode", "episodes/s",
             "speed-up over 1 thread", "Ray start s", "Ray overhead ms per task"]]
    base = res["serial_1thread_episode_ms"]
    for name, case, workers in CASES:
        ms = res[f"{case}_episode_ms"]
        ray_case = case.startswith("ray")
        rows.append([name, str(workers), f"{res[f'{case}_fixed_s']:.2f}", f"{ms:.2f}",
                     f"{1e3 / ms:.0f}", f"{base / ms:.2f}",
                     f"{res[f'ray_start_{workers}_s']:.1f}" if ray_case else "-",
                     f"{res[f'ray_overhead_{workers}_ms']:.2f}" if ray_case else "-"])
    return (f"DP demonstrations (regen dataset, tasks of 8 episodes), timed at {SIZES[0]} and "
            f"{SIZES[1]} episodes; numba has {int(res['threads'])} threads in this process, "
            f"1 in each worker\n" + format_table(rows))
