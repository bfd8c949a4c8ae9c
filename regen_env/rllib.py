"""RegenBraking-v0 for RLlib: the env id its remote runners can build, and its action masks.

RLlib builds the env in every env runner (a Ray actor, possibly on another node) with
``gym.make(config.env, **config.env_config)``. A bare ``"regen_env/RegenBraking-v0"`` is
registered only in a process that imported ``regen_env``; :data:`RLLIB_ENV_ID`
(``"regen_env:regen_env/RegenBraking-v0"``) makes Gymnasium import the package first, in
every runner. RLlib pins its own Gymnasium (1.2.2 for Ray 2.61), so it lives in its own
environment: ``pip install 'regen-env[rllib]'`` in a fresh venv (docs/integrations.md).

Masks: the rate limit D makes only some levels reachable from the present one
(``env.action_masks()``). RLlib's masking example module
(``ray.rllib.examples.rl_modules.classes.action_masking_rlm.ActionMaskingTorchRLModule``)
reads them from a Dict observation ``{"action_mask", "observations"}``, which
:class:`MaskedObservation` provides; :func:`ppo_config` wires both. Without masks (plain
PPO) the env applies its rate limit to whatever level is asked, as for SB3's PPO.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from regen_env import ENV_ID

RLLIB_ENV_ID = f"regen_env:{ENV_ID}"
"""The id RLlib's remote env runners can ``gym.make`` (it imports ``regen_env`` first)."""

MASKED_ENV_NAME = "regen_env_masked"
"""The name :func:`register_masked_env` registers with Ray's env registry."""


class MaskedObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """The observation as ``{"observations": obs, "action_mask": mask}`` (mask 0/1 float).

    The mask is the env's ``action_masks()`` after the step (the levels the next step can
    reach), the layout RLlib's ``ActionMaskingTorchRLModule`` expects.

    Raises:
        ValueError: for an env whose actions are not discrete levels (``action_type="box"``
            has no levels to mask).
    """

    def __init__(self, env: gym.Env):
        if not isinstance(env.action_space, gym.spaces.Discrete):
            raise ValueError(f"MaskedObservation: masks need discrete levels "
                             f"(action_type='discrete'), got {env.action_space}")
        gym.utils.RecordConstructorArgs.__init__(self)
        super().__init__(env)
        n = int(env.action_space.n)
        self.observation_space = gym.spaces.Dict({
            "action_mask": gym.spaces.Box(0.0, 1.0, (n,), np.float32),
            "observations": env.observation_space})

    def observation(self, observation: Any) -> dict[str, Any]:
        """The observation and the mask of the levels the next step can reach."""
        mask = self.env.unwrapped.action_masks()  # type: ignore[attr-defined]
        return {"action_mask": mask.astype(np.float32), "observations": observation}


def masked_env(env_config: dict[str, Any]) -> gym.Env:
    """RegenBraking-v0 with ``env_config`` as its kwargs, its observation masked."""
    return MaskedObservation(gym.make(ENV_ID, **dict(env_config)))


def register_masked_env() -> str:
    """Register :func:`masked_env` with Ray (its runners find it by name); the name."""
    from ray.tune.registry import register_env

    register_env(MASKED_ENV_NAME, masked_env)
    return MASKED_ENV_NAME


def ppo_config(env_config: dict[str, Any] | None = None, masked: bool = True,
               num_env_runners: int = 1, **training: Any) -> Any:
    """An RLlib ``PPOConfig`` for RegenBraking-v0 (new API stack, torch).

    Args:
        env_config: the env's kwargs (default: random profiles, rewards in units of 100 kJ
            like the shipped RL Zoo settings, since RLlib's value function starts unscaled).
        masked: the masked observation and RLlib's masking module; False: plain PPO.
        num_env_runners: remote env runners (Ray actors); 0 samples in the driver.
        training: ``PPOConfig.training`` settings (``train_batch_size_per_learner``, ...).
    """
    from ray.rllib.algorithms.ppo import PPOConfig

    config = PPOConfig().env_runners(num_env_runners=num_env_runners)
    env_config = {"profile": "random", "reward_scale": 0.01} if env_config is None \
        else env_config
    if masked:
        from ray.rllib.core.rl_module.rl_module import RLModuleSpec
        from ray.rllib.examples.rl_modules.classes.action_masking_rlm import (
            ActionMaskingTorchRLModule,
        )

        config = config.environment(register_masked_env(), env_config=env_config) \
            .rl_module(rl_module_spec=RLModuleSpec(module_class=ActionMaskingTorchRLModule))
    else:
        config = config.environment(RLLIB_ENV_ID, env_config=env_config)
    return config.training(**training) if training else config
