"""A user's own policy scored like every agent: regen evaluate --policy, evaluate_policy."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import regen_env
from agents.user_policy import policy_agent
from regen_env.profiles import random_profiles, save_profiles
from train.cli import main
from train.evaluate import evaluate_policy


@pytest.fixture
def profiles(tmp_path: Path) -> Path:
    path = tmp_path / "two.json"
    save_profiles(path, random_profiles(2, 3000))
    return path


def _energies(out: Path, agent: str) -> list[float]:
    results = json.loads((out / "results.json").read_text())
    return [p["agents"][agent]["battery_kj"] for p in results["profiles"]]


def test_cli_scores_a_toy_callable_as_max_front(profiles: Path, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "toy_policy.py").write_text("def always_top(obs):\n    return 224\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "eval"
    assert main(["evaluate", "--profiles", str(profiles), "--agents", "dp,max_front",
                 "--policy", "toy_policy:always_top", "--policy-name", "mine", "--out",
                 str(out), "--no-figures"]) == 0
    assert _energies(out, "mine") == _energies(out, "max_front")  # the same rule, exactly
    sys.modules.pop("toy_policy", None)


def test_a_saved_sb3_model_is_scored_as_its_predict(profiles: Path, tmp_path: Path) -> None:
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", gym.make(regen_env.ENV_ID, n_levels=31), n_steps=64,
                batch_size=32, seed=0, device="cpu")
    model.learn(64)
    model.save(tmp_path / "ppo_model.zip")
    from regen_env.config import EnvConfig

    results = evaluate_policy(str(tmp_path / "ppo_model.zip"), profiles, tmp_path / "eval",
                              agents=("dp",), env=EnvConfig(n_levels=31), figures=False)
    # by hand: the loaded model's deterministic action at every step
    env = gym.make(regen_env.ENV_ID, n_levels=31)
    loaded = PPO.load(tmp_path / "ppo_model.zip", device="cpu")
    for entry, profile in zip(results["profiles"], random_profiles(2, 3000), strict=True):
        obs, _ = env.reset(options={"profile": profile})
        done, levels = False, []
        while not done:
            action = int(loaded.predict(obs, deterministic=True)[0])
            obs, _, terminated, truncated, info = env.step(action)
            levels.append(info["applied_level"])
            done = terminated or truncated
        assert entry["agents"]["policy"]["levels"] == levels
        assert entry["agents"]["policy"]["battery_kj"] == pytest.approx(
            env.unwrapped.ledger()["battery_kj"], rel=1e-12)


def test_evaluate_policy_takes_any_callable(profiles: Path, tmp_path: Path) -> None:
    results = evaluate_policy(lambda obs: 0, profiles, tmp_path / "e", agents=("dp",),
                              name="rear_only", figures=False)
    assert {"dp", "rear_only"} <= set(results["summary"])
    assert all(p["agents"]["rear_only"]["levels"] == [0] * len(p["agents"]["dp"]["levels"])
               for p in results["profiles"])


@pytest.mark.parametrize(("spec", "names"), [
    ("no_such_module_here:policy", "cannot import 'no_such_module_here'"),
    ("os:no_such_name", "'os' has no 'no_such_name'"),
    ("just_a_name", "expected MODULE:NAME"),
    ("missing.zip", "no such SB3 model file"),
    ("math:pi", "neither callable"),
])
def test_bad_policy_specs_are_named(spec: str, names: str, profiles: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture) -> None:
    rc = main(["evaluate", "--profiles", str(profiles), "--agents", "dp", "--policy", spec,
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and names in err and "Traceback" not in err


def test_a_policy_that_answers_nonsense_is_named() -> None:
    agent = policy_agent(lambda obs: "x", "silly")
    env = regen_env.env.RegenBrakingEnv()
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="policy 'silly' on profile '': must return one "
                                         "integer level"):
        agent.act(obs, env)
    assert policy_agent(lambda obs: np.int64(5)).act(obs, env) == 5


@pytest.mark.parametrize("answer, names", [
    (True, "must return one integer level, got True"),
    (np.bool_(False), "must return one integer level"),
    (225, "level 225 outside [0, 224]"), (-1, "level -1 outside [0, 224]")])
def test_a_policy_level_that_is_no_level_names_the_policy_and_profile(answer: object,
                                                                      names: str) -> None:
    # a bool would pass as level 0 or 1; an out-of-range level used to reach the env, whose
    # message named neither the policy nor the profile
    agent = policy_agent(lambda obs: answer, "mine")
    env = regen_env.env.RegenBrakingEnv(profile=2)
    obs, _ = env.reset(seed=0)
    agent.reset(env, env.profile)
    with pytest.raises(ValueError, match=re.escape(f"policy 'mine' on profile 'paper_2': "
                                                   f"{names}")):
        agent.act(obs, env)


@pytest.mark.parametrize("name", ["dp", "fixed_beta", "bc"])
def test_a_policy_may_not_take_a_built_in_agents_name(name: str) -> None:
    # named "dp" it stood in for the DP, and every "% of DP" was relative to it
    with pytest.raises(ValueError, match=f"policy name '{name}': a built-in agent's"):
        policy_agent(half_front, name)


def test_evaluate_refuses_an_env_whose_actions_are_not_levels(profiles: Path,
                                                             tmp_path: Path) -> None:
    # every agent's level read as a Box value was clipped to the top level: fixed beta
    # scored as max_front, and a policy answering 0 as the DP
    from regen_env.config import EnvConfig

    with pytest.raises(ValueError, match="agents act on levels; run them in an env with "
                                         "action_type='discrete', got 'box'"):
        evaluate_policy(half_front, profiles, tmp_path / "o", agents=("dp", "fixed_beta"),
                        env=EnvConfig(action_type="box"))
    assert not (tmp_path / "o").exists()


def half_front(obs: np.ndarray) -> int:
    """A module-level policy: it pickles by reference, so worker processes can run it."""
    return 112


def test_evaluate_policy_in_worker_processes_writes_the_same_bytes(tmp_path: Path) -> None:
    six = tmp_path / "six.json"
    save_profiles(six, random_profiles(6, 3000))  # two tasks of train.tasks.EVALUATE_CHUNK
    runs = {}
    for workers in (1, 2):
        evaluate_policy(half_front, six, tmp_path / f"w{workers}", agents=("dp",),
                        figures=False, workers=workers)
        runs[workers] = (tmp_path / f"w{workers}" / "results.json").read_bytes()
    assert runs[1] == runs[2] and b'"policy"' in runs[1]


def test_a_policy_module_in_the_working_directory_imports(profiles: Path, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    # `regen` is a console script: its sys.path holds its own directory, not the user's
    (tmp_path / "beside_me.py").write_text("def policy(obs):\n    return 224\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    path_before = list(sys.path)
    agent = policy_agent("beside_me:policy")
    assert agent.policy(None) == 224
    assert sys.path == path_before  # the working directory was importable for this only
    sys.modules.pop("beside_me", None)


@pytest.mark.parametrize(("n_levels", "names"), [
    (7, "acts in Discrete(7), the env's levels are Discrete(31)"),
])
def test_a_model_made_for_other_levels_is_refused_naming_them(profiles: Path, tmp_path: Path,
                                                              n_levels: int,
                                                              names: str) -> None:
    # e.g. a regen ppo checkpoint, which acts in 2 D + 1 level steps
    from stable_baselines3 import PPO

    from regen_env.config import EnvConfig

    model = PPO("MlpPolicy", gym.make(regen_env.ENV_ID, n_levels=n_levels), n_steps=64,
                batch_size=32, seed=0, device="cpu")
    model.save(tmp_path / "other.zip")
    with pytest.raises(ValueError, match=re.escape(f"policy 'policy': {names}")):
        evaluate_policy(str(tmp_path / "other.zip"), profiles, tmp_path / "eval",
                        agents=("dp",), env=EnvConfig(n_levels=31), figures=False)
