"""The figures' file formats: which there are, the default, and the check.

Apart from :mod:`train.figures` so that the CLI and the runs that draw figures name the
default and check a format before any simulation without importing matplotlib.
"""

from __future__ import annotations

import json
from pathlib import Path

FIGURE_FORMATS = ("png", "pdf", "svg")
"""What ``figure_format`` may be: PNG at 150 dpi, or vector PDF or SVG for a paper."""

DEFAULT_FIGURE_FORMAT = "png"
"""The format of every figure unless a caller (``--figure-format``) asks for another."""


def check_format(figure_format: str) -> str:
    """``figure_format`` if it is one of :data:`FIGURE_FORMATS`.

    Raises:
        ValueError: naming it and the formats there are.
    """
    if figure_format not in FIGURE_FORMATS:
        raise ValueError(f"figure format: must be one of {', '.join(FIGURE_FORMATS)}, got "
                         f"{figure_format!r}")
    return figure_format


FIGURES_MANIFEST = "figures.json"
"""Names of the figures the last run wrote into its output directory (so a rerun into the
same directory removes the stale ones, e.g. level traces of profiles no longer evaluated,
and nothing else)."""


def forget_figures(out: Path, manifest_too: bool = False) -> None:
    """Delete the figures listed by an earlier run's manifest in ``out`` (and the manifest).

    A run with figures lists its own afterwards; one without (``--no-figures``) passes
    ``manifest_too``, so that no figure of an earlier profile set is left beside its
    results.
    """
    path = out / FIGURES_MANIFEST
    try:
        names = json.loads(path.read_text())
    except (OSError, ValueError):
        return  # no manifest (first run) or an unreadable one: delete nothing
    for name in names if isinstance(names, list) else []:
        # Only plain figure names in this directory: a crafted manifest cannot reach elsewhere.
        if (isinstance(name, str) and Path(name).suffix[1:] in FIGURE_FORMATS
                and Path(name).name == name):
            (out / name).unlink(missing_ok=True)
    if manifest_too:
        path.unlink(missing_ok=True)
