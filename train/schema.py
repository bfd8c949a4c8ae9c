"""Validation of ``results.json`` (docs/contracts.md), for the writers' tests and readers."""

from __future__ import annotations

import math
from typing import Any

from regen_env.layout import LEDGER_KEYS

AGENT_KEYS = ("battery_kj", "friction_kj", "ledger", "levels")
SUMMARY_KEYS = ("battery_kj_mean", "pct_of_dp_mean", "pct_of_dp_min")
FAMILY_KEYS = ("n_profiles", "pct_of_dp_mean", "pct_of_dp_min")


def _real(value: Any, where: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(
            value):
        raise ValueError(f"results.json: {where} must be a finite number, got {value!r}")


def validate_results(data: Any) -> None:
    """Raise ValueError naming the first place where ``data`` breaks the schema.

    The schema: docs/contracts.md.
    """
    if not isinstance(data, dict) or not isinstance(data.get("profiles"), list) or not \
            isinstance(data.get("summary"), dict):
        raise ValueError("results.json: needs a 'profiles' list and a 'summary' dict")
    for i, prof in enumerate(data["profiles"]):
        where = f"profiles[{i}]"
        if not isinstance(prof, dict) or not isinstance(prof.get("name"), str) \
                or not isinstance(prof.get("agents"), dict):
            raise ValueError(f"results.json: {where} needs 'name' (str) and 'agents' (dict)")
        for agent, run in prof["agents"].items():
            _validate_run(run, f"{where}.agents.{agent}")
    has_dp = all("dp" in p["agents"] for p in data["profiles"])
    for agent, entry in data["summary"].items():
        if not isinstance(entry, dict):
            raise ValueError(f"results.json: summary.{agent} must be a dict")
        keys = SUMMARY_KEYS if has_dp else SUMMARY_KEYS[:1]
        for key in keys:
            _real(entry.get(key), f"summary.{agent}.{key}")
    _validate_families(data)


def _validate_families(data: dict[str, Any]) -> None:
    """``families`` (regen evaluate): every family's agents with numbers and a worst profile."""
    families = data.get("families", {})
    if not isinstance(families, dict):
        raise ValueError("results.json: 'families' must be a dict")
    names = {p["name"] for p in data["profiles"]}
    for family, agents in families.items():
        if not isinstance(agents, dict):
            raise ValueError(f"results.json: families.{family} must be a dict of agents")
        for agent, entry in agents.items():
            where = f"families.{family}.{agent}"
            if not isinstance(entry, dict):
                raise ValueError(f"results.json: {where} must be a dict")
            for key in FAMILY_KEYS:
                _real(entry.get(key), f"{where}.{key}")
            if entry.get("worst_profile") not in names:
                raise ValueError(f"results.json: {where}.worst_profile must name a profile, "
                                 f"got {entry.get('worst_profile')!r}")


def _validate_run(run: Any, where: str) -> None:
    if not isinstance(run, dict):
        raise ValueError(f"results.json: {where} must be a dict")
    for key in AGENT_KEYS:
        if key not in run:
            raise ValueError(f"results.json: {where} lacks {key!r}")
    _real(run["battery_kj"], f"{where}.battery_kj")
    _real(run["friction_kj"], f"{where}.friction_kj")
    if not isinstance(run["ledger"], dict):
        raise ValueError(f"results.json: {where}.ledger must be a dict")
    for key in LEDGER_KEYS:
        _real(run["ledger"].get(key), f"{where}.ledger.{key}")
    levels = run["levels"]
    if not isinstance(levels, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in levels):
        raise ValueError(f"results.json: {where}.levels must be a list of ints")
