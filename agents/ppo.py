"""PPO fine-tuning of the BC policy (sb3-contrib MaskablePPO) in the batched simulator.

Guards against the known collapse of BC policies under PPO: the critic is warmed up first
with the actor frozen; a low learning rate, a small clip range and a target KL keep the
updates small; KL(pi_BC || pi) to the frozen BC policy in the loss (:class:`AnchoredPPO`)
keeps the policy near BC where the PPO gradient is noise; the policy is evaluated on a
held-out validation split during training and the best one is kept, the BC policy
included, so fine-tuning never ends worse than BC on that split (ranked by its worst
family, :mod:`agents.selection`). TensorBoard logs, a
progress bar, periodic checkpoints (SB3 zip files: trusted input, they may carry pickles)
and ``resume`` after an interruption.
"""

from __future__ import annotations

import copy
import json
import shutil
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib import MaskablePPO
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecEnvWrapper
from torch.nn import functional as F

from agents.network import distribution_checks_off, masked_log_probs
from agents.policy import REWARD_SCALE, ActionCoding, PolicyConfig, coding_for, policy_kwargs
from agents.ppo_checkpoints import AtomicCheckpoint, load_newest, save_checkpoint
from agents.ppo_config import PPOConfig
from agents.selection import SelectionScore, SelectionSplit
from regen_env.atomic import atomic_write_text
from regen_env.config import EnvConfig
from regen_env.mappings import refuse_other_settings
from regen_env.sb3 import RegenBrakingSB3VecEnv


def _log_probs(policy: Any, obs: th.Tensor, masks: Any) -> th.Tensor:
    """The masked log pi(a | obs) of every action, shape (batch, actions)."""
    feasible = th.as_tensor(masks, dtype=th.bool).reshape(obs.shape[0], -1)
    return th.log_softmax(masked_log_probs(policy, obs, feasible), dim=1)


UPSTREAM_TRAIN_SHA256 = "79500464b6a71d5adcfdf10028df56fbaf72b7754952e760f9e377610b9cf809"
"""SHA-256 of the source of sb3-contrib 2.9.2's ``MaskablePPO.train``, which
:meth:`AnchoredPPO.train` copies; a test fails when the installed one differs, so an
upgrade cannot silently leave the copy behind (sb3-contrib has no hook for a loss term)."""


class AnchoredPPO(MaskablePPO):
    """MaskablePPO whose loss adds ``anchor_coef`` * KL(pi_anchor || pi) on each minibatch.

    The anchor is the frozen BC policy: the term keeps the fine-tuned policy near the
    demonstrations' behaviour wherever the PPO gradient is noise (the known collapse of BC
    policies under PPO). With ``anchor`` None or ``anchor_coef`` 0 this is MaskablePPO.
    ``train`` is sb3-contrib 2.9.2's ``MaskablePPO.train`` (MIT licence), pinned in
    ``constraints.txt``, with the anchor term added and the value-function clipping and
    verbose printing (unused here) left out.
    """

    anchor: MaskableActorCriticPolicy | None = None
    anchor_coef: float = 0.0

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "anchor"]  # not pickled into checkpoints

    def anchor_kl(self, obs: th.Tensor, masks: Any) -> th.Tensor:
        """Mean KL(pi_anchor || pi) over the observations (feasible actions only)."""
        assert self.anchor is not None
        with th.no_grad():
            log_ref = _log_probs(self.anchor, obs, masks)
        p_ref = th.exp(log_ref)  # masked actions: exactly 0
        terms = p_ref * (log_ref - _log_probs(self.policy, obs, masks))
        return th.where(p_ref > 0, terms, 0.0).sum(dim=1).mean()

    def train(self) -> None:
        """One PPO update on the rollout buffer (see the class docstring)."""
        if self.anchor is None or self.anchor_coef == 0.0:
            return super().train()
        assert self.clip_range_vf is None, "value clipping is not supported here"
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        logs: dict[str, list[float]] = {k: [] for k in (
            "entropy_loss", "policy_gradient_loss", "value_loss", "clip_fraction", "anchor_kl")}
        approx_kl_divs: list[float] = []
        continue_training = True
        for _ in range(self.n_epochs):
            approx_kl_divs = []
            for data in self.rollout_buffer.get(self.batch_size):
                actions = data.actions.long().flatten()
                values, log_prob, entropy = self.policy.evaluate_actions(
                    data.observations, actions, action_masks=data.action_masks)
                advantages = data.advantages
                if self.normalize_advantage:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                ratio = th.exp(log_prob - data.old_log_prob)
                policy_loss = -th.min(advantages * ratio, advantages * th.clamp(
                    ratio, 1 - clip_range, 1 + clip_range)).mean()
                value_loss = F.mse_loss(data.returns, values.flatten())
                entropy_loss = -th.mean(entropy) if entropy is not None else th.mean(log_prob)
                kl_anchor = self.anchor_kl(data.observations, data.action_masks)
                loss = (policy_loss + self.ent_coef * entropy_loss
                        + self.vf_coef * value_loss + self.anchor_coef * kl_anchor)
                for key, val in (("entropy_loss", entropy_loss), ("value_loss", value_loss),
                                 ("policy_gradient_loss", policy_loss),
                                 ("anchor_kl", kl_anchor)):
                    logs[key].append(val.item())
                logs["clip_fraction"].append(
                    th.mean((th.abs(ratio - 1) > clip_range).float()).item())
                with th.no_grad():  # Schulman's approximate KL to the rollout policy
                    log_ratio = log_prob - data.old_log_prob
                    approx_kl_divs.append(th.mean(th.exp(log_ratio) - 1 - log_ratio).item())
                if self.target_kl is not None and approx_kl_divs[-1] > 1.5 * self.target_kl:
                    continue_training = False
                    break
                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
            self._n_updates += 1
            if not continue_training:
                break
        for key, vals in logs.items():
            self.logger.record(f"train/{key}", float(np.mean(vals)) if vals else 0.0)
        self.logger.record("train/approx_kl", float(np.mean(approx_kl_divs)))
        self.logger.record("train/explained_variance", explained_variance(
            self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten()))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)


