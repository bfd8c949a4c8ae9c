"""``regen bench``: simulation speed as ratios to CartPole measured in the same process.

Ratios, not wall-clock numbers, are what docs/speed.md reports: they travel between machines.
Numba compile/cache-load time is measured separately, in fresh subprocesses.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numba
import numpy as np

import regen_env
from regen_env.config import EnvConfig
from regen_env.profiles import ALL_FAMILIES
from train.bench_tables import format_bench
from train.cli_options import BENCH_SIZES

FIRST_STEP_SNIPPET = (
    "import time; t = time.perf_counter(); import gymnasium as gym; import regen_env; "
    "e = gym.make(regen_env.ENV_ID); e.reset(seed=0); e.step(0); "
    "print(time.perf_counter() - t)"
)


def median_step_us(env: gym.Env, action: Callable[[int], Any], n_steps: int) -> float:
    """Median wall time of env.step [us] over n_steps (resets are not timed)."""
    env.reset(seed=0)
    times = np.empty(n_steps)
    for k in range(n_steps):
        a = action(k)
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        times[k] = time.perf_counter() - t0
        if terminated or truncated:
            env.reset()
    return float(np.median(times) * 1e6)


def _mean_chunk_us(env: gym.Env, action: Callable[[int], Any], n_steps: int) -> float:
    """Mean wall time per env.step [us] over n_steps, the resets they end in included.

    What a training loop pays per transition, with ``profile="random"`` a new profile drawn
    at every reset.
    """
    t0 = time.perf_counter()
    for k in range(n_steps):
        _, _, terminated, truncated, _ = env.step(action(k))
        if terminated or truncated:
            env.reset()
    return (time.perf_counter() - t0) / n_steps * 1e6


def paired_mean_step_us(env: gym.Env, action: Callable[[int], Any], ref: gym.Env,
                        ref_action: Callable[[int], Any], n_steps: int,
                        chunks: int = 10) -> tuple[float, float, float]:
    """:func:`_mean_chunk_us` of ``env`` and ``ref`` in alternating chunks, and their ratio.

    Returns:
        (mean step of ``env`` [us], of ``ref`` [us], median of the chunks' ratios); the
        means are over all chunks (see :func:`paired_vector_rates` for why pairs).
    """
    env.reset(seed=0)
    ref.reset(seed=0)
    k = max(n_steps // chunks, 1)
    us = _alternating(lambda: _mean_chunk_us(env, action, k),
                      lambda: _mean_chunk_us(ref, ref_action, k), chunks)
    return float(us[:, 0].mean()), float(us[:, 1].mean()), float(np.median(us[:, 0] / us[:, 1]))


def _alternating(ours: Callable[[], float], ref: Callable[[], float], pairs: int) -> np.ndarray:
    """``pairs`` measurements of each, ours then the reference's. Shape: (pairs, 2)."""
    return np.array([(ours(), ref()) for _ in range(pairs)])


def ppo_steps_per_s(env_id: str, n_steps: int = 8192) -> float:
    """Env steps per second of SB3 PPO's ``learn`` with ``regen ppo``'s settings.

    ``regen_env`` runs MaskablePPO on the batched SB3 adapter (:class:`PPOConfig`'s
    ``n_envs`` cars, random profiles), as ``regen ppo`` does; CartPole runs SB3's PPO with
    the same rollout, minibatch, epochs and layers (without our observation-bounds scaling)
    on a DummyVecEnv of as many copies. Both without torch's distribution checks, as
    ``regen ppo`` runs (:func:`agents.network.distribution_checks_off`).
    """
    from sb3_contrib import MaskablePPO
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from agents.network import distribution_checks_off
    from agents.policy import PolicyConfig, policy_kwargs
    from agents.ppo import PPOConfig
    from regen_env.sb3 import RegenBrakingSB3VecEnv

    cfg = PPOConfig()
    kwargs: dict[str, Any] = {"n_steps": cfg.n_steps, "batch_size": cfg.batch_size,
                              "n_epochs": cfg.n_epochs, "seed": 0, "verbose": 0,
                              "policy_kwargs": policy_kwargs(PolicyConfig())}
    if env_id == "CartPole-v1":  # CartPole's unbounded observations: no bounds scaling
        kwargs["policy_kwargs"] = {k: v for k, v in kwargs["policy_kwargs"].items()
                                   if k != "features_extractor_class"}
        model: Any = PPO("MlpPolicy", make_vec_env(env_id, n_envs=cfg.n_envs), **kwargs)
    else:
        from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy

        model = MaskablePPO(MaskableActorCriticPolicy, RegenBrakingSB3VecEnv(
            cfg.n_envs, seed=0, profile="random"), **kwargs)
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(None, []))  # no log output: SB3's default makes a /tmp folder
    with distribution_checks_off():
        model.learn(cfg.n_envs * cfg.n_steps)  # warm-up: JIT, torch
        t0 = time.perf_counter()
        model.learn(n_steps, reset_num_timesteps=False)
        return n_steps / (time.perf_counter() - t0)


