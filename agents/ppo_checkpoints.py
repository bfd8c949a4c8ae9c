"""PPO's resume points: SB3 checkpoints written atomically, the newest readable one found.

SB3's ``CheckpointCallback`` writes its zip in place, so a kill during the write leaves a
truncated newest checkpoint, and resuming from it crashed. Here every checkpoint is written
to a temporary file and renamed (:func:`regen_env.atomic.atomic_write`), with a sidecar
``ppo_N_steps.keep.pt`` holding what :class:`agents.ppo.KeepBest` knows at that step (the
validation history, the best score and its weights), so a resumed run's report keeps the
evaluations from before the kill. :func:`load_newest` falls back to the newest checkpoint
that loads, and says which.

SB3 zips can carry pickles: they are trusted input (load only your own). The sidecar is
loaded with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from stable_baselines3.common.callbacks import BaseCallback

from regen_env.atomic import atomic_write

PREFIX = "ppo"


def checkpoint_steps(path: Path) -> int:
    """The step count in a checkpoint's name ``ppo_N_steps.zip``."""
    return int(path.name.split("_")[1])


def checkpoints(directory: Path) -> list[Path]:
    """The checkpoints of a run, oldest first."""
    return sorted(directory.glob(f"{PREFIX}_*_steps.zip"), key=checkpoint_steps)


def save_checkpoint(model: Any, directory: Path, keep_state: dict[str, Any]) -> Path:
    """Write ``model`` and ``keep_state`` as the checkpoint of its step count; the zip's path.

    The sidecar goes first: a checkpoint whose zip exists always has its sidecar.
    """
    path = directory / f"{PREFIX}_{model.num_timesteps}_steps.zip"
    atomic_write(path.with_suffix(".keep.pt"), lambda fh: torch.save(keep_state, fh))
    atomic_write(path, lambda fh: model.save(fh))
    return path


def load_newest(directory: Path, load: Callable[[Path], Any], log: Callable[[str], None]
                ) -> tuple[Any, dict[str, Any] | None] | None:
    """The newest checkpoint that loads, with its sidecar; None if there is none.

    A checkpoint that does not load (truncated, foreign) is reported and the previous one
    tried.
    """
    for path in reversed(checkpoints(directory)):
        try:
            model = load(path)
            side = path.with_suffix(".keep.pt")
            keep = torch.load(side, weights_only=True) if side.exists() else None
        except Exception as exc:  # noqa: BLE001 (a bad file can fail in many ways)
            log(f"resume: {path} does not load ({type(exc).__name__}); "
                "trying the previous checkpoint")
            continue
        log(f"resume: from {path} (step {checkpoint_steps(path)})")
        return model, keep
    log(f"resume: no checkpoint in {directory} yet; starting from step 0")
    return None


class AtomicCheckpoint(BaseCallback):
    """Save a checkpoint every ``every`` calls (SB3 counts one call per vector step)."""

    def __init__(self, every: int, directory: Path,
                 keep_state: Callable[[], dict[str, Any]]) -> None:
        """``keep_state`` gives the sidecar's content at save time."""
        super().__init__()
        self.every, self.directory, self.keep_state = every, directory, keep_state

    def _on_step(self) -> bool:
        if self.n_calls % self.every == 0:
            save_checkpoint(self.model, self.directory, self.keep_state())
        return True