class ScaleReward(VecEnvWrapper):
    """Multiply rewards by a constant (the critic sees returns of order 1)."""

    def __init__(self, venv: Any, scale: float) -> None:
        """Wrap ``venv``."""
        super().__init__(venv)
        self.scale = scale

    def reset(self) -> Any:
        """Reset the wrapped env."""
        return self.venv.reset()

    def step_wait(self) -> tuple:
        """Scaled rewards, everything else unchanged."""
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, rewards * self.scale, dones, infos


class CodedActions(VecEnvWrapper):
    """Let the policy act in its ActionCoding (level changes under a rate limit)."""

    def __init__(self, venv: Any, coding: ActionCoding) -> None:
        """Wrap ``venv`` whose actions are env levels."""
        super().__init__(venv, action_space=gym.spaces.Discrete(coding.n_actions))
        self.coding = coding
        self._obs: Any = None

    def reset(self) -> Any:
        """Reset and remember the observation (the previous levels live in it)."""
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        """Decode the actions into levels."""
        assert self._obs is not None, "reset() first"
        self.venv.step_async(self.coding.to_level(np.asarray(actions).reshape(-1), self._obs))

    def step_wait(self) -> tuple:
        """Step, remembering the observation."""
        obs, rewards, dones, infos = self.venv.step_wait()
        self._obs = obs
        return obs, rewards, dones, infos

    def env_method(self, method_name: str, *args: Any, indices: Any = None,
                   **kwargs: Any) -> list[Any]:
        """``action_masks`` in the policy's coding; everything else passes through."""
        if method_name == "action_masks":
            assert self._obs is not None, "reset() first"
            return list(self.coding.masks(self._obs))
        return self.venv.env_method(method_name, *args, indices=indices, **kwargs)


