"""The learned policy: an sb3-contrib MaskablePPO actor-critic, trained first by BC.

BC trains the very ``MaskableActorCriticPolicy`` that PPO fine-tunes, through
``policy.evaluate_actions`` (log-likelihood of the DP's actions under the rate-limit masks,
plus the value head fitted to the demonstrations' discounted returns), so nothing is
converted between the two.

Cost-sensitive targets (``BCConfig.q_temperature_kj``, the default): instead of the one level
the DP picked, the target is a distribution over every feasible action, softmax(-regret / tau)
with regret = max Q - Q from the DP's action values (``Demonstrations.q_kj``). This is
imitation with the expert's cost-to-go (AggreVaTe, Ross & Bagnell 2014). It matters because
the policy is causal: one observation stands for many futures. With the pedal still at 0 the
DP's label is level 0 when nothing follows (every level ties) and full front torque when an
emergency press follows within the interval; hard labels average those into level 0 and lose
a third of the press's energy, while the regrets say that full torque costs nothing in the
first case, so the cloned policy learns to be ready.

How the policy meets those targets matters for the same reason (``BCConfig.target_loss``).
Cross-entropy to them makes the greedy action the one that is most *often* near-best over
the futures an observation stands for; the default, KL(pi || targets) = E_pi[regret] / tau -
H(pi) + const, makes it the one with the least *expected* regret, which is what a causal
policy should minimise. On the held-out split the two are within seed noise of each other
(README, "Learned agents").

Which states are labelled (``BCConfig.resolved``): the DP's transitions always; under a
rate limit also the states the fitted policy itself visits on the dataset's profiles (one
DAgger round, :func:`visited_states`), without one the dataset's off-path labels instead.

Observations are scaled to [-1, 1] by the env's own bounds inside the policy
(:class:`BoundsScaler`), so checkpoints take raw env observations.

The parts: :mod:`agents.network` (the actor-critic and the action coding), :mod:`agents.bc`
(behaviour cloning and its labels), :mod:`agents.checkpoints` (``policy.pt`` and
``policy.json``). This module gathers their public names.
"""

from __future__ import annotations

from agents.bc import (
    OPTIMAL_TOL_KJ,
    TARGET_LOSSES,
    BCConfig,
    bc_accuracy,
    bc_regret_kj,
    coded_action_values,
    dp_best_levels,
    log_soft_targets,
    soft_targets,
    train_bc,
    visited_states,
)
from agents.checkpoints import (
    POLICY_FORMAT_VERSION,
    checkpoint_env,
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
           "dp_best_levels", "load_policy", "log_soft_targets", "make_policy",
           "policy_config", "policy_kwargs", "save_policy", "soft_targets", "train_bc",
           "visited_states"]
