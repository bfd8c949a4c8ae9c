"""``regen reproduce``: the paper's three scenarios, DP against the baselines.

Every agent's plan is replayed in ``RegenBrakingEnv`` (the same env any RL agent sees), and
its ledger, levels and per-step traces are recorded. Writes ``results.json`` (the
documented schema, plus the paper's own Table 2 values under ``paper_table2``),
``traces.json`` (per-step series behind the figures) and the figures.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agents.backends import map_chunks
from agents.base import make_agent
from dp_expert.baselines import FixedBeta, fixed_beta_for
from dp_expert.dp import DPSolver
from dp_expert.rollout import controller_plan, replay
from regen_env.config import EnvConfig
from regen_env.model import VehicleModel
from regen_env.profiles import Profile, paper_profile
from train.figure_format import DEFAULT_FIGURE_FORMAT, check_format, forget_figures
from train.scoring import evaluate_profile, format_table, summarize, write_json_atomic
from train.tasks import rate_limited_envs

PAPER_TABLE2 = {
    "paper_1": {"dp_kj": 586.952, "fixed_beta_kj": 570.334, "dp_kwh": 0.163,
                "fixed_beta_kwh": 0.158, "gain_pct": 2.91},
    "paper_2": {"dp_kj": 598.995, "fixed_beta_kj": 580.442, "dp_kwh": 0.166,
                "fixed_beta_kwh": 0.161, "gain_pct": 3.196},
    "paper_3": {"dp_kj": 621.935, "fixed_beta_kj": 603.787, "dp_kwh": 0.173,
                "fixed_beta_kwh": 0.168, "gain_pct": 3.0},
}
"""The article's results per scenario: kJ from its text (section "Simulation Study and
Results"), kWh and gain from its Table 2 (the kWh are the kJ rounded: 586.952 kJ =
0.16304 kWh)."""

SENSITIVITY_STEPS: tuple[int | None, ...] = (3, 10, 30, None)
"""Rate limits D of the sensitivity table (None = no limit)."""


REPRO_AGENTS = ("dp", "fixed_beta", "fixed_beta_free", "best_fixed_beta", "ideal_beta",
                "greedy")
"""Agents of the reproduction, in table order."""


def sensitivity(profiles: list[Profile], env: EnvConfig, progress: Callable[[], None],
                backend: str = "local", workers: int = 1,
                address: str | None = None) -> list[dict[str, Any]]:
    """DP gain over fixed beta (same D, and without limit) for each D of SENSITIVITY_STEPS.

    One task per (D, profile) on ``backend`` (:func:`agents.backends.map_chunks`), rows in
    the order of D then profile.
    """
    tasks = [(env.to_dict(), d, prof.to_dict()) for d in SENSITIVITY_STEPS for prof in profiles]
    return map_chunks(sensitivity_row, tasks, backend, workers, address,
                      progress=lambda _: progress(),
                      describe=lambda t: f"D = {t[1]}, profile {t[2]['name']}")


def sensitivity_row(task: tuple[dict[str, Any], int | None, dict[str, Any]]) -> dict[str, Any]:
    """One row of the sensitivity table: the DP and fixed beta on one profile at one D."""
    env_dict, d, data = task
    env, prof = EnvConfig.from_dict(env_dict), Profile.from_dict(data)
    model, free = env.replace(max_level_step=d).model, env.replace(max_level_step=None).model
    dp = DPSolver(model).solve(prof).predicted_j * 1e-3  # exactly its replayed energy
    fixed = _energy_kj(model, prof, controller_plan(model, prof, FixedBeta(model)))
    fixed_free = _energy_kj(free, prof, controller_plan(free, prof, FixedBeta(free)))
    return {"max_level_step": d, "profile": prof.name, "dp_kj": dp,
            "fixed_beta_kj": fixed, "fixed_beta_free_kj": fixed_free,
            "gain_pct": 100 * (dp / fixed - 1), "gain_vs_free_pct": 100 * (dp / fixed_free - 1)}


def _energy_kj(model: VehicleModel, profile: Profile, plan: np.ndarray) -> float:
    return float(replay(model, profile, plan)[1].sum()) * 1e-3


def reproduce(out_dir: str | os.PathLike, env: EnvConfig | None = None, figures: bool = True,
              log: Callable[[str], None] = print, backend: str = "local", workers: int = 1,
              address: str | None = None, figure_format: str = DEFAULT_FIGURE_FORMAT
              ) -> dict[str, Any]:
    """Run the reproduction; write results.json, traces.json and figures into out_dir.

    ``env``: the car and levels (the default config by default; its profile is replaced
    by the paper's scenarios). ``backend``, ``workers``, ``address``: where the D sweep's
    solves run (:func:`sensitivity`; the same results on every backend).
    ``figure_format``: the figures', ``train.figure_format.FIGURE_FORMATS`` (png, pdf, svg).
    """
    from tqdm import tqdm

    if figures:  # before the runs, not after them
        check_format(figure_format)

    env = env or EnvConfig()
    max_level_step = env.max_level_step
    out = Path(out_dir)
    envs = rate_limited_envs(env)
    agents = [make_agent(name) for name in REPRO_AGENTS]
    profiles = [paper_profile(s) for s in (1, 2, 3)]
    entries, traces = [], {}
    with tqdm(total=len(profiles) * (1 + len(SENSITIVITY_STEPS)), desc="reproduce",
              unit="run") as bar:
        for prof in profiles:
            entry, traces[prof.name] = evaluate_profile(envs, prof, agents, substeps=("dp",))
            entries.append(entry)
            bar.update()
        sens = sensitivity(profiles, env, bar.update, backend, workers, address)
    results = {"profiles": entries, "summary": summarize(entries),
               "sensitivity": sens, "max_level_step": max_level_step,
               "n_levels": env.n_levels, "env": env.to_dict(), "paper_table2": PAPER_TABLE2}
    write_json_atomic(out / "results.json", results)
    write_json_atomic(out / "traces.json", traces)
    if not figures:  # an earlier run's figures would stand beside results they do not show
        forget_figures(out, manifest_too=True)
    else:
        from train.figures import reproduction_figures

        reproduction_figures(results, traces, out, figure_format=figure_format)
    log(table2(entries, max_level_step, env))
    log(sensitivity_table(sens))
    log(ledger_table(entries))
    return results


def table2(profiles: list[dict[str, Any]], max_level_step: int | None,
           env: EnvConfig | None = None) -> str:
    """The paper's Table 2 beside ours (kJ, kWh, DP gain over fixed beta), then the rest.

    ``env``: the car, to state its fixed beta and any ``params`` overrides (the paper's
    columns are for the paper's car).
    """
    rows = [["scenario", "DP kJ", "paper DP kJ", "fixed-β kJ", "paper fixed-β kJ", "gain %",
             "paper gain %", "DP kWh", "paper DP kWh"]]
    rest = [["scenario", "greedy kJ", "fixed-β free kJ", "best β", "best-β kJ",
             "ideal-β kJ"]]
    for p in profiles:
        a, paper = p["agents"], PAPER_TABLE2.get(p["name"], {})
        dp, fb = a["dp"]["battery_kj"], a["fixed_beta"]["battery_kj"]
        rows.append([p["name"], f"{dp:.1f}", _paper(paper, "dp_kj", ".1f"), f"{fb:.1f}",
                     _paper(paper, "fixed_beta_kj", ".1f"), f"{100 * (dp / fb - 1):+.2f}",
                     _paper(paper, "gain_pct", "+.2f"), f"{dp / 3600:.4f}",
                     _paper(paper, "dp_kwh", ".3f")])
        rest.append([p["name"], f"{a['greedy']['battery_kj']:.1f}",
                     f"{a['fixed_beta_free']['battery_kj']:.1f}",
                     f"{a['best_fixed_beta']['beta']:.2f}",
                     f"{a['best_fixed_beta']['battery_kj']:.1f}",
                     f"{a['ideal_beta']['battery_kj']:.1f}"])
    env = env or EnvConfig()
    head = (f"Table 2: ours (D = {max_level_step}, fixed β = "
            f"{fixed_beta_for(env.resolved_preset.vehicle)}) beside the paper's (its kJ from "
            "the text, kWh and gain from its Table 2)")
    changes = [f"{k}={v}" for k, v in env.params.items()]
    if env.preset != EnvConfig.preset:
        changes.insert(0, f"preset {env.preset}")
    if changes:
        head += ("\nOurs with " + ", ".join(changes)
                 + ": the paper's columns are for the paper's car")
    return head + "\n" + format_table(rows) + "\nThe other baselines (ours)\n" + format_table(rest)


def _paper(values: dict[str, float], key: str, fmt: str) -> str:
    return format(values[key], fmt) if key in values else "-"


def sensitivity_table(rows: list[dict[str, Any]]) -> str:
    """DP gain over fixed beta against the rate limit D."""
    out = [["D", "profile", "DP kJ", "fixed-β kJ", "gain %", "fixed-β free kJ",
            "gain vs free %"]]
    for r in rows:
        out.append([str(r["max_level_step"]), r["profile"], f"{r['dp_kj']:.1f}",
                    f"{r['fixed_beta_kj']:.1f}", f"{r['gain_pct']:+.2f}",
                    f"{r['fixed_beta_free_kj']:.1f}", f"{r['gain_vs_free_pct']:+.2f}"])
    return "DP gain vs the rate limit D (levels per 0.5 s)\n" + format_table(out)


LEDGER_COLUMNS = ("kinetic_kj", "battery_kj", "friction_kj", "motor_loss_kj", "battery_loss_kj",
                  "aero_kj", "rolling_kj", "tire_slip_kj")


def ledger_table(profiles: list[dict[str, Any]], agents: tuple[str, ...] = (
        "dp", "fixed_beta")) -> str:
    """Plain-text energy ledger (kJ) with the closure error in % of the energy given up."""
    rows = [["profile", "agent", *[c.removesuffix("_kj") for c in LEDGER_COLUMNS],
             "closure_%"]]
    for p in profiles:
        for name, run in p["agents"].items():
            if name not in agents:
                continue
            led = run["ledger"]
            given = led["kinetic_kj"] + led["potential_kj"]
            closure = 100.0 * led["detail"]["closure_error_kj"] / given if given else 0.0
            rows.append([p["name"], name, *[f"{led[c]:.1f}" for c in LEDGER_COLUMNS],
                         f"{closure:.1e}"])
    return "Energy ledger (kJ)\n" + format_table(rows)


