"""Backends: Ray's dataset is the local one byte for byte; a failing task is retried."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from agents.backends import map_chunks
from agents.dataset import build_dataset
from regen_env.config import EnvConfig

ENV = EnvConfig(max_level_step=3, n_levels=31)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_ray_dataset_equals_the_local_one_byte_for_byte(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    # the local pool first: it forks, which a process running a Ray driver should not
    local = build_dataset(tmp_path / "local.npz", 20, 5, ENV, workers=2)
    remote = build_dataset(tmp_path / "ray.npz", 20, 5, ENV, workers=2, backend="ray")
    assert _sha(local) == _sha(remote)


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray")
    import sys

    # the workers cannot import this test module: ship its functions by value
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _fails_once(args: tuple[str, int]) -> int:
    marker, value = args
    flag = Path(marker)
    if value == 2 and not flag.exists():
        flag.write_text("failed once")
        raise RuntimeError("a worker's bad day")
    return value * 10


def _worker_dies_once(args: tuple[str, int]) -> int:
    import os

    marker, value = args
    if value == 1 and not Path(marker).exists():
        Path(marker).write_text("killed once")
        os._exit(1)  # the worker process dies mid-task, as if killed
    return value * 10


def test_a_worker_killed_mid_task_is_replaced_and_nothing_is_lost(tmp_path: Path,
                                                                  ray_local) -> None:
    marker = str(tmp_path / "killed")
    out = map_chunks(_worker_dies_once, [(marker, i) for i in range(4)], "ray")
    assert out == [0, 10, 20, 30] and Path(marker).exists()


def _always_fails(args: tuple[str, int]) -> int:
    raise RuntimeError(f"chunk {args[1]} is cursed")


def test_a_task_that_fails_once_is_retried_and_nothing_is_lost(tmp_path: Path,
                                                                ray_local) -> None:
    marker = str(tmp_path / "failed")
    done: list[int] = []
    out = map_chunks(_fails_once, [(marker, i) for i in range(5)], "ray",
                     progress=done.append)
    assert out == [0, 10, 20, 30, 40]  # in order, none lost, none twice
    assert sorted(done) == out and Path(marker).exists()


def test_a_chunk_that_keeps_failing_is_named(ray_local) -> None:
    with pytest.raises(ValueError, match=r"chunk #\d: failed 4 times on Ray \(RuntimeError: "
                                         r"chunk \d is cursed\)"):
        map_chunks(_always_fails, [("", i) for i in range(4)], "ray",
                   describe=lambda c: f"chunk #{c[1]}")


def test_unknown_backend_is_refused() -> None:
    with pytest.raises(ValueError, match="backend: must be one of"):
        map_chunks(abs, [1], "dask")


def _results_bytes(out: Path) -> tuple[bytes, bytes]:
    return (out / "results.json").read_bytes(), (out / "traces.json").read_bytes()


def test_evaluate_writes_the_same_bytes_serial_pooled_and_on_ray(tmp_path: Path,
                                                                 ray_local) -> None:
    from regen_env.profiles import random_profiles, save_profiles
    from train.evaluate import evaluate

    save_profiles(tmp_path / "p.json", random_profiles(6, 11))  # two tasks: 4 + 2
    runs = {"serial": {}, "pool": {"workers": 2}, "ray": {"backend": "ray"}}
    written = {}
    for name, kw in runs.items():
        evaluate(tmp_path / "p.json", ["dp", "fixed_beta", "max_front"], tmp_path / name,
                 env=ENV, figures=False, log=lambda _: None, **kw)
        written[name] = _results_bytes(tmp_path / name)
    assert written["serial"] == written["pool"] == written["ray"]
    assert b'"random_11_5"' in written["serial"][0]  # the last profile, in the last task


def test_the_d_sweep_of_reproduce_is_the_same_on_ray(ray_local) -> None:
    from regen_env.profiles import paper_profile
    from train.reproduce import SENSITIVITY_STEPS, sensitivity

    profiles = [paper_profile(1), paper_profile(3)]
    calls: list[int] = []
    serial = sensitivity(profiles, ENV, lambda: calls.append(1))
    remote = sensitivity(profiles, ENV, lambda: calls.append(1), backend="ray")
    assert remote == serial
    assert [(r["max_level_step"], r["profile"]) for r in serial] == [
        (d, p.name) for d in SENSITIVITY_STEPS for p in profiles]
    assert len(calls) == 2 * len(serial)


def test_a_policy_that_cannot_travel_to_worker_processes_is_named(tmp_path: Path) -> None:
    from agents.user_policy import policy_agent
    from regen_env.profiles import random_profiles, save_profiles
    from train.evaluate import evaluate

    save_profiles(tmp_path / "p.json", random_profiles(2, 11))
    closure = policy_agent(lambda obs: 0, "mine")  # a lambda does not pickle
    with pytest.raises(ValueError, match="agent 'mine': cannot be sent to worker processes"):
        evaluate(tmp_path / "p.json", ["fixed_beta"], tmp_path / "out", env=ENV,
                 figures=False, extra_agents=[closure], workers=2)
    serial = evaluate(tmp_path / "p.json", ["fixed_beta"], tmp_path / "out", env=ENV,
                      figures=False, extra_agents=[closure], log=lambda _: None)
    assert set(serial["summary"]) == {"fixed_beta", "mine"}


def _threads(_: int) -> tuple[int, str]:
    import os

    import numba

    return numba.get_num_threads(), os.environ.get("OMP_NUM_THREADS", "")


def test_every_worker_runs_on_one_thread(ray_local) -> None:
    # two workers of all the cores each would oversubscribe the machine (docs/cluster.md)
    assert map_chunks(_threads, [0, 1, 2], "local", workers=2) == [(1, "1")] * 3
    assert map_chunks(_threads, [0, 1], "ray") == [(1, "1")] * 2


def test_the_scaling_fit_recovers_a_line() -> None:
    from train.bench_scaling import SIZES, _fit

    fixed, per_episode = _fit((0.5 + SIZES[0] * 0.01, 0.5 + SIZES[1] * 0.01))
    assert fixed == pytest.approx(0.5) and per_episode == pytest.approx(0.01)


def test_a_learned_agent_from_a_relative_models_dir_scores_the_same_on_ray(
        bc, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, ray_local) -> None:
    from agent_helpers import ENV as BC_ENV

    from regen_env.profiles import random_profiles, save_profiles
    from train.evaluate import evaluate

    models = bc[2].parent  # a directory with bc/ in it, as regen train writes; the driver
    # loads the agent and it travels to the workers with its weights
    monkeypatch.chdir(models.parent)
    save_profiles(tmp_path / "p.json", random_profiles(5, 12))
    written = []
    for kw in ({}, {"backend": "ray"}):
        out = tmp_path / f"out{len(kw)}"
        evaluate(tmp_path / "p.json", ["dp", "bc"], out, models_dir=models.name, env=BC_ENV,
                 figures=False, log=lambda _: None, **kw)
        written.append(_results_bytes(out))
    assert written[0] == written[1] and b'"bc"' in written[0][0]


def test_an_interrupted_pool_drops_only_the_fd_sharing_threads_errors() -> None:
    # A worker killed mid-handshake made multiprocessing's resource_sharer thread print a
    # ConnectionResetError traceback under "interrupted" (2 of 45 Ctrl-C's); errors of any
    # other thread still reach the hook that was there.
    import multiprocessing.resource_sharer as sharer
    from types import SimpleNamespace

    from agents.backends import _quiet_resource_sharer

    def raised_in(filename: str) -> SimpleNamespace:
        try:
            exec(compile("raise ConnectionResetError(104, 'reset')", filename, "exec"))
        except ConnectionResetError as exc:
            return SimpleNamespace(exc_type=type(exc), exc_value=exc,
                                   exc_traceback=exc.__traceback__, thread=None)
        raise AssertionError("not raised")

    seen: list[BaseException] = []
    hook = _quiet_resource_sharer(lambda args: seen.append(args.exc_value))
    hook(raised_in(sharer.__file__))
    assert seen == []
    other = raised_in(__file__)
    hook(other)
    assert seen == [other.exc_value]
