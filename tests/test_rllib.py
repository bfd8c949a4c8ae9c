"""RLlib trains PPO on RegenBraking-v0 with remote env runners, masked and plain.

RLlib pins its own Gymnasium, so this runs ``examples/rllib_ppo.py`` in the RLlib venv
(``.venv-rllib``, made by scripts/setup_venv.sh) in a subprocess.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYTHON = ROOT / ".venv-rllib" / "bin" / "python"


def _run(*args: str) -> list[dict]:
    if not PYTHON.exists():
        pytest.skip("no .venv-rllib (bash test.sh makes it, through scripts/setup_venv.sh --rllib, "
                    "unless REGEN_NO_RLLIB=1)")
    proc = subprocess.run([str(PYTHON), str(ROOT / "examples" / "rllib_ppo.py"),
                           "--env-runners", "1", "--batch", "400", *args],
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]


def test_masked_ppo_trains_in_remote_runners_and_never_samples_a_blocked_level() -> None:
    lines = _run("--iterations", "2")
    iterations, check = lines[:-1], lines[-1]
    assert [it["env_steps"] for it in iterations] == [400, 800]  # sampled by the runner
    assert all(it["episodes"] > 0 and it["episode_return_mean"] > 0 for it in iterations)
    assert check["mask_check_observations"] >= 20  # of 30: D = 3 blocks most of 225 levels
    assert check["max_masked_logit"] < -1e30  # RLlib's FLOAT_MIN: probability 0


def test_plain_ppo_builds_the_env_from_its_module_qualified_id() -> None:
    (only,) = _run("--plain", "--iterations", "1")
    assert only["env_steps"] == 400 and only["episodes"] > 0


@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")
def test_masked_observation_passes_gymnasiums_checker_and_refuses_box_actions() -> None:
    # the wrapper itself needs no Ray: checked here with the project's Gymnasium
    from gymnasium.utils.env_checker import check_env

    from regen_env.rllib import masked_env

    env = masked_env({"profile": 1})
    check_env(env, skip_render_check=True)  # it must be re-creatable from its spec
    obs, _ = env.reset(seed=0)
    assert obs["action_mask"].sum() == 4  # level 0 and the 3 above it under D = 3
    with pytest.raises(ValueError, match="MaskedObservation: masks need discrete levels"):
        masked_env({"action_type": "box"})
