"""Shared pieces of the agent tests: the env they train for, a small dataset and a BC fit.

The fixtures live in tests/conftest.py (session-scoped, so each is built once for the
dataset, BC and agent tests); these are the functions behind them.
"""

from __future__ import annotations

from pathlib import Path

from agents.dataset import build_dataset, load_dataset
from agents.policy import BCConfig, save_policy, train_bc
from regen_env.config import EnvConfig

ENV = EnvConfig(max_level_step=3)
ENV_KWARGS = ENV.to_dict()


def small_dataset(folder: Path) -> Path:
    """24 DP demonstrations under D = 3 (seed 11)."""
    return build_dataset(folder / "demos.npz", 24, seed=11, env=ENV, workers=1)


def fitted_bc(dataset: Path, folder: Path):  # noqa: ANN201
    """BC on the small dataset: (policy, metrics, its saved directory)."""
    demos = load_dataset(dataset)
    policy, metrics = train_bc(demos, BCConfig(epochs=25, seed=0))
    out = save_policy(policy, folder / "bc", demos.env, BCConfig().policy)
    return policy, metrics, out
