"""End to end: `regen reproduce` in a subprocess, its results.json and figures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from train.schema import validate_results


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reproduce")
    proc = subprocess.run([sys.executable, "-m", "train.cli", "reproduce", "--out", str(out)],
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    (out / "stdout.txt").write_text(proc.stdout)
    return out


def test_results_json_validates_and_is_consistent(reproduction: Path) -> None:
    data = json.loads((reproduction / "results.json").read_text())
    validate_results(data)
    assert [p["name"] for p in data["profiles"]] == ["paper_1", "paper_2", "paper_3"]
    for prof in data["profiles"]:
        agents = prof["agents"]
        assert {"dp", "fixed_beta", "fixed_beta_free", "greedy"} <= set(agents)
        dp = agents["dp"]["battery_kj"]
        for name, run in agents.items():
            led = run["ledger"]
            assert run["battery_kj"] == led["battery_kj"]
            assert len(run["levels"]) == 20  # 10 s in 0.5 s intervals, no stop at 28 m/s
            if name != "fixed_beta_free":  # the only agent without the D = 3 rate limit
                assert max(abs(b - a) for a, b in zip([0, *run["levels"]], run["levels"],
                                                      strict=False)) <= 3
                assert run["battery_kj"] <= dp * (1 + 2e-3), name  # DP is the optimum
    summary = data["summary"]
    for name in ("fixed_beta", "greedy", "best_fixed_beta"):  # the summary from the entries
        pct = [100 * p["agents"][name]["battery_kj"] / p["agents"]["dp"]["battery_kj"]
               for p in data["profiles"]]
        energy = [p["agents"][name]["battery_kj"] for p in data["profiles"]]
        assert summary[name]["pct_of_dp_mean"] == pytest.approx(sum(pct) / 3, rel=1e-12)
        assert summary[name]["pct_of_dp_min"] == pytest.approx(min(pct), rel=1e-12)
        assert summary[name]["battery_kj_mean"] == pytest.approx(sum(energy) / 3, rel=1e-12)
    sens = {(r["max_level_step"], r["profile"]): r for r in data["sensitivity"]}
    assert {d for d, _ in sens} == {3, 10, 30, None}
    for prof in ("paper_1", "paper_2", "paper_3"):  # a looser rate limit never hurts the DP
        dps = [sens[(d, prof)]["dp_kj"] for d in (3, 10, 30, None)]
        assert all(b >= a * (1 - 2e-3) for a, b in zip(dps, dps[1:], strict=False))


def test_tables_and_figures_are_written(reproduction: Path) -> None:
    text = (reproduction / "stdout.txt").read_text()
    assert "Table 2" in text and "DP gain vs the rate limit" in text
    assert "Energy ledger" in text
    # the paper's own values beside ours, as the article prints them
    data = json.loads((reproduction / "results.json").read_text())
    assert data["paper_table2"]["paper_1"]["dp_kj"] == 586.952
    rows = [line.split() for line in text.splitlines() if line.strip().startswith("paper_")]
    for row, paper_dp_kj in zip(rows[:3], ("587.0", "599.0", "621.9"), strict=True):
        assert row[2] == paper_dp_kj
    for prof in data["profiles"]:  # the DP is the optimum on the paper's scenarios
        assert prof["agents"]["dp"]["dp_converged"] and not prof["agents"]["dp"]["dp_dominated"]
    traces = json.loads((reproduction / "traces.json").read_text())
    sub = traces["paper_3"]["dp"]["substeps"]  # the band and beta of the same substeps
    for beta, lo, hi in zip(sub["beta"], sub["beta_min"], sub["beta_max"], strict=True):
        assert beta == 0.0 or lo - 1e-9 <= beta <= hi + 1e-9
    pngs = sorted(p.name for p in reproduction.glob("*.png"))
    for scenario in (1, 2, 3):
        for kind in ("pedal_torque", "energy", "level_beta", "ledger"):
            assert f"paper_{scenario}_{kind}.png" in pngs
    assert "speed.png" in pngs
    for name in pngs:
        assert (reproduction / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_table_2_names_the_cars_fixed_beta_and_its_overrides(reproduction: Path) -> None:
    from regen_env.config import EnvConfig
    from train.reproduce import table2

    data = json.loads((reproduction / "results.json").read_text())
    assert "fixed β = 0.6) beside the paper's" in table2(data["profiles"], 3)
    assert "Ours with" not in table2(data["profiles"], 3)
    heavy = EnvConfig(params={"vehicle.cg_to_front_axle_m": 1.0,
                              "vehicle.cg_to_rear_axle_m": 1.6})
    head = table2(data["profiles"], 3, heavy).splitlines()[:2]
    assert "fixed β = 0.7)" in head[0]
    assert head[1] == ("Ours with vehicle.cg_to_front_axle_m=1.0, vehicle.cg_to_rear_axle_m="
                       "1.6: the paper's columns are for the paper's car")
    assert "preset paper_uncapped" in table2(data["profiles"], 3,
                                             EnvConfig(preset="paper_uncapped"))


def test_schema_rejects_broken_results() -> None:
    good = {"profiles": [{"name": "p", "agents": {"dp": {
        "battery_kj": 1.0, "friction_kj": 0.0, "levels": [1, 2],
        "ledger": dict.fromkeys(("kinetic_kj", "potential_kj", "battery_kj",
                                 "battery_loss_kj", "motor_loss_kj", "friction_kj",
                                 "aero_kj", "rolling_kj", "tire_slip_kj"), 0.0)}}}],
        "summary": {"dp": {"battery_kj_mean": 1.0, "pct_of_dp_mean": 100.0,
                           "pct_of_dp_min": 100.0}}}
    validate_results(good)
    bad_levels = json.loads(json.dumps(good))
    bad_levels["profiles"][0]["agents"]["dp"]["levels"] = [1.5]
    bad_summary = json.loads(json.dumps(good))
    del bad_summary["summary"]["dp"]["pct_of_dp_min"]
    bad_ledger = json.loads(json.dumps(good))
    bad_ledger["profiles"][0]["agents"]["dp"]["ledger"]["aero_kj"] = float("nan")
    good["families"] = {"f": {"dp": {"n_profiles": 1, "pct_of_dp_mean": 100.0,
                                     "pct_of_dp_min": 100.0, "worst_profile": "p"}}}
    validate_results(good)
    bad_worst = json.loads(json.dumps(good))
    bad_worst["families"]["f"]["dp"]["worst_profile"] = "q"
    bad_family = json.loads(json.dumps(good))
    del bad_family["families"]["f"]["dp"]["n_profiles"]
    for bad, where in ((bad_levels, "levels"), (bad_summary, "pct_of_dp_min"),
                       (bad_ledger, "aero_kj"), (bad_worst, "worst_profile"),
                       (bad_family, r"families\.f\.dp\.n_profiles")):
        with pytest.raises(ValueError, match=where):
            validate_results(bad)


def test_cli_reports_bad_input_cleanly(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "train.cli", "reproduce", "--out",
                           str(tmp_path), "--n-levels", "1", "--no-figures"],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2
    assert "argument --n-levels: must be >= 2, got 1" in proc.stderr
    assert "Traceback" not in proc.stderr
