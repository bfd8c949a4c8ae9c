"""``regen train``: DP demonstrations -> behaviour cloning -> PPO fine-tuning.

One :class:`TrainConfig` (every field documented; YAML files override it, see
``configs/``) drives the run. The output directory gets ``dataset.npz``, ``bc/``, ``ppo/``
and ``ppo_scratch/`` (policy checkpoints that ``regen evaluate --models DIR`` loads),
``ppo_run/`` and ``ppo_scratch_run/`` (TensorBoard logs and checkpoints for ``--resume``),
``config.json`` and
``report.json``.

Splits: training profiles come from the generator with ``train_seed`` (the dataset) and from
the PPO env's own seeded generators; the validation split (``validation_seed``) picks the
best PPO checkpoint; held-out test profiles for ``regen evaluate`` are written by
``regen profiles`` with yet another seed, so training never sees them.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.dataset import build_dataset, load_dataset
from agents.policy import (
    BCConfig,
    PolicyConfig,
    bc_accuracy,
    coding_for,
    load_policy,
    make_policy,
    policy_config,
    save_policy,
    train_bc,
)
from agents.ppo import PPOConfig, finetune
from agents.selection import SelectionSplit
from regen_env.atomic import atomic_write_text
from regen_env.config import EnvConfig
from regen_env.mappings import typed_value
from regen_env.profiles import FAMILIES, Profile
from regen_env.profiles.cycles import cycle_events
from train.resume import check_resumed, check_same_config, forget_earlier_run

TRAINING_FAMILIES = (*FAMILIES, "staircase", "taps", "easing", "late_press")
"""The generator families ``regen train`` learns from by default: the four default ones and
four shift families. ``descent``, ``low_mu``, ``noisy``, ``payload``, ``ice_patch``,
``pumping``, ``wander`` and the drive cycles stay out, so they are held out
(docs/generalisation.md: without a rate limit this mixture lifted BC on the first four
from 99.52 to 99.63 % of the DP, worst 98.09 to 98.82 %)."""


def _check_candidates(seeds: tuple[int, ...], temperatures: tuple[float | None, ...]
                      ) -> None:
    """The BC seeds and temperatures, checked on load: BC would refuse them after the DP."""
    for name, values in (("bc_seeds", seeds), ("bc_q_temperatures_kj", temperatures)):
        if len(set(values)) != len(values):
            raise ValueError(f"{name}: each value once, got {list(values)}")
    for seed in seeds:
        if not seed >= 0:
            raise ValueError(f"bc_seeds: each must be >= 0, got {seed!r}")
    for tau in temperatures:
        if tau is not None and not 0 < tau < math.inf:
            raise ValueError(f"bc_q_temperatures_kj: each must be finite and > 0 or null "
                             f"(hard labels), got {tau!r}")


@dataclass(frozen=True)
class TrainConfig:
    """Everything ``regen train`` does, in one place."""

    env: EnvConfig = field(default_factory=lambda: EnvConfig(
        profile={"random": {"families": list(TRAINING_FAMILIES)}}))
    """The env the agents are trained for (car, levels, rate limit; its profile is the
    generator of the demonstrations, the selection split and PPO: :data:`TRAINING_FAMILIES`).
    In YAML: ``env: {max_level_step: null, params: {...}}``."""
    dataset_episodes: int = 1200
    """DP-labelled random profiles in the demonstration dataset (1200 against 400 lifted
    the D = 3 BC from 99.2 % to 99.4 % of the DP on validation)."""
    train_seed: int = 1000
    """Seed of the dataset's profiles."""
    validation_episodes: int = 64
    """Held-out profiles that choose the best PPO checkpoint (evaluated every
    ``ppo.eval_every`` steps, so kept small)."""
    selection_episodes: int = 256
    """Held-out profiles that choose the BC variant: the first ``validation_episodes`` of
    them and more (same seed). 64 ranked the D = 3 seeds by 0.02 %, inside their noise; 256
    cost about 10 s per candidate and hold more of the rare ambiguous profiles (docs/agents.md)."""
    validation_seed: int = 2000
    """Seed of the validation profiles."""
    demo_cycles: tuple[str, ...] = ()
    """Drive cycles whose braking events (:func:`regen_env.profiles.cycles.cycle_profiles`)
    join the demonstrations after the ``dataset_episodes`` random ones, DP-labelled and
    replayed by DAgger like them: ``udds``, ``hwfet`` (the ``cycles`` extra) or speed-trace
    CSV files, as ``regen evaluate --cycle`` reads them. None by default: the standard
    cycles are the held-out real driving (docs/generalisation.md)."""
    workers: int = 2
    """Processes that solve the DP for the dataset."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """Network layout (shared by BC and PPO)."""
    bc: BCConfig = field(default_factory=BCConfig)
    """Behaviour cloning."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO fine-tuning."""
    ppo_profile: Any = None
    """The generator PPO trains on and validates on, e.g. ``{"random": {"families": [...]}}``
    (a profile spec, like ``env.profile``); None: ``env``'s. PPO needs no DP labels, so it
    can train on a broader mixture than the demonstrations cover."""
    ppo_scratch_timesteps: int = 200_000
    """Budget of the PPO-from-scratch baseline (0: skip it)."""
    scratch_learning_rate: float = 3e-4
    """Adam step size of PPO from scratch (SB3's default; with clip 0.2 and no target KL)."""
    bc_seeds: tuple[int, ...] | None = None
    """Seeds BC is trained with (``BCConfig.seed``), once each; the best on the selection
    split is kept. None (:attr:`seeds`): 0, 1, 2 under a rate limit, where the held-out
    worst profile once moved by up to 6 points between seeds and a bad draw shows on the
    selection split; seed 0 alone without one, where the seeds' selection scores stayed
    within 0.05 point in every run and a seed costs 80 s (docs/agents.md)."""
    bc_level_actions_too: bool = False
    """Under a rate limit BC acts on level changes (``ActionCoding``: "ramp" is one
    action); True also trains it on absolute levels and lets the selection split choose.
    With the default BC those lost by 2 % (169.6-170.6 against 174.2 kJ, docs/agents.md)."""
    bc_q_temperatures_kj: tuple[float | None, ...] = (0.3,)
    """Temperatures of the cost-sensitive BC targets tried (``BCConfig.q_temperature_kj``;
    None: the DP's hard labels). Hard labels lose 3-20 % on emergency presses (docs/agents.md)."""

    def __post_init__(self) -> None:
        """Validate the counts and the PPO generator (:attr:`ppo_env` resolves it)."""
        for name in ("dataset_episodes", "validation_episodes", "selection_episodes",
                     "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)!r}")
        for name in ("train_seed", "validation_seed", "ppo_scratch_timesteps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)!r}")
        if len(set(self.demo_cycles)) != len(self.demo_cycles):
            raise ValueError(f"demo_cycles: each cycle once, got {list(self.demo_cycles)}")
        if self.bc_seeds is not None and not self.bc_seeds:
            raise ValueError("bc_seeds: need at least one entry (null: the default)")
        if not self.bc_q_temperatures_kj:
            raise ValueError("bc_q_temperatures_kj: need at least one entry")
        _check_candidates(self.bc_seeds or (), self.bc_q_temperatures_kj)
        if not 0 < self.scratch_learning_rate < math.inf:  # NaN fails every comparison
            raise ValueError(f"scratch_learning_rate: must be finite and > 0, "
                             f"got {self.scratch_learning_rate!r}")
        try:
            self.ppo_env  # noqa: B018
        except ValueError as exc:
            raise ValueError(f"ppo_profile: {exc}") from exc

    @property
    def seeds(self) -> tuple[int, ...]:
        """The BC seeds: :attr:`bc_seeds`, or its default for ``env``'s rate limit."""
        if self.bc_seeds is not None:
            return self.bc_seeds
        return (0, 1, 2) if self.env.max_level_step is not None else (0,)

    @property
    def ppo_env(self) -> EnvConfig:
        """``env`` with PPO's generator (:attr:`ppo_profile`), always a random one."""
        env = self.env if self.ppo_profile is None else self.env.replace(
            profile=self.ppo_profile)
        return env.randomised()

    def demo_profiles(self) -> list[Profile]:
        """The braking events of :attr:`demo_cycles`, in order.

        Raises:
            ValueError: naming a cycle that cannot be read or that has no braking event
                (:func:`regen_env.profiles.cycles.cycle_events`).
        """
        preset = self.env.model.preset
        return [event for source in self.demo_cycles for event in cycle_events(source, preset)]

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (``config.json``): every field, the env's as its own JSON form."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, EnvConfig):
                value = value.to_dict()
            elif dataclasses.is_dataclass(value) and not isinstance(value, type):
                value = dataclasses.asdict(value)
            out[f.name] = value
        return out


