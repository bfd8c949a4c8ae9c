"""The DP's action values as BC's targets, and the scores of a policy against them.

Each BC sample is a state with a row of the DP's action values ``Demonstrations.q_kj``
(the value of every level from it, Q = R + V). :func:`coded_action_values` reads them in
the policy's action coding; the targets are softmax(-regret / tau) over the feasible
actions (:func:`log_soft_targets`, :mod:`agents.bc` explains why) or the best level
(:func:`dp_best_levels`); :func:`bc_accuracy`, :func:`bc_regret_kj` and the fit's metrics
score the policy's greedy actions on the DP's transitions.
"""

from __future__ import annotations

import numpy as np
import torch
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy

from agents.dataset import Q_UNREACHABLE_KJ, Demonstrations
from agents.network import ActionCoding


def dp_best_levels(q_kj: np.ndarray, rows: np.ndarray, obs: np.ndarray,
                   coding: ActionCoding) -> np.ndarray:
    """The level with the best DP action value among those feasible from each state. (S,)."""
    values, feasible = coded_action_values(q_kj, rows, obs, coding)
    best = np.where(feasible, values, -np.inf).argmax(axis=1)
    return coding.to_level(best, obs)


def coded_action_values(q_kj: np.ndarray, rows: np.ndarray, obs: np.ndarray,
                        coding: ActionCoding) -> tuple[np.ndarray, np.ndarray]:
    """The DP's action values of each row's policy actions, and which actions are feasible.

    Args:
        q_kj: ``Demonstrations.q_kj``, shape (T, N).
        rows: the ``q_kj`` row of each sample, shape (S,).
        obs: the samples' observations (their applied level sets the feasible actions).
        coding: the policy's action coding.

    Returns:
        (values [kJ], feasible), both of shape (S, coding.n_actions).
    """
    feasible = coding.masks(obs)
    if not coding.relative:
        values = q_kj[rows]
    else:
        level = coding.to_level(np.arange(coding.n_actions)[None, :], obs[:, None, :])
        values = np.take_along_axis(q_kj[rows], np.clip(level, 0, coding.n_levels - 1),
                                    axis=1)
    feasible = feasible & (values > Q_UNREACHABLE_KJ / 2)
    return values, feasible


def log_soft_targets(q_kj: np.ndarray, rows: np.ndarray, obs: np.ndarray,
                     coding: ActionCoding, temperature_kj: float) -> np.ndarray:
    """The log targets: log softmax(-regret / tau) on feasible actions, -inf elsewhere; (S, A)."""
    values, feasible = coded_action_values(q_kj, rows, obs, coding)
    values = np.where(feasible, values.astype(np.float64), -np.inf)
    logits = (values - values.max(axis=1, keepdims=True)) / temperature_kj
    log_z = np.log(np.exp(logits).sum(axis=1, keepdims=True))
    return (logits - log_z).astype(np.float32)


def soft_targets(q_kj: np.ndarray, rows: np.ndarray, obs: np.ndarray, coding: ActionCoding,
                 temperature_kj: float) -> np.ndarray:
    """softmax(-regret / temperature) over each sample's feasible actions. Shape (S, A)."""
    return np.exp(log_soft_targets(q_kj, rows, obs, coding, temperature_kj))


def soft_target_loss(logits: torch.Tensor, log_q: torch.Tensor, kind: str,
                      feasible: torch.Tensor | None = None) -> torch.Tensor:
    """Per-sample loss of masked policy logits against log targets (``BCConfig.target_loss``).

    Infeasible actions have log_q = -inf and (masked) probability 0: they contribute 0.
    ``feasible`` is ``isfinite(log_q)``, if the caller has it already (BC: once per fit).
    """
    if feasible is None:
        feasible = torch.isfinite(log_q)
    # 0 for both where infeasible: every term there is then 0, and no inf * 0 reaches the
    # gradient
    log_pi = torch.where(feasible, torch.log_softmax(logits, dim=1), 0.0)
    log_q = torch.where(feasible, log_q, 0.0)
    if kind == "cross_entropy":
        return -(torch.exp(log_q) * log_pi).sum(dim=1)
    return (torch.exp(log_pi) * (log_pi - log_q)).sum(dim=1)  # KL(pi || q)


def _greedy_actions(policy: MaskableActorCriticPolicy, demos: Demonstrations,
                    coding: ActionCoding) -> np.ndarray:
    """The policy's deterministic, masked actions on the DP's transitions."""
    with torch.no_grad():
        actions, _ = policy.predict(demos.obs, deterministic=True,
                                    action_masks=coding.masks(demos.obs))
    return np.asarray(actions, np.int64)


def bc_accuracy(policy: MaskableActorCriticPolicy, demos: Demonstrations,
                coding: ActionCoding, tolerance: int = 0) -> float:
    """Share of transitions where the greedy masked level is within ``tolerance`` levels."""
    return _accuracy(_greedy_actions(policy, demos, coding), demos, coding, tolerance)


def _accuracy(actions: np.ndarray, demos: Demonstrations, coding: ActionCoding,
              tolerance: int = 0) -> float:
    return float(np.mean(np.abs(coding.to_level(actions, demos.obs) - demos.actions)
                         <= tolerance))


def bc_regret_kj(policy: MaskableActorCriticPolicy, demos: Demonstrations,
                 coding: ActionCoding) -> float:
    """Mean one-step regret [kJ] of the policy's greedy action on the DP's transitions.

    Regret is max Q - Q(action) with the DP's action values: 0 when the policy always picks
    an action as good as the DP's.
    """
    return float(np.mean(_regrets_kj(_greedy_actions(policy, demos, coding),
                                     regret_table_kj(demos, coding))))


OPTIMAL_TOL_KJ = 0.01
"""An action within this of the best action value counts as optimal (``optimal_rate``)."""


def regret_table_kj(demos: Demonstrations, coding: ActionCoding) -> np.ndarray:
    """Regret [kJ] of every coded action on the DP's transitions (max Q - Q). (T, A)."""
    values, feasible = coded_action_values(demos.q_kj, np.arange(demos.obs.shape[0]),
                                           demos.obs, coding)
    return np.where(feasible, values, -np.inf).max(axis=1, keepdims=True) - values


def _regrets_kj(actions: np.ndarray, table_kj: np.ndarray) -> np.ndarray:
    return table_kj[np.arange(actions.size), actions]


def fit_scores(policy: MaskableActorCriticPolicy, demos: Demonstrations, coding: ActionCoding,
               table_kj: np.ndarray) -> dict[str, float]:
    """Accuracy, optimal rate and mean regret from one prediction pass.

    Accuracy: the DP's very action; optimal rate: an action as good as the DP's (ties count,
    within OPTIMAL_TOL_KJ). ``table_kj``: :func:`regret_table_kj` of the same demos.
    """
    actions = _greedy_actions(policy, demos, coding)
    regrets = _regrets_kj(actions, table_kj)
    return {"accuracy": _accuracy(actions, demos, coding),
            "optimal_rate": float(np.mean(regrets <= OPTIMAL_TOL_KJ)),
            "regret_kj": float(np.mean(regrets))}
