"""``regen ppo --out DIR`` over a folder an earlier run wrote: what a killed run leaves there."""

from __future__ import annotations

from pathlib import Path

import pytest

import agents.ppo
from agents.network import PolicyConfig, make_policy
from agents.policy import load_policy, save_policy
from regen_env.config import EnvConfig
from train.cli import main

ENV = EnvConfig(n_levels=31)


class Killed(Exception):
    """Stands for the signal that stops a run once it trains (raised as ``finetune`` starts)."""


def _policy_dir(path: Path, tag: str) -> Path:
    save_policy(make_policy(ENV, PolicyConfig()), path, ENV, PolicyConfig(), {"tag": tag})
    return path


def _killed_ppo(monkeypatch: pytest.MonkeyPatch, *args: str) -> None:
    def killed(*_: object, **__: object) -> None:
        raise Killed

    monkeypatch.setattr(agents.ppo, "finetune", killed)
    with pytest.raises(Killed):
        main(["ppo", *args, "--validation-episodes", "2"])


def test_a_killed_fresh_run_leaves_no_policy_that_loads(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    init = _policy_dir(tmp_path / "bc", "init")
    out = _policy_dir(tmp_path / "ppo", "earlier run")
    assert load_policy(out)[1]["tag"] == "earlier run"
    _killed_ppo(monkeypatch, "--init", str(init), "--out", str(out))
    with pytest.raises(ValueError, match="no readable policy.json"):
        load_policy(out)
    assert not (out / "policy.pt").exists()
    assert load_policy(init)[1]["tag"] == "init"


def test_a_killed_resume_or_a_run_in_place_keeps_the_policy_there(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    init = _policy_dir(tmp_path / "bc", "init")
    out = _policy_dir(tmp_path / "ppo", "same run, finished")
    _killed_ppo(monkeypatch, "--init", str(init), "--out", str(out), "--resume")
    assert load_policy(out)[1]["tag"] == "same run, finished"  # the run it resumes wrote it
    # the starting policy itself is kept, however its folder is named
    (tmp_path / "link").symlink_to(init, target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    for same in (str(tmp_path / "link"), "bc", "ppo/../bc"):
        _killed_ppo(monkeypatch, "--init", str(init), "--out", same)
        assert load_policy(init)[1]["tag"] == "init"


def test_a_refused_option_or_a_new_folder_deletes_nothing(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    init = _policy_dir(tmp_path / "bc", "init")
    out = _policy_dir(tmp_path / "ppo", "earlier run")
    code = main(["ppo", "--init", str(init), "--out", str(out), "--family-weights", "1,2"])
    assert code != 0  # refused (a clean message), before anything is deleted
    assert load_policy(out)[1]["tag"] == "earlier run"
    _killed_ppo(monkeypatch, "--init", str(init), "--out", str(tmp_path / "new" / "ppo"))
    assert not (tmp_path / "new" / "ppo" / "policy.json").exists()