def config_from_dict(data: dict[str, Any], base: TrainConfig | None = None) -> TrainConfig:
    """A config with ``data``'s fields overriding ``base`` (nested dicts for sections).

    Raises:
        ValueError: naming an unknown field.
    """
    return _merge(base or TrainConfig(), data, "config")


def _resumed_bc(directory: Path, env: EnvConfig, log: Callable[[str], None]
                ) -> tuple[Any, PolicyConfig, dict[str, Any]] | None:
    """The killed run's BC, if it was saved whole; else None.

    PPO's checkpoints start from it, so a resumed run must not train another
    (``--resume``'s config equals the run's, :func:`train.resume.check_same_config`).
    """
    if not (directory / "policy.json").exists():
        return None  # not saved yet, or killed while saving (policy.json goes first)
    policy, meta = load_policy(directory, env)
    metrics = meta.get("metrics")
    if not isinstance(metrics, dict):
        return None
    log(f"BC: resumed from {directory}")
    return policy, policy_config(meta, f"policy {directory}"), metrics


def _best_bc(demos: Any, config: TrainConfig, selection: SelectionSplit,
             log: Callable[[str], None]) -> tuple[Any, PolicyConfig, dict[str, Any]]:
    """BC for each action coding, temperature and seed; the best on the selection split wins.

    Ranked by the worst family, then the mean (:meth:`agents.selection.SelectionScore.key`).

    Returns:
        (policy, its PolicyConfig, metrics with every candidate's selection-split score).
    """
    if config.env.max_level_step is None:
        codings: tuple[bool, ...] = (False,)
    else:
        codings = (True, False) if config.bc_level_actions_too else (True,)
    best: tuple[tuple[float, float], Any, PolicyConfig, dict[str, Any]] | None = None
    scores = {}
    for delta in codings:
        pconf = dataclasses.replace(config.policy, delta_actions=delta)
        for tau, seed in itertools.product(config.bc_q_temperatures_kj, config.seeds):
            bc_cfg = dataclasses.replace(config.bc, policy=pconf, q_temperature_kj=tau,
                                         seed=seed)
            policy, metrics = train_bc(demos, bc_cfg)
            score = selection.score(policy, coding_for(config.env, pconf))
            tag = (f"{'delta' if delta else 'absolute'} actions, "
                   f"{'hard labels' if tau is None else f'temperature {tau} kJ'}, "
                   f"seed {seed}")
            scores[tag] = score.to_dict()
            log(f"BC ({tag}; off-path weight {metrics['off_path_weight']}, DAgger rounds "
                f"{metrics['dagger_rounds']}): accuracy {metrics['accuracy']:.3f}, optimal "
                f"{metrics['optimal_rate']:.3f}, regret "
                f"{metrics['regret_kj']:.3f} kJ, selection split: worst family "
                f"{score.worst_family} {score.worst_family_pct:.2f} % of DP, mean "
                f"{score.mean_pct:.2f} %")
            if best is None or score.key() > best[0]:
                best = (score.key(), policy, pconf, metrics | {
                    "delta_actions": delta, "q_temperature_kj": tau, "seed": seed})
    assert best is not None
    return best[1], best[2], best[3] | {"selection": scores}