def _chunk_rate(venv: Any, actions: np.ndarray, n_steps: int) -> float:
    """Sub-env steps per second of a vector env over n_steps."""
    t0 = time.perf_counter()
    for _ in range(n_steps):
        venv.step(actions)
    return venv.num_envs * n_steps / (time.perf_counter() - t0)


def paired_vector_rates(venv: Any, actions: np.ndarray, n_steps: int, ref: Any,
                        ref_actions: np.ndarray, ref_steps: int,
                        pairs: int = 7) -> tuple[float, float, float]:
    """Steps per second of ``venv`` and ``ref``, timed in alternating chunks, and their ratio.

    This machine's speed drifts by tens of percent within a minute; a reference timed
    once, before, moved a ratio as much as a code change. Each pair times a chunk of the
    reference right after one of ours, and the ratio is the median of the pairs' ratios.

    Returns:
        (median rate of ``venv``, median rate of ``ref``, median of the pair ratios).
    """
    for env, act in ((venv, actions), (ref, ref_actions)):
        env.reset(seed=0)
        for _ in range(10):
            env.step(act)
    rates = _alternating(lambda: _chunk_rate(venv, actions, n_steps),
                         lambda: _chunk_rate(ref, ref_actions, ref_steps), pairs)
    return (float(np.median(rates[:, 0])), float(np.median(rates[:, 1])),
            float(np.median(rates[:, 0] / rates[:, 1])))


def thread_speedup(venv: Any, actions: np.ndarray, n_steps: int, pairs: int = 7) -> float:
    """Steps per second of ``venv`` on all of numba's threads over one thread.

    The median of alternating pairs: what the cores add to the vector env's kernel in this
    run. CartPole's vector env, the reference of the ratios, is NumPy on one core; on this
    project's 2-core VM the second core added 1.3-1.7x (docs/speed.md).
    """
    threads = numba.get_num_threads()

    def rate(n: int) -> float:
        numba.set_num_threads(n)
        try:
            return _chunk_rate(venv, actions, n_steps)
        finally:
            numba.set_num_threads(threads)
    rates = _alternating(lambda: rate(threads), lambda: rate(1), pairs)
    return float(np.median(rates[:, 0] / rates[:, 1]))


def first_step_s(cold: bool) -> float:
    """Seconds from interpreter start-up work to the first env step, in a subprocess.

    cold=True points numba at an empty cache (full JIT compile); else the package cache.
    """
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as cache:
        if cold:
            env["NUMBA_CACHE_DIR"] = cache
        out = subprocess.run([sys.executable, "-c", FIRST_STEP_SNIPPET], env=env, check=True,
                             capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def episode_s(env: gym.Env, level: int = 60) -> float:
    """Wall time of one whole episode through ``gymnasium.make``'s wrappers [s]."""
    env.reset(seed=0)
    t0 = time.perf_counter()
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.int64(level))
        done = terminated or truncated
    return time.perf_counter() - t0


def dp_solve_s(n_levels: int, max_level_step: int | None, params: dict | None = None,
               profile: Any = 1) -> tuple[float, int, int]:
    """(seconds, stages, iterations) of one DP solve, stage rewards included."""
    from dp_expert.dp import DPSolver
    from regen_env.profiles import resolve_profile

    model = EnvConfig(n_levels=n_levels, max_level_step=max_level_step,
                      params=params or {}).model
    prof = resolve_profile(profile)
    solver = DPSolver(model)
    t0 = time.perf_counter()
    res = solver.solve(prof)
    return time.perf_counter() - t0, res.plan.size, res.iterations


