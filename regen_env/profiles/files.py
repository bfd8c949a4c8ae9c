"""Profile files: JSON (one profile or a list) and CSV (one profile); JSON writes atomic.

The formats are in :mod:`regen_env.profiles`.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Sequence
from pathlib import Path

from regen_env.atomic import atomic_write_text
from regen_env.profiles.profile import Profile

HELDOUT_SET = "heldout"
"""What :func:`load_profiles` (and so ``regen evaluate --profiles``) reads as the held-out
family set shipped with the package, :data:`HELDOUT_FAMILIES_FILE`."""

HELDOUT_FAMILIES_FILE = Path(__file__).with_name("heldout_families.json")
"""5 profiles of every shift family, seed 2026, that training never draws
(``scripts/make_heldout_families.py``; docs/generalisation.md). Package data: it is in the
wheel, so an installed copy has it too."""


def load_profiles(path: str | os.PathLike) -> list[Profile]:
    """Load the profiles of a JSON or CSV file (format in the module docstring).

    Args:
        path: A ``.json`` or ``.csv`` file, or ``"heldout"`` (:data:`HELDOUT_SET`).

    Returns:
        The profiles in file order (a CSV file gives exactly one).

    Raises:
        ValueError: Unsupported extension, not a file, not UTF-8 text or malformed content;
            the message names the file.
        FileNotFoundError: The file does not exist.

    """
    path = HELDOUT_FAMILIES_FILE if str(path) == HELDOUT_SET else Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".csv"):
        raise ValueError(
            f"{path}: unsupported profile file extension {path.suffix!r} (expected .json or .csv)"
        )
    text = read_text_file(path, "a profile file")
    return _parse_json(path, text) if suffix == ".json" else [_parse_csv(path, text)]


def read_text_file(path: Path, what: str) -> str:
    """The UTF-8 text of ``path`` (a byte-order mark dropped).

    Raises:
        FileNotFoundError: if it does not exist.
        ValueError: naming the file, if it is not a regular file, cannot be read or is not
            UTF-8 text (``what`` says what was expected).
    """
    if path.exists() and not path.is_file():
        raise ValueError(f"{path}: is not a file (expected {what})")
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: is not UTF-8 text (expected {what}; byte {exc.start} "
                         f"is {exc.object[exc.start:exc.start + 1]!r})") from exc
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise ValueError(f"{path}: cannot be read ({exc.strerror or exc})") from exc


def _parse_json(path: Path, text: str) -> list[Profile]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: invalid JSON ({exc})") from exc
    if isinstance(data, dict):
        return [Profile.from_dict(data, source=str(path))]
    if not isinstance(data, list) or not data:
        raise ValueError(
            f"{path}: expected a profile object or a non-empty list of them, "
            f"got {'an empty list' if data == [] else type(data).__name__}"
        )
    return [Profile.from_dict(d, source=f"{path}[{i}]") for i, d in enumerate(data)]


def read_csv_columns(path: Path, text: str, required: tuple[str, ...],
                     optional: tuple[str, ...] = ()) -> dict[str, list[float]]:
    """The numeric columns of a CSV file with a header: ``required`` and any of ``optional``.

    Raises:
        ValueError: for an empty file, another header, a short row or a cell that is not a
            number; the message names the file, the line and the column.
    """
    rows = [
        (line, row)
        for line, row in enumerate(csv.reader(text.splitlines()), start=1)
        if any(cell.strip() for cell in row)
    ]
    expected = ",".join(required) + (f" (optionally {','.join(optional)})" if optional else "")
    if not rows:
        raise ValueError(f"{path}: empty CSV file (expected a header {expected})")
    header = [cell.strip() for cell in rows[0][1]]
    if (len(set(header)) != len(header) or not set(required) <= set(header)
            or not set(header) <= set(required) | set(optional)):
        raise ValueError(
            f"{path}: CSV header must be the columns {expected}, got {','.join(header)!r}"
        )
    columns: dict[str, list[float]] = {key: [] for key in header}
    for line, row in rows[1:]:
        if len(row) != len(header):
            raise ValueError(f"{path}: line {line} has {len(row)} cells, expected {len(header)}")
        for key, cell in zip(header, row, strict=True):
            try:
                columns[key].append(float(cell))
            except ValueError as exc:
                raise ValueError(
                    f"{path}: line {line}, column {key}: {cell!r} is not a number"
                ) from exc
    return columns


def _parse_csv(path: Path, text: str) -> Profile:
    columns = read_csv_columns(path, text, ("t_s", "pedal_mm"), ("steer_rad", "mu_points"))
    try:
        return Profile(name=path.stem, **columns)  # type: ignore[arg-type]
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc


def save_profiles(path: str | os.PathLike, profiles: Profile | Sequence[Profile]) -> None:
    """Write profiles to a JSON file atomically.

    The data goes to a temporary ``.tmp`` file in the same directory, is flushed and fsynced,
    and then renamed over ``path``; an interrupted write leaves ``path`` as it was and removes
    the temporary file.

    Args:
        path: Target file; must end in ``.json``.
        profiles: One profile (written as one object) or a non-empty sequence (a list).

    Raises:
        ValueError: Wrong extension, empty sequence or an element that is not a Profile.

    """
    path = Path(path)
    if path.suffix.lower() != ".json":
        raise ValueError(f"{path}: profiles are saved as JSON; the file must end in .json")
    if isinstance(profiles, Profile):
        payload: dict | list = profiles.to_dict()
    else:
        if not profiles or not all(isinstance(p, Profile) for p in profiles):
            raise ValueError(f"{path}: profiles must be a Profile or a non-empty sequence of them")
        payload = [p.to_dict() for p in profiles]
    atomic_write_text(path, json.dumps(payload, indent=2, allow_nan=False) + "\n")
