"""The wheel holds what an installed copy reads: the packages and their data files."""

from __future__ import annotations

import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

from regen_env.profiles import HELDOUT_FAMILIES_FILE, load_profiles

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("regen_env", "dp_expert", "agents", "train")


def _data_files() -> set[str]:
    """Every file of the packages that is not Python source (what package-data must ship)."""
    return {str(p.relative_to(ROOT)) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*")
            if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
            and not any(part.endswith(".egg-info") for part in p.parts)}


def test_the_wheel_carries_the_data_an_installed_copy_reads(tmp_path: Path) -> None:
    # built from a copy, so that nothing is written into the checkout
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE", "MANIFEST.in"):
        shutil.copy2(ROOT / name, src / name)
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                    "--no-build-isolation", "-w", str(tmp_path / "dist"), str(src)],
                   check=True, capture_output=True, timeout=300)
    (wheel,) = (tmp_path / "dist").glob("regen_env-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        z.extractall(tmp_path / "site")
    assert "regen_env/profiles/heldout_families.json" in _data_files()
    assert _data_files() <= names, sorted(_data_files() - names)
    assert {f"{pkg}/__init__.py" for pkg in PACKAGES} <= names
    # the unpacked wheel, run outside the checkout, reads the held-out set by its name
    code = ("import regen_env, regen_env.profiles as p; print(regen_env.__file__); "
            "print(len(p.load_profiles('heldout')))")
    run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(tmp_path / "site")})
    assert run.returncode == 0, run.stderr[-2000:]
    where, count = run.stdout.split()
    assert Path(where).is_relative_to(tmp_path / "site")
    assert int(count) == len(load_profiles(HELDOUT_FAMILIES_FILE)) > 0


def _name(requirement: str) -> str:
    return re.split(r"[\[<>=!~; ]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def test_each_extra_a_cli_message_names_brings_that_module() -> None:
    # train.cli_errors.EXTRAS tells a user which extra to install for a missing module
    from train.cli_errors import EXTRAS

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    providers = importlib.metadata.packages_distributions()
    checked = 0
    for module, extra in EXTRAS.items():
        dists = {d.lower().replace("_", "-") for d in providers.get(module, [])}
        if not dists:  # not installed here (fastsim): nothing to compare with
            continue
        assert dists & {_name(r) for r in extras[extra]}, (module, extra, dists)
        checked += 1
    assert checked >= len(EXTRAS) - 1
