"""A snapshot of results that a refactoring must leave unchanged, bit for bit.

``python tests/golden_snapshot.py`` rewrites ``tests/golden/snapshot.json``; do that only for
a change meant to move the numbers (new physics, a new default), and say so in its commit.
``tests/test_golden.py`` recomputes the snapshot and compares it exactly.

What it holds: the paper scenarios' DP and baseline energies and plans (D = 3 and the D
sweep's DP), a DP demonstration dataset's arrays (24 episodes, seed 11) and a fixed-seed
BC policy's action probabilities on that dataset's first 40 observations (each projected on
one fixed random vector, and the first one's first 12).
"""

from __future__ import annotations

import hashlib
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

GOLDEN_PATH = Path(__file__).parent / "golden" / "snapshot.json"
LEARNING_RTOL = 1e-4
"""Relative tolerance on the BC probabilities. torch's float32 kernels follow the CPU (AVX2
or AVX-512 sums in another order): the same code and seed gave probabilities up to 1.5e-6 apart
(relative) on an AMD EPYC with AVX2 and on the machine that wrote the snapshot. The physics,
the DP and the dataset (float64, numba) are compared bit for bit."""
ENV_KWARGS = {"max_level_step": 3, "n_levels": 225}


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def reproduction() -> dict[str, Any]:
    """Energies and plans of ``regen reproduce``'s agents on the paper's scenarios."""
    from agents.base import make_agent
    from regen_env.config import EnvConfig
    from regen_env.env import RegenBrakingEnv
    from regen_env.profiles import paper_profile
    from train.reproduce import REPRO_AGENTS, SENSITIVITY_STEPS, evaluate_profile, sensitivity

    envs = {True: RegenBrakingEnv(max_level_step=3), False: RegenBrakingEnv(max_level_step=None)}
    agents = [make_agent(name) for name in REPRO_AGENTS]
    profiles = [paper_profile(s) for s in (1, 2, 3)]
    out: dict[str, Any] = {}
    for prof in profiles:
        entry, _ = evaluate_profile(envs, prof, agents)
        out[prof.name] = {name: {"battery_kj": run["battery_kj"], "levels": run["levels"]}
                          for name, run in entry["agents"].items()}
    sens = sensitivity(profiles, EnvConfig(), lambda: None)
    out["sensitivity"] = {f"{r['max_level_step']}/{r['profile']}": r["dp_kj"] for r in sens}
    assert len(sens) == len(SENSITIVITY_STEPS) * len(profiles)
    return out


def learning() -> dict[str, Any]:
    """A small dataset's arrays and a fixed-seed BC policy's probabilities on it."""
    import torch

    from agents.dataset import build_dataset, load_dataset
    from agents.policy import BCConfig, coding_for, train_bc
    from regen_env.config import EnvConfig

    with tempfile.TemporaryDirectory() as tmp:
        path = build_dataset(Path(tmp) / "demos.npz", 24, seed=11,
                             env=EnvConfig(**ENV_KWARGS), workers=1)
        demos = load_dataset(path)
    policy, _ = train_bc(demos, BCConfig(epochs=4, seed=0))
    coding = coding_for(EnvConfig(**ENV_KWARGS), BCConfig().policy)
    obs = demos.obs[:40]
    with torch.no_grad():
        dist = policy.get_distribution(policy.obs_to_tensor(obs)[0],
                                       action_masks=coding.masks(obs))
        probs = dist.distribution.probs.numpy().astype(np.float64)
    weights = np.random.default_rng(0).random(probs.shape[1])
    return {"dataset_sha256": _digest(demos.obs, demos.actions, demos.rewards, demos.q_kj),
            "transitions": int(demos.obs.shape[0]),
            # float32 training: compared to LEARNING_RTOL, not bit for bit (tests/test_golden.py)
            "bc_probs_projected": (probs @ weights).tolist(),
            "bc_probs_first": probs[0].tolist()[:12]}


def snapshot() -> dict[str, Any]:
    """Everything the golden file holds."""
    return {"reproduction": reproduction(), "learning": learning()}


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    GOLDEN_PATH.parent.mkdir(exist_ok=True)
    GOLDEN_PATH.write_text(json.dumps(snapshot(), indent=1) + "\n")
    print(f"wrote {GOLDEN_PATH}")
