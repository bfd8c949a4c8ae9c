"""The figures' file formats: which there are, the default, and the check.

Apart from :mod:`train.figures` so that the CLI and the runs that draw figures name the
default and check a format before any simulation without importing matplotlib.
"""

from __future__ import annotations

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
