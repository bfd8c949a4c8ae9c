"""Figures for a paper: a vector format on request, nothing hidden, every agent drawn."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from regen_env.profiles import random_profiles, save_profiles
from train import figures
from train.evaluate import evaluate


@pytest.fixture
def drawn(monkeypatch: pytest.MonkeyPatch) -> dict[str, object]:
    """The figures drawn, by file name, instead of written."""
    out: dict[str, object] = {}
    monkeypatch.setattr(figures, "_save", lambda fig, path: out.__setitem__(path.name, fig))
    return out


def test_a_pdf_run_writes_pdfs_and_a_png_rerun_replaces_them(tmp_path: Path) -> None:
    save_profiles(tmp_path / "p.json", random_profiles(2, 3000))
    out = tmp_path / "eval"
    evaluate(tmp_path / "p.json", ["dp", "fixed_beta"], out, log=lambda _: None,
             figure_format="pdf")
    listed = json.loads((out / figures.FIGURES_MANIFEST).read_text())
    assert listed and all(name.endswith(".pdf") for name in listed)
    assert all((out / name).read_bytes().startswith(b"%PDF") for name in listed)
    evaluate(tmp_path / "p.json", ["dp", "fixed_beta"], out, log=lambda _: None)
    assert not list(out.glob("*.pdf"))  # the manifest's figures, in any format, go first
    assert {p.name for p in out.glob("*.png")} == set(
        json.loads((out / figures.FIGURES_MANIFEST).read_text()))


def test_a_figure_format_not_known_is_refused_before_the_runs(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="figure format: must be one of png, pdf, svg, got 'jpg'"):
        evaluate(tmp_path / "missing.json", ["dp"], tmp_path / "eval", figure_format="jpg")


def _family_results(pct: dict[str, tuple[float, float]]) -> dict:
    return {"families": {"f": {a: {"pct_of_dp_mean": m, "pct_of_dp_min": w}
                               for a, (m, w) in pct.items()}},
            "max_level_step": 3}


def test_the_format_is_named_and_checked_without_matplotlib() -> None:
    # The CLI's parser and the runs check a format before drawing anything; the one default
    # they share is train.figure_format's, and none of them may need matplotlib for it.
    code = ("import sys, argparse; sys.modules['matplotlib'] = None\n"
            "from train.cli_options import figure_args\n"
            "from train.evaluate import evaluate\n"
            "from train.reproduce import reproduce\n"
            "p = argparse.ArgumentParser(); figure_args(p)\n"
            "assert p.parse_args([]).figure_format == 'png'\n"
            "try:\n    reproduce('unused', figure_format='tiff')\n"
            "except ValueError as exc:\n    print(exc)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=False)
    assert done.returncode == 0, done.stderr
    assert "figure format: must be one of png, pdf, svg, got 'tiff'" in done.stdout


def test_the_family_chart_shows_an_agent_above_the_dp(drawn: dict) -> None:
    # fixed beta without a rate limit stores 130-160 % of a rate-limited DP: the axis was
    # cut at 100.5 and hid it
    figures.family_pct_of_dp(_family_results({"fixed_beta": (92.0, 80.0),
                                              "fixed_beta_free": (150.0, 130.0)}),
                             Path("family.png"))
    low, high = drawn["family.png"].axes[0].get_ylim()
    assert low <= 78.0 and high >= 150.0


def test_level_traces_draw_every_agent_run(drawn: dict) -> None:
    series = {"time_s": [0.5, 1.0], "level": [3, 6]}
    traces = {a: series for a in ("max_front", "dp", "mine", "fixed_beta", "bc")}
    figures.level_traces("p", traces, Path("p_levels.png"))
    labels = [t.get_text() for t in drawn["p_levels.png"].axes[0].get_legend().get_texts()]
    assert labels == ["DP", "fixed β", "max front (ramp)", "mine", "BC"]


def test_no_two_agents_share_a_colour() -> None:
    # resolved, so that a cycle name ("C5") and the hex it stands for count as one colour
    from matplotlib.colors import to_hex

    colours = [to_hex(style[1]) for style in figures.AGENT_STYLE.values()]
    assert len(set(colours)) == len(colours)
