"""Scoring agents on profiles, and the tables and files of the results.

:func:`evaluate_profile` runs every agent on one profile in the env; :func:`summarize` and
:func:`summary_table` turn the entries into the ``results.json`` summary and the printed
table; ``regen reproduce`` and ``regen evaluate`` both use them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import Agent, run_episode
from regen_env.atomic import atomic_write_text
from regen_env.env import RegenBrakingEnv
from regen_env.profiles import Profile


def evaluate_profile(envs: dict[bool, RegenBrakingEnv], profile: Profile,
                     agents: list[Agent], substeps: tuple[str, ...] = ()
                     ) -> tuple[dict[str, Any], dict[str, Any]]:
    """Every agent on one profile: (results.json profile entry, traces per agent).

    ``envs[True]`` has the rate limit, ``envs[False]`` none (for ``fixed_beta_free``);
    the agents named in ``substeps`` also get their substep traces.
    """
    runs, traces = {}, {}
    for agent in agents:
        runs[agent.name], traces[agent.name] = run_episode(
            envs[agent.rate_limited], profile, agent, substeps=agent.name in substeps)
    return {"name": profile.name, "agents": runs}, traces


def summarize(profiles: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per-agent summary (docs/contracts.md); % of DP where a ``dp`` agent ran everywhere."""
    names = {a for p in profiles for a in p["agents"]}
    summary: dict[str, dict[str, float]] = {}
    for name in sorted(names):
        energies = [p["agents"][name]["battery_kj"] for p in profiles if name in p["agents"]]
        entry = {"battery_kj_mean": float(np.mean(energies))}
        if all("dp" in p["agents"] and name in p["agents"] for p in profiles):
            pct = [100.0 * p["agents"][name]["battery_kj"] / p["agents"]["dp"]["battery_kj"]
                   for p in profiles]
            entry |= {"pct_of_dp_mean": float(np.mean(pct)), "pct_of_dp_min": float(min(pct))}
        summary[name] = entry
    return summary


def format_table(rows: list[list[str]]) -> str:
    """Right-aligned plain-text columns (the first row is the header)."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True))
                     for r in rows)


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
    return format_table(rows)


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


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON atomically (never a half-written file); NaN is refused."""
    atomic_write_text(path, json.dumps(data, indent=1, allow_nan=False))
