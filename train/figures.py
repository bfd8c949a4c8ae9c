"""Figures of the reproduction and the evaluation (matplotlib, Agg backend).

PNG at 150 dpi, or PDF or SVG for a paper (``figure_format``).

One function per figure; each takes the traces written to ``traces.json`` so a figure can
be redrawn without re-running the simulation.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

from regen_env import kernel as K
from regen_env.atomic import atomic_write, atomic_write_text
from regen_env.render import TORQUE_COLOURS
from train.figure_format import (
    DEFAULT_FIGURE_FORMAT,
    FIGURES_MANIFEST,
    check_format,
    forget_figures,
)
from train.scoring import pct_of_dp

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)

# The agents of every default run in Okabe and Ito's colour-blind-safe palette (and line
# styles where lines cross); the variants after them in other colours of their own.
AGENT_STYLE = {"dp": ("DP", "#0072B2", "-"),
               "fixed_beta": ("fixed β", "#E69F00", "--"),
               "fixed_beta_free": ("fixed β, no rate limit", "#56B4E9", ":"),
               "greedy": ("greedy", "#D55E00", "-."),
               "best_fixed_beta": ("best fixed β", "#CC79A7", "--"),
               "ideal_beta": ("ideal β", "#F0E442", ":"), "bc": ("BC", "#009E73", "-"),
               "ppo": ("PPO", "#000000", "-"), "max_front": ("max front (ramp)", "#999999", "--"),
               "ppo_scratch": ("PPO from scratch", "#882255", "-."),
               "predictive": ("predictive (rate forecast)", "#44AA99", ":"),
               "bc_guarded": ("BC + guard", "#8c564b", "--"),
               "ppo_guarded": ("PPO + guard", "#393b79", "--"),
               "max_front_guarded": ("max front + guard", "#637939", ":"),
               "bc_rollout": ("BC + rollout arbiter", "#e7298a", "-"),
               "ppo_rollout": ("PPO + rollout arbiter", "#66a61e", "-"),
               "bc_rollout_guarded": ("BC + arbiter + guard", "#a6761d", "--"),
               "ppo_rollout_guarded": ("PPO + arbiter + guard", "#1b9e77", "--"),
               "bc_refined": ("BC + forecast refiner", "#6a3d9a", "-"),
               "ppo_refined": ("PPO + forecast refiner", "#b15928", "-")}
"""Label, colour and line style of each agent, shared by every figure. ``fixed_beta`` runs
under the env's rate limit, whatever it is (the evaluation figures' titles say which);
``fixed_beta_free`` never has one."""


LEDGER_SINKS = K.LEDGER_KEYS[2:]
"""The ledger's sinks, stacked in this order."""


def _setting(results: dict[str, Any]) -> str:
    """The rate limit the results were computed under, for titles."""
    d = results["max_level_step"]
    return "no rate limit" if d is None else f"rate limit D = {d}"


def _step_t(tr: dict[str, list[float]]) -> list[float]:
    return [0.0, *tr["time_s"]]


def _steps(tr: dict[str, list[float]], key: str) -> tuple[list[float], list[float]]:
    """Interval values as a post-step series over [0, t_1, ..., t_K]."""
    return _step_t(tr), [*tr[key], tr[key][-1]]




def _remember(out: Path, written: list[Path]) -> list[Path]:
    atomic_write_text(out / FIGURES_MANIFEST, json.dumps([p.name for p in written], indent=1))
    return written


def _save(fig: plt.Figure, path: Path) -> None:
    """Write the figure atomically (its format from the suffix) and close it."""
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, dpi=150, format=path.suffix[1:]))
    plt.close(fig)