def dp_cells_timer(n_levels: int, max_level_step: int | None) -> Callable[[], float]:
    """A timer of the DP's cells alone on paper profile 1: one call, seconds each time.

    Every reachable (stage, level) cell simulated from the first round's trajectory in one
    kernel call (:meth:`regen_env.model.VehicleModel.branch_energy`), the work a solve
    cannot skip; the rest of a solve is its replays, the recursion and Python.
    """
    from dp_expert.dp import DPSolver, reachable
    from dp_expert.rollout import n_stages, replay_outputs_many
    from regen_env.profiles import resolve_profile

    model = EnvConfig(n_levels=n_levels, max_level_step=max_level_step).model
    prof = resolve_profile(1)
    n_k = n_stages(model, prof)
    first = DPSolver(model).initial_guess(n_k, 0)
    states = replay_outputs_many(model, prof, first[None])[0][0]
    ks, js = np.nonzero(reachable(n_k, n_levels, max_level_step, 0))

    def timed() -> float:
        t0 = time.perf_counter()
        model.branch_energy(prof, states, ks, js)
        return time.perf_counter() - t0
    timed()
    return timed


def fine_grid(n_levels: int, n_stages: int) -> tuple[float, float, int]:
    """(seconds, peak traced MB, iterations) of a DP on n_stages intervals of 10 ms."""
    import tracemalloc

    duration = n_stages * 0.01
    profile = {"name": "fine", "t_s": [0.0, duration], "pedal_mm": [0.0, 3.0 * duration]}
    params = {"sim.control_interval_s": 0.01, "sim.substep_s": 0.01}
    tracemalloc.start()
    seconds, _, iterations = dp_solve_s(n_levels, 3, params, profile)
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    return seconds, peak, iterations


def run_dp_bench(repeats: int = 5, pairs: int = 25) -> dict[str, float]:
    """DP solve time against one env episode on the paper grid, and fine-grid scaling.

    The paper-grid ratio is the median over ``pairs`` alternating (solve, episode) pairs,
    the episode the median of 4: timed apart, a few slow milliseconds of the machine on
    either side moved the ratio by 2x between two runs of the same code (docs/speed.md).
    """
    ours = gym.make(regen_env.ENV_ID, profile=1)
    episode_s(ours)
    res: dict[str, float] = {}
    n, d = EnvConfig.n_levels, EnvConfig.max_level_step  # the paper's grid, the defaults
    res["dp_paper_iterations"] = float(dp_solve_s(n, d)[2])
    def episode() -> float:
        return float(np.median([episode_s(ours) for _ in range(4)]))
    timed = _alternating(lambda: dp_solve_s(n, d)[0], episode, pairs)
    res["dp_paper_s"], res["episode_s"] = (float(x) for x in np.median(timed, axis=0))
    res["dp_paper_ratio"] = float(np.median(timed[:, 0] / timed[:, 1]))
    cells = _alternating(dp_cells_timer(n, d), episode, pairs)
    res["dp_cells_s"] = float(np.median(cells[:, 0]))
    res["dp_cells_ratio"] = float(np.median(cells[:, 0] / cells[:, 1]))
    dp_solve_s(n, None)  # no rate limit: N levels each stage, most cells skipped (docs/dp.md)
    res["dp_free_s"] = float(np.median([dp_solve_s(n, None)[0] for _ in range(repeats)]))
    res["dp_free_ratio"] = res["dp_free_s"] / res["episode_s"]
    for n, k in ((500, 250), (2000, 1000)):
        sec, peak, its = fine_grid(n, k)
        res[f"fine_{n}x{k}_s"], res[f"fine_{n}x{k}_peak_mb"] = sec, peak
        res[f"fine_{n}x{k}_ns_per_cell"] = sec / its / (k * n * 7) * 1e9  # 2D + 1 = 7
    return res


def render_frame_s(n_frames: int = 20) -> float:
    """Median wall time of one ``render()`` in ``rgb_array`` mode on paper profile 1 [s]."""
    env = gym.make(regen_env.ENV_ID, render_mode="rgb_array", profile=1)
    env.reset(seed=0)
    env.render()  # the figure is built on the first frame
    times = []
    for _ in range(n_frames):
        _, _, terminated, truncated, _ = env.step(np.int64(60))
        t0 = time.perf_counter()
        env.render()
        times.append(time.perf_counter() - t0)
        if terminated or truncated:
            env.reset()
    return float(np.median(times))


