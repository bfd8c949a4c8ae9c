"""Policy checkpoints: ``policy.pt`` (a state dict) and ``policy.json`` (what it is for).

``policy.pt`` is loaded with ``torch.load(..., weights_only=True)``: no pickle is executed.
``policy.json`` holds the format version, the env the policy was trained for
(:meth:`regen_env.config.EnvConfig.to_dict`), the observation names, the network layout and
the reward scale; loading for another env names the fields that differ. SB3 ``.zip`` files
written by PPO checkpoints are trusted input: they can carry pickles, so load only your own.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy

from agents.network import REWARD_SCALE, PolicyConfig, make_policy
from regen_env.atomic import atomic_write, atomic_write_text
from regen_env.config import MODEL_FIELDS, EnvConfig
from regen_env.env import OBSERVATION_NAMES

POLICY_FORMAT_VERSION = 3
"""Bumped when the checkpoint layout changes; loading another version fails (3: the whole
env config, was its keyword arguments)."""


def save_policy(policy: MaskableActorCriticPolicy, directory: str | os.PathLike,
                env: EnvConfig, config: PolicyConfig,
                extra: dict[str, Any] | None = None) -> Path:
    """Write ``policy.pt`` and ``policy.json`` into directory (both via rename).

    The old ``policy.json`` goes first: a writer killed between the two renames leaves
    weights without metadata, which does not load, never new weights under old metadata.
    """
    d = Path(directory)
    (d / "policy.json").unlink(missing_ok=True)
    atomic_write(d / "policy.pt", lambda fh: torch.save(policy.state_dict(), fh))
    meta = {"format": "regen-policy", "version": POLICY_FORMAT_VERSION,
            "env": env.to_dict(), "observation_names": list(OBSERVATION_NAMES),
            "policy": asdict(config), "reward_scale": REWARD_SCALE} | (extra or {})
    atomic_write_text(d / "policy.json", json.dumps(meta, indent=1))
    return d


def forget_policy(directory: str | os.PathLike) -> None:
    """Delete the ``policy.json`` and ``policy.pt`` an earlier run left in ``directory``.

    A fresh ``regen ppo`` calls it before it trains, so that a run killed before its own
    :func:`save_policy` leaves a folder that does not load, never the earlier run's weights
    read as its own. The metadata goes first, as in :func:`save_policy`.
    """
    d = Path(directory)
    (d / "policy.json").unlink(missing_ok=True)
    (d / "policy.pt").unlink(missing_ok=True)


def policy_config(meta: dict[str, Any], source: str = "policy") -> PolicyConfig:
    """The PolicyConfig stored in a checkpoint's metadata.

    Raises:
        ValueError: naming ``source``, for a missing or malformed ``policy`` entry.
    """
    entry = meta.get("policy")
    layout = (f"{source}: policy.json has no network layout (expected \"policy\": "
              f"{{\"hidden\": [...], \"delta_actions\": true|false}}, got {entry!r:.80}")
    if not isinstance(entry, dict) or not {"hidden", "delta_actions"} <= entry.keys():
        raise ValueError(f"{layout})")
    try:  # PolicyConfig checks the widths and the flag
        return PolicyConfig(hidden=entry["hidden"], delta_actions=entry["delta_actions"])
    except ValueError as exc:
        raise ValueError(f"{layout}: {exc})") from None


def checkpoint_env(meta: dict[str, Any], source: str = "policy") -> EnvConfig:
    """The env a checkpoint was trained for (its ``policy.json``'s ``env``).

    Raises:
        ValueError: naming ``source``, for a missing or invalid ``env`` entry.
    """
    if "env" not in meta:
        raise ValueError(f"{source}: policy.json has no env entry")
    return EnvConfig.from_dict(meta["env"], source=f"{source}: env")


def load_policy(directory: str | os.PathLike, env: EnvConfig | None = None
                ) -> tuple[MaskableActorCriticPolicy, dict[str, Any]]:
    """Load a policy saved by :func:`save_policy`.

    Args:
        directory: the checkpoint directory.
        env: if given, the env the caller will run; its car and levels (``MODEL_FIELDS``:
            preset, parameters, N, D) must be the checkpoint's.

    Raises:
        ValueError: naming the directory, for a missing/foreign/other-version checkpoint or
            one made for another env; the message names every field that differs.
    """
    d = Path(directory)
    try:
        meta = json.loads((d / "policy.json").read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"policy {d}: no readable policy.json ({exc})") from exc
    if not isinstance(meta, dict):
        raise ValueError(f"policy {d}: policy.json is not a JSON object")
    if meta.get("format") != "regen-policy" or meta.get("version") != POLICY_FORMAT_VERSION:
        raise ValueError(f"policy {d}: not a regen policy of version {POLICY_FORMAT_VERSION}")
    if meta.get("observation_names") != list(OBSERVATION_NAMES):
        raise ValueError(f"policy {d}: made for another observation layout")
    trained = checkpoint_env(meta, f"policy {d}")
    if env is not None and trained.diff(env, MODEL_FIELDS):
        raise ValueError(f"policy {d}: made for another env ("
                         f"{trained.describe_diff(env, MODEL_FIELDS)}: trained vs this env)")
    config = policy_config(meta, f"policy {d}")
    policy = make_policy(trained, config)
    pt = d / "policy.pt"
    if not pt.is_file():
        raise ValueError(f"policy {d}: no policy.pt")
    try:
        state = torch.load(pt, weights_only=True)
    except Exception as exc:  # noqa: BLE001 (torch raises many kinds; its advice is not ours)
        # torch's message suggests weights_only=False, i.e. unpickling an untrusted file:
        # never pass that on
        raise ValueError(f"policy {d}: policy.pt is not a PyTorch state dict saved by "
                         f"regen ({type(exc).__name__}); retrain or restore it") from None
    try:
        policy.load_state_dict(state)
    except Exception as exc:  # noqa: BLE001 wrong keys or shapes: another layout
        raise ValueError(f"policy {d}: policy.pt does not fit this policy.json's network "
                         f"({str(exc).splitlines()[0]})") from None
    policy.set_training_mode(False)
    return policy, meta
