"""Behaviour cloning of the DP: the policy that PPO fine-tunes, trained on the DP's action values.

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
(docs/agents.md).

Which states are labelled (``BCConfig.resolved``): the DP's transitions always; under a
rate limit also the states the fitted policy itself visits on the dataset's profiles (one
DAgger round, :func:`visited_states`), without one the dataset's off-path labels instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy

from agents.bc_targets import (
    dp_best_levels,
    fit_scores,
    log_soft_targets,
    regret_table_kj,
    soft_target_loss,
)
from agents.dataset import AUGMENT_PER_STAGE, Demonstrations
from agents.network import (
    REWARD_SCALE,
    ActionCoding,
    PolicyConfig,
    coding_for,
    greedy_rollout,
    is_count,
    make_policy,
    masked_log_probs,
)
from regen_env.config import EnvConfig
from regen_env.model import Batch
from regen_env.profiles import Profile

TARGET_LOSSES = ("expected_regret", "cross_entropy")
"""Values of ``BCConfig.target_loss``."""


@dataclass(frozen=True)
class BCConfig:
    """Behaviour-cloning hyperparameters."""

    epochs: int | None = None
    """Passes over the demonstrations. None (:meth:`resolved`): 30 under a rate limit; 60
    without one, where each pass sees a fresh eighth of the off-path labels (below), so
    each label is seen 7.5 times (docs/agents.md)."""
    batch_size: int = 256
    """Transitions per gradient step."""
    learning_rate: float = 1e-3
    """Adam step size."""
    value_coef: float = 0.5
    """Weight of the value-head regression (returns scaled by REWARD_SCALE)."""
    gamma: float = 0.99
    """Discount of the value targets (PPO's, so the critic starts calibrated)."""
    q_temperature_kj: float | None = 0.3
    """Temperature tau [kJ] of the cost-sensitive targets softmax(-regret / tau) (module
    docstring); None clones the DP's chosen actions (hard labels). 0.3 kJ: below the regret
    of missing an emergency press (several kJ), above the spread of near-equivalent splits,
    which then share the target; 0.1-1 kJ scored within 0.3 % of each other on validation
    (with the cross-entropy loss)."""
    target_loss: str = "expected_regret"
    """How the policy meets the cost-sensitive targets q = softmax(-regret / tau).
    ``"expected_regret"``: minimise KL(pi || q) = E_pi[regret] / tau - H(pi) + const. Where
    one observation stands for several futures its minimiser is softmax(-E[regret | obs] /
    tau): the greedy action is the one with the least expected regret. ``"cross_entropy"``:
    minimise CE(q, pi), whose minimiser E[q | obs] makes the greedy action the one most
    often near-best, which can be a costly gamble (the synthetic case in the tests)."""
    off_path_weight: float | None = None
    """Loss weight of each off-path label relative to a transition; 0 ignores them. None
    (:meth:`resolved`): 1 / (labels per stage) without a rate limit (a stage's off-path labels
    weigh as much as its on-path transition), 0 under one. A weight w < 1 is met by
    sampling: each epoch draws a random w-share of the labels, each at weight 1 (the same
    loss in expectation at w times the cost; with all of them at weight 1/8, BC without a
    limit spent 85 % of its time on these labels). Without a limit the applied
    level changes nothing, but on the DP's paths it predicts the DP's next level, and BC on
    the paths alone leans on it; the off-path labels show every level in the same state.
    Under a limit they teach step-downs that cost on held-out profiles (docs/agents.md)."""
    dagger_rounds: int | None = None
    """Rounds of DAgger (:func:`visited_states`): label the states the fitted policy visits
    on the dataset's profiles with the DP's action values and refit. Needs a dataset that
    records its profile seed. None (:meth:`resolved`): 1 under a rate limit, where the
    visited states replace the off-path labels, 0 without one (on top of the off-path
    labels it added nothing there)."""
    dagger_epochs: int = 10
    """Epochs of each DAgger refit, which goes on from the fit before it (its weights, a
    fresh Adam). On the D = 3 selection split, seeds 0, 1, 2: worst family 98.38, 98.38,
    98.36 % of the DP and mean 99.71 % with 10 such epochs, against 98.34, 98.33, 98.37 %
    and 99.69-99.71 % with 30 from fresh weights, in 40 % of the time (docs/agents.md)."""
    visited_weight: float = 1.0
    """Loss weight of each visited state relative to a transition."""
    seed: int = 0
    """Torch seed (initial weights, minibatch order)."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """Network layout."""

    def __post_init__(self) -> None:
        """Validate the counts, rates and choices; raise ValueError naming the field."""
        for name in ("epochs", "batch_size", "dagger_epochs"):
            if getattr(self, name) is not None and not is_count(getattr(self, name)):
                raise ValueError(f"bc.{name}: must be an integer >= 1, "
                                 f"got {getattr(self, name)!r}")
        if not 0 < self.learning_rate < math.inf:  # NaN fails every comparison
            raise ValueError(f"bc.learning_rate: must be finite and > 0, "
                             f"got {self.learning_rate!r}")
        for name in ("value_coef", "visited_weight", "seed", "off_path_weight",
                     "dagger_rounds"):
            value = getattr(self, name)
            if value is not None and not 0 <= value < math.inf:
                raise ValueError(f"bc.{name}: must be finite and >= 0, got {value!r}")
        if self.q_temperature_kj is not None and not 0 < self.q_temperature_kj < math.inf:
            raise ValueError(f"bc.q_temperature_kj: must be finite and > 0 or None (hard "
                             f"labels), got {self.q_temperature_kj!r}")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"bc.gamma: must be in (0, 1], got {self.gamma!r}")
        if self.target_loss not in TARGET_LOSSES:
            raise ValueError(f"bc.target_loss: must be one of {TARGET_LOSSES}, "
                             f"got {self.target_loss!r}")

    def resolved(self, env: EnvConfig, augment_per_stage: int = AUGMENT_PER_STAGE
                 ) -> BCConfig:
        """This config with its rate-limit-dependent defaults (the None fields) filled in.

        Args:
            env: the env of the demonstrations.
            augment_per_stage: their off-path labels per stage (``Demonstrations``).
        """
        limited = env.max_level_step is not None
        weight = self.off_path_weight
        rounds = self.dagger_rounds
        return replace(self, epochs=(30 if limited else 60) if self.epochs is None
                       else self.epochs,
                       off_path_weight=(0.0 if limited else 1.0 / augment_per_stage)
                       if weight is None else weight,
                       dagger_rounds=(1 if limited else 0) if rounds is None else rounds)


def train_bc(demos: Demonstrations, config: BCConfig,
             log: Any = None) -> tuple[MaskableActorCriticPolicy, dict[str, float]]:
    """Fit the policy to the DP (hard or cost-sensitive targets) and its value head.

    With ``config.dagger_rounds`` > 0, each round replays the fitted policy on the dataset's
    own profiles, labels the states it visits with the DP's action values of the same
    stage (:func:`visited_states`), and refits on everything so far for
    ``config.dagger_epochs``, from the weights it has.

    Returns:
        (policy, metrics with the final training accuracy, mean regret and losses).
    """
    if config.target_loss not in TARGET_LOSSES:
        raise ValueError(f"bc.target_loss: must be one of {TARGET_LOSSES}, "
                         f"got {config.target_loss!r}")
    if config.q_temperature_kj is not None and not config.q_temperature_kj > 0:
        raise ValueError(f"bc.q_temperature_kj: must be > 0 or None, "
                         f"got {config.q_temperature_kj!r}")
    config = config.resolved(demos.env, demos.augment_per_stage)
    assert config.dagger_rounds is not None and config.off_path_weight is not None
    if config.dagger_rounds < 0:
        raise ValueError(f"bc.dagger_rounds: must be >= 0, got {config.dagger_rounds!r}")
    if config.off_path_weight < 0:
        raise ValueError(f"bc.off_path_weight: must be >= 0, got {config.off_path_weight!r}")
    coding = coding_for(demos.env, config.policy)
    n_aug = demos.aug_obs.shape[0] if config.off_path_weight > 0 else 0
    # Trajectory transitions, then the off-path labels (no return: no value target).
    obs = np.concatenate([demos.obs, demos.aug_obs[:n_aug]])
    rows = np.concatenate([np.arange(demos.obs.shape[0]), demos.aug_rows[:n_aug]])
    levels = np.concatenate([demos.actions, demos.aug_actions[:n_aug]])
    sampled = 0.0 < config.off_path_weight < 1.0  # a share drawn per epoch, at weight 1
    weight = np.concatenate([np.ones(demos.obs.shape[0]),
                             np.full(n_aug, 1.0 if sampled else config.off_path_weight)])
    drawn = np.concatenate([np.zeros(demos.obs.shape[0], bool), np.full(n_aug, sampled)])
    profiles = demos.profiles() if config.dagger_rounds else []
    def log_round(r: int) -> Any:
        return None if log is None else lambda m: log(m | {"dagger_round": r})

    assert config.epochs is not None  # resolved
    policy, metrics = _fit(demos, config, coding, (obs, rows, levels, weight, drawn),
                           config.epochs, None, log_round(0))
    for r in range(1, config.dagger_rounds + 1):
        v_obs, v_rows = visited_states(policy, coding, demos, profiles)
        obs, rows = np.concatenate([obs, v_obs]), np.concatenate([rows, v_rows])
        levels = np.concatenate([levels, dp_best_levels(demos.q_kj, v_rows, v_obs, coding)])
        weight = np.concatenate([weight, np.full(v_rows.size, config.visited_weight)])
        drawn = np.concatenate([drawn, np.zeros(v_rows.size, bool)])
        policy, metrics = _fit(demos, config, coding, (obs, rows, levels, weight, drawn),
                               config.dagger_epochs, policy, log_round(r))
    return policy, metrics | {"off_path_weight": config.off_path_weight,
                              "dagger_rounds": config.dagger_rounds}


def _fit(demos: Demonstrations, config: BCConfig, coding: ActionCoding,
         states: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
         epochs: int, warm: MaskableActorCriticPolicy | None,
         log: Any) -> tuple[MaskableActorCriticPolicy, dict[str, float]]:
    """A policy fitted to labelled states; the first T are the transitions.

    Args:
        demos: the dataset (action values, returns, the metrics' transitions).
        config: BC settings.
        coding: the policy's action coding.
        states: per state, its observation (S, N_OBS), the ``q_kj`` row with its action
            values (S,), its hard label (a level, S), its loss weight (S,) and whether it
            is drawn (S,): the sampled off-path labels, of which each epoch takes a fresh
            ``off_path_weight`` share; the other states are in every epoch.
        epochs: passes over them.
        warm: the policy whose weights the fit starts from (a new one is returned; the
            optimizer starts afresh); None: fresh weights (``config.seed``).
        log: called with each epoch's metrics, if given.
    """
    obs_np, rows, levels, weight_np, drawn_np = states
    assert config.off_path_weight is not None  # resolved
    torch.manual_seed(config.seed)
    policy = make_policy(demos.env, config.policy)
    if warm is not None:
        policy.load_state_dict(warm.state_dict())
    # foreach: the same arithmetic as the per-tensor loop (the same weights), fewer calls
    opt = torch.optim.Adam(policy.parameters(), lr=config.learning_rate, foreach=True)
    obs = torch.as_tensor(obs_np)
    acts = torch.as_tensor(coding.encode(levels, obs_np))
    masks = torch.as_tensor(coding.masks(obs_np))
    log_q = q_feasible = None
    if config.q_temperature_kj is not None:
        log_q = torch.as_tensor(log_soft_targets(demos.q_kj, rows, obs_np, coding,
                                                 config.q_temperature_kj))
        q_feasible = torch.isfinite(log_q)
    n_traj = demos.obs.shape[0]
    target_v = torch.zeros(obs.shape[0])
    target_v[:n_traj] = torch.as_tensor(demos.returns_to_go(config.gamma) * REWARD_SCALE,
                                        dtype=torch.float32)
    has_v = torch.arange(obs.shape[0]) < n_traj
    weight = torch.as_tensor(weight_np, dtype=torch.float32)
    gen = torch.Generator().manual_seed(config.seed)
    metrics: dict[str, float] = {}
    table_kj = regret_table_kj(demos, coding)  # for the metrics
    always = torch.as_tensor(np.flatnonzero(~drawn_np))
    drawn = torch.as_tensor(np.flatnonzero(drawn_np))
    n_drawn = int(round(config.off_path_weight * drawn.numel()))
    for epoch in range(epochs):
        perm = epoch_order(always, drawn, n_drawn, gen)
        for start in range(0, perm.numel(), config.batch_size):
            idx = perm[start:start + config.batch_size]
            if log_q is None:
                values, log_prob, _ = policy.evaluate_actions(obs[idx], acts[idx],
                                                              action_masks=masks[idx])
                fit = -log_prob
            else:
                assert q_feasible is not None  # with log_q
                fit = soft_target_loss(masked_log_probs(policy, obs[idx], masks[idx]),
                                       log_q[idx], config.target_loss, q_feasible[idx])
                values = policy.predict_values(obs[idx])
            loss_pi = (weight[idx] * fit).sum() / weight[idx].sum()
            sel = has_v[idx]
            loss_v = (torch.nn.functional.mse_loss(values.flatten()[sel], target_v[idx][sel])
                      if sel.any() else torch.zeros(()))
            loss = loss_pi + config.value_coef * loss_v
            opt.zero_grad()
            loss.backward()
            opt.step()
        if log is None and epoch + 1 < epochs:
            continue  # the scores (a prediction pass) are returned for the last epoch only
        metrics = {"epoch": epoch + 1, "loss_pi": float(loss_pi.detach()),
                   "loss_v": float(loss_v.detach()),
                   **fit_scores(policy, demos, coding, table_kj)}
        if log is not None:
            log(metrics)
    return policy, metrics


def epoch_order(always: torch.Tensor, drawn: torch.Tensor, n_drawn: int,
                gen: torch.Generator) -> torch.Tensor:
    """One epoch's order of states: all of ``always`` and ``n_drawn`` of ``drawn``, shuffled.

    The ``n_drawn`` are drawn afresh each call, without replacement. Without any ``drawn``
    this is ``always[torch.randperm(...)]``, the order BC used before it sampled.
    """
    if not drawn.numel():
        return always[torch.randperm(always.numel(), generator=gen)]
    draw = drawn[torch.randperm(drawn.numel(), generator=gen)[:n_drawn]]
    pool = torch.cat([always, draw])
    return pool[torch.randperm(pool.numel(), generator=gen)]


def visited_states(policy: MaskableActorCriticPolicy, coding: ActionCoding,
                   demos: Demonstrations,
                   profiles: list[Profile]) -> tuple[np.ndarray, np.ndarray]:
    """The states the greedy policy visits on the dataset's profiles, and their labels.

    DAgger (Ross et al. 2011) with the expert's cost-to-go (AggreVaTe): every profile is
    driven by the policy, all in one batched kernel call per stage, and the observation at
    stage k is labelled by the DP's action values of the same episode's stage k,
    Q_k(j) = R_k(j) + V_{k+1}(j). Those were evaluated along the DP's own trajectory; the
    policy's differs only through the split (the same approximation as the off-path labels:
    the car's speed barely depends on it). Stages past the DP episode's end are left out.

    Returns:
        (observations, shape (S, N_OBS); their ``q_kj`` rows, shape (S,)).
    """
    starts = demos.episode_starts
    lengths = np.diff(starts)
    obs: list[np.ndarray] = []
    rows: list[np.ndarray] = []

    def record(k: int, now: np.ndarray, batch: Batch) -> None:
        active = (lengths > k) & ~batch.stopped
        obs.append(now[active])
        rows.append(starts[:-1][active] + k)

    greedy_rollout(policy, coding, demos.env.model, profiles, record)
    return np.concatenate(obs), np.concatenate(rows)

