"""RL Zoo trains on the env with the shipped hyperparameters (a short run in a subprocess)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from regen_env import ENV_ID
from regen_env.zoo import PPO


def test_shipped_hyperparameters_name_the_env_and_scale_the_reward() -> None:
    conf = yaml.safe_load(Path(PPO).read_text())
    assert set(conf) == {ENV_ID}
    assert conf[ENV_ID]["env_kwargs"] == {"profile": "random", "reward_scale": 0.01}


def test_rl_zoo_trains_with_the_shipped_hyperparameters(tmp_path: Path) -> None:
    pytest.importorskip("rl_zoo3")
    proc = subprocess.run(
        [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", ENV_ID,
         "--gym-packages", "regen_env", "--conf-file", PPO, "-n", "4096", "-f",
         str(tmp_path), "--seed", "0", "--eval-freq", "256", "--eval-episodes", "2",
         # as docs/integrations.md gives it: RL Zoo's evaluation env ignores env_kwargs
         "--eval-env-kwargs", "profile:'random'", "reward_scale:0.01"],
        capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    value_losses = [float(line.split("|")[2]) for line in proc.stdout.splitlines()
                    if "value_loss" in line]
    assert value_losses and max(value_losses) < 10.0  # raw kJ rewards gave ~2e4
    assert list(tmp_path.glob("ppo/*/*.zip"))
    # evaluated on random profiles, scaled: without --eval-env-kwargs every evaluation was
    # paper profile 1 unscaled (372 per episode, 20 steps each)
    (evals,) = tmp_path.glob("ppo/*/evaluations.npz")
    with np.load(evals) as data:
        returns, lengths = data["results"], data["ep_lengths"]
    assert 0.0 < returns.max() < 20.0 and len(set(lengths.ravel().tolist())) > 1
