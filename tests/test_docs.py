"""The docs: the site builds strictly, the README stays short, every Python snippet runs."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SNIPPET_PAGES = ("integrations.md", "index.md", "agents.md", "generalisation.md")
"""Every page with Python snippets but the dated logs (docs/log/), which record commands
run against the files of their day (models, results) as they were run."""


def test_readme_is_short() -> None:
    assert len((ROOT / "README.md").read_text().splitlines()) <= 150


def test_the_site_builds_strictly(tmp_path: Path) -> None:
    pytest.importorskip("mkdocs")
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d",
                           str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert (tmp_path / "site" / "api" / "index.html").exists()


def _snippets() -> list[tuple[str, str]]:
    out = []
    for page in SNIPPET_PAGES:
        text = (ROOT / "docs" / page).read_text()
        for k, block in enumerate(re.findall(r"```python\n(.*?)```", text, re.S)):
            out.append((f"{page}#{k}", block))
    return out


@pytest.mark.parametrize(("where", "code"), _snippets(), ids=[w for w, _ in _snippets()])
def test_every_python_snippet_runs(where: str, code: str, tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300, check=False)
    assert proc.returncode == 0, f"{where}:\n{proc.stderr[-3000:]}"


def test_cli_reference_is_up_to_date() -> None:
    sys.path.insert(0, str(ROOT / "scripts"))
    from cli_reference import PAGE, reference

    assert PAGE.read_text() == reference(), "run python scripts/cli_reference.py"
