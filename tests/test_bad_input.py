"""Bad input gets a clear error that names its culprit; interrupted work leaves nothing bad.

One table of the command-line mistakes (exit code 2, no traceback, the culprit named) and
one of the library's (a ValueError naming it), then the files a killed run leaves behind.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import regen_env
from regen_env.atomic import STALE_AFTER_S, atomic_write_text
from regen_env.config import EnvConfig
from regen_env.levels import check_level, check_level_array
from train.cli import main


def _cli(capsys: pytest.CaptureFixture, *argv: str) -> tuple[int, str]:
    """Run ``regen ARGV`` in-process: (exit code, stderr)."""
    try:
        rc = main(list(argv))
    except SystemExit as exc:  # argparse's own errors
        rc = int(exc.code or 0)
    return rc, capsys.readouterr().err


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    rng = np.random.default_rng(0)
    out = {"random_bytes": tmp_path / "noise.json", "utf16": tmp_path / "wide.csv",
           "directory": tmp_path / "set.json", "a_file": tmp_path / "results.txt",
           "yaml_lots": tmp_path / "lots.yaml", "yaml_zero_epochs": tmp_path / "zero.yaml",
           "yaml_no_seeds": tmp_path / "seeds.yaml", "yaml_hidden": tmp_path / "hidden.yaml",
           "yaml_tau_0": tmp_path / "tau.yaml", "ok_profiles": tmp_path / "ok.json"}
    out["random_bytes"].write_bytes(bytes(rng.integers(128, 256, 64, dtype=np.uint8)))
    out["utf16"].write_text("t_s,pedal_mm\n0,0\n1,10\n", encoding="utf-16")
    out["directory"].mkdir()
    out["a_file"].write_text("not a directory")
    out["yaml_lots"].write_text("dataset_episodes: lots\n")
    out["yaml_zero_epochs"].write_text("bc:\n  epochs: 0\n")
    out["yaml_no_seeds"].write_text("bc_seeds: []\n")
    out["yaml_hidden"].write_text("policy:\n  hidden: [-4]\n")
    out["yaml_tau_0"].write_text("bc_q_temperatures_kj: [0]\n")
    out["ok_profiles"].write_text('{"name": "p", "t_s": [0, 1], "pedal_mm": [0, 10]}')
    return out


CLI_ROWS = [
    # (command line with {file} placeholders, what the message must say)
    ("evaluate --profiles {random_bytes} --agents dp --out {tmp}/o", "noise.json: is not UTF-8"),
    ("evaluate --profiles {utf16} --agents dp --out {tmp}/o", "wide.csv: is not UTF-8"),
    ("evaluate --profiles {directory} --agents dp --out {tmp}/o", "set.json: is not a file"),
    ("evaluate --profiles {ok_profiles} --agents dp --out {a_file}",
     "results.txt is an existing file"),
    ("evaluate --profiles {ok_profiles} --agents= --out {tmp}/o", "agents: none given"),
    ("evaluate --profiles {ok_profiles} --agents ,,, --out {tmp}/o", "agents: none given"),
    ("evaluate --profiles {ok_profiles} --agents dp,dp --out {tmp}/o", "dp given more than once"),
    ("evaluate --profiles {tmp}/missing.json --agents dp --out {tmp}/o", "missing.json"),
    ("bc --dataset {tmp} --out {tmp}/o", "a directory; regen train writes DIR/dataset.npz"),
    ("bc --dataset {ok_profiles} --out {tmp}/o",
     "not a readable regen dataset, the .npz regen dataset writes (ValueError)"),
    ("train --out {tmp}/t --config {yaml_lots}",
     "config.dataset_episodes: expected an integer, got 'lots'"),
    ("train --out {tmp}/t --config {yaml_zero_epochs}",
     "bc.epochs: must be an integer >= 1, got 0"),
    ("train --out {tmp}/t --config {yaml_no_seeds}", "bc_seeds: need at least one entry"),
    ("train --out {tmp}/t --config {yaml_hidden}",
     "config.policy.hidden: must be a non-empty list of integers >= 1"),
    ("train --out {tmp}/t --config {yaml_tau_0}",
     "bc_q_temperatures_kj: each must be finite and > 0 or null"),
    ("train --out {tmp}/t --config {random_bytes}", "noise.json: is not UTF-8"),
    ("train --out {a_file}", "results.txt is an existing file"),
    ("train --out {tmp}/t --max-level-step 3 --no-rate-limit",
     "argument --no-rate-limit: not allowed with argument --max-level-step"),
    ("reproduce --out {tmp}/o --param vehicle.mass_kg=1800 --param vehicle.mass_kg=1900",
     "--param: vehicle.mass_kg given twice"),
    ("sweep --grid vehicle.mass_kg=1500,1800 --param vehicle.mass_kg=1700 --out {tmp}/o",
     "--grid: vehicle.mass_kg is also given with --param"),
    ("sweep --grid vehicle.mass_kg=1500,1800 --agents= --out {tmp}/o", "agents: none given"),
    ("sweep --grid vehicle.mass_kg=1500,1500.0 --agents fixed_beta --out {tmp}/o",
     "grid: vehicle.mass_kg has the value 1500.0 twice"),
    ("dataset --out {directory} --episodes 1", "set.json is an existing directory"),
    ("dataset --out {tmp}/d.npz --episodes 0", "argument --episodes: must be >= 1, got 0"),
    ("dataset --out {tmp}/d.npz --episodes many", "argument --episodes: expected an integer"),
    ("dataset --out {tmp}/d.npz --workers 0", "argument --workers: must be >= 1"),
    ("bench --steps -1", "argument --steps: must be >= 1, got -1"),
    ("bench --vec-steps 1", "argument --vec-steps: must be >= 2, got 1"),
    ("bench --scaling --markdown", "--markdown: not with --scaling"),
    ("bench --scaling --num-envs 8", "--steps, --vec-steps, --num-envs: not with --scaling"),
    ("bench --json {directory}", "set.json is an existing directory"),
    ("bc --dataset {tmp}/d.npz --out {a_file}", "results.txt is an existing file"),
    ("bc --dataset {tmp}/d.npz --out {tmp}/p --hard-labels --temperature-kj 0.5",
     "--hard-labels: not with --temperature-kj"),
    ("bc --dataset {tmp}/d.npz --out {tmp}/p --hard-labels --target-loss cross_entropy",
     "--hard-labels: not with --target-loss"),
    ("bc --dataset {tmp}/d.npz --out {tmp}/p --epochs 0", "argument --epochs: must be >= 1"),
    ("bc --dataset {tmp}/d.npz --out {tmp}/p --epochs -1", "argument --epochs: must be >= 1"),
    ("bc --dataset {tmp}/d.npz --out {tmp}/p --dagger-epochs 0",
     "argument --dagger-epochs: must be >= 1"),
    ("bc --dataset {tmp}/d.npz --out {tmp}/p --temperature-kj 0",
     "argument --temperature-kj: must be > 0"),
    ("bc --dataset {tmp}/d.npz --out {tmp}/p --off-path-weight nan",
     "argument --off-path-weight: expected a finite number"),
    ("ppo --init {tmp}/p --out {tmp}/q --timesteps -5", "argument --timesteps: must be >= 1"),
    ("ppo --init {tmp}/p --out {tmp}/q --checkpoint-every 0",
     "argument --checkpoint-every: must be >= 1"),
    ("ppo --init {tmp}/p --out {a_file}", "results.txt is an existing file"),
    ("profiles --out {tmp}/x.json --n 0", "argument --n: must be >= 1, got 0"),
    ("profiles --out {directory} --n 2", "set.json: is a directory, not a file to write"),
    ("profiles --out {tmp}/x.json --seed -3", "argument --seed: must be >= 0, got -3"),
    ("reproduce --out {tmp}/r --param vehicle.mass_kg=1e30",
     "vehicle.mass_kg=1e+30 is outside the plausible range"),
    ("reproduce --out {tmp}/r --n-levels 4611686018427387904",
     "n_levels: must be an integer in [2, 32767]"),
]


@pytest.mark.parametrize(("line", "names"), CLI_ROWS, ids=[r[0][:48] for r in CLI_ROWS])
def test_cli_mistakes_exit_2_with_the_culprit_named(line: str, names: str, files, tmp_path,
                                                    capsys) -> None:
    argv = line.format(tmp=tmp_path, **files).split()
    rc, err = _cli(capsys, *argv)
    assert rc == 2, err
    assert "Traceback" not in err
    assert names in err, err
    assert not (tmp_path / "o").exists() and not (tmp_path / "t" / "dataset.npz").exists()


@pytest.mark.parametrize("flag", ["--families", "--family-weights"])
def test_an_empty_family_option_is_refused_not_read_as_the_default(flag: str, capsys,
                                                                   tmp_path: Path) -> None:
    # before, --families "" drew the four default families
    argv = ["profiles", "--out", str(tmp_path / "p.json"), "--n", "2", flag, ""]
    if flag == "--family-weights":
        argv += ["--families", "staircase"]
    rc, err = _cli(capsys, *argv)
    assert rc == 2 and "Traceback" not in err
    assert ("families must be a non-empty sequence" if flag == "--families"
            else "--family-weights: comma-separated numbers, got ''") in err, err
    assert not (tmp_path / "p.json").exists()


@pytest.mark.parametrize(("dataset_id", "names"), [
    ("bad id with spaces", "'bad id with spaces' is not a Minari dataset id"),
    ("regen/dp", "'regen/dp' is not a Minari dataset id: (NAMESPACE/)NAME-vVERSION"),
    ("regen/taken-v0", "dataset regen/taken-v0 already exists"),
])
def test_minari_id_is_checked_before_the_dataset_is_built(dataset_id: str, names: str,
                                                          tmp_path, capsys,
                                                          monkeypatch) -> None:
    pytest.importorskip("minari")
    root = tmp_path / "minari"
    (root / "regen" / "taken-v0").mkdir(parents=True)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    rc, err = _cli(capsys, "dataset", "--out", str(tmp_path / "d.npz"), "--episodes", "1",
                   "--minari", dataset_id)
    assert rc == 2 and "Traceback" not in err
    assert names in err, err
    assert not (tmp_path / "d.npz").exists()  # refused before the DP ran
    assert sorted(p.relative_to(root).as_posix() for p in root.rglob("*")) == [
        "regen", "regen/taken-v0"]  # and no empty ID/data folder left behind


def test_ppo_help_says_how_its_step_counts_are_rounded() -> None:
    from agents.ppo import PPOConfig
    from train.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    ppo = sub.choices["ppo"]  # type: ignore[index]
    helps = {a.dest: " ".join((a.help or "").split()) for a in ppo._actions}
    cfg = PPOConfig()
    assert (f"rounded up to whole rollouts of n_envs x n_steps (PPOConfig: {cfg.n_envs} x "
            f"{cfg.n_steps} = {cfg.n_envs * cfg.n_steps} steps), as SB3 does"
            in helps["timesteps"])
    assert (f"rounded down to a multiple of n_envs (PPOConfig: {cfg.n_envs})"
            in helps["checkpoint_every"])


def test_bench_refuses_counts_it_cannot_time_before_timing() -> None:
    from train.bench import run_bench

    for kwargs, names in (({"n_vec_steps": 1}, "n_vec_steps: must be an integer >= 2, got 1"),
                          ({"n_steps": 0}, "n_steps: must be an integer >= 1, got 0"),
                          ({"num_envs": 0}, "num_envs: must be an integer >= 1, got 0")):
        with pytest.raises(ValueError, match=_re(names)):
            run_bench(**kwargs, log=lambda _: None)


def test_debug_shows_the_traceback(files, tmp_path, capsys) -> None:
    with pytest.raises(ValueError, match="is not UTF-8"):
        main(["--debug", "evaluate", "--profiles", str(files["random_bytes"]), "--agents",
              "dp", "--out", str(tmp_path / "o")])


ENV_ROWS = [
    ({"initial_level": 2.5},
     "initial_level: must be an integer level in [0, 224], got 2.5 (float)"),
    ({"initial_level": True},
     "initial_level: must be an integer level in [0, 224], got True (bool)"),
    ({"initial_level": "3"},
     "initial_level: must be an integer level in [0, 224], got '3' (str)"),
    ({"initial_level": 225}, "initial_level: level 225 outside [0, 224]"),
    ({"profle": 2}, "unknown key(s) 'profle'; known: profile, initial_level"),
]


@pytest.mark.parametrize(("options", "names"), ENV_ROWS, ids=[str(r[0]) for r in ENV_ROWS])
def test_reset_options_are_checked(options: dict, names: str) -> None:
    env = gym.make(regen_env.ENV_ID)
    with pytest.raises(ValueError, match=f"options: {_re(names)}"):
        env.reset(options=options)
    assert env.reset(options={"initial_level": np.int64(3)})[1]["applied_level"] == 3


def test_vector_reset_checks_its_options_and_seeds() -> None:
    from regen_env.vector_env import RegenBrakingVectorEnv

    venv = RegenBrakingVectorEnv(num_envs=3)
    for options, names in ENV_ROWS:  # the single env's options, the same messages
        with pytest.raises(ValueError, match=f"options: {_re(names)}"):
            venv.reset(options=options)
    for seeds in ([1, 2], (1, 2, 3, 4)):
        with pytest.raises(ValueError, match="seed: a sequence of 3 seeds"):
            venv.reset(seed=seeds)
    venv.reset(seed=[1, 2, 3])


@pytest.mark.parametrize("action", ["x", "0.5", b"0.5", np.array(["0.5"]), None, True],
                         ids=["word", "numeral", "bytes", "array of str", "None", "bool"])
def test_box_action_that_is_not_a_number_is_named(action: object) -> None:
    # a numeral string was converted and applied before; None was called NaN
    env = gym.make(regen_env.ENV_ID, action_type="box")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action: a Box action must be a number in \\[-1, 1\\], "
                                         f"got {re.escape(repr(action))}"):
        env.step(action)


def test_a_box_action_may_be_any_real_number() -> None:
    from fractions import Fraction

    env = gym.make(regen_env.ENV_ID, action_type="box")
    env.reset(seed=0)
    env.step(Fraction(1, 2))  # a Real that NumPy keeps as an object: it was refused
    assert env.unwrapped._batch.applied[0] == 3  # the rate limit's 3 towards level 168


@pytest.mark.parametrize(("kwargs", "names"), [
    ({"params": {"vehicle.mass_kg": 1e30}}, "vehicle.mass_kg=1e+30 is outside the plausible"),
    ({"params": {"tire.long_stiffness_front_n": 1e-9}},
     "tire.long_stiffness_front_n=1e-09 is outside the plausible"),
    ({"n_levels": 2**62}, "n_levels: must be an integer in [2, 32767]"),
])
def test_implausible_parameters_are_refused(kwargs: dict, names: str) -> None:
    with pytest.raises(ValueError, match=_re(names)):
        EnvConfig(**kwargs)


@pytest.mark.parametrize(("path", "preset", "at", "past", "shown"), [
    ("vehicle.rolling_resistance_coeff", 0.01, 1e-6, 0.99999e-6, "[1e-06, 100]"),
    ("vehicle.rolling_resistance_coeff", 0.01, 100.0, 100.001, "[1e-06, 100]"),
    ("vehicle.cg_to_rear_axle_m", 1.07, 0.000107, 0.0001069, "[0.000107, 10700]"),
    ("vehicle.wheel_inertia_kg_m2", 0.563, 5630.0, 5630.1, "[5.63e-05, 5630]"),
])
def test_a_value_at_a_stated_plausible_bound_is_accepted(path: str, preset: float, at: float,
                                                         past: float, shown: str) -> None:
    # The stated bounds were refused where the product rounds past them: 1e-6 for the
    # preset's 0.01 (1e-6 / 0.01 is 9.999999999999999e-05), 0.000107 for 1.07.
    from regen_env.overrides import OutsideTestedRangeWarning

    section, name = path.split(".")
    assert getattr(getattr(EnvConfig().resolved_preset, section), name) == preset
    with pytest.warns(OutsideTestedRangeWarning):
        config = EnvConfig(params={path: at})
    assert getattr(getattr(config.resolved_preset, section), name) == at
    with pytest.raises(ValueError, match=_re(f"is outside the plausible range {shown}")):
        EnvConfig(params={path: past})


def test_parameters_far_from_the_preset_warn_by_name_once() -> None:
    from regen_env.overrides import OutsideTestedRangeWarning

    with pytest.warns(OutsideTestedRangeWarning, match="vehicle.mass_kg=200000 is more than "
                                                       "100 times") as caught:
        gym.make(regen_env.ENV_ID, params={"vehicle.mass_kg": 2e5}).reset(seed=0)
    assert len(caught) == 1  # the config's check and its model apply the overrides once


def test_garbage_policy_pt_is_named_without_torchs_advice(tmp_path: Path) -> None:
    from agents.network import PolicyConfig, make_policy
    from agents.policy import load_policy, save_policy

    env = EnvConfig()
    save_policy(make_policy(env, PolicyConfig()), tmp_path / "p", env, PolicyConfig())
    (tmp_path / "p" / "policy.pt").write_bytes(b"\x80\x04garbage, not a state dict")
    with pytest.raises(ValueError, match="policy.pt is not a PyTorch state dict") as info:
        load_policy(tmp_path / "p")
    assert "weights_only" not in str(info.value)
    (tmp_path / "p" / "policy.pt").unlink()
    with pytest.raises(ValueError, match="no policy.pt"):
        load_policy(tmp_path / "p")


def test_a_killed_writers_temporary_file_is_removed_by_the_next_write(tmp_path: Path) -> None:
    target = tmp_path / "demo.npz"
    stale = tmp_path / ".demo.npz.k1ll3d.tmp"  # what SIGKILL during a save leaves
    fresh = tmp_path / ".demo.npz.wr1t1ng.tmp"  # another writer, right now
    for p in (stale, fresh):
        p.write_bytes(b"half")
    old = time.time() - STALE_AFTER_S - 10
    os.utime(stale, (old, old))
    atomic_write_text(target, "done")
    assert target.read_text() == "done"
    assert not stale.exists() and fresh.exists()


def _re(text: str) -> str:
    import re

    return re.escape(text)


def _children(pid: int) -> set[int]:
    """PIDs whose parent is ``pid`` (Linux /proc)."""
    kids = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.add(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_dataset_workers_die_with_a_killed_parent(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "train.cli", "dataset", "--out",
                             str(tmp_path / "d.npz"), "--episodes", "4000", "--workers", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline, workers = time.time() + 120, set()
        while len(workers) < 2 and time.time() < deadline and proc.poll() is None:
            time.sleep(0.2)
            workers = {k for k in _children(proc.pid) if _alive(k)}
        assert len(workers) >= 2, "the pool's workers never started"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        deadline = time.time() + 30  # a worker still importing exits once it gets going
        while any(_alive(w) for w in workers) and time.time() < deadline:
            time.sleep(0.1)
        assert not any(_alive(w) for w in workers), "workers outlived their killed parent"
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not (tmp_path / "d.npz").exists()



def _pool_worker(pid: int) -> bool:
    """Whether ``pid`` is a spawned pool worker (not multiprocessing's resource tracker)."""
    try:
        return b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("after_s", [0.0, 4.0])
def test_ctrl_c_stops_a_pooled_dataset_with_one_line(tmp_path: Path, after_s: float) -> None:
    # a terminal's Ctrl-C goes to the whole process group: workers starting (0 s) or
    # running (4 s) must not print tracebacks or outlive it, and nothing is written
    import os
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "train.cli", "dataset", "--out",
                             str(tmp_path / "d.npz"), "--episodes", "4000", "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        deadline, workers = time.time() + 120, set()
        while len(workers) < 2 and time.time() < deadline and proc.poll() is None:
            time.sleep(0.05)
            workers = {k for k in _children(proc.pid) if _alive(k) and _pool_worker(k)}
        assert len(workers) >= 2, "the pool's workers never started"
        time.sleep(after_s)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    lines = err.decode().strip().splitlines()  # the progress bar's lines, then the message
    assert lines[-1] == "regen dataset: interrupted"
    assert not any("Traceback" in line or "Error" in line for line in lines)
    deadline = time.time() + 10
    while any(_alive(w) for w in workers) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "workers outlived the Ctrl-C"
    assert not (tmp_path / "d.npz").exists()

PPO_SCRIPT = """
import json, sys
from pathlib import Path
from agents.network import PolicyConfig
from agents.ppo import PPOConfig, finetune
from agents.selection import SelectionSplit
from regen_env.config import EnvConfig
out, resume, steps = Path(sys.argv[1]), sys.argv[2] == "resume", int(sys.argv[3])
env = EnvConfig(n_levels=31)
cfg = PPOConfig(total_timesteps=steps, n_envs=8, n_steps=32, batch_size=64, n_epochs=1,
                eval_every=256, checkpoint_every=256, value_warmup_steps=0)
_, report = finetune(None, env, PolicyConfig(), cfg, SelectionSplit.draw(env, 2, 7), out,
                     resume=resume, progress_bar=False)
print("REPORT", json.dumps({"history": [h[0] for h in report["history"]],
                            "timesteps": report["timesteps"]}))
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_ppo_killed_then_resumed_past_a_torn_checkpoint_keeps_its_history(
        tmp_path: Path) -> None:
    import json
    import signal
    import subprocess
    import sys

    from agents.ppo_checkpoints import checkpoint_steps, checkpoints

    script, out = tmp_path / "ppo.py", tmp_path / "run"
    script.write_text(PPO_SCRIPT)
    first = subprocess.Popen([sys.executable, str(script), str(out), "fresh", "1000000"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 180
        while len(checkpoints(out / "checkpoints")) < 4 and time.time() < deadline:
            time.sleep(0.2)
        first.send_signal(signal.SIGKILL)
        first.wait(10)
    finally:
        if first.poll() is None:
            first.kill()
    saved = checkpoints(out / "checkpoints")
    assert len(saved) >= 4, "no checkpoints before the kill"
    newest = saved[-1]
    newest.write_bytes(newest.read_bytes()[: newest.stat().st_size // 2])  # a torn write
    fallback = checkpoint_steps(saved[-2])
    again = subprocess.run([sys.executable, str(script), str(out), "resume",
                            str(fallback + 1024)], capture_output=True, text=True,
                           timeout=300, check=False)
    assert again.returncode == 0, again.stderr[-3000:]
    assert f"{newest.name} does not load" in again.stdout
    assert f"resume: from {saved[-2]} (step {fallback})" in again.stdout
    report = json.loads(again.stdout.split("REPORT", 1)[1])
    steps = report["history"]
    assert steps == sorted(set(steps))  # none lost twice, none duplicated
    assert min(steps) <= 256 and max(steps) > fallback  # before the kill, and after it
    assert report["timesteps"] >= fallback + 1024
    # resuming where no checkpoint exists says so and starts at step 0
    fresh = subprocess.run([sys.executable, str(script), str(tmp_path / "new"), "resume",
                            "512"], capture_output=True, text=True, timeout=300, check=False)
    assert fresh.returncode == 0, fresh.stderr[-3000:]
    assert "resume: no checkpoint in" in fresh.stdout and "starting from step 0" in fresh.stdout


def test_a_ctrl_c_wrapped_by_numba_still_reads_as_an_interruption() -> None:
    # a KeyboardInterrupt inside compiled code surfaces as a SystemError (1 in ~13 Ctrl-Cs
    # during the DP): it must exit 130 with one line, not as a crash
    from train.cli_errors import interrupted

    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as inner:
            raise SystemError("CPUDispatcher(<function backward>) returned a result with an "
                              "exception set") from inner
    except SystemError as exc:
        assert interrupted(exc)
    assert not interrupted(SystemError("a real one"))


@pytest.mark.parametrize(("missing", "command"), [
    ("tqdm", ["reproduce", "--no-figures"]),
    ("torch", ["evaluate", "--profiles", "PROFILES", "--agents", "fixed_beta", "--no-figures"]),
])
def test_a_missing_optional_dependency_names_its_extra(tmp_path: Path, missing: str,
                                                      command: list[str]) -> None:
    # the base install (numpy, numba, gymnasium) has the `regen` script but not [train]
    import subprocess
    import sys

    from regen_env.profiles import paper_profile, save_profiles

    save_profiles(tmp_path / "p.json", [paper_profile(1)])
    argv = [str(tmp_path / "p.json") if a == "PROFILES" else a for a in command]
    argv += ["--out", str(tmp_path / "out")]
    code = (f"import sys; sys.modules[{missing!r}] = None; from train.cli import main; "
            f"sys.exit(main({argv!r}))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines()[-1] == (
        f"regen {command[0]}: error: needs {missing}: pip install 'regen-env[train]'")
    assert "Traceback" not in run.stderr


def test_a_resumed_ppo_run_reports_the_start_of_the_run(tmp_path: Path) -> None:
    # the start's score is the first run's: a resume used to score the checkpoint it
    # resumed from as the "start" (`ppo_scratch: best 78.40 % (start 79.43 %)`)
    from agents.network import PolicyConfig
    from agents.ppo import PPOConfig, finetune
    from agents.selection import SelectionSplit
    from regen_env.config import EnvConfig

    env = EnvConfig(n_levels=31)
    split = SelectionSplit.draw(env, 2, 7)

    def run(steps: int, resume: bool) -> dict:
        cfg = PPOConfig(total_timesteps=steps, n_envs=8, n_steps=32, batch_size=64,
                        n_epochs=1, eval_every=256, checkpoint_every=256, value_warmup_steps=0)
        return finetune(None, env, PolicyConfig(), cfg, split, tmp_path, resume=resume,
                        progress_bar=False)[1]

    first, resumed = run(512, False), run(1024, True)
    assert resumed["timesteps"] > first["timesteps"]
    assert resumed["start_validation"] == first["start_validation"]
    assert resumed["history"][:len(first["history"])] == first["history"]


# --- the one level check (regen_env.levels.check_level), behind every caller ----------------

@pytest.mark.parametrize(("level", "message"), [
    (225, "what: level 225 outside [0, 224]"), (-1, "what: level -1 outside [0, 224]"),
    (np.int64(300), "what: level 300 outside [0, 224]"),
    (True, "what: must be an integer level in [0, 224], got True (bool)"),
    (np.bool_(False), "what: must be an integer level in [0, 224], got np.False_ (bool)"),
    (3.0, "what: must be an integer level in [0, 224], got 3.0 (float)")])
def test_check_level_refuses_with_its_caller_named(level: object, message: str) -> None:
    with pytest.raises(ValueError, match=_re(message)):
        check_level(level, 225, "what")


def test_check_level_accepts_python_and_numpy_integers_at_the_edges() -> None:
    for level in (0, 224, np.int64(0), np.int32(224), np.uint8(7)):
        out = check_level(level, 225, "what")
        assert type(out) is int and out == int(level)


def test_check_level_array_names_the_first_sub_env_out_of_range() -> None:
    ok = np.array([0, 224, 7])
    assert check_level_array(ok, 225, "what") is ok
    assert check_level_array(np.zeros(0, np.int64), 225, "what").size == 0
    for bad, n_levels, message in (
            (np.array([3, 225, -1]), 225, "what: sub-env 1: level 225 outside [0, 224]"),
            (np.array([5, 0, -2]), 225, "what: sub-env 2: level -2 outside [0, 224]"),
            (np.array([2, 2], np.uint8), 2, "what: sub-env 0: level 2 outside [0, 1]")):
        with pytest.raises(ValueError, match=_re(message)):
            check_level_array(bad, n_levels, "what")
