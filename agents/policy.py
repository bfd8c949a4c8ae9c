"""The learned policy: an sb3-contrib MaskablePPO actor-critic, trained first by BC.

The parts: :mod:`agents.network` (the actor-critic and the action coding), :mod:`agents.bc`
(behaviour cloning of the DP's action values, DAgger; its docstring explains the targets and
the losses), :mod:`agents.bc_targets` (the targets and the fit's scores),
:mod:`agents.checkpoints` (``policy.pt`` and ``policy.json``). This module gathers their
public names.
"""

from __future__ import annotations

from agents.bc import TARGET_LOSSES, BCConfig, train_bc, visited_states
from agents.bc_targets import (
    OPTIMAL_TOL_KJ,
    bc_accuracy,
    bc_regret_kj,
    coded_action_values,
    dp_best_levels,
    log_soft_targets,
    soft_targets,
)
from agents.checkpoints import (
    POLICY_FORMAT_VERSION,
    checkpoint_env,
    forget_policy,
    load_policy,
    policy_config,
    save_policy,
)
from agents.network import (
    REWARD_SCALE,
    ActionCoding,
    BoundsScaler,
    PolicyConfig,
    coding_for,
    make_policy,
    policy_kwargs,
)

__all__ = ["OPTIMAL_TOL_KJ", "POLICY_FORMAT_VERSION", "REWARD_SCALE", "TARGET_LOSSES",
           "ActionCoding", "BCConfig", "BoundsScaler", "PolicyConfig", "bc_accuracy",
           "bc_regret_kj", "checkpoint_env", "coded_action_values", "coding_for",
           "dp_best_levels", "forget_policy", "load_policy", "log_soft_targets", "make_policy",
           "policy_config", "policy_kwargs", "save_policy", "soft_targets", "train_bc",
           "visited_states"]
