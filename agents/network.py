"""The actor-critic the agents learn, and how its actions map to the env's levels.

One sb3-contrib ``MaskableActorCriticPolicy`` serves behaviour cloning and PPO alike
(:mod:`agents.bc`, :mod:`agents.ppo`). Observations are scaled to [-1, 1] by the env's own
bounds inside the policy (:class:`BoundsScaler`), so checkpoints take raw env
observations. Under a rate limit the policy acts on level changes (:class:`ActionCoding`).
"""

from __future__ import annotations

import contextlib
import numbers
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch.distributions import Distribution

from regen_env import kernel as K
from regen_env.config import EnvConfig
from regen_env.env import observation_bounds
from regen_env.levels import feasible_levels
from regen_env.model import Batch, VehicleModel
from regen_env.profiles import Profile

REWARD_SCALE = 0.01
"""Rewards (kJ) times this are what the value head and PPO see: returns of order 1-5."""


class BoundsScaler(BaseFeaturesExtractor):
    """Affine map of the observation box onto [-1, 1] (the bounds are buffers, saved)."""

    def __init__(self, observation_space: gym.spaces.Box) -> None:
        """Store the centre and half-width of the box."""
        super().__init__(observation_space, features_dim=int(observation_space.shape[0]))
        low = torch.as_tensor(observation_space.low, dtype=torch.float32)
        high = torch.as_tensor(observation_space.high, dtype=torch.float32)
        self.register_buffer("centre", (high + low) / 2)
        self.register_buffer("half_width", torch.clamp((high - low) / 2, min=1e-6))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """Scaled observations."""
        centre, half_width = self.get_buffer("centre"), self.get_buffer("half_width")
        return (observations - centre) / half_width


@dataclass(frozen=True)
class PolicyConfig:
    """Network layout of the actor-critic."""

    hidden: tuple[int, ...] = (128, 128)
    """Hidden layer widths of the policy and value networks (separate, same widths)."""
    delta_actions: bool = True
    """Under a rate limit, act on level changes (ActionCoding) instead of levels."""

    def __post_init__(self) -> None:
        """Validate the layout here, so a bad one fails on load, not in torch after work."""
        hidden = self.hidden
        if isinstance(hidden, str | bytes) or not isinstance(hidden, Sequence) or not hidden \
                or not all(is_count(w) for w in hidden):
            raise ValueError(f"policy.hidden: must be a non-empty list of integers >= 1 (the "
                             f"hidden layers' widths), got {hidden!r}")
        if not isinstance(self.delta_actions, bool):
            raise ValueError(f"policy.delta_actions: must be true or false, "
                             f"got {self.delta_actions!r}")
        object.__setattr__(self, "hidden", tuple(int(w) for w in hidden))  # hashable, JSON


def is_count(value: Any) -> bool:
    """Whether ``value`` is a count (a layer width, epochs, steps): an integer >= 1.

    Not a bool: ``True < 1`` is False, so a bool passed a plain ``>= 1`` check.
    """
    return isinstance(value, numbers.Integral) and not isinstance(value, bool) \
        and int(value) >= 1


def policy_kwargs(config: PolicyConfig) -> dict[str, Any]:
    """``policy_kwargs`` for MaskablePPO / MaskableActorCriticPolicy."""
    return {"net_arch": {"pi": list(config.hidden), "vf": list(config.hidden)},
            "features_extractor_class": BoundsScaler, "activation_fn": torch.nn.Tanh}