def pedal_and_torque(name: str, traces: dict[str, Any], path: Path) -> None:
    """Pedal stroke and the DP's torque split against time (the paper's Fig. 6, 8, 10)."""
    tr = traces["dp"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    ax1.plot(_step_t(tr), [tr["pedal0_mm"][0], *tr["pedal_mm"]], "k-")
    ax1.set_ylabel("pedal stroke [mm]")
    ax1.set_title(f"{name}: pedal and DP torque split")
    c = TORQUE_COLOURS  # the env's frames' colours; front solid, rear dashed
    for key, label, colour, style in (
            ("demand_nm", "demand", c["demand"], ":"),
            ("front_em_nm", "front EM", c["front_em"], "-"),
            ("front_friction_nm", "front friction", c["friction"], "-"),
            ("rear_em_nm", "rear EM", c["rear_em"], "--"),
            ("rear_friction_nm", "rear friction", c["friction"], "--")):
        ax2.step(*_steps(tr, key), where="post", label=label, color=colour, ls=style)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("wheel torque, interval mean [N m]")
    ax2.legend(fontsize=8)
    _save(fig, path)


def recovered_energy(name: str, traces: dict[str, Any], path: Path) -> None:
    """Battery energy against time for every agent (the paper's Fig. 7, 9, 11, 12)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for agent, tr in traces.items():
        label, colour, style = AGENT_STYLE.get(agent, (agent, None, "-"))
        ax.plot(_step_t(tr), [0.0, *tr["battery_kj_cum"]], style, color=colour, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("energy stored in the battery [kJ]")
    ax.set_title(f"{name}: recovered energy")
    ax.legend(fontsize=8)
    _save(fig, path)


def speeds(all_traces: dict[str, dict[str, Any]], path: Path) -> None:
    """Speed against time under the DP, every scenario (the paper's Fig. 13)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, traces in all_traces.items():
        tr = traces["dp"]
        ax.plot(_step_t(tr), [tr["v0_mps"][0], *tr["speed_mps"]], label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("speed [m/s]")
    ax.set_title("vehicle speed (DP)")
    ax.legend(fontsize=8)
    _save(fig, path)


def level_and_beta(name: str, traces: dict[str, Any], path: Path) -> None:
    """The DP's front level and beta, with the ECE R13-H band shaded."""
    tr = traces["dp"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    ax1.step(*_steps(tr, "level"), where="post", color="C0", label="DP")
    if "fixed_beta" in traces:
        ax1.step(*_steps(traces["fixed_beta"], "level"), where="post", color="C1", ls="--",
                 label="fixed β")
    ax1.set_ylabel("applied front level")
    ax1.set_title(f"{name}: front torque level and β")
    ax1.legend(fontsize=8)
    sub = tr["substeps"]  # the band and beta of the same substeps
    t = [*sub["t_s"], sub["t_s"][-1] + sub["dt_s"][-1]]
    ax2.fill_between(t, [*sub["beta_min"], sub["beta_min"][-1]],
                     [*sub["beta_max"], sub["beta_max"][-1]], step="post", alpha=0.25,
                     color="C2", label="ECE R13-H band (each substep)")
    ax2.step(t, [*sub["beta"], sub["beta"][-1]], where="post", color="C0",
             label="β applied (DP, each substep)")
    ax2.set_ylim(-0.02, 1.02)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("front share β")
    ax2.legend(fontsize=8)
    _save(fig, path)


def ledger_bars(profile_entry: dict[str, Any], path: Path) -> None:
    """Energy ledger of each agent as stacked bars, beside the energy the car gave up."""
    agents = profile_entry["agents"]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    names = list(agents)
    for x, agent in enumerate(names):
        led = agents[agent]["ledger"]
        bottom = 0.0
        for i, key in enumerate(LEDGER_SINKS):
            ax.bar(x, led[key], bottom=bottom, color=f"C{i}",
                   label=key.removesuffix("_kj").replace("_", " ") if x == 0 else None)
            bottom += led[key]
        ax.plot([x - 0.4, x + 0.4], [led["kinetic_kj"] + led["potential_kj"]] * 2, "k-",
                lw=2, label="kinetic + potential given up" if x == 0 else None)
    ax.set_xticks(range(len(names)), [AGENT_STYLE.get(n, (n,))[0] for n in names],
                  rotation=20, fontsize=8)
    ax.set_ylabel("energy [kJ]")
    ax.set_title(f"{profile_entry['name']}: energy ledger")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    _save(fig, path)


def reproduction_figures(results: dict[str, Any], traces: dict[str, dict[str, Any]],
                         out: Path, figure_format: str = DEFAULT_FIGURE_FORMAT) -> list[Path]:
    """Every figure of ``regen reproduce``, in ``figure_format``; returns the files written.

    They are listed in ``FIGURES_MANIFEST``, after the figures an earlier run listed there
    are deleted.
    """
    ext = check_format(figure_format)
    out.mkdir(parents=True, exist_ok=True)
    forget_figures(out)
    written = []
    for entry in results["profiles"]:
        name = entry["name"]
        for suffix, draw in (("pedal_torque", pedal_and_torque),
                             ("energy", recovered_energy), ("level_beta", level_and_beta)):
            path = out / f"{name}_{suffix}.{ext}"
            draw(f"{name} ({_setting(results)})", traces[name], path)
            written.append(path)
        path = out / f"{name}_ledger.{ext}"
        ledger_bars(entry, path)
        written.append(path)
    path = out / f"speed.{ext}"
    speeds(traces, path)
    written.append(path)
    return _remember(out, written)


def energy_per_profile(results: dict[str, Any], path: Path) -> None:
    """Battery energy of each agent on every profile as % of the DP's (one dot a profile)."""
    profs = results["profiles"]
    agents = [a for a in profs[0]["agents"] if a != "dp"]
    fig, ax = plt.subplots(figsize=(1.1 * len(agents) + 2, 4))
    rng = np.random.default_rng(0)
    for i, agent in enumerate(agents):
        pct = np.array([pct_of_dp(p, agent) for p in profs])
        label, colour, _ = AGENT_STYLE.get(agent, (agent, None, "-"))
        ax.scatter(i + rng.uniform(-0.2, 0.2, pct.size), pct, s=10, color=colour, alpha=0.6)
        ax.plot([i - 0.3, i + 0.3], [pct.mean()] * 2, color="k", lw=2)
    ax.axhline(100, color="k", lw=1, ls=":")
    ax.set_xticks(range(len(agents)), [AGENT_STYLE.get(a, (a,))[0] for a in agents],
                  rotation=20, fontsize=8)
    ax.set_ylabel("battery energy, % of DP (bar: mean)")
    ax.set_title(f"{len(profs)} profiles, {_setting(results)}")
    _save(fig, path)


def family_pct_of_dp(results: dict[str, Any], path: Path) -> None:
    """% of the DP per family per agent: bar = mean, marker = worst profile of the family."""
    families = results["families"]
    agents = [a for a in sorted({a for f in families.values() for a in f}) if a != "dp"]
    names = list(families)
    width = 0.8 / max(len(agents), 1)
    fig, ax = plt.subplots(figsize=(min(11.0, 2.0 + 0.18 * len(names) * len(agents)), 4.2))
    lowest, highest = 100.0, 100.0
    for j, agent in enumerate(agents):
        label, colour, _ = AGENT_STYLE.get(agent, (agent, None, "-"))
        x = np.arange(len(names)) + (j - (len(agents) - 1) / 2) * width
        mean = [families[f].get(agent, {}).get("pct_of_dp_mean", np.nan) for f in names]
        worst = [families[f].get(agent, {}).get("pct_of_dp_min", np.nan) for f in names]
        ax.bar(x, mean, width, color=colour, label=label, alpha=0.8)
        ax.scatter(x, worst, marker="v", color="k", s=12, zorder=3)
        lowest = min(lowest, float(np.nanmin(worst)))
        highest = max(highest, float(np.nanmax(mean)))
    ax.axhline(100, color="k", lw=1, ls=":")
    # zoomed on the range the agents span (most are within a few % of the DP), and never
    # cut at the top: fixed β without a rate limit beats a rate-limited DP
    ax.set_ylim(max(0.0, lowest - 2.0), highest + 0.5 + 0.02 * (highest - lowest))
    ax.set_xticks(range(len(names)), [n.replace("_", " ") for n in names], rotation=25,
                  fontsize=8)
    ax.set_ylabel("battery energy, % of DP\n(bar: mean, triangle: worst profile)")
    ax.set_title(f"by family, {_setting(results)}")
    ax.legend(fontsize=7, ncol=min(len(agents), 4), loc="upper center",
              bbox_to_anchor=(0.5, -0.2))
    _save(fig, path)


def energy_kj_per_profile(results: dict[str, Any], path: Path) -> None:
    """Battery energy [kJ] of each agent on every profile, profiles sorted by the DP's."""
    profs = results["profiles"]
    agents = list(profs[0]["agents"])
    order = np.argsort([p["agents"].get("dp", p["agents"][agents[0]])["battery_kj"]
                        for p in profs])
    fig, ax = plt.subplots(figsize=(8, 4))
    for agent in agents:
        label, colour, style = AGENT_STYLE.get(agent, (agent, None, "-"))
        kj = [profs[i]["agents"][agent]["battery_kj"] for i in order]
        ax.plot(range(len(kj)), kj, color=colour, ls=style, marker=".", ms=4, lw=0.8,
                label=label)
    ax.set_xlabel("profile (sorted by the DP's energy)" if "dp" in agents else "profile")
    ax.set_ylabel("battery energy [kJ]")
    ax.set_title(f"{len(profs)} profiles, {_setting(results)}")
    ax.legend(fontsize=7, ncol=2)
    _save(fig, path)


def trace_profiles(results: dict[str, Any], n: int) -> list[str]:
    """Profiles worth a level trace: the first one, then the learned agent's worst.

    The learned agent is ``ppo`` or else ``bc``; worst by % of the DP. Without both a
    learned agent and the DP, the first ``n`` profiles.
    """
    profs = results["profiles"]
    names = [p["name"] for p in profs]
    learned = next((a for a in ("ppo", "bc") if all(a in p["agents"] for p in profs)), None)
    if learned is None or not all("dp" in p["agents"] for p in profs):
        return names[:n]
    pct = [p["agents"][learned]["battery_kj"] / p["agents"]["dp"]["battery_kj"] for p in profs]
    worst = [names[i] for i in np.argsort(pct, kind="stable") if i != 0]
    return (names[:1] + worst)[:n]


def level_traces(name: str, traces: dict[str, Any], path: Path) -> None:
    """Applied front level against time of every agent run (the DP and fixed beta first)."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    first = [a for a in ("dp", "fixed_beta") if a in traces]
    for agent in first + [a for a in traces if a not in first]:
        if "level" in traces[agent]:
            label, colour, style = AGENT_STYLE.get(agent, (agent, None, "-"))
            ax.step(*_steps(traces[agent], "level"), where="post", color=colour, ls=style,
                    label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("applied front level")
    ax.set_title(f"{name}: front torque level")
    ax.legend(fontsize=8)
    _save(fig, path)


def evaluation_figures(results: dict[str, Any], traces: dict[str, dict[str, Any]],
                       out: Path, n_traces: int = 3,
                       figure_format: str = DEFAULT_FIGURE_FORMAT) -> list[Path]:
    """Figures of ``regen evaluate``, in ``figure_format``; returns the files written.

    They are listed in ``FIGURES_MANIFEST``, after the figures an earlier run listed there
    are deleted.
    """
    ext = check_format(figure_format)
    out.mkdir(parents=True, exist_ok=True)
    forget_figures(out)
    written = []
    if all("dp" in p["agents"] for p in results["profiles"]):
        path = out / f"energy_pct_of_dp.{ext}"
        energy_per_profile(results, path)
        written.append(path)
    if results.get("families"):
        path = out / f"family_pct_of_dp.{ext}"
        family_pct_of_dp(results, path)
        written.append(path)
    path = out / f"energy_kj.{ext}"
    energy_kj_per_profile(results, path)
    written.append(path)
    for name in trace_profiles(results, n_traces):
        path = out / f"{name}_levels.{ext}"
        level_traces(name, traces[name], path)
        written.append(path)
    return _remember(out, written)
