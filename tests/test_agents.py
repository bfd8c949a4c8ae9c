"""The agent interface, PPO fine-tuning, `regen train` and `regen evaluate` end to end."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from agent_helpers import ENV, ENV_KWARGS

from agents.base import AGENT_NAMES, GUARDED, LEARNED, ROLLOUT, make_agent, run_episode
from agents.dataset import (
    load_dataset,
)
from agents.policy import (
    BCConfig,
    checkpoint_env,
    coding_for,
    load_policy,
    make_policy,
    policy_config,
)
from agents.ppo import AnchoredPPO, PPOConfig, finetune
from agents.selection import SelectionScore, SelectionSplit
from regen_env.config import EnvConfig
from regen_env.env import RegenBrakingEnv
from regen_env.profiles import random_profiles, save_profiles
from train.figures import trace_profiles
from train.schema import validate_results


# --- agents + evaluate -----------------------------------------------------------------------
def test_every_baseline_agent_runs_and_dp_is_best() -> None:
    env = RegenBrakingEnv(**ENV_KWARGS)
    free = RegenBrakingEnv(max_level_step=None)
    prof = random_profiles(3, 5)[2]
    scores = {}
    for name in AGENT_NAMES:
        if name.removesuffix("_guarded").removesuffix("_rollout").removesuffix(
                "_refined") in LEARNED:
            with pytest.raises(ValueError, match="--models"):
                make_agent(name)
            continue
        agent = make_agent(name)
        scores[name] = run_episode(env if agent.rate_limited else free, prof,
                                   agent)[0]["battery_kj"]
    for name, kj in scores.items():
        if name != "fixed_beta_free":  # it has no limit
            assert kj <= scores["dp"] * (1 + 2e-3), name
    for name in GUARDED:  # the guard, under the rate limit, at or above fixed beta
        if name in scores:
            assert scores[name] >= scores["fixed_beta"], name
    with pytest.raises(ValueError, match="unknown"):
        make_agent("nope")


def test_max_front_ramps_as_fast_as_the_limit_allows() -> None:
    prof = random_profiles(3, 5)[2]
    agent = make_agent("max_front")
    limited = run_episode(RegenBrakingEnv(**ENV_KWARGS), prof, agent)[0]["levels"]
    assert limited == [min(3 * (k + 1), 224) for k in range(len(limited))]
    free = run_episode(RegenBrakingEnv(max_level_step=None), prof, agent)[0]["levels"]
    assert free == [224] * len(free)


def _run_cli(*args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "train.cli", *args], capture_output=True,
                          text=True, timeout=timeout, check=False)


CITY_KMH = (0, 20, 40, 50, 50, 45, 35, 20, 8, 0, 0, 15, 30, 30, 22, 12, 0)
"""A short speed trace with two braking events (tests/test_cycles.py's)."""


def write_city_cycle(folder: Path) -> Path:
    """CITY_KMH as a speed-trace CSV, one sample a second."""
    path = folder / "city.csv"
    path.write_text("t_s,speed_kmh\n" + "".join(f"{i},{v}\n" for i, v in enumerate(CITY_KMH)))
    return path


@pytest.fixture(scope="module")
def tiny_training(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("train")
    city = write_city_cycle(out)
    proc = _run_cli("train", "--out", str(out), "--config", "configs/tiny.yaml",
                    "--demo-cycle", str(city))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_train_learns_from_the_drive_cycle_events_it_is_given(tiny_training: Path) -> None:
    from regen_env.params import get_preset
    from regen_env.profiles.cycles import cycle_profiles, load_speed_trace

    report = json.loads((tiny_training / "report.json").read_text())
    events = cycle_profiles(load_speed_trace(tiny_training / "city.csv"), get_preset("paper"))
    assert report["dataset"]["cycle_events"] == len(events) == 2
    demos = load_dataset(tiny_training / "dataset.npz")
    assert demos.n_episodes == 16 + 2  # configs/tiny.yaml's dataset_episodes, then the events
    assert [p.name for p in demos.extra_profiles] == ["city_0", "city_1"]
    assert [p.name for p in demos.profiles()[-2:]] == ["city_0", "city_1"]
    assert json.loads((tiny_training / "config.json").read_text())["demo_cycles"] == [
        str(tiny_training / "city.csv")]
    # a resumed run with other cycle events is refused, naming the setting
    proc = _run_cli("train", "--out", str(tiny_training), "--config", "configs/tiny.yaml",
                    "--resume")
    assert proc.returncode != 0 and "other settings (demo_cycles: " in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_resumed_train_keeps_the_bc_its_ppo_checkpoints_started_from(
        tiny_training: Path, tmp_path: Path) -> None:
    # --resume used to train BC again: PPO went on from checkpoints of the old BC, and a BC
    # that came out otherwise (seen in 3 of ~30 tiny runs) was saved beside them
    import shutil

    out = tmp_path / "run"
    shutil.copytree(tiny_training, out)
    before = (out / "bc" / "policy.pt").read_bytes()
    city = out / "city.csv"
    config = json.loads((out / "config.json").read_text())
    config["demo_cycles"] = [str(city)]
    (out / "config.json").write_text(json.dumps(config))
    proc = _run_cli("train", "--out", str(out), "--config", "configs/tiny.yaml",
                    "--demo-cycle", str(city), "--resume")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"BC: resumed from {out / 'bc'}" in proc.stdout
    assert (out / "bc" / "policy.pt").read_bytes() == before
    report = json.loads((out / "report.json").read_text())
    assert report["bc"]["accuracy"] == json.loads(
        (tiny_training / "report.json").read_text())["bc"]["accuracy"]


def test_dataset_command_takes_drive_cycle_events(tmp_path: Path) -> None:
    city = write_city_cycle(tmp_path)
    proc = _run_cli("dataset", "--out", str(tmp_path / "d.npz"), "--episodes", "2",
                    "--workers", "1", "--demo-cycle", str(city))
    assert proc.returncode == 0, proc.stderr[-2000:]
    demos = load_dataset(tmp_path / "d.npz")
    assert demos.n_episodes == 4
    assert [p.name for p in demos.profiles()[2:]] == ["city_0", "city_1"]


def test_train_refuses_a_bad_demo_cycle_by_name(tmp_path: Path) -> None:
    proc = _run_cli("train", "--out", str(tmp_path / "o"), "--config", "configs/tiny.yaml",
                    "--demo-cycle", str(tmp_path / "missing.csv"))
    assert proc.returncode != 0 and "missing.csv" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()  # nothing written before the cycles are read
    flat = tmp_path / "flat.csv"
    flat.write_text("t_s,speed_mps\n0,10\n1,10\n2,10\n")
    proc = _run_cli("train", "--out", str(tmp_path / "o"), "--config", "configs/tiny.yaml",
                    "--demo-cycle", str(flat))
    assert proc.returncode != 0 and "no braking event" in proc.stderr
    assert not (tmp_path / "o" / "dataset.npz").exists()
    proc = _run_cli("train", "--out", str(tmp_path / "o"), "--config", "configs/tiny.yaml",
                    "--demo-cycle", str(flat), "--demo-cycle", str(flat))
    assert proc.returncode != 0 and "each cycle once" in proc.stderr


def test_train_writes_models_and_ppo_never_ends_below_bc(tiny_training: Path) -> None:
    report = json.loads((tiny_training / "report.json").read_text())
    for name in ("bc", "ppo", "ppo_scratch"):
        assert (tiny_training / name / "policy.pt").exists()
    # the kept checkpoint follows the rule: a later score replaces the best only if its
    # worst family is PPOConfig.min_gain higher; the saved weights score exactly that
    best = SelectionScore.from_dict(report["ppo"]["start_validation"])
    for _, entry in report["ppo"]["history"]:
        score = SelectionScore.from_dict(entry)
        best = score if score.beats(best, PPOConfig().min_gain) else best
    assert report["ppo"]["best_validation"] == best.to_dict()
    policy, meta = load_policy(tiny_training / "ppo")
    env = checkpoint_env(meta)
    validation = SelectionSplit.draw(env, 4, 2000)  # configs/tiny.yaml: 4, validation seed
    again = validation.score(policy, coding_for(env, policy_config(meta)))
    assert again.mean_kj == pytest.approx(report["ppo"]["best_validation_kj"], rel=1e-9)
    assert again.worst_family_pct == pytest.approx(best.worst_family_pct, rel=1e-9)
    # under the rate limit: one DAgger round, no off-path labels, level-change actions
    assert (report["bc"]["dagger_rounds"], report["bc"]["off_path_weight"]) == (1, 0.0)
    assert report["bc"]["delta_actions"] and len(report["bc"]["selection"]) == 2
    assert list((tiny_training / "ppo_run" / "checkpoints").glob("ppo_*_steps.zip"))
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(next((tiny_training / "ppo_run" / "tb").iterdir())))
    tags = set(events.Reload().Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "train/anchor_kl", "eval/validation_battery_kj"} <= tags
    # episode returns are logged in kJ, not in the critic's scaled units
    assert np.mean([e.value for e in events.Scalars("rollout/ep_rew_mean")]) > 20.0


def test_anchored_ppo_copies_the_installed_maskable_ppo_train() -> None:
    # AnchoredPPO.train is MaskablePPO.train with the anchor term added: when sb3-contrib's
    # own changes, the copy must be brought up to date (and this hash with it).
    import hashlib
    import inspect

    from sb3_contrib import MaskablePPO

    from agents.ppo import UPSTREAM_TRAIN_SHA256

    source = inspect.getsource(MaskablePPO.train)
    assert hashlib.sha256(source.encode()).hexdigest() == UPSTREAM_TRAIN_SHA256


def _kl_to(reference, policy, obs: np.ndarray, masks: np.ndarray) -> float:
    with torch.no_grad():
        p = reference.get_distribution(torch.as_tensor(obs), action_masks=masks).distribution
        q = policy.get_distribution(torch.as_tensor(obs), action_masks=masks).distribution
        log_ratio = torch.log_softmax(p.logits, 1) - torch.log_softmax(q.logits, 1)
        return float(torch.where(p.probs > 0, p.probs * log_ratio, 0.0).sum(1).mean())


def test_anchor_term_keeps_ppo_near_bc(dataset: Path, bc, tmp_path: Path) -> None:
    """Same aggressive PPO run with and without the KL term to the frozen BC policy: the
    anchored one ends much closer to BC; the term is 0 at the start and is not saved."""
    policy, _, _ = bc
    demos = load_dataset(dataset)
    pconf = BCConfig().policy
    masks = coding_for(ENV, pconf).masks(demos.obs)
    kl = {}
    for coef in (0.0, 30.0):
        cfg = PPOConfig(total_timesteps=4096, n_envs=8, n_steps=64, batch_size=128,
                        n_epochs=4, learning_rate=3e-3, clip_range=0.3, target_kl=None,
                        value_warmup_steps=0, eval_every=10**9, checkpoint_every=10**9,
                        anchor_coef=coef, min_gain=-1.0)  # -1: return the final policy
        state, _ = finetune(policy.state_dict(), ENV, pconf, cfg,
                            SelectionSplit.draw(ENV, 1, 7), tmp_path / str(coef),
                            progress_bar=False)
        tuned = make_policy(ENV, pconf)
        tuned.load_state_dict(state)
        kl[coef] = _kl_to(policy, tuned, demos.obs, masks)
    assert kl[30.0] < 0.5 * kl[0.0], kl
    ckpt = next((tmp_path / "30.0" / "checkpoints").glob("ppo_*_steps.zip"))
    model = AnchoredPPO.load(ckpt)
    assert model.anchor is None  # the checkpoint does not carry the anchor
    model.anchor = copy.deepcopy(model.policy)
    obs = torch.as_tensor(demos.obs[:64])
    assert model.anchor_kl(obs, torch.as_tensor(masks[:64])).item() == pytest.approx(0, abs=1e-6)


def test_ppo_trains_without_distribution_checks_to_the_same_weights(
        bc, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import contextlib

    from torch.distributions import Distribution

    import agents.ppo

    policy, _, _ = bc
    pconf = BCConfig().policy
    cfg = PPOConfig(total_timesteps=1024, n_envs=8, n_steps=64, batch_size=128, n_epochs=2,
                    learning_rate=3e-3, value_warmup_steps=0, eval_every=512,
                    checkpoint_every=10**9, min_gain=-1.0)  # -1: return the final policy
    checks_seen: list[bool] = []
    train = AnchoredPPO.train

    def spy(self: AnchoredPPO) -> None:
        checks_seen.append(Distribution._validate_args)
        train(self)

    monkeypatch.setattr(AnchoredPPO, "train", spy)
    split = SelectionSplit.draw(ENV, 1, 7)
    runs = []
    for name in ("off", "on"):
        if name == "on":  # torch's checks left on: they must change no number
            monkeypatch.setattr(agents.ppo, "distribution_checks_off", contextlib.nullcontext)
        Distribution.set_default_validate_args(True)
        checks_seen.clear()
        state, report = finetune(policy.state_dict(), ENV, pconf, cfg, split,
                                 tmp_path / name, progress_bar=False)
        assert checks_seen and set(checks_seen) == {name == "on"}
        assert Distribution._validate_args  # restored after the run
        runs.append((state, report["history"]))
    (off, history_off), (on, history_on) = runs
    assert history_off == history_on and len(history_off) >= 2
    assert all(torch.equal(off[k], on[k]) for k in on)
    assert not all(torch.equal(off[k], policy.state_dict()[k]) for k in off)  # it learnt


def test_ppo_resume_continues_from_the_checkpoint(tiny_training: Path, tmp_path: Path) -> None:
    out = tmp_path / "ppo"
    first = _run_cli("ppo", "--init", str(tiny_training / "bc"), "--out", str(out),
                     "--timesteps", "2048", "--validation-episodes", "2")
    assert first.returncode == 0, first.stderr[-3000:]
    steps_1 = json.loads((out / "policy.json").read_text())["report"]["timesteps"]
    again = _run_cli("ppo", "--init", str(tiny_training / "bc"), "--out", str(out),
                     "--timesteps", "4096", "--validation-episodes", "2", "--resume")
    assert again.returncode == 0, again.stderr[-3000:]
    report_2 = json.loads((out / "policy.json").read_text())["report"]
    steps_2 = report_2["timesteps"]
    assert steps_1 >= 2048 and steps_2 >= 4096
    # the fallback after a resume is still the BC policy, not the resumed checkpoint
    bc_kj = json.loads(first.stdout.strip().splitlines()[-1])["start_validation_kj"]
    assert report_2["start_validation_kj"] == pytest.approx(bc_kj, rel=1e-12)
    # resumed: the last checkpoint of the first run is still the oldest one there
    ckpts = sorted(int(p.stem.split("_")[-2]) for p in (out / "run" / "checkpoints").glob(
        "ppo_*_steps.zip"))
    assert ckpts[0] <= steps_1 < ckpts[-1]


def test_trace_profiles_are_the_first_and_the_learned_agents_worst() -> None:
    def prof(name: str, bc_kj: float) -> dict:
        return {"name": name, "agents": {"dp": {"battery_kj": 10.0},
                                         "bc": {"battery_kj": bc_kj}}}

    results = {"profiles": [prof("a", 9.0), prof("b", 9.9), prof("c", 5.0), prof("d", 8.0)]}
    assert trace_profiles(results, 3) == ["a", "c", "d"]
    for p in results["profiles"]:
        del p["agents"]["bc"]
    assert trace_profiles(results, 3) == ["a", "b", "c"]  # no learned agent: the first ones


def test_evaluate_end_to_end_on_two_profiles(tiny_training: Path, tmp_path: Path) -> None:
    profiles = tmp_path / "two.json"
    save_profiles(profiles, random_profiles(2, 3000))
    out = tmp_path / "eval"
    proc = _run_cli("evaluate", "--profiles", str(profiles), "--agents",
                    "dp,fixed_beta,fixed_beta_free,greedy,bc,ppo,ppo_rollout,ppo_rollout_guarded",
                    "--models",
                    str(tiny_training), "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads((out / "results.json").read_text())
    validate_results(data)
    assert len(data["profiles"]) == 2
    assert set(data["summary"]) == {"dp", "fixed_beta", "fixed_beta_free", "greedy", "bc",
                                    "ppo", "ppo_rollout", "ppo_rollout_guarded"}
    assert set(ROLLOUT) == {"bc_rollout", "ppo_rollout"}
    assert data["summary"]["dp"]["pct_of_dp_min"] == pytest.approx(100.0)
    assert (out / "energy_pct_of_dp.png").exists() and (out / "energy_kj.png").exists()
    assert len(list(out.glob("*_levels.png"))) == 2
    assert "DP gain captured" in proc.stdout
    # Grouped by the generator's family field; the figure of the groups is drawn.
    drawn = [p.family for p in random_profiles(2, 3000)]
    assert [p["family"] for p in data["profiles"]] == drawn
    assert set(data["families"]) == set(drawn)
    assert (out / "family_pct_of_dp.png").exists()


def test_evaluate_rerun_replaces_its_own_stale_figures_only(tmp_path: Path) -> None:
    from train.evaluate import evaluate
    from train.figure_format import FIGURES_MANIFEST

    out = tmp_path / "eval"
    first, second = tmp_path / "first.json", tmp_path / "second.json"
    save_profiles(first, random_profiles(3, 3000))
    save_profiles(second, random_profiles(2, 3100))
    evaluate(first, ["dp", "fixed_beta"], out, log=lambda _: None)
    old = {p.name for p in out.glob("*_levels.png")}
    assert len(old) == 3
    (out / "mine.png").write_bytes(b"a user's own file")
    outside = tmp_path / "outside.png"
    outside.write_bytes(b"x")
    listed = json.loads((out / FIGURES_MANIFEST).read_text())
    (out / FIGURES_MANIFEST).write_text(json.dumps([*listed, "../outside.png"]))
    evaluate(second, ["dp", "fixed_beta"], out, log=lambda _: None)
    new = {p.name for p in out.glob("*_levels.png")}
    assert len(new) == 2 and not new & old  # the first run's traces are gone
    assert (out / "mine.png").exists() and outside.exists()  # nothing it did not write
    assert set(json.loads((out / FIGURES_MANIFEST).read_text())) == new | {
        "energy_pct_of_dp.png", "energy_kj.png", "family_pct_of_dp.png"}
    # a rerun without figures leaves none of them beside results they do not show (they
    # stayed, with their manifest, until 2026-12-25)
    evaluate(first, ["dp", "fixed_beta"], out, figures=False, log=lambda _: None)
    assert sorted(p.name for p in out.iterdir()) == ["mine.png", "results.json", "traces.json"]


def test_evaluate_rejects_bad_input_cleanly(tiny_training: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "x", "t_s": [0, 1, 1], "pedal_mm": [0, 1, 2]}))
    proc = _run_cli("evaluate", "--profiles", str(bad), "--agents", "dp", "--out",
                    str(tmp_path / "o"))
    assert proc.returncode == 2 and "bad.json" in proc.stderr and "t_s" in proc.stderr
    proc = _run_cli("evaluate", "--profiles", str(bad), "--agents", "bc", "--out",
                    str(tmp_path / "o"), "--no-rate-limit", "--models", str(tiny_training))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    two = tmp_path / "ok.json"
    save_profiles(two, random_profiles(1, 3000))
    proc = _run_cli("evaluate", "--profiles", str(two), "--agents", "bc", "--out",
                    str(tmp_path / "o"), "--no-rate-limit", "--models", str(tiny_training))
    assert proc.returncode == 2 and "max_level_step" in proc.stderr
    # the forecast refiner has no rate-limit version: refused, pointing to the arbiter
    proc = _run_cli("evaluate", "--profiles", str(two), "--agents", "bc_refined", "--out",
                    str(tmp_path / "o"), "--models", str(tiny_training))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "without a rate limit" in proc.stderr and "bc_rollout" in proc.stderr
    # trained on the paper car, evaluated on a heavier one: refused, naming the parameter
    proc = _run_cli("evaluate", "--profiles", str(two), "--agents", "dp,bc", "--out",
                    str(tmp_path / "o"), "--models", str(tiny_training),
                    "--param", "vehicle.mass_kg=1800")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "params.vehicle.mass_kg: None vs 1800" in proc.stderr
    proc = _run_cli("evaluate", "--profiles", str(two), "--agents", "dp", "--out",
                    str(tmp_path / "o"), "--param", "vehicle.mas_kg=1800")
    assert proc.returncode == 2 and "vehicle.mas_kg" in proc.stderr
    proc = _run_cli("evaluate", "--profiles", str(two), "--agents", "dp", "--out",
                    str(tmp_path / "o"), "--param", "vehicle.mass_kg")
    assert proc.returncode == 2 and "PATH=VALUE" in proc.stderr


def test_cli_env_options_reach_every_command(tmp_path: Path) -> None:
    # --preset and --param set the env of reproduce, dataset and evaluate (train: the config)
    from train.cli import build_parser
    from train.cli_options import env_from_args

    for cmd in (["reproduce", "--out", "o"], ["dataset", "--out", "d.npz"],
                ["evaluate", "--profiles", "p.json", "--out", "o"], ["train", "--out", "o"]):
        args = build_parser().parse_args([*cmd, "--preset", "paper_uncapped", "--param",
                                          "vehicle.mass_kg=1800", "--param",
                                          "front_motor.efficiency_map_file=x.csv",
                                          "--no-rate-limit"])
        env = env_from_args(args, EnvConfig(params={"vehicle.mass_kg": 1700.0}))
        assert env.preset == "paper_uncapped" and env.max_level_step is None
        assert env.params == {"vehicle.mass_kg": 1800, "front_motor.efficiency_map_file":
                              "x.csv"}
    assert env_from_args(build_parser().parse_args(["reproduce", "--out", "o"])) == EnvConfig()


def test_a_policy_for_another_car_is_refused_naming_the_parameter(bc) -> None:
    _, _, path = bc
    heavy = ENV.replace(params={"vehicle.mass_kg": 1800.0})
    with pytest.raises(ValueError, match=re.escape("params.vehicle.mass_kg: None vs 1800.0")):
        load_policy(path, heavy)
    from train.evaluate import _check_models

    agent = make_agent("bc", Path(path).parent)
    _check_models([agent], ENV, "models")  # the same car: accepted
    with pytest.raises(ValueError, match=r"agent 'bc'.*params\.vehicle\.mass_kg"):
        _check_models([agent], heavy, "models")


def test_summary_table_by_hand() -> None:
    from train.evaluate import summary_table
    from train.reproduce import summarize

    def agent(kj: float) -> dict:
        return {"battery_kj": kj, "friction_kj": 0.0, "ledger": {}, "levels": [0]}

    profiles = [{"name": "a", "agents": {"dp": agent(10.0), "fixed_beta": agent(8.0),
                                         "x": agent(9.0)}},
                {"name": "b", "agents": {"dp": agent(20.0), "fixed_beta": agent(18.0),
                                         "x": agent(17.0)}}]
    table = summary_table({"profiles": profiles, "summary": summarize(profiles)})
    row = next(line.split() for line in table.splitlines() if line.split()[0] == "x")
    # mean 13 kJ; 90 % and 85 % of DP; (26 - 26) / (30 - 26) = 0 % of the DP's gain; one
    # profile below fixed beta
    assert row == ["x", "13.00", "87.50", "85.00", "0.0", "1"]


def test_summary_table_without_the_dp_has_no_nan() -> None:
    # no DP run: no % of the DP and no DP gain; the cells say so instead of "nan"
    from train.evaluate import summary_table
    from train.reproduce import summarize

    def agent(kj: float) -> dict:
        return {"battery_kj": kj, "friction_kj": 0.0, "ledger": {}, "levels": [0]}

    profiles = [{"name": "a", "agents": {"fixed_beta": agent(8.0), "x": agent(9.0)}}]
    table = summary_table({"profiles": profiles, "summary": summarize(profiles)})
    row = next(line.split() for line in table.splitlines() if line.split()[0] == "x")
    assert row == ["x", "9.00", "-", "-", "-", "0"]
