"""What a resumed ``regen train`` must match: the killed run's settings and its dataset.

A run resumed with other settings would go on from checkpoints made with the old ones (PPO)
or train on a dataset the config would not record; both are refused, naming what differs,
before anything is written. A run without ``--resume`` first forgets an earlier run's
outputs in its folder, so that resuming it later can only go on from its own.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from regen_env.config import MODEL_FIELDS
from regen_env.mappings import refuse_other_settings
from regen_env.profiles import Profile


def check_same_config(path: Path, config: Any) -> None:
    """Refuse to resume a run whose ``config.json`` holds other settings than ``config``.

    ``workers`` aside (it changes no result). PPO would go on from checkpoints made with the
    old settings. ``config``: a :class:`train.pipeline.TrainConfig`.

    Raises:
        ValueError: naming the file and every setting that differs.
    """
    refuse_other_settings(path, config.to_dict(), "this config's",
                          "resume with the same config", ignore=("workers",))


def check_resumed(demos: Any, ds_path: Path, config: Any, extra: list[Profile]) -> None:
    """Refuse a dataset (of a resumed run) that is not the one the config would record.

    It must have the config's (a :class:`train.pipeline.TrainConfig`) car and levels,
    generator, episode count and seed, and the same drive-cycle events.

    Raises:
        ValueError: naming the dataset and what differs.
    """
    hint = "use another --out or drop --resume"
    env = config.env
    if demos.env.diff(env, MODEL_FIELDS):
        raise ValueError(f"dataset {ds_path}: made for another env "
                         f"({demos.env.describe_diff(env, MODEL_FIELDS)}: dataset vs config); "
                         f"{hint}")
    if list(demos.extra_profiles) != list(extra):  # the events themselves, not their names:
        # a cycle CSV edited between the kill and the resume cuts other events
        changed = next((p.name for p, q in zip(demos.extra_profiles, extra, strict=False)
                        if p != q), None)
        raise ValueError(f"dataset {ds_path}: made with other drive-cycle events "
                         f"({len(demos.extra_profiles)} against the config's {len(extra)}"
                         f"{'' if changed is None else f'; {changed} differs'}); {hint}")
    recorded = (demos.n_episodes - len(extra), demos.profile_seed, demos.env.generator)
    if recorded != (config.dataset_episodes, config.train_seed, env.generator):
        raise ValueError(f"dataset {ds_path}: {recorded[0]} random episodes of seed "
                         f"{recorded[1]}, the config asks for {config.dataset_episodes} of seed "
                         f"{config.train_seed}"
                         f"{'' if recorded[2] == env.generator else ' from another generator'}"
                         f"; {hint}")


RUN_OUTPUTS = ("dataset.npz", "bc", "ppo_run", "ppo", "ppo_scratch_run", "ppo_scratch",
               "report.json")
"""What :func:`train.pipeline.run_training` writes in its folder besides ``config.json``."""


def forget_earlier_run(out: Path) -> None:
    """Delete an earlier run's :data:`RUN_OUTPUTS` in ``out``: a run without ``--resume``.

    Else an interrupted new run, resumed, would go on from the earlier run's BC and PPO
    checkpoints, made with other settings, under the new ``config.json``. An earlier run
    is one that wrote its ``config.json`` there (its first write): a folder without one
    (``--out .``) is not a run's, and nothing in it is deleted.
    """
    if not (out / "config.json").is_file():
        return
    for name in RUN_OUTPUTS:
        path = out / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():  # a link goes, not what it points to
            path.unlink()