@dataclass(frozen=True)
class ActionCoding:
    """How the policy's discrete action maps to the env's front torque level.

    With a rate limit D the policy acts on the *change*: action a in [0, 2D] commands the
    previous applied level + a - D, so "ramp up as fast as allowed" (what the DP mostly does
    under D = 3) is one constant action instead of a different level every step. Without a
    limit the action is the level itself. The previous level is read from the observation
    (``applied_level_frac``), so the coding needs no access to the env.
    """

    n_levels: int
    """Number of levels N."""
    max_step: int | None
    """Rate limit D (None: no limit, absolute levels)."""
    delta: bool = True
    """Act on level changes when there is a rate limit (False: absolute levels, masked)."""

    @property
    def relative(self) -> bool:
        """Whether actions are level changes (a rate limit and delta coding)."""
        return self.delta and self.max_step is not None

    @property
    def n_actions(self) -> int:
        """Size of the policy's action space."""
        return 2 * self.max_step + 1 if self.relative else self.n_levels  # type: ignore

    def previous(self, obs: np.ndarray) -> np.ndarray:
        """Applied level in the observation(s)."""
        frac = np.asarray(obs, dtype=np.float64)[..., K.OBS_LEVEL]
        return np.rint(frac * (self.n_levels - 1)).astype(np.int64)

    def to_level(self, action: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Env level(s) of policy action(s)."""
        if not self.relative:
            return np.asarray(action, np.int64)
        return self.previous(obs) + np.asarray(action, np.int64) - self.max_step

    def encode(self, levels: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Policy action(s) that command the given rate-feasible level(s)."""
        if not self.relative:
            return np.asarray(levels, np.int64)
        return np.asarray(levels, np.int64) - self.previous(obs) + self.max_step

    def masks(self, obs: np.ndarray) -> np.ndarray:
        """Feasible policy actions. Shape: obs.shape[:-1] + (n_actions,).

        The levels that may follow each observation's applied level
        (:func:`regen_env.levels.feasible_levels`), as the coding's actions.
        """
        obs = np.asarray(obs)
        levels = feasible_levels(self.previous(obs), self.n_levels, self.max_step)
        if not self.relative:
            return levels
        level = self.to_level(np.arange(self.n_actions), obs[..., None, :])
        inside = (level >= 0) & (level < self.n_levels)
        return inside & np.take_along_axis(levels, np.clip(level, 0, self.n_levels - 1), -1)


def coding_for(env: EnvConfig, config: PolicyConfig) -> ActionCoding:
    """The action coding of a policy for an env."""
    return ActionCoding(env.n_levels, env.max_level_step, config.delta_actions)


def make_policy(env: EnvConfig, config: PolicyConfig) -> MaskableActorCriticPolicy:
    """A fresh policy for an env."""
    low, high = observation_bounds(env.model)
    obs_space = gym.spaces.Box(low, high, dtype=np.float32)
    return MaskableActorCriticPolicy(obs_space,
                                     gym.spaces.Discrete(coding_for(env, config).n_actions),
                                     lambda _: 3e-4, **policy_kwargs(config))


_HUGE_NEG = -1e8
"""The logit sb3-contrib's ``MaskableCategorical`` gives a masked action."""


def masked_log_probs(policy: MaskableActorCriticPolicy, obs: torch.Tensor,
                     masks: torch.Tensor) -> torch.Tensor:
    """The policy's masked action log-probabilities, ``get_distribution(...).logits``'s values.

    The same operations as sb3-contrib's ``MaskableCategorical`` (normalise, mask to -1e8,
    normalise again), bit for bit (``tests/test_bc.py``), without building two distribution
    objects and validating their arguments at every call: BC evaluates it once per
    minibatch, where those objects were a tenth of a fit (docs/speed.md).

    Args:
        policy: the policy.
        obs: observations. Shape: (B, N_OBS).
        masks: feasible actions, bool. Shape: (B, A).
    """
    # the call get_distribution makes (the base class's: one extractor, one tensor)
    features = super(MaskableActorCriticPolicy, policy).extract_features(
        obs, policy.pi_features_extractor)
    raw = policy.action_net(policy.mlp_extractor.forward_actor(features))
    logits = raw - raw.logsumexp(dim=-1, keepdim=True)
    logits = torch.where(masks, logits, torch.tensor(_HUGE_NEG, dtype=logits.dtype))
    return logits - logits.logsumexp(dim=-1, keepdim=True)


@contextlib.contextmanager
def distribution_checks_off() -> Iterator[None]:
    """Torch's argument checks of every distribution object off, restored on exit.

    SB3 builds a masked categorical distribution at every rollout step and minibatch, and
    torch checks its arguments each time ("validation may be expensive, so you may want to
    disable it once a model is working": ``Distribution.set_default_validate_args``). The
    checks change no number; without them ``regen ppo`` ran 4-21 % faster, with the same
    weights (docs/speed.md, "PPO without distribution checks").
    """
    before = Distribution._validate_args
    Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        Distribution.set_default_validate_args(before)


def policy_controller(policy: MaskableActorCriticPolicy, coding: ActionCoding
                      ) -> Callable[[np.ndarray], np.ndarray]:
    """A learned policy's greedy feasible level for a batch of observations (B, N_OBS)."""

    def control(obs: np.ndarray) -> np.ndarray:
        action, _ = policy.predict(obs, deterministic=True, action_masks=coding.masks(obs))
        return np.asarray(coding.to_level(action, obs), np.int64)

    return control


def greedy_rollout(policy: MaskableActorCriticPolicy, coding: ActionCoding, model: VehicleModel,
                   profiles: list[Profile] | tuple[Profile, ...],
                   before_step: Callable[[int, np.ndarray, Batch], None] | None = None
                   ) -> np.ndarray:
    """Drive every profile with the policy's greedy action, one batched kernel call a stage.

    Each car starts as ``env.reset`` puts it (level 0) and its episode ends where the env's
    would: stopped (``terminated``) or at its profile's end (``truncated``). The decisions
    are one batched forward pass a stage; a single env's are one pass per observation, and
    float32 rounding can differ between the two: on 256 profiles each, the same decisions
    for two D = 3 policies and one no-limit policy, one near-tie decided the other way for
    another no-limit policy (0.03 kJ on one profile; docs/agents.md).

    Args:
        policy: the policy.
        coding: its action coding.
        model: the car (``EnvConfig.model``).
        profiles: one car per profile.
        before_step: called with the stage, the observations (B, N_OBS) and the batch
            before each stage's decision; every car is stepped until all have ended.

    Returns:
        Each car's battery energy at its episode's end [kJ] (the ledger's ``battery_kj``,
        what :func:`agents.base.run_episode` reports). Shape: (len(profiles),).
    """
    batch = model.new_batch(len(profiles), max(p.t_s.size for p in profiles))
    for b, prof in enumerate(profiles):
        model.load(batch, b, prof, 0)
    model.observe(batch)
    control = policy_controller(policy, coding)
    battery = np.full(len(profiles), np.nan)
    ledger = np.empty((len(profiles), K.N_LEDGER))
    stage = 0
    while np.isnan(battery).any():
        now = batch.obs.copy()
        if before_step is not None:
            before_step(stage, now, batch)
        batch.command[:] = control(now)  # SB3's predict runs without gradients
        model.step(batch)
        ended = np.isnan(battery) & ((batch.out[:, K.O_STOPPED] > 0.0)
                                     | (batch.out[:, K.O_TRUNC] > 0.0))
        K.ledgers(batch.state, batch.params, ledger)  # read as each episode ends
        battery[ended] = ledger[ended, _BATTERY]
        stage += 1
    return battery


_BATTERY = K.LEDGER_KEYS.index("battery_kj")