def _merge(obj: Any, data: dict[str, Any], where: str) -> Any:
    names = {f.name for f in dataclasses.fields(obj)}
    changes = {}
    for key, value in data.items():
        if key not in names:
            raise ValueError(f"{where}: unknown field {key!r}; fields: {sorted(names)}")
        current = getattr(obj, key)
        if isinstance(current, EnvConfig):
            if not isinstance(value, dict):
                raise ValueError(f"{where}.{key}: must be a mapping")
            value = EnvConfig.from_dict(current.to_dict() | value, f"{where}.{key}")
        elif dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ValueError(f"{where}.{key}: must be a mapping")
            value = _merge(current, value, f"{where}.{key}")
        else:
            value = typed_value(type(obj), key, value, where)
        changes[key] = value
    try:
        return dataclasses.replace(obj, **changes)
    except ValueError as exc:
        raise ValueError(_located(str(exc), where)) from None


def _located(message: str, where: str) -> str:
    """``message`` of a section's check, prefixed with ``where`` once.

    The sections' own checks name their fields ``bc.epochs``, ``policy.hidden``: under
    ``where`` = ``config.bc`` that reads ``config.bc.epochs``, not ``config.bc: bc.epochs``.
    """
    if message.startswith(where):
        return message
    above, _, section = where.rpartition(".")
    if above and message.startswith(f"{section}."):
        return f"{above}.{message}"
    return f"{where}: {message}"


def load_config(path: str | Path | None) -> TrainConfig:
    """The default config, overridden by a YAML file if given."""
    if path is None:
        return TrainConfig()
    from train.yaml_file import read_yaml_mapping

    return config_from_dict(read_yaml_mapping(path))


