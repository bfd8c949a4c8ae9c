"""TorchRL's batched GymEnv reads the env, infos included (one flat layout of numbers)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = """
import regen_env
from torchrl.envs import GymEnv

if __name__ == "__main__":  # GymEnv(num_envs=...) spawns Gymnasium's AsyncVectorEnv
    env = GymEnv(regen_env.ENV_ID, num_envs=4, profile="random")
    rollout = env.rollout(5)
    assert tuple(rollout.batch_size) == (4, 5)
    keys = set(rollout["next"].keys())
    assert {"beta", "ledger_battery_kj", "demand_met"} <= keys, keys
    assert (rollout["next", "ledger_battery_kj"] >= 0).all()
    env.close()
    print("ok")
"""


def test_torchrl_batched_gym_env_reads_the_infos(tmp_path: Path) -> None:
    pytest.importorskip("torchrl")
    script = tmp_path / "torchrl_check.py"
    script.write_text(SCRIPT)
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=300, check=False, cwd=tmp_path)
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stderr[-3000:]
