"""Test-wide settings: hypothesis runs derandomized under CI (CI=true), so a landing never
depends on which examples were drawn; locally it explores new examples each run."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from agent_helpers import fitted_bc, small_dataset
from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None)
if os.environ.get("CI", "").lower() == "true":
    settings.load_profile("ci")


@pytest.fixture(scope="session", autouse=True)
def sb3_log_dir(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Where SB3 puts the logger folder of models trained without one (not /tmp/SB3-*)."""
    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3"))


@pytest.fixture(scope="session")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small DP dataset (tests/agent_helpers.py), built once for the session."""
    return small_dataset(tmp_path_factory.mktemp("ds"))


@pytest.fixture(scope="session")
def bc(dataset: Path, tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201
    """BC fitted on ``dataset``: (policy, metrics, its saved directory)."""
    return fitted_bc(dataset, tmp_path_factory.mktemp("bc"))
