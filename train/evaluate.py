"""``regen evaluate``: every agent on every profile of a file; results.json and figures."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.base import GuardedAgent, make_agent
from regen_env.env import RegenBrakingEnv
from regen_env.profiles import load_profiles
from train.reproduce import evaluate_profile, summarize, write_json_atomic


def evaluate(profiles_file: str | os.PathLike, agent_names: list[str],
             out_dir: str | os.PathLike, models_dir: str | os.PathLike | None = None,
             max_level_step: int | None = 3, n_levels: int = 225, figures: bool = True,
             log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the agents; write results.json (SPEC 4), traces.json and figures.

    Raises:
        ValueError: for a profile file the env rejects, an unknown agent, or a learned
            agent whose checkpoint is missing or made for another env layout.
    """
    from tqdm import tqdm

    profiles = load_profiles(profiles_file)
    envs = {True: RegenBrakingEnv(max_level_step=max_level_step, n_levels=n_levels),
            False: RegenBrakingEnv(max_level_step=None, n_levels=n_levels)}
    for prof in profiles:
        envs[True].model.conditions(prof)  # reject bad payloads before any work
    agents = [make_agent(name, models_dir) for name in agent_names]
    guarded = [a.name for a in agents if isinstance(a, GuardedAgent)]
    if guarded and max_level_step is not None:
        raise ValueError(f"agents {', '.join(guarded)}: the baseline guard needs no rate "
                         f"limit (--no-rate-limit), got max_level_step={max_level_step}")
    _check_models(agents, max_level_step, n_levels, models_dir)
    entries, traces = [], {}
    for prof in tqdm(profiles, desc="evaluate", unit="profile"):
        entry, traces[prof.name] = evaluate_profile(envs, prof, agents)
        entries.append(entry)
    results = {"profiles": entries, "summary": summarize(entries),
               "max_level_step": max_level_step, "n_levels": n_levels}
    out = Path(out_dir)
    write_json_atomic(out / "results.json", results)
    write_json_atomic(out / "traces.json", traces)
    if figures:
        from train.figures import evaluation_figures

        evaluation_figures(results, traces, out)
    log(summary_table(results))
    warning = dp_warning(results)
    if warning:
        log(warning)
    return results


def dp_warning(results: dict[str, Any]) -> str:
    """A warning naming the profiles where the DP is not the optimum ("" if none)."""
    names = [p["name"] for p in results["profiles"]
             if p["agents"].get("dp", {}).get("dp_dominated")]
    if not names:
        return ""
    shown = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
    return (f"warning: on {len(names)} profile(s) ({shown}) a constant front level stored "
            f"more than the DP's fixed point: the trajectory depends on the split (a car "
            f"sliding near the grip limit), so 'dp' there is the best plan found, not the "
            f"optimum, and % of DP is relative to it (results.json: dp_dominated; "
            f"docs/dp.md)")


def _check_models(agents: list[Any], max_level_step: int | None, n_levels: int,
                  models_dir: str | os.PathLike | None) -> None:
    for agent in agents:
        meta = getattr(agent, "meta", None)
        if meta is None:
            continue
        kw = meta["env_kwargs"]
        if kw.get("max_level_step", 3) != max_level_step or kw.get("n_levels", 225) != \
                n_levels:
            raise ValueError(f"agent {agent.name!r} in {models_dir}: trained for "
                             f"max_level_step={kw.get('max_level_step', 3)}, n_levels="
                             f"{kw.get('n_levels', 225)}; evaluating max_level_step="
                             f"{max_level_step}, n_levels={n_levels}")


def summary_table(results: dict[str, Any]) -> str:
    """Mean energy, % of DP (mean, worst), DP gain captured and profiles below fixed beta."""
    summary = results["summary"]
    rows = [["agent", "battery kJ (mean)", "% of DP (mean)", "% of DP (worst)",
             "DP gain captured %", "profiles below fixed_beta"]]
    gain = _gain_captured(results)
    below = _below_fixed_beta(results)
    for name, s in summary.items():
        rows.append([name, f"{s['battery_kj_mean']:.2f}",
                     f"{s.get('pct_of_dp_mean', float('nan')):.2f}",
                     f"{s.get('pct_of_dp_min', float('nan')):.2f}",
                     f"{gain.get(name, float('nan')):.1f}",
                     str(below[name]) if name in below else "-"])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True))
                     for r in rows)


def _common_agents(profs: list[dict[str, Any]]) -> set[str]:
    """Agents evaluated on every profile."""
    return set.intersection(*(set(p["agents"]) for p in profs))


def _below_fixed_beta(results: dict[str, Any]) -> dict[str, int]:
    """Per agent, the profiles where it stores less energy than fixed beta."""
    profs = results["profiles"]
    if not all("fixed_beta" in p["agents"] for p in profs):
        return {}
    names = _common_agents(profs)
    return {n: sum(p["agents"][n]["battery_kj"] < p["agents"]["fixed_beta"]["battery_kj"]
                   for p in profs) for n in names}


def _gain_captured(results: dict[str, Any]) -> dict[str, float]:
    """(agent - fixed beta) / (DP - fixed beta), summed over profiles, in %."""
    profs = results["profiles"]
    if not all({"dp", "fixed_beta"} <= set(p["agents"]) for p in profs):
        return {}
    dp = sum(p["agents"]["dp"]["battery_kj"] for p in profs)
    fb = sum(p["agents"]["fixed_beta"]["battery_kj"] for p in profs)
    if dp - fb <= 0:
        return {}
    names = _common_agents(profs)
    return {n: 100 * (sum(p["agents"][n]["battery_kj"] for p in profs) - fb) / (dp - fb)
            for n in names}
