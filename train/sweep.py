"""``regen sweep``: the DP and the rules over a grid of parameter values × profile sets.

Every point of the grid (the product of the values given for each parameter path, as
``--param`` takes them) is the env with those overrides; every profile set is run at every
point, all of it in one batch of tasks on the chosen backend (:mod:`train.tasks`). A
drive cycle's braking events are cut again at each point, since the pedal the inverse of
eq. 1 gives depends on the car (its mass, drag and rolling resistance). Writes
``sweep.json`` (one row per point and set, each with the :func:`train.scoring.summarize`
of its agents) and ``sweep.csv`` (one line per point, set and agent), and prints the table.
"""

from __future__ import annotations

import csv
import io
import itertools
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from agents.base import AGENT_NAMES, CONTROLLERS, PLANNERS, make_agent
from regen_env.atomic import atomic_write_text
from regen_env.config import EnvConfig
from regen_env.profiles import Profile, load_profiles, paper_profile
from regen_env.profiles.cycles import STANDARD_CYCLES, cycle_events
from train.scoring import (
    check_brakes,
    check_level_actions,
    check_out_dir,
    check_unique,
    format_table,
    summarize,
    write_json_atomic,
)
from train.tasks import EvaluateTask, evaluate_tasks, run_evaluate_tasks

SWEEP_AGENTS = ("dp", "fixed_beta", "max_front")
"""The agents of a sweep unless told: the optimum and the two rules of the tables."""

PAPER_SET = "paper"
"""The profile set of the paper's three scenarios."""


