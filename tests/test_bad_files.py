"""Files that parse but are not what they claim, names that would escape a folder, writes
that must be whole or absent, and values that would not survive their JSON form.

Each case is refused with a ValueError that names the file or the field (docs/contracts.md,
"Interruptions" and what is validated).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import regen_env
from agents.checkpoints import load_policy, save_policy
from agents.dataset import load_dataset
from agents.network import PolicyConfig, make_policy
from regen_env.config import EnvConfig
from regen_env.motor_map import EfficiencyMap, load_efficiency_map, save_efficiency_map
from regen_env.profiles import Profile
from train.evaluate import evaluate
from train.pipeline import load_config, record_demonstrations, run_training
from train.schema import validate_results

ENV = EnvConfig(n_levels=9)


@pytest.fixture(scope="module")
def saved_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("policy")
    save_policy(make_policy(ENV, PolicyConfig()), d, ENV, PolicyConfig())
    return d


def _with_meta(src: Path, dst: Path, change: Any) -> Path:
    """A copy of the policy folder whose policy.json is ``change(meta)``."""
    dst.mkdir()
    (dst / "policy.pt").write_bytes((src / "policy.pt").read_bytes())
    meta = json.loads((src / "policy.json").read_text())
    (dst / "policy.json").write_text(json.dumps(change(meta)))
    return dst


def _drop(key: str) -> Any:
    return lambda m: {k: v for k, v in m.items() if k != key}


@pytest.mark.parametrize("change, message", [
    (lambda m: [], "policy.json is not a JSON object"),
    (_drop("policy"), "policy.json has no network layout"),
    (lambda m: m | {"policy": [1]}, "policy.json has no network layout"),
    (lambda m: m | {"policy": {"hidden": "ab", "delta_actions": True}}, "no network layout"),
    (lambda m: m | {"policy": m["policy"] | {"delta_actions": 1}}, "no network layout"),
    (_drop("env"), "policy.json has no env entry"),
    (lambda m: m | {"env": m["env"] | {"n_levels": 1}}, r"env: n_levels: must be"),
], ids=["list", "no policy", "policy list", "hidden str", "delta int", "no env", "bad env"])
def test_a_policy_json_of_the_wrong_shape_is_refused_naming_the_folder(
        saved_policy: Path, tmp_path: Path, change: Any, message: str) -> None:
    bad = _with_meta(saved_policy, tmp_path / "bad", change)
    with pytest.raises(ValueError, match=f"policy {bad}: .*{message}"):
        load_policy(bad)
    load_policy(saved_policy)  # the original loads


def test_a_policy_killed_between_its_two_files_does_not_load(
        saved_policy: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # save_policy removes the old policy.json first: a writer killed after the new weights
    # leaves a folder without metadata, never new weights under old metadata
    d = tmp_path / "p"
    d.mkdir()
    for name in ("policy.pt", "policy.json"):
        (d / name).write_bytes((saved_policy / name).read_bytes())

    def killed(*args: Any) -> None:
        raise KeyboardInterrupt  # as a kill after policy.pt's rename
    monkeypatch.setattr("agents.checkpoints.atomic_write_text", killed)
    with pytest.raises(KeyboardInterrupt):
        save_policy(make_policy(ENV, PolicyConfig()), d, ENV, PolicyConfig())
    with pytest.raises(ValueError, match="no readable policy.json"):
        load_policy(d)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cfg = dataclasses.replace(load_config("configs/tiny.yaml"), dataset_episodes=2,
                              train_seed=3)
    return record_demonstrations(tmp_path_factory.mktemp("ds") / "dataset.npz", cfg, [])


def _with_header(src: Path, dst: Path, change: Any) -> Path:
    with np.load(src, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["header"] = np.array(json.dumps(change(json.loads(str(arrays["header"])))))
    np.savez_compressed(dst, **arrays)
    return dst


@pytest.mark.parametrize("change, message", [
    (lambda h: [1], "not a regen demonstrations file"),
    (_drop("env"), "header without a valid env"),
    (_drop("augment_per_stage"), "header without a valid augment_per_stage"),
    (lambda h: h | {"augment_per_stage": "2"}, "header without a valid augment_per_stage"),
    (lambda h: h | {"profile_seed": 1.5}, "profile_seed is not an integer"),
    (lambda h: h | {"env": h["env"] | {"max_level_step": -1}}, "env: max_level_step"),
], ids=["list", "no env", "no augment", "augment str", "seed float", "bad env"])
def test_a_dataset_header_of_the_wrong_shape_is_refused_naming_the_file(
        dataset: Path, tmp_path: Path, change: Any, message: str) -> None:
    # the header is outside the arrays' checksum: its shape is checked on its own
    bad = _with_header(dataset, tmp_path / "bad.npz", change)
    with pytest.raises(ValueError, match=f"dataset {bad}: .*{message}"):
        load_dataset(bad)
    assert load_dataset(dataset).profile_seed == 3


def test_a_resumed_run_refuses_a_dataset_the_config_would_not_record(dataset: Path,
                                                                      tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "dataset.npz").write_bytes(dataset.read_bytes())
    base = load_config("configs/tiny.yaml")
    for changes, message in (({"dataset_episodes": 3, "train_seed": 3}, "2 random episodes "
                              "of seed 3, the config asks for 3 of seed 3"),
                             ({"dataset_episodes": 2, "train_seed": 7}, "asks for 2 of seed 7"),
                             ({"dataset_episodes": 2, "train_seed": 3,
                               "env": base.env.replace(profile={"random": {"mu": [0.3, 0.6]}})},
                              "from another generator")):
        with pytest.raises(ValueError, match=message):
            run_training(out, dataclasses.replace(base, **changes), resume=True)
        assert not (out / "config.json").exists()  # a refused run writes nothing


def test_an_efficiency_map_is_written_whole_or_not_at_all(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    # a CSV cut at a line boundary would load as a smaller valid map
    emap = EfficiencyMap(np.array([0.0, 100.0, 200.0]), np.array([0.0, 50.0]),
                         np.array([[0.8, 0.85], [0.9, 0.92], [0.88, 0.9]]))
    smaller = EfficiencyMap(emap.speed_rad_s[:2], emap.torque_nm, emap.efficiency[:2])

    def killed(*args: Any) -> None:
        raise KeyboardInterrupt  # the writer dies before its rename
    for name in ("map.csv", "map.npz"):
        path = tmp_path / name
        save_efficiency_map(emap, path)
        with monkeypatch.context() as patch:
            patch.setattr("regen_env.atomic.os.replace", killed)
            with pytest.raises(KeyboardInterrupt):
                save_efficiency_map(smaller, path)
        np.testing.assert_array_equal(load_efficiency_map(path).efficiency, emap.efficiency)
        assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


@pytest.mark.parametrize("name", ["../escaped", "sub/x", "a\\b", "..", ".", "tab\tname"])
def test_a_profile_name_that_is_not_a_file_name_is_refused(name: str) -> None:
    with pytest.raises(ValueError, match="profile: name must not contain"):
        Profile(name, np.array([0.0, 1.0]), np.array([0.0, 10.0]))


def test_repeated_profile_names_are_refused_before_any_work(tmp_path: Path) -> None:
    one = {"name": "a", "t_s": [0, 2], "pedal_mm": [0, 20]}
    path = tmp_path / "dup.json"
    path.write_text(json.dumps([one, one | {"pedal_mm": [0, 30]}]))
    with pytest.raises(ValueError, match=r"profile names in .*dup\.json: a given more than once"):
        evaluate(path, ["fixed_beta"], tmp_path / "out", figures=False)
    assert not (tmp_path / "out" / "results.json").exists()


def test_a_profile_whose_pedal_never_brakes_is_refused_before_any_work(tmp_path: Path
                                                                      ) -> None:
    # the DP stores 0 kJ on it: "% of DP" divided by zero after every episode had run
    path = tmp_path / "idle.json"
    path.write_text(json.dumps([{"name": "idle", "t_s": [0, 2], "pedal_mm": [0, 0]}]))
    with pytest.raises(ValueError, match="profile 'idle': the pedal never brakes"):
        evaluate(path, ["dp", "fixed_beta"], tmp_path / "out", figures=False)
    from train.scoring import pct_of_dp

    entry = {"name": "x", "agents": {"dp": {"battery_kj": 0.0}, "a": {"battery_kj": 0.0}}}
    with pytest.raises(ValueError, match="profile 'x': the DP stores 0.0 kJ"):
        pct_of_dp(entry, "a")


def test_numpy_numbers_in_an_env_config_are_stored_as_python_numbers() -> None:
    cfg = EnvConfig(n_levels=np.int64(10), max_level_step=np.int32(3),
                    params={"vehicle.mass_kg": np.float32(1800.0)})
    again = EnvConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg and type(cfg.n_levels) is int and type(cfg.max_level_step) is int
    assert type(cfg.params["vehicle.mass_kg"]) is float


def test_from_dict_names_its_source_for_a_bad_value() -> None:
    with pytest.raises(ValueError, match=r"^run.json: env: n_levels: must be"):
        EnvConfig.from_dict({"n_levels": 1}, source="run.json: env")


@pytest.mark.parametrize("make", [
    lambda: gym.make(regen_env.ENV_ID, foo=1),
    lambda: gym.make_vec(regen_env.ENV_ID, 2, vectorization_mode="vector_entry_point",
                         foo=9)])
def test_an_unknown_env_keyword_is_pythons_type_error_naming_it(make: Any) -> None:
    # not a ValueError: libraries probe the constructor with a keyword and catch TypeError
    # (TorchRL's GymEnv passes frameskip, tests/test_torchrl.py)
    with pytest.raises(TypeError, match="unexpected keyword argument 'foo'"):
        make()


@pytest.mark.parametrize("data, where", [
    ({"profiles": [1], "summary": {}}, r"profiles\[0\] needs"),
    ({"profiles": [], "summary": {"dp": [1]}}, "summary.dp must be a dict"),
    ({"profiles": [], "summary": {}, "families": {"f": [1]}}, "families.f must be a dict"),
    ({"profiles": [], "summary": {}, "families": {"f": {"dp": 1}}}, "families.f.dp must be"),
    ({"profiles": [{"name": "a", "agents": {"dp": {
        "battery_kj": 1.0, "friction_kj": 1.0, "ledger": [], "levels": []}}}], "summary": {}},
     r"profiles\[0\]\.agents\.dp\.ledger must be a dict")])
def test_results_json_of_the_wrong_shape_is_a_value_error(data: dict, where: str) -> None:
    with pytest.raises(ValueError, match=f"results.json: {where}"):
        validate_results(data)


def test_a_resumed_run_refuses_other_settings_than_its_config_json(tmp_path: Path) -> None:
    # PPO went on from the killed run's checkpoints with the new settings (exit 0)
    from train.resume import check_same_config

    base = load_config("configs/tiny.yaml")
    path = tmp_path / "config.json"
    path.write_text(json.dumps(base.to_dict()))
    other = dataclasses.replace(base, ppo=dataclasses.replace(base.ppo, learning_rate=0.01),
                                bc_seeds=(3,))
    with pytest.raises(ValueError, match=r"config\.json: the run was made with other settings "
                                         r"\(bc_seeds: \[0, 1\] vs \[3\], ppo.learning_rate: "):
        run_training(tmp_path, other, resume=True)
    assert json.loads(path.read_text()) == json.loads(json.dumps(base.to_dict()))  # untouched
    check_same_config(path, dataclasses.replace(base, workers=2))  # changes no result
    check_same_config(tmp_path / "none.json", other)  # a run that wrote nothing yet


@pytest.mark.parametrize("damage", ["truncated", "a directory", "not UTF-8"])
def test_a_resumed_run_whose_recorded_settings_cannot_be_read_is_refused_naming_them(
        tmp_path: Path, damage: str) -> None:
    # before: "regen train: error: Expecting value: line 2 column 1 (char 6)", no file named
    base = load_config("configs/tiny.yaml")
    path = tmp_path / "config.json"
    text = json.dumps(base.to_dict())
    if damage == "truncated":
        path.write_text(text[:len(text) // 2])
    elif damage == "a directory":
        path.mkdir()
    else:
        path.write_bytes(b"\xff\xfe{")
    with pytest.raises(ValueError, match=r"config\.json: the run's recorded settings cannot be "
                                         r"read \(.+\); resume with the same config"):
        run_training(tmp_path, base, resume=True)


def test_a_resumed_run_refuses_drive_cycle_events_that_changed(tmp_path: Path) -> None:
    # only the events' names were compared: a cycle CSV edited between the kill and the
    # resume (the peak 60 -> 90 km/h) went on with the old events in the dataset
    from types import SimpleNamespace

    from train.resume import check_resumed

    base = load_config("configs/tiny.yaml")
    event = Profile("city_0", np.array([0.0, 1.0]), np.array([0.0, 10.0]), v0_mps=16.67)
    edited = Profile("city_0", event.t_s, event.pedal_mm, v0_mps=25.0)
    demos = SimpleNamespace(env=base.env, extra_profiles=(event,),
                            n_episodes=base.dataset_episodes + 1, profile_seed=base.train_seed)
    check_resumed(demos, tmp_path / "dataset.npz", base, [event])  # the same events resume
    with pytest.raises(ValueError, match=r"made with other drive-cycle events \(1 against the "
                                         r"config's 1; city_0 differs\)"):
        check_resumed(demos, tmp_path / "dataset.npz", base, [edited])


def test_a_new_run_forgets_an_earlier_runs_outputs_before_it_starts(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # A new run into a finished run's folder, interrupted and resumed, went on from the
    # earlier run's BC and PPO checkpoints (made with other settings) under its config.json.
    # A folder no run wrote a config.json into (--out .) keeps everything.
    def killed(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt
    monkeypatch.setattr("train.pipeline.record_demonstrations", killed)
    outputs = ("bc/policy.json", "ppo_run/checkpoints/ppo_2048_steps.zip", "ppo/policy.pt",
               "ppo_scratch_run/settings.json", "report.json", "dataset.npz")
    for earlier_run in (True, False):
        out = tmp_path / f"run_{earlier_run}"
        for name in outputs + (("config.json",) if earlier_run else ()):
            (out / name).parent.mkdir(parents=True, exist_ok=True)
            (out / name).write_text("the earlier run's")
        (out / "notes.txt").write_text("the user's")
        with pytest.raises(KeyboardInterrupt):
            run_training(out, load_config("configs/tiny.yaml"))
        left = sorted(p.name for p in out.iterdir())
        assert left == (["config.json", "notes.txt"] if earlier_run else sorted(
            ["config.json", "notes.txt", *{n.split("/")[0] for n in outputs}]))
    # a link among the outputs goes, not what it points to (rmtree refused a link)
    kept = tmp_path / "elsewhere"
    (kept / "bc").mkdir(parents=True)
    (kept / "bc" / "policy.json").write_text("not the run's")
    out = tmp_path / "linked"
    out.mkdir()
    (out / "config.json").write_text("the earlier run's")
    (out / "bc").symlink_to(kept / "bc")
    with pytest.raises(KeyboardInterrupt):
        run_training(out, load_config("configs/tiny.yaml"))
    assert not (out / "bc").exists() and (kept / "bc" / "policy.json").exists()


def test_a_new_ppo_run_forgets_an_earlier_runs_checkpoints(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # regen ppo without --resume into a finished run's folder, interrupted, then resumed,
    # went on from the earlier run's last checkpoint
    from agents.ppo import PPOConfig, finetune
    from agents.selection import SelectionSplit

    env = EnvConfig(n_levels=9)
    ckpt = tmp_path / "checkpoints" / "ppo_65536_steps.zip"
    ckpt.parent.mkdir()
    ckpt.write_text("the earlier run's")

    def killed(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt
    monkeypatch.setattr("agents.ppo.AnchoredPPO", killed)
    with pytest.raises(KeyboardInterrupt):
        finetune(None, env, PolicyConfig(), PPOConfig(), SelectionSplit.draw(env, 2, 5),
                 tmp_path)
    assert not ckpt.parent.exists()


def test_a_resumed_ppo_run_refuses_other_settings(tmp_path: Path) -> None:
    # regen ppo --resume went on with another seed, anchor or validation split (exit 0)
    from agents.ppo import PPOConfig, check_run_settings, run_settings
    from agents.selection import SelectionSplit

    env = EnvConfig(n_levels=9)
    split = SelectionSplit.draw(env, 2, 5)
    path = tmp_path / "settings.json"
    base = run_settings(env, PolicyConfig(), PPOConfig(), split)
    check_run_settings(path, base, resume=False)  # a new run records its settings
    assert json.loads(path.read_text()) == base
    longer = run_settings(env, PolicyConfig(), PPOConfig(total_timesteps=10, checkpoint_every=5),
                          split)
    check_run_settings(path, longer, resume=True)  # a longer budget may resume
    for changed, key in ((run_settings(env, PolicyConfig(), PPOConfig(seed=7), split),
                          "ppo.seed: 0 vs 7"),
                         (run_settings(env, PolicyConfig(), PPOConfig(anchor_coef=0.5), split),
                          "ppo.anchor_coef: 1.0 vs 0.5"),
                         (run_settings(env, PolicyConfig(), PPOConfig(),
                                       SelectionSplit.draw(env, 3, 5)), "validation: ")):
        with pytest.raises(ValueError, match=f"settings.json: the run was made with other "
                                             f"settings \\({key}"):
            check_run_settings(path, changed, resume=True)
