"""``regen sweep``: each grid point is the env with those overrides, cut into one table."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from regen_env.config import EnvConfig
from regen_env.profiles import paper_profile, random_profiles, save_profiles
from train.cli import main
from train.evaluate import evaluate
from train.sweep import grid_points, sweep

ENV = EnvConfig(n_levels=31)


def test_grid_points_are_the_product_first_parameter_slowest() -> None:
    assert grid_points({"a": [1, 2], "b": ["x", "y", "z"]}) == [
        {"a": 1, "b": "x"}, {"a": 1, "b": "y"}, {"a": 1, "b": "z"},
        {"a": 2, "b": "x"}, {"a": 2, "b": "y"}, {"a": 2, "b": "z"}]


def test_every_point_equals_regen_evaluate_with_that_param(tmp_path: Path) -> None:
    save_profiles(tmp_path / "p.json", random_profiles(5, 21))
    masses = [1500.0, 2100.0]
    res = sweep(tmp_path / "sw", {"vehicle.mass_kg": masses},
                ["paper", str(tmp_path / "p.json")], ["dp", "fixed_beta"], env=ENV,
                log=lambda _: None)
    assert [(r["params"]["vehicle.mass_kg"], r["profile_set"], r["n_profiles"])
            for r in res["rows"]] == [(m, s, n) for m in masses
                                      for s, n in (("paper", 3), (str(tmp_path / "p.json"), 5))]
    for row in res["rows"]:
        if row["profile_set"] == "paper":
            continue
        point = ENV.replace(params={"vehicle.mass_kg": row["params"]["vehicle.mass_kg"]})
        alone = evaluate(tmp_path / "p.json", ["dp", "fixed_beta"], tmp_path / "ev",
                         env=point, figures=False, log=lambda _: None)
        assert row["summary"] == alone["summary"]
    heavy, light = (r["summary"]["dp"]["battery_kj_mean"] for r in res["rows"][::-2])
    assert heavy > light  # a heavier car has more kinetic energy to recover
    lines = list(csv.reader((tmp_path / "sw" / "sweep.csv").open()))
    assert lines[0] == ["vehicle.mass_kg", "profile_set", "n_profiles", "agent",
                        "battery_kj_mean", "pct_of_dp_mean", "pct_of_dp_min"]
    assert len(lines) == 1 + 4 * 2  # points x sets x agents
    assert json.loads((tmp_path / "sw" / "sweep.json").read_text()) == res


def test_the_cli_writes_the_table_for_a_grid(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    main(["sweep", "--grid", "vehicle.mass_kg=1600,1800", "--agents", "dp,fixed_beta",
          "--n-levels", "31", "--out", str(tmp_path / "sw")])
    out = capsys.readouterr().out
    assert "DP gain over fixed β %" in out and out.count(" paper ") == 2
    res = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    assert res["grid"] == {"vehicle.mass_kg": [1600, 1800]}
    dp = [r["summary"]["dp"]["battery_kj_mean"] for r in res["rows"]]
    assert dp[1] > dp[0]
    assert res["rows"][0]["n_profiles"] == len([paper_profile(s) for s in (1, 2, 3)])


@pytest.mark.parametrize(("args", "message"), [
    (["--grid", "vehicle.mass_kg"], "expected PATH=V1,V2"),
    (["--grid", "vehicle.mass_kg=1500", "--grid", "vehicle.mass_kg=1600"], "given twice"),
    (["--grid", "vehicle.wings=2"], r"grid point \{'vehicle.wings': 2\}: params: unknown"),
    (["--grid", "vehicle.mass_kg=-5"], r"grid point \{'vehicle.mass_kg': -5\}"),
    (["--grid", "vehicle.mass_kg=1500", "--agents", "bc"], "learned for one car"),
    (["--grid", "vehicle.mass_kg=1500", "--agents", "dp,dp"], "more than once"),
    (["--grid", "vehicle.mass_kg=1500", "--profiles", "paper", "--profiles", "paper"],
     "more than once"),
    (["--grid", "vehicle.mass_kg=1500", "--profiles", "nowhere.json"], "nowhere.json"),
    (["--grid", "vehicle.mass_kg=1500", "--address", "auto"], "needs --backend ray"),
    (["--grid", "vehicle.mass_kg=1500", "--backend", "ray", "--address", "auto", "--workers",
      "2"], "--workers: not with --address"),
])
def test_bad_sweeps_exit_2_naming_the_culprit(tmp_path: Path, args: list[str], message: str,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    try:
        code = main(["sweep", *args, "--out", str(tmp_path / "sw")])
    except SystemExit as stop:  # argparse's own refusals
        code = stop.code
    assert code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    import re

    assert re.search(message, err), err
    assert not (tmp_path / "sw" / "sweep.json").exists()