def record_demonstrations(path: str | Path, config: TrainConfig, extra: list[Profile],
                          **backend: Any) -> Path:
    """``regen dataset``'s and ``regen train``'s demonstrations, with a progress bar.

    The config's ``dataset_episodes`` random profiles (``train_seed``), then ``extra`` (its
    :meth:`~TrainConfig.demo_profiles`), on :func:`agents.dataset.build_dataset`'s
    ``backend``, ``workers`` and ``address``.
    """
    from tqdm import tqdm

    with tqdm(total=config.dataset_episodes + len(extra), desc="DP demonstrations",
              unit="ep") as bar:
        return build_dataset(path, config.dataset_episodes, config.train_seed, config.env,
                             progress=bar.update, extra_profiles=extra, **backend)


def run_training(out_dir: str | Path, config: TrainConfig, resume: bool = False,
                 log: Callable[[str], None] = print) -> dict[str, Any]:
    """Dataset -> BC -> PPO (and PPO from scratch); return the report (also written)."""
    extra = config.demo_profiles()  # read the cycles before anything is written
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ds_path = out / "dataset.npz"
    if resume:  # before config.json is replaced: a refused run changes nothing
        check_same_config(out / "config.json", config)
    demos = load_dataset(ds_path) if resume and ds_path.exists() else None
    if demos is not None:
        check_resumed(demos, ds_path, config, extra)
    if not resume:
        forget_earlier_run(out)
    atomic_write_text(out / "config.json", json.dumps(config.to_dict(), indent=1))
    env = config.env
    report: dict[str, Any] = {"env": env.to_dict()}
    t0 = time.perf_counter()
    if demos is None:
        record_demonstrations(ds_path, config, extra, workers=config.workers)
        demos = load_dataset(ds_path)
    report["dataset"] = {"episodes": demos.n_episodes, "cycle_events": len(extra),
                         "transitions": int(demos.obs.shape[0]),
                         "dp_kj_mean": float(demos.dp_kj.mean()),
                         "seconds": time.perf_counter() - t0}
    log(f"dataset: {demos.n_episodes} episodes, {demos.obs.shape[0]} transitions")
    t1 = time.perf_counter()
    n_sel = max(config.selection_episodes, config.validation_episodes)
    selection = SelectionSplit.draw(env, n_sel, config.validation_seed)
    # PPO validates on its own generator; the same draws as the selection's when it is env's
    validation = (selection if config.ppo_profile is None else SelectionSplit.draw(
        config.ppo_env, n_sel, config.validation_seed)).head(config.validation_episodes)
    found = _resumed_bc(out / "bc", env, log) if resume else None
    if found is None:
        bc_policy, bc_pconf, bc_metrics = _best_bc(demos, config, selection, log)
        save_policy(bc_policy, out / "bc", env, bc_pconf, {"metrics": bc_metrics})
    else:
        bc_policy, bc_pconf, bc_metrics = found
    report["bc"] = bc_metrics | {
        "accuracy_within_1": bc_accuracy(bc_policy, demos, coding_for(env, bc_pconf),
                                         1),
        "seconds": time.perf_counter() - t1}
    scratch_pconf = dataclasses.replace(config.policy, delta_actions=True)
    ppo_env = config.ppo_env
    for name, init, pconf, budget in (
            ("ppo", bc_policy.state_dict(), bc_pconf, config.ppo.total_timesteps),
            ("ppo_scratch", None, scratch_pconf, config.ppo_scratch_timesteps)):
        if budget <= 0:
            continue
        t2 = time.perf_counter()
        ppo_cfg = dataclasses.replace(config.ppo, total_timesteps=budget)
        if init is None:  # from scratch: SB3's usual step sizes, not fine-tuning's
            ppo_cfg = dataclasses.replace(ppo_cfg, learning_rate=config.scratch_learning_rate,
                                          clip_range=0.2, target_kl=None)
        state, ppo_report = finetune(init, ppo_env, pconf, ppo_cfg, validation,
                                     out / f"{name}_run", resume=resume, log=log)
        policy = make_policy(env, pconf)
        policy.load_state_dict(state)
        save_policy(policy, out / name, env, pconf, {"report": ppo_report})
        report[name] = ppo_report | {"seconds": time.perf_counter() - t2}
        best, start = ppo_report["best_validation"], ppo_report["start_validation"]
        log(f"{name}: best validation worst family {best['worst_family_pct']:.2f} % of DP "
            f"(start {start['worst_family_pct']:.2f} %), mean {best['mean_kj']:.2f} kJ")
    report["seconds"] = time.perf_counter() - t0
    atomic_write_text(out / "report.json", json.dumps(report, indent=1))
    return report
