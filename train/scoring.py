"""Scoring agents on profiles, and the tables and files of the results.

:func:`evaluate_profile` runs every agent on one profile in the env; :func:`summarize` and
:func:`summary_table` turn the entries into the ``results.json`` summary and the printed
table; ``regen reproduce`` and ``regen evaluate`` both use them. :func:`family_summary`
groups the entries by :func:`profile_family` for ``regen evaluate``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import Agent, run_episode
from regen_env.atomic import atomic_write_text
from regen_env.components import braking_intensity
from regen_env.config import EnvConfig
from regen_env.env import RegenBrakingEnv
from regen_env.profiles import Profile, profile_family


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
    return {"name": profile.name, "family": profile_family(profile), "agents": runs}, traces


def family_summary(profiles: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """Per family, per agent: % of DP mean and worst, worst profile, profiles below fixed beta.

    The keys are in docs/contracts.md. Needs ``dp`` on every profile; {} without it.
    """
    if not profiles or not all("dp" in p["agents"] for p in profiles):
        return {}
    groups: dict[str, list[dict[str, Any]]] = {}
    for p in profiles:
        groups.setdefault(p["family"], []).append(p)
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for family, members in sorted(groups.items()):
        below = _below_fixed_beta({"profiles": members})
        out[family] = {}
        for name in sorted(_common_agents(members)):
            pct = [pct_of_dp(p, name) for p in members]
            worst = int(np.argmin(pct))
            entry: dict[str, Any] = {"n_profiles": len(members),
                                     "pct_of_dp_mean": float(np.mean(pct)),
                                     "pct_of_dp_min": float(pct[worst]),
                                     "worst_profile": members[worst]["name"]}
            if name in below:
                entry["below_fixed_beta"] = below[name]
            out[family][name] = entry
    return out


def pct_of_dp(profile: dict[str, Any], agent: str) -> float:
    """An agent's battery energy on a profile entry as % of the DP's.

    Raises:
        ValueError: naming the profile, where the DP stores nothing (no % of it exists).
    """
    dp = profile["agents"]["dp"]["battery_kj"]
    if not dp > 0.0:
        raise ValueError(f"profile {profile['name']!r}: the DP stores {dp} kJ, so there is "
                         f"no % of it; leave the profile out")
    return 100.0 * profile["agents"][agent]["battery_kj"] / dp


def check_level_actions(env: EnvConfig) -> None:
    """Refuse an env whose actions are not levels (agents act on levels).

    A level read as a Box value in [-1, 1] would be clipped to the top level.

    Raises:
        ValueError: naming the action type.
    """
    if env.action_type != "discrete":
        raise ValueError(f"env: agents act on levels; run them in an env with "
                         f"action_type='discrete', got {env.action_type!r}")


def check_brakes(profile: Profile) -> None:
    """Refuse a profile whose pedal never asks for braking (checked before any work).

    No agent can store anything on it, and "% of the DP" would divide by zero.

    Raises:
        ValueError: naming the profile.
    """
    if braking_intensity(float(np.max(profile.pedal_mm))) <= 0.0:
        raise ValueError(f"profile {profile.name!r}: the pedal never brakes (at most "
                         f"{float(np.max(profile.pedal_mm))} mm), so there is nothing to "
                         f"recover and no % of the DP")


def cycle_total(profiles: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per agent, battery energy summed over all the events [kJ], and % of the DP's sum."""
    totals = {name: float(sum(p["agents"][name]["battery_kj"] for p in profiles))
              for name in sorted(_common_agents(profiles))}
    out: dict[str, dict[str, float]] = {n: {"battery_kj": kj} for n, kj in totals.items()}
    if totals.get("dp", 0.0) > 0.0:
        for name, kj in totals.items():
            out[name]["pct_of_dp"] = 100.0 * kj / totals["dp"]
    return out


def cycle_table(total: dict[str, dict[str, float]]) -> str:
    """The whole-cycle totals, one row an agent."""
    rows = [["agent", "battery kJ (cycle)", "% of DP (cycle)"]]
    rows += [[n, f"{t['battery_kj']:.2f}", _cell(t.get("pct_of_dp"), 2)]
             for n, t in total.items()]
    return format_table(rows)


def family_table(families: dict[str, dict[str, dict[str, Any]]]) -> str:
    """% of DP mean / worst of every agent in every family, one row a family."""
    if not families:
        return ""
    agents = sorted({a for f in families.values() for a in f} - {"dp"})
    rows = [["family", "n"] + [f"{a} mean/worst" for a in agents]]
    for family, entry in families.items():
        n = next(iter(entry.values()))["n_profiles"]
        rows.append([family, str(n)] + [
            f"{entry[a]['pct_of_dp_mean']:.2f}/{entry[a]['pct_of_dp_min']:.2f}"
            if a in entry else "-" for a in agents])
    return format_table(rows)


def summarize(profiles: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per-agent summary (docs/contracts.md); % of DP where a ``dp`` agent ran everywhere."""
    names = {a for p in profiles for a in p["agents"]}
    summary: dict[str, dict[str, float]] = {}
    for name in sorted(names):
        energies = [p["agents"][name]["battery_kj"] for p in profiles if name in p["agents"]]
        entry = {"battery_kj_mean": float(np.mean(energies))}
        if all("dp" in p["agents"] and name in p["agents"] for p in profiles):
            pct = [pct_of_dp(p, name) for p in profiles]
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
        rows.append([name, f"{s['battery_kj_mean']:.2f}", _cell(s.get("pct_of_dp_mean"), 2),
                     _cell(s.get("pct_of_dp_min"), 2), _cell(gain.get(name), 1),
                     str(below[name]) if name in below else "-"])
    return format_table(rows)


def _cell(value: float | None, digits: int) -> str:
    """A table's number, or "-" where there is none (no DP run: no % of the DP)."""
    return "-" if value is None else f"{value:.{digits}f}"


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


def check_unique(what: str, names: Sequence[str]) -> None:
    """Refuse a list (agents, profile sets) that names an entry twice, naming the entries."""
    repeated = sorted({n for n in names if list(names).count(n) > 1})
    if repeated:
        raise ValueError(f"{what}: {', '.join(repeated)} given more than once")


def check_out_dir(out_dir: str | os.PathLike) -> None:
    """Refuse an output directory that is an existing file."""
    if Path(out_dir).exists() and not Path(out_dir).is_dir():
        raise ValueError(f"out: {out_dir} is an existing file; --out is a directory")


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON atomically (never a half-written file); NaN is refused."""
    atomic_write_text(path, json.dumps(data, indent=1, allow_nan=False))