def grid_points(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of the values, the first parameter varying slowest.

    Raises:
        ValueError: for an empty grid, a parameter without values, or a value given twice
            (1500 and 1500.0 are one value: the same point twice, in two rows).
    """
    if not grid:
        raise ValueError("grid: no parameter given (--grid PATH=V1,V2,...)")
    for path, values in grid.items():
        if not values:
            raise ValueError(f"grid: {path} has no values")
        twice = next((b for i, b in enumerate(values) if any(a == b for a in values[:i])),
                     None)
        if twice is not None:
            raise ValueError(f"grid: {path} has the value {twice!r} twice (list each once)")
    return [dict(zip(grid, combo, strict=True))
            for combo in itertools.product(*grid.values())]


def set_profiles(source: str, env: EnvConfig,
                 loaded: dict[str, list[Profile]]) -> list[Profile]:
    """The profiles of a set at the point ``env``.

    ``paper``, a standard cycle, a cycle CSV (``cycle:FILE``) or a profile file (loaded
    once into ``loaded``).
    """
    if source == PAPER_SET:
        return [paper_profile(s) for s in (1, 2, 3)]
    if source in STANDARD_CYCLES or source.startswith("cycle:"):
        return cycle_events(source.removeprefix("cycle:"), env.model.preset)
    if source not in loaded:
        loaded[source] = load_profiles(source)
        check_unique(f"profile names in {source}", [p.name for p in loaded[source]])
        for profile in loaded[source]:
            check_brakes(profile)
    return loaded[source]


def sweep(out_dir: str | os.PathLike, grid: Mapping[str, Sequence[Any]],
          sets: list[str] | tuple[str, ...] = (PAPER_SET,), agents: Sequence[str] = SWEEP_AGENTS,
          env: EnvConfig | None = None, backend: str = "local", workers: int = 1,
          address: str | None = None, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the sweep; write sweep.json and sweep.csv into ``out_dir``; return the JSON.

    Raises:
        ValueError: for no sets, no or repeated agents, a learned agent (trained for one
            car, it has no meaning across a grid that changes the car), a parameter path or
            value the env refuses (the point is named), or a set that cannot be read.
    """
    from tqdm import tqdm

    _check_agents(agents)
    if not sets:
        raise ValueError("sets: none given (paper, udds, hwfet, cycle:FILE.csv or a profile "
                         "file)")
    check_unique("sets", sets)
    check_out_dir(out_dir)
    env = env or EnvConfig()
    check_level_actions(env)
    points = grid_points(grid)
    keys, tasks = _tasks(points, sets, [make_agent(name) for name in agents], env)
    with tqdm(total=sum(len(t[2]) for t in tasks), desc="sweep", unit="profile") as bar:
        done = run_evaluate_tasks(tasks, backend, workers, address, progress=bar.update)
    entries: dict[tuple[int, str], list[dict[str, Any]]] = {}
    for key, chunk in zip(keys, done, strict=True):
        entries.setdefault(key, []).extend(entry for entry, _ in chunk)
    rows = [{"params": points[i], "profile_set": name, "n_profiles": len(found),
             "summary": summarize(found)} for (i, name), found in entries.items()]
    results = {"grid": {k: list(v) for k, v in grid.items()}, "sets": list(sets),
               "agents": list(agents), "env": env.to_dict(), "rows": rows}
    out = Path(out_dir)
    write_json_atomic(out / "sweep.json", results)
    atomic_write_text(out / "sweep.csv", sweep_csv(results))
    log(sweep_table(results))
    return results


def _check_agents(agents: Sequence[str]) -> None:
    """Only the planners and rules: they are defined for any car."""
    allowed = PLANNERS + CONTROLLERS
    if not agents:
        raise ValueError(f"agents: none given (some of {', '.join(allowed)})")
    check_unique("agents", agents)
    for name in agents:
        if name not in allowed:
            why = ("learned for one car; score it with regen evaluate"
                   if name in AGENT_NAMES else "unknown")
            raise ValueError(f"agent {name!r}: not for a sweep ({why}); a sweep runs "
                             f"{', '.join(allowed)}")


def _tasks(points: Sequence[dict[str, Any]], sets: Sequence[str], agents: Sequence[Any],
           env: EnvConfig) -> tuple[list[tuple[int, str]], list[EvaluateTask]]:
    """Every point's env (validated before any work) and its sets' tasks, with their keys."""
    keys: list[tuple[int, str]] = []
    tasks: list[EvaluateTask] = []
    loaded: dict[str, list[Profile]] = {}
    for i, point in enumerate(points):
        try:
            point_env = env.replace(params=dict(env.params) | point)
            model = point_env.model
        except ValueError as exc:
            raise ValueError(f"grid point {point}: {exc}") from None
        for name in sets:
            profiles = set_profiles(name, point_env, loaded)
            for prof in profiles:
                model.conditions(prof)  # a payload the car refuses, before any work
            chunk = evaluate_tasks(point_env, profiles, agents, keep_traces=False)
            keys += [(i, name)] * len(chunk)
            tasks += chunk
    return keys, tasks


CSV_FIELDS = ("battery_kj_mean", "pct_of_dp_mean", "pct_of_dp_min")


def sweep_csv(results: Mapping[str, Any]) -> str:
    """One line per point, set and agent: the grid's values, then the summary's."""
    params = list(results["grid"])
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([*params, "profile_set", "n_profiles", "agent", *CSV_FIELDS])
    for row in results["rows"]:
        for agent, summary in row["summary"].items():
            writer.writerow([*(row["params"][p] for p in params), row["profile_set"],
                             row["n_profiles"], agent,
                             *(repr(summary[f]) if f in summary else "" for f in CSV_FIELDS)])
    return buffer.getvalue()


def sweep_table(results: Mapping[str, Any]) -> str:
    """Mean battery energy per agent at every point and set, and the DP's gain over fixed β."""
    params, agents = list(results["grid"]), list(results["agents"])
    gain = {"dp", "fixed_beta"} <= set(agents)
    head = [*params, "set", "n", *(f"{a} kJ" for a in agents)]
    rows = [head + (["DP gain over fixed β %"] if gain else [])]
    for row in results["rows"]:
        s = row["summary"]
        line = [*(str(row["params"][p]) for p in params), row["profile_set"],
                str(row["n_profiles"]), *(f"{s[a]['battery_kj_mean']:.2f}" for a in agents)]
        if gain:
            dp, fb = s["dp"]["battery_kj_mean"], s["fixed_beta"]["battery_kj_mean"]
            line.append(f"{100 * (dp / fb - 1):+.2f}" if fb > 0 else "-")
        rows.append(line)
    return "mean battery energy per profile\n" + format_table(rows)
