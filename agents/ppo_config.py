"""PPO fine-tuning's hyperparameters, validated (:class:`PPOConfig`; used by :mod:`agents.ppo`).

Every field is documented where it is declared; ``regen train``'s YAML ``ppo:`` section and
``regen ppo``'s options override them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agents.network import is_count


@dataclass(frozen=True)
class PPOConfig:
    """PPO fine-tuning hyperparameters (CleanRL-style: one documented field each)."""

    total_timesteps: int = 200_000
    """Environment steps of fine-tuning, warm-up included, rounded up to whole rollouts of
    ``n_envs * n_steps`` as SB3 does (the warm-up too): SB3 collects whole rollouts."""
    n_envs: int = 32
    """Cars simulated together (one kernel call per step)."""
    n_steps: int = 64
    """Rollout length per car between updates."""
    batch_size: int = 512
    """Minibatch size."""
    n_epochs: int = 4
    """Passes over each rollout."""
    learning_rate: float = 3e-5
    """Adam step size: low, to stay near the BC policy."""
    clip_range: float = 0.1
    """PPO ratio clip: small, for the same reason."""
    target_kl: float | None = 0.02
    """Early stop of an update once the KL to the rollout policy exceeds this (None: no)."""
    ent_coef: float = 0.0
    """Entropy bonus (none: BC already gives a spread)."""
    gamma: float = 0.99
    """Discount (the BC value head was fitted with the same)."""
    anchor_coef: float = 1.0
    """Weight of KL(pi_BC || pi) in the PPO loss (``AnchoredPPO``; 0: plain MaskablePPO).
    Only when fine-tuning; PPO from scratch has no anchor. With 1, validation stayed within
    0.03 % of BC over 200 000 steps in both settings; without it, a BC policy trained with
    cross-entropy targets drifted 2.6 % down (docs/agents.md)."""
    value_warmup_steps: int = 8192
    """First steps with the actor frozen, so the critic adapts before the actor moves."""
    eval_every: int = 16384
    """Steps between evaluations on the validation split."""
    min_gain: float = 0.001
    """A checkpoint replaces the kept policy (BC's to begin with) only if it scores more than
    this fraction above it on the validation split's worst family (% of the DP): smaller
    gains were within the validation split's noise and did not hold on the test split."""
    checkpoint_every: int = 32768
    """Steps between SB3 checkpoints (for ``resume``), rounded down to a multiple of
    ``n_envs`` (at least ``n_envs``): SB3's callbacks count vector steps."""
    seed: int = 0
    """Seed of the policy, PPO and the training profiles' generators."""

    def __post_init__(self) -> None:
        """Validate the counts and rates; raise ValueError naming the field."""
        for name in ("total_timesteps", "n_envs", "n_steps", "batch_size", "n_epochs",
                     "eval_every", "checkpoint_every"):
            if not is_count(getattr(self, name)):
                raise ValueError(f"ppo.{name}: must be an integer >= 1, "
                                 f"got {getattr(self, name)!r}")
        for name in ("learning_rate", "clip_range"):  # `> 0` alone lets infinity through
            if not 0 < getattr(self, name) < math.inf:
                raise ValueError(f"ppo.{name}: must be finite and > 0, "
                                 f"got {getattr(self, name)!r}")
        for name in ("anchor_coef", "ent_coef", "value_warmup_steps", "seed"):
            if not 0 <= getattr(self, name) < math.inf:
                raise ValueError(f"ppo.{name}: must be finite and >= 0, "
                                 f"got {getattr(self, name)!r}")
        if not math.isfinite(self.min_gain):  # negative is allowed: keep the final policy
            raise ValueError(f"ppo.min_gain: must be finite, got {self.min_gain!r}")
        if self.target_kl is not None and not 0 < self.target_kl < math.inf:
            raise ValueError(f"ppo.target_kl: must be finite and > 0 or null (no early stop), "
                             f"got {self.target_kl!r}")  # 0 would stop every update at once
        if not 0 < self.gamma <= 1:
            raise ValueError(f"ppo.gamma: must be in (0, 1], got {self.gamma!r}")
        self._check_batch()

    def _check_batch(self) -> None:
        """Refuse a minibatch that does not split one rollout.

        It needs >= 2 steps (SB3 normalises the advantages over it) and no more than the
        rollout's ``n_envs * n_steps`` (SB3 would clip it).
        """
        rollout = self.n_envs * self.n_steps
        if not 2 <= self.batch_size <= rollout:
            raise ValueError(f"ppo.batch_size: must be in [2, ppo.n_envs x ppo.n_steps = "
                             f"{self.n_envs} x {self.n_steps} = {rollout}], "
                             f"got {self.batch_size}")