def guard_decision_s(repeats: int = 3, max_level_step: int | None = None) -> float:
    """Median wall time of one baseline-guard decision [s] (agents.guard).

    The guarded controller is ``max_front`` on the paper's profile 1, so the policy's own
    cost (a network forward pass for a learned agent) is not included. Under a rate limit
    a decision also simulates the returns (the exit times of ``agents.guard``).
    """
    from agents.guard import guarded_plan
    from regen_env.profiles import resolve_profile

    model = EnvConfig(max_level_step=max_level_step).model
    prof = resolve_profile(1)
    top = model.n_levels - 1
    times = []
    for _ in range(repeats + 1):  # the first run is a warm-up
        t0 = time.perf_counter()
        plan = guarded_plan(model, prof, lambda obs: top)
        times.append((time.perf_counter() - t0) / plan.size)
    return float(np.median(times[1:]))


def _check_sizes(n_steps: int, n_vec_steps: int, num_envs: int) -> None:
    """Refuse counts whose figures would be 0 or NaN, which the JSON file then refuses.

    The vector rows time chunks of ``n_vec_steps // 2`` steps: 1 step gives empty chunks.
    """
    for name, value, least in (("n_steps", n_steps, 1), ("n_vec_steps", n_vec_steps, 2),
                               ("num_envs", num_envs, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise ValueError(f"{name}: must be an integer >= {least}, got {value!r}")


def run_bench(n_steps: int = BENCH_SIZES["n_steps"], n_vec_steps: int = BENCH_SIZES["n_vec_steps"],
              num_envs: int = BENCH_SIZES["num_envs"],
              log: Callable[[str], None] = print) -> dict[str, float]:
    """Measure everything; return the figures (also printed as a table).

    Raises:
        ValueError: for a count too small to time (checked before any timing).
    """
    _check_sizes(n_steps, n_vec_steps, num_envs)
    first_step_s(cold=False)  # make sure the package cache exists before timing it
    res: dict[str, float] = {"jit_first_step_cold_s": first_step_s(cold=True),
                             "jit_first_step_cached_s": first_step_s(cold=False)}
    cart = gym.make("CartPole-v1")
    ours = gym.make(regen_env.ENV_ID, profile=1)
    res["cartpole_step_us"] = median_step_us(cart, lambda k: k % 2, n_steps)
    n_levels = EnvConfig.n_levels
    res["regen_step_us"] = median_step_us(ours, lambda k: np.int64((k * 7) % n_levels),
                                          n_steps)
    res["single_step_ratio"] = res["regen_step_us"] / res["cartpole_step_us"]
    (res["regen_random_step_reset_us"], res["cartpole_step_reset_us"],
     res["single_random_ratio"]) = paired_mean_step_us(
        gym.make(regen_env.ENV_ID, profile="random"), lambda k: np.int64((k * 7) % n_levels),
        cart, lambda k: k % 2, n_steps)
    cart_vec = gym.make_vec("CartPole-v1", num_envs=num_envs,
                            vectorization_mode="vector_entry_point")
    mixture = {"random": {"families": list(ALL_FAMILIES)}}
    level_60 = np.full(num_envs, 60, np.int64)
    cart_rates = []
    for name, profile in (("paper1", 1), ("random", "random"), ("mixture", mixture)):
        venv = gym.make_vec(regen_env.ENV_ID, num_envs=num_envs,
                            vectorization_mode="vector_entry_point", profile=profile)
        rate, cart_rate, ratio = paired_vector_rates(
            venv, level_60, n_vec_steps // 2, cart_vec,
            np.zeros(num_envs, np.int64), n_vec_steps * 2)
        res[f"regen_vec_{name}_steps_per_s"] = rate
        res[f"vec_{name}_ratio"] = ratio
        cart_rates.append(cart_rate)
        if name == "paper1":
            res["threads"] = float(numba.get_num_threads())
            res["vec_thread_speedup"] = thread_speedup(venv, level_60, n_vec_steps // 2)
    res["cartpole_vec_steps_per_s"] = float(np.median(cart_rates))
    res |= run_dp_bench()
    res["cartpole_ppo_steps_per_s"] = ppo_steps_per_s("CartPole-v1")
    res["regen_ppo_steps_per_s"] = ppo_steps_per_s(regen_env.ENV_ID)
    res["ppo_ratio"] = res["regen_ppo_steps_per_s"] / res["cartpole_ppo_steps_per_s"]
    res["render_frame_s"] = render_frame_s()
    for key, limit in (("guard", None), ("guard_limited", EnvConfig.max_level_step)):
        res[f"{key}_decision_s"] = guard_decision_s(max_level_step=limit)
        res[f"{key}_decision_steps"] = res[f"{key}_decision_s"] / (res["regen_step_us"] * 1e-6)
    log(format_bench(res, num_envs))
    return res
