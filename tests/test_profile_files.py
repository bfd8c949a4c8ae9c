"""Profile files: JSON and CSV round trips, malformed files named, atomic writes."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from profile_helpers import _mixed

from regen_env.profiles import load_profiles, paper_profile, save_profiles


def test_json_round_trip(tmp_path):
    """Save then load gives the same profiles, with and without optional fields."""
    path = tmp_path / "set.json"
    original = _mixed()
    save_profiles(path, original)
    loaded = load_profiles(path)
    assert loaded == original
    for a, b in zip(original, loaded, strict=True):
        np.testing.assert_array_equal(a.t_s, b.t_s)
        np.testing.assert_array_equal(a.pedal_mm, b.pedal_mm)
        assert (a.v0_mps, a.mu, a.grade_rad, a.load_kg) == (b.v0_mps, b.mu, b.grade_rad, b.load_kg)
    assert loaded[0].steer_rad is None and loaded[0].mu is None
    assert list(tmp_path.iterdir()) == [path]


def test_json_single_object(tmp_path):
    """A single profile is written as one JSON object and loads back."""
    path = tmp_path / "one.json"
    save_profiles(str(path), paper_profile(1))
    assert isinstance(json.loads(path.read_text()), dict)
    assert load_profiles(path) == [paper_profile(1)]


def test_save_overwrites(tmp_path):
    """Saving over an existing file replaces it."""
    path = tmp_path / "p.json"
    save_profiles(path, paper_profile(1))
    save_profiles(path, [paper_profile(2)])
    assert load_profiles(path) == [paper_profile(2)]


@pytest.mark.parametrize("bad", [[], ["x"], paper_profile(1).to_dict()])
def test_save_rejects_bad_input(tmp_path, bad):
    """Empty lists, non-profiles and dicts are rejected, nothing is written."""
    with pytest.raises(ValueError):
        save_profiles(tmp_path / "p.json", bad)
    assert not (tmp_path / "p.json").exists()


def test_save_rejects_non_json_extension(tmp_path):
    """Only .json files are written."""
    with pytest.raises(ValueError, match=".json"):
        save_profiles(tmp_path / "p.csv", paper_profile(1))


def test_csv_load(tmp_path):
    """A CSV with t_s,pedal_mm (any order) is one profile named after the stem."""
    path = tmp_path / "city_stop.csv"
    path.write_text("pedal_mm, t_s\n0,0\n20,2.5\n20,8\n\n")
    (p,) = load_profiles(path)
    assert p.name == "city_stop"
    np.testing.assert_array_equal(p.t_s, [0, 2.5, 8])
    np.testing.assert_array_equal(p.pedal_mm, [0, 20, 20])
    assert p.v0_mps is None and p.mu is None and p.steer_rad is None


def test_csv_with_steer(tmp_path):
    """A CSV may carry a steer_rad column."""
    path = tmp_path / "lane.csv"
    path.write_text("t_s,pedal_mm,steer_rad\n0,0,0\n1,10,0.05\n")
    np.testing.assert_array_equal(load_profiles(path)[0].steer_rad, [0.0, 0.05])


@pytest.mark.parametrize(
    ("name", "text", "what"),
    [
        ("bad.json", '{"name": "x", "t_s": [0, 1]', "invalid JSON"),
        ("bad.json", "[]", "empty list"),
        ("bad.json", "3", "int"),
        ("bad.json", '[{"name": "x", "t_s": [0, 1], "pedal_mm": [0, 1], "vo": 2}]', "'vo'"),
        ("bad.json", '[{"name": "x", "t_s": [0, 1], "pedal_mm": [0, -1]}]', "pedal_mm"),
        ("bad.json", '{"name": "x", "t_s": [0, 1], "pedal_mm": [0, NaN]}', "pedal_mm"),
        ("bad.csv", "time,pedal\n0,0\n1,1\n", "header"),
        ("bad.csv", "t_s,pedal_mm,extra\n0,0,0\n1,1,1\n", "header"),
        ("bad.csv", "t_s,t_s\n0,0\n", "header"),
        ("bad.csv", "t_s,pedal_mm\n0,0\n1,abc\n", "abc"),
        ("bad.csv", "t_s,pedal_mm\n0,0\n1\n", "line 3"),
        ("bad.csv", "t_s,pedal_mm\n\n0,0\n\n1,x\n", "line 5, column pedal_mm"),
        ("bad.csv", "", "empty"),
        ("bad.csv", "t_s,pedal_mm\n0,0\n0,1\n", "t_s"),
        ("bad.txt", "t_s,pedal_mm\n0,0\n1,1\n", "extension"),
    ],
)
def test_malformed_files(tmp_path, name, text, what):
    """Malformed files raise a ValueError naming the file and the problem."""
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ValueError, match=what) as info:
        load_profiles(path)
    assert name in str(info.value)


def test_json_error_names_the_list_index(tmp_path):
    """An invalid entry of a JSON list is named by its index."""
    path = tmp_path / "set.json"
    items = [paper_profile(1).to_dict(), {"name": "x", "t_s": [0, 1], "pedal_mm": [0]}]
    path.write_text(json.dumps(items))
    with pytest.raises(ValueError, match=r"set\.json\[1\]"):
        load_profiles(path)


def test_missing_file_is_an_os_error(tmp_path):
    """A missing file raises FileNotFoundError, not ValueError."""
    with pytest.raises(FileNotFoundError):
        load_profiles(tmp_path / "nope.json")


def _fail_replace(*args, **kwargs):
    """Stand in for os.replace, failing like a power cut before the rename."""
    raise OSError("simulated power cut")


def test_interrupted_write_leaves_no_file(tmp_path, monkeypatch):
    """A write interrupted before the rename leaves no file at all."""
    path = tmp_path / "p.json"
    monkeypatch.setattr(os, "replace", _fail_replace)
    with pytest.raises(OSError, match="power cut"):
        save_profiles(path, _mixed())
    assert list(tmp_path.iterdir()) == []


def test_interrupted_write_keeps_old_file(tmp_path, monkeypatch):
    """A write interrupted before the rename keeps the old file intact."""
    path = tmp_path / "p.json"
    save_profiles(path, paper_profile(1))
    before = path.read_bytes()
    monkeypatch.setattr(os, "replace", _fail_replace)
    with pytest.raises(OSError):
        save_profiles(path, _mixed())
    assert path.read_bytes() == before
    assert list(tmp_path.iterdir()) == [path]
    assert load_profiles(path) == [paper_profile(1)]


def test_interrupted_during_write_cleans_up(tmp_path, monkeypatch):
    """An interrupt while writing the temporary file removes it."""

    def fail_fsync(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "fsync", fail_fsync)
    with pytest.raises(KeyboardInterrupt):
        save_profiles(tmp_path / "p.json", paper_profile(1))
    assert list(tmp_path.iterdir()) == []