class KeepBest(BaseCallback):
    """Score on the validation split every ``every`` steps; keep the best state dict.

    Scores rank by the worst family (:class:`agents.selection.SelectionScore`); a checkpoint
    replaces the kept one only if it :meth:`~agents.selection.SelectionScore.beats` it by
    ``min_gain``.
    """

    def __init__(self, split: SelectionSplit, coding: ActionCoding, every: int,
                 best: SelectionScore, best_state: dict | None,
                 log: Callable[[str], None] | None = None, min_gain: float = 0.0) -> None:
        """Start from a known best (the BC policy's score and weights), also the start's."""
        super().__init__()
        self.split, self.coding, self.every = split, coding, every
        self.min_gain = min_gain
        self.best, self.best_state = best, best_state
        self.start = best
        """The starting policy's score, kept through resumes (a resumed run's own start is
        the checkpoint's, which is no start at all)."""
        self.history: list[tuple[int, dict[str, Any]]] = []
        self._next = every
        self._log = log

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next = (self.num_timesteps // self.every + 1) * self.every
            self.evaluate()
        return True

    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps of this callback (history, best score and weights)."""
        return {"history": [[int(n), s] for n, s in self.history],
                "best": self.best.to_dict(), "best_state": self.best_state,
                "start": self.start.to_dict()}

    def restore(self, state: dict[str, Any], num_timesteps: int) -> None:
        """Continue from a checkpoint's :meth:`state` at ``num_timesteps``."""
        self.history = [(int(n), s) for n, s in state["history"]]
        self.best = SelectionScore.from_dict(state["best"])
        self.best_state = state["best_state"]
        if "start" in state:  # checkpoints before 2026-12-22 did not keep it
            self.start = SelectionScore.from_dict(state["start"])
        self._next = (num_timesteps // self.every + 1) * self.every

    def evaluate(self) -> None:
        """Score the current policy; keep it if it beats the best so far."""
        policy = self.model.policy
        policy.set_training_mode(False)
        score = self.split.score(policy, self.coding)
        self.history.append((self.num_timesteps, score.to_dict()))
        if getattr(self.model, "_logger", None) is not None:  # none before any learn()
            self.logger.record("eval/validation_battery_kj", score.mean_kj)
            self.logger.record("eval/validation_worst_family_pct", score.worst_family_pct)
        if score.beats(self.best, self.min_gain):
            self.best, self.best_state = score, copy.deepcopy(policy.state_dict())
        if self._log:
            self._log(f"step {self.num_timesteps}: validation worst family "
                      f"{score.worst_family} {score.worst_family_pct:.2f} % of DP, mean "
                      f"{score.mean_kj:.2f} kJ (best {self.best.worst_family_pct:.2f} %)")


def _set_actor_trainable(policy: MaskableActorCriticPolicy, trainable: bool) -> None:
    for module in (policy.mlp_extractor.policy_net, policy.action_net):
        for p in module.parameters():
            p.requires_grad_(trainable)


RUN_SETTINGS = "settings.json"
"""The run folder's record of what its checkpoints were made with (:func:`run_settings`)."""


def run_settings(env: EnvConfig, policy_config: PolicyConfig, config: PPOConfig,
                 validation: SelectionSplit) -> dict[str, Any]:
    """What a resumed run must share with the killed one, as JSON.

    The env, the network layout, the PPO settings (the step budget and checkpoint spacing
    may change) and the validation profiles. The initial weights are not compared.
    """
    ppo = {k: v for k, v in asdict(config).items()
           if k not in ("total_timesteps", "checkpoint_every")}
    return json.loads(json.dumps({"env": env.to_dict(), "policy": asdict(policy_config),
                                  "ppo": ppo, "validation": [p.name for p in validation.profiles]}))


def check_run_settings(path: Path, settings: dict[str, Any], resume: bool) -> None:
    """Record a new run's settings; refuse to resume one made with others.

    Raises:
        ValueError: naming the file and every setting that differs.
    """
    if resume and path.exists():
        refuse_other_settings(path, settings, "these", "resume with the same options")
        return
    atomic_write_text(path, json.dumps(settings, indent=1))


def finetune(init_state: dict | None, env: EnvConfig, policy_config: PolicyConfig,
             config: PPOConfig, validation: SelectionSplit, out_dir: str | Path,
             resume: bool = False, log: Callable[[str], None] | None = None,
             progress_bar: bool = True) -> tuple[dict, dict[str, Any]]:
    """Fine-tune from ``init_state`` (None: PPO from scratch); return the best state dict.

    ``validation`` chooses the checkpoint by its worst family; its env must be ``env``'s
    car (the episodes' generator may differ). PPO's own episodes come from ``env``'s
    generator.

    Returns:
        (best state dict, report with the validation history and the BC baseline score).
    """
    if not config.anchor_coef >= 0:
        raise ValueError(f"ppo.anchor_coef: must be >= 0, got {config.anchor_coef!r}")
    with distribution_checks_off():
        return _finetune(init_state, env, policy_config, config, validation, Path(out_dir),
                         resume, log, progress_bar)


def _finetune(init_state: dict | None, env: EnvConfig, policy_config: PolicyConfig,
              config: PPOConfig, validation: SelectionSplit, out: Path, resume: bool,
              log: Callable[[str], None] | None,
              progress_bar: bool) -> tuple[dict, dict[str, Any]]:
    """:func:`finetune`'s run (its arguments, the output directory as a Path)."""
    coding = coding_for(env, policy_config)
    # the adapter writes Monitor's episode info, unscaled: TensorBoard's ep_rew_mean is in kJ
    venv = CodedActions(ScaleReward(RegenBrakingSB3VecEnv(
        config.n_envs, seed=config.seed, **env.randomised().to_dict()),
        REWARD_SCALE), coding)
    ckpt_dir = out / "checkpoints"
    check_run_settings(out / RUN_SETTINGS, run_settings(env, policy_config, config, validation),
                       resume)
    if not resume and ckpt_dir.exists():  # an earlier run's: a later --resume of this run
        shutil.rmtree(ckpt_dir)  # must not go on from checkpoints made with other settings
    found = load_newest(ckpt_dir, lambda p: AnchoredPPO.load(
        p, env=venv, tensorboard_log=str(out / "tb")), log or print) if resume else None
    kept: dict[str, Any] | None = None
    if found is not None:
        model, kept = found
    else:
        model = AnchoredPPO(
            MaskableActorCriticPolicy, venv, learning_rate=config.learning_rate,
            n_steps=config.n_steps, batch_size=config.batch_size, n_epochs=config.n_epochs,
            gamma=config.gamma, clip_range=config.clip_range, target_kl=config.target_kl,
            ent_coef=config.ent_coef, policy_kwargs=policy_kwargs(policy_config),
            seed=config.seed, tensorboard_log=str(out / "tb"), verbose=0)
        if init_state is not None:
            model.policy.load_state_dict(init_state)
    # The starting policy (BC's weights, also after a resume) is the fallback, and the anchor
    start_policy = copy.deepcopy(init_state if init_state is not None
                                 else model.policy.state_dict())
    frozen = copy.deepcopy(model.policy)
    frozen.load_state_dict(start_policy)
    frozen.set_training_mode(False)
    if init_state is not None and config.anchor_coef > 0:
        model.anchor, model.anchor_coef = frozen, config.anchor_coef
    start = validation.score(frozen, coding)
    keep = KeepBest(validation, coding, config.eval_every, start, start_policy,
                    log, config.min_gain if init_state is not None else 0.0)
    if kept is not None:
        keep.restore(kept, model.num_timesteps)
    every_call = max(config.checkpoint_every // config.n_envs, 1)  # SB3 counts env.step calls
    callbacks = CallbackList([keep, AtomicCheckpoint(every_call, ckpt_dir, keep.state)])
    keep.init_callback(model)  # so a final evaluate() works even with nothing left to learn
    done = model.num_timesteps
    warmup = min(max(0, config.value_warmup_steps - done),
                 max(0, config.total_timesteps - done)) if init_state is not None else 0
    if warmup:
        _set_actor_trainable(model.policy, False)
        model.learn(warmup, callback=callbacks, reset_num_timesteps=found is None,
                    progress_bar=progress_bar, tb_log_name="ppo")
        _set_actor_trainable(model.policy, True)
    remaining = config.total_timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=callbacks, reset_num_timesteps=False,
                    progress_bar=progress_bar, tb_log_name="ppo")
    if not keep.history or keep.history[-1][0] != model.num_timesteps:
        keep.evaluate()  # the final policy, unless just evaluated
    save_checkpoint(model, ckpt_dir, keep.state())  # the resume point of a longer run
    assert keep.best_state is not None
    report = {"start_validation_kj": keep.start.mean_kj, "best_validation_kj": keep.best.mean_kj,
              "start_validation": keep.start.to_dict(), "best_validation": keep.best.to_dict(),
              "history": keep.history, "timesteps": model.num_timesteps}
    return keep.best_state, report
