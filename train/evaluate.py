"""``regen evaluate``: every agent on every profile of a file; results.json and figures."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from agents.base import make_agent
from agents.checkpoints import checkpoint_env
from regen_env.config import MODEL_FIELDS, EnvConfig
from regen_env.profiles import Profile, load_profiles
from regen_env.profiles.cycles import cycle_events
from train.figure_format import DEFAULT_FIGURE_FORMAT, check_format, forget_figures
from train.scoring import (
    check_brakes,
    check_level_actions,
    check_out_dir,
    check_unique,
    cycle_table,
    cycle_total,
    dp_warning,
    family_summary,
    family_table,
    summarize,
    summary_table,
    write_json_atomic,
)
from train.tasks import evaluate_profiles


def evaluate(profiles_file: str | os.PathLike | None, agent_names: list[str],
             out_dir: str | os.PathLike, models_dir: str | os.PathLike | None = None,
             env: EnvConfig | None = None, figures: bool = True,
             log: Callable[[str], None] = print,
             cycle: str | os.PathLike | None = None,
             extra_agents: Sequence[Any] = (), backend: str = "local", workers: int = 1,
             address: str | None = None, figure_format: str = DEFAULT_FIGURE_FORMAT
             ) -> dict[str, Any]:
    """Run the agents; write results.json, traces.json and figures.

    Args:
        profiles_file: the profiles (JSON or CSV); None with ``cycle``.
        agent_names: agents (``agents.base.AGENT_NAMES``).
        out_dir: where the files go.
        models_dir: a directory written by ``regen train``, for the learned agents.
        env: the env the agents run in (its profile is replaced by each profile in turn);
            the default config by default. ``fixed_beta_free`` runs it without a rate limit.
        figures: whether to draw the figures.
        figure_format: theirs, ``train.figure_format.FIGURE_FORMATS`` (png, pdf, svg).
        log: where the tables go.
        cycle: instead of ``profiles_file``, ``"udds"``, ``"hwfet"`` (the ``cycles`` extra)
            or a drive-cycle CSV: its braking events
            (regen_env.profiles.cycles) are the profiles, and results.json adds
            ``cycle_total``, every agent's energy summed over the events.
        extra_agents: agents built elsewhere (a user's policy,
            :func:`agents.user_policy.policy_agent`), scored with the named ones.
        backend: where the profiles run, a few a task (:func:`train.tasks.evaluate_profiles`):
            ``"local"`` processes or ``"ray"``. The files are the same bytes on every backend.
        workers: local processes (1: this one), or the CPUs of a local Ray instance.
        address: with ``"ray"``, an existing cluster (``"auto"``); None starts one.

    Raises:
        ValueError: for no agents, a repeated or unknown agent, an output path that is
            an existing file, a profile file the env rejects, or a learned agent whose
            checkpoint is missing or made for another env (the message names the fields
            that differ).
    """
    from tqdm import tqdm

    names = [*agent_names, *(a.name for a in extra_agents)]
    if not names:
        raise ValueError("agents: none given (a comma-separated list of agents.base."
                         "AGENT_NAMES, e.g. dp,fixed_beta)")
    check_unique("agents", names)
    check_out_dir(out_dir)
    if figures:  # before the runs, not after them
        check_format(figure_format)
    env = env or EnvConfig()
    check_level_actions(env)
    profiles = _profiles(profiles_file, cycle, env)
    # results are kept by profile name (traces.json, the figures): a repeated name is lost
    check_unique(f"profile names in {profiles_file or cycle}", [p.name for p in profiles])
    model = env.model
    for prof in profiles:
        model.conditions(prof)  # reject bad payloads before any work
        check_brakes(prof)
    agents = [*(make_agent(name, models_dir) for name in agent_names), *extra_agents]
    _check_models(agents, env, models_dir)
    with tqdm(total=len(profiles), desc="evaluate", unit="profile") as bar:
        done = evaluate_profiles(env, profiles, agents, backend=backend, workers=workers,
                                 address=address, progress=bar.update)
    entries = [entry for entry, _ in done]
    traces = {entry["name"]: trace for entry, trace in done}
    results: dict[str, Any] = {
        "profiles": entries, "summary": summarize(entries),
        "families": family_summary(entries),
        "max_level_step": env.max_level_step, "n_levels": env.n_levels, "env": env.to_dict()}
    if cycle is not None:
        results["cycle_total"] = cycle_total(entries)
    out = Path(out_dir)
    write_json_atomic(out / "results.json", results)
    write_json_atomic(out / "traces.json", traces)
    if not figures:  # an earlier run's figures would stand beside results they do not show
        forget_figures(out, manifest_too=True)
    else:
        from train.figures import evaluation_figures

        evaluation_figures(results, traces, out, figure_format=figure_format)
    _report(results, log)
    return results


def _report(results: dict[str, Any], log: Callable[[str], None]) -> None:
    """The summary, the cycle's total, the families and the DP warning, as tables."""
    log(summary_table(results))
    if "cycle_total" in results:
        log(f"whole cycle ({len(results['profiles'])} braking events):")
        log(cycle_table(results["cycle_total"]))
    if len(results["families"]) > 1:
        log("% of DP by family (mean/worst):")
        log(family_table(results["families"]))
    warning = dp_warning(results)
    if warning:
        log(warning)


def _profiles(profiles_file: str | os.PathLike | None, cycle: str | os.PathLike | None,
              env: EnvConfig) -> list[Profile]:
    """The profiles of the file, or the braking events of the cycle (exactly one given)."""
    if profiles_file is not None and cycle is None:
        return load_profiles(profiles_file)
    if cycle is None or profiles_file is not None:
        raise ValueError("evaluate: give exactly one of a profile file and a drive cycle")
    return cycle_events(cycle, env.model.preset)


def _check_models(agents: list[Any], env: EnvConfig,
                  models_dir: str | os.PathLike | None) -> None:
    """Refuse a learned agent trained for another car or other levels, naming the fields."""
    for agent in agents:
        meta = getattr(agent, "meta", None)
        if meta is None:
            continue
        trained = checkpoint_env(meta, f"agent {agent.name!r} in {models_dir}")
        if trained.diff(env, MODEL_FIELDS):
            raise ValueError(f"agent {agent.name!r} in {models_dir}: trained for another env "
                             f"({trained.describe_diff(env, MODEL_FIELDS)}: trained vs "
                             f"evaluated)")


def evaluate_policy(policy: Any, profiles: str | os.PathLike, out_dir: str | os.PathLike,
                    agents: Sequence[str] = ("dp", "fixed_beta", "max_front", "predictive"),
                    env: EnvConfig | None = None, name: str = "policy",
                    figures: bool = True, backend: str = "local", workers: int = 1,
                    address: str | None = None,
                    figure_format: str = DEFAULT_FIGURE_FORMAT) -> dict[str, Any]:
    """Score a policy of yours against the DP and the rules: ``results.json`` and figures.

    ``policy``: a callable ``obs -> level``, an object with SB3's ``predict`` (a trained
    model), or a spec string (``MODULE:NAME``, an SB3 ``FILE.zip``;
    :func:`agents.user_policy.policy_agent`). The results are those of ``regen evaluate``
    with the policy as one more agent named ``name``; ``backend``, ``workers`` and
    ``address`` as there (worker processes need a policy that pickles: a module-level
    function or an SB3 model; Ray also sends closures).
    """
    from agents.user_policy import policy_agent

    return evaluate(profiles, list(agents), out_dir, env=env, figures=figures,
                    extra_agents=[policy_agent(policy, name)], backend=backend,
                    workers=workers, address=address, figure_format=figure_format)
