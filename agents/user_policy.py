"""A user's own policy behind the agent interface, scored like every other agent.

``regen evaluate --policy SPEC`` and :func:`policy_agent` accept:

- ``MODULE:NAME``: an object importable from the working directory or the Python path;
  a callable ``obs -> level`` (a function, a
  ``torch.nn.Module`` returning a level, anything), or an object with SB3's
  ``predict(obs, deterministic=True)`` (a loaded SB3 or sb3-contrib model);
- ``FILE.zip``: an SB3 model saved with ``model.save``, loaded with the first of
  MaskablePPO, PPO, A2C and DQN that reads it (SB3 zips can carry pickles: trusted input).

The policy sees the env's observation (``regen_env.env.OBSERVATION_NAMES``) and returns a
level in [0, N - 1]; a model with a ``predict`` that takes ``action_masks`` (MaskablePPO)
gets the env's rate-limit mask. Masked or not, the env's rate limit applies to whatever
level is commanded, as for every agent.
"""

from __future__ import annotations

import importlib
import inspect
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import AGENT_NAMES
from regen_env.env import RegenBrakingEnv
from regen_env.profiles import Profile


@dataclass
class UserPolicyAgent:
    """A user's policy as an :class:`agents.base.Agent`."""

    name: str
    policy: Any
    """A callable ``obs -> level`` or an object with SB3's ``predict``."""
    rate_limited: bool = True
    profile_name: str = field(default="", init=False, repr=False)
    """The profile of the episode being run (for error messages)."""

    def reset(self, env: RegenBrakingEnv, profile: Profile) -> None:
        """Check a model's spaces against the env's; remember the profile's name.

        Raises:
            ValueError: naming the policy, for a model (SB3's ``action_space`` and
                ``observation_space``) made for other spaces than the env's.
        """
        self.profile_name = profile.name
        _check_spaces(self.name, self.policy, env)

    def act(self, obs: np.ndarray, env: RegenBrakingEnv) -> int:
        """The policy's level for this observation.

        Raises:
            ValueError: naming the policy, for an answer that is not one integer level.
        """
        predict = getattr(self.policy, "predict", None)
        if predict is not None:
            kwargs: dict[str, Any] = {"deterministic": True}
            if "action_masks" in inspect.signature(predict).parameters:
                kwargs["action_masks"] = env.action_masks()
            action = predict(obs, **kwargs)[0]
        else:
            action = self.policy(obs)
        arr = np.asarray(action.detach().cpu() if hasattr(action, "detach") else action)
        where = f"policy {self.name!r} on profile {self.profile_name!r}"
        if arr.size != 1 or arr.dtype.kind not in "iu" and not (
                arr.dtype.kind == "f" and float(arr.reshape(-1)[0]).is_integer()):
            raise ValueError(f"{where}: must return one integer level, got {action!r}")
        return env.model.check_level(int(arr.reshape(-1)[0]), where)


def policy_agent(spec: str | Any, name: str = "policy") -> UserPolicyAgent:
    """An agent from ``MODULE:NAME``, an SB3 ``FILE.zip`` or a policy object (module doc).

    Raises:
        ValueError: naming the spec, for a module or name that does not import, a file
            no SB3 algorithm reads, or an object that is neither callable nor has
            ``predict``.
    """
    if name in AGENT_NAMES:  # "dp" would stand in for the DP every "% of DP" divides by
        raise ValueError(f"policy name {name!r}: a built-in agent's; give it another name")
    policy = _load(spec) if isinstance(spec, str) else spec
    if not (callable(policy) or hasattr(policy, "predict")):
        raise ValueError(f"policy {spec!r}: neither callable (obs -> level) nor an object "
                         "with SB3's predict()")
    return UserPolicyAgent(name, policy)


def _check_spaces(name: str, policy: Any, env: RegenBrakingEnv) -> None:
    """Refuse a model whose spaces are not the env's (its answers would mean other levels)."""
    acts, sees = getattr(policy, "action_space", None), getattr(policy, "observation_space", None)
    n = getattr(acts, "n", None)
    if n is not None and int(n) != env.n_levels:
        raise ValueError(f"policy {name!r}: acts in {acts}, the env's levels are "
                         f"{env.action_space} (regen's own PPO checkpoints act in level steps: "
                         f"score a regen ppo or regen train output with --models DIR)")
    shape = getattr(sees, "shape", None)
    if shape is not None and tuple(shape) != env.observation_space.shape:
        raise ValueError(f"policy {name!r}: observes {sees}, the env's observation is "
                         f"{env.observation_space}")


def _load(spec: str) -> Any:
    if spec.endswith(".zip"):
        return _load_sb3(Path(spec))
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"policy {spec!r}: expected MODULE:NAME (e.g. mypkg.agents:policy) "
                         "or an SB3 model FILE.zip")
    try:
        obj: Any = _import_here(module_name)
    except ImportError as exc:
        raise ValueError(f"policy {spec!r}: cannot import {module_name!r} ({exc})") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"policy {spec!r}: {module_name!r} has no {attr!r}")
        obj = getattr(obj, part)
    return obj


def _import_here(module_name: str) -> Any:
    """``importlib.import_module`` with the working directory importable, as ``python -m``.

    A console script's sys.path does not hold it, and ``mypol.py`` beside the user is what
    ``--policy mypol:policy`` means.
    """
    here = os.getcwd()
    added = here not in sys.path and "" not in sys.path
    if added:
        sys.path.insert(0, here)
    try:
        return importlib.import_module(module_name)
    finally:
        if added:
            sys.path.remove(here)


def _load_sb3(path: Path) -> Any:
    if not path.is_file():
        raise ValueError(f"policy {path}: no such SB3 model file")
    from sb3_contrib import MaskablePPO
    from stable_baselines3 import A2C, DQN, PPO

    for algo in (MaskablePPO, PPO, A2C, DQN):
        try:
            return algo.load(path, device="cpu")
        except Exception:  # noqa: BLE001,S112 (the next algorithm may read it)
            continue
    raise ValueError(f"policy {path}: not an SB3 model that MaskablePPO, PPO, A2C or DQN "
                     "can load")
