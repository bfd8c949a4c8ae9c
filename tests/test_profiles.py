"""Tests of regen_env.profiles: the paper scenarios, validation of a profile, resolution of a
profile spec. The generator: tests/test_generator.py; files: tests/test_profile_files.py."""

from __future__ import annotations

import copy
import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from profile_helpers import T3, X3, _mixed

from regen_env import profiles as P
from regen_env.profiles import (
    Profile,
    paper_profile,
    resolve_profile,
    save_profiles,
)

# --- paper scenarios ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("scenario", "t_s", "pedal_mm"),
    [
        (1, [0, 10], [0, 30]),
        (2, [0, 6, 10], [0, 30, 30]),
        (3, [0, 3, 5, 8, 10], [0, 30, 0, 30, 0]),
    ],
)
def test_paper_breakpoints(scenario, t_s, pedal_mm):
    """The paper's scenarios have exactly the documented breakpoints and v0."""
    p = paper_profile(scenario)
    assert p.name == f"paper_{scenario}"
    np.testing.assert_array_equal(p.t_s, t_s)
    np.testing.assert_array_equal(p.pedal_mm, pedal_mm)
    assert p.v0_mps == 28.0
    assert p.mu is None and p.grade_rad is None and p.steer_rad is None and p.load_kg is None
    assert p.duration_s == 10.0


@pytest.mark.parametrize(
    ("scenario", "t", "expected"),
    [
        (1, 5.0, 15.0),
        (1, 0.0, 0.0),
        (1, 10.0, 30.0),
        (1, 12.0, 30.0),
        (1, -1.0, 0.0),
        (2, 3.0, 15.0),
        (2, 6.0, 30.0),
        (2, 8.5, 30.0),
        (3, 1.5, 15.0),
        (3, 3.0, 30.0),
        (3, 4.0, 15.0),
        (3, 5.0, 0.0),
        (3, 9.0, 15.0),
    ],
)
def test_paper_pedal_at(scenario, t, expected):
    """pedal_at interpolates linearly and holds the end values."""
    value = paper_profile(scenario).pedal_at(t)
    assert isinstance(value, float)
    assert value == pytest.approx(expected)


def test_pedal_at_array():
    """pedal_at keeps the shape of an array argument."""
    out = paper_profile(3).pedal_at(np.array([[0.0, 4.0], [5.0, 6.5]]))
    np.testing.assert_allclose(out, [[0.0, 15.0], [0.0, 15.0]])


def test_scenario_3_presses_slower_than_releases():
    """In scenario 3 every press lasts longer than every release."""
    t, x = P.PAPER_SCENARIOS[3]
    durations = np.diff(t)
    rising = np.diff(x) > 0
    assert durations[rising].min() > durations[~rising].max()


@pytest.mark.parametrize("bad", [0, 4, -1, True, 1.0, "1", None])
def test_paper_profile_rejects(bad):
    """Only the ints 1, 2 and 3 name a paper scenario."""
    with pytest.raises(ValueError, match="scenario"):
        paper_profile(bad)


# --- validation ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"t_s": [0.0, 1.0, 1.0], "pedal_mm": [0, 1, 2]}, "t_s"),
        ({"t_s": [0.0, 2.0, 1.0], "pedal_mm": [0, 1, 2]}, "t_s"),
        ({"t_s": [0.5, 1.0, 2.0], "pedal_mm": [0, 1, 2]}, "t_s"),
        ({"t_s": [0.0], "pedal_mm": [0.0]}, "t_s"),
        ({"t_s": [0.0, 4000.0], "pedal_mm": [0, 1]}, "t_s"),
        ({"t_s": [0.0, np.nan, 2.0], "pedal_mm": [0, 1, 2]}, "t_s"),
        ({"t_s": [[0.0, 1.0]], "pedal_mm": [0, 1]}, "t_s"),
        ({"t_s": "0,1", "pedal_mm": [0, 1]}, "t_s"),
        ({"t_s": [0.0, True], "pedal_mm": [0, 1]}, "t_s"),
        ({"pedal_mm": [0.0, 1.0]}, "pedal_mm"),
        ({"pedal_mm": [0.0, 1.0, np.nan]}, "pedal_mm"),
        ({"pedal_mm": [0.0, np.inf, 1.0]}, "pedal_mm"),
        ({"pedal_mm": [0.0, -0.1, 1.0]}, "pedal_mm"),
        ({"pedal_mm": [0.0, "a", 1.0]}, "pedal_mm"),
        ({"pedal_mm": [0.0, None, 1.0]}, "pedal_mm"),
        ({"v0_mps": 0.0}, "v0_mps"),
        ({"v0_mps": -5.0}, "v0_mps"),
        ({"v0_mps": 61.0}, "v0_mps"),
        ({"v0_mps": True}, "v0_mps"),
        ({"v0_mps": "28"}, "v0_mps"),
        ({"v0_mps": np.nan}, "v0_mps"),
        ({"mu": 0.0}, "mu"),
        ({"mu": -0.2}, "mu"),
        ({"mu": 1.6}, "mu"),
        ({"mu": False}, "mu"),
        ({"grade_rad": 0.31}, "grade_rad"),
        ({"grade_rad": -0.31}, "grade_rad"),
        ({"grade_rad": np.inf}, "grade_rad"),
        ({"load_kg": -1.0}, "load_kg"),
        ({"load_kg": True}, "load_kg"),
        ({"steer_rad": [0.0, 0.1]}, "steer_rad"),
        ({"steer_rad": [0.0, 0.1, 0.6]}, "steer_rad"),
        ({"steer_rad": [0.0, np.nan, 0.0]}, "steer_rad"),
    ],
)
def test_invalid_field_names_the_field(kwargs, field):
    """Each invalid value raises a ValueError naming the profile and the field."""
    full = {"name": "x", "t_s": T3, "pedal_mm": X3, **kwargs}
    with pytest.raises(ValueError, match=field) as info:
        Profile(**full)
    assert "'x'" in str(info.value)


def test_error_message_gives_the_offending_index():
    """The t_s message points at the first non-increasing pair."""
    with pytest.raises(ValueError, match=r"t_s\[3\]=1\.0 <= t_s\[2\]=1\.0"):
        Profile("x", [0.0, 0.5, 1.0, 1.0], [0, 0, 0, 0])


@pytest.mark.parametrize("name", [3, None, "", b"x"])
def test_name_must_be_a_string(name):
    """The name must be a non-empty str."""
    with pytest.raises(ValueError, match="name"):
        Profile(name, T3, X3)


def test_strokes_above_80_are_allowed():
    """Strokes above 80 mm are stored as given (eq. 1 clamps them)."""
    assert Profile("x", [0, 1], [0, 95.0]).pedal_mm[-1] == 95.0


def test_arrays_are_readonly_float_copies():
    """Arrays become read-only float64 copies; numbers become floats."""
    t = np.array([0, 1, 2])
    p = Profile("x", t, [0, 1, 2], steer_rad=(0, 0, 0.1), v0_mps=np.int64(20))
    for arr in (p.t_s, p.pedal_mm, p.steer_rad):
        assert arr.dtype == np.float64 and arr.ndim == 1 and not arr.flags.writeable
    t[1] = 5
    assert p.t_s[1] == 1.0
    assert type(p.v0_mps) is float and p.v0_mps == 20.0
    with pytest.raises(ValueError):
        p.t_s[0] = 1.0


def test_equality_and_hash():
    """Profiles compare and hash by value."""
    a = Profile("x", T3, X3, mu=0.5, steer_rad=[0, 0, 0])
    b = Profile("x", np.array(T3), np.array(X3), mu=0.5, steer_rad=[0, 0, 0])
    assert a == b and hash(a) == hash(b)
    assert a != Profile("x", T3, X3, mu=0.5)
    assert a != Profile("x", T3, [0, 10, 21], mu=0.5, steer_rad=[0, 0, 0])


def test_pickle_and_copy_keep_arrays_readonly():
    """Pickled and deep-copied profiles are equal and still read-only."""
    p = Profile("x", T3, X3, steer_rad=[0, 0, 0.1])
    for q in (pickle.loads(pickle.dumps(p)), copy.deepcopy(p)):
        assert q == p
        assert not (
            q.t_s.flags.writeable or q.pedal_mm.flags.writeable or q.steer_rad.flags.writeable
        )


def test_from_dict_unknown_and_missing_keys():
    """from_dict names unknown and missing keys and the source."""
    with pytest.raises(ValueError, match=r"my_source.*'v0'"):
        Profile.from_dict({"name": "x", "t_s": T3, "pedal_mm": X3, "v0": 3.0}, "my_source")
    with pytest.raises(ValueError, match="pedal_mm"):
        Profile.from_dict({"name": "x", "t_s": T3})
    with pytest.raises(ValueError, match="name"):
        Profile.from_dict({"t_s": T3, "pedal_mm": X3})
    with pytest.raises(ValueError, match=r"src.*mu"):
        Profile.from_dict({"name": "x", "t_s": T3, "pedal_mm": X3, "mu": True}, "src")
    with pytest.raises(ValueError, match="object"):
        Profile.from_dict([1, 2])


def test_to_dict_keys_and_types():
    """to_dict leaves out None fields and gives plain JSON types."""
    d = paper_profile(2).to_dict()
    assert list(d) == ["name", "t_s", "pedal_mm", "v0_mps"]
    full = Profile("y", T3, X3, 20, 0.7, 0.01, [0, 0.1, 0], 100).to_dict()
    assert set(full) == {
        "name",
        "t_s",
        "pedal_mm",
        "v0_mps",
        "mu",
        "grade_rad",
        "steer_rad",
        "load_kg",
    }
    assert json.loads(json.dumps(full)) == full
    assert all(type(v) is float for v in full["t_s"] + full["steer_rad"])
    assert Profile.from_dict(full) == Profile("y", T3, X3, 20, 0.7, 0.01, [0, 0.1, 0], 100)



# --- resolve_profile ----------------------------------------------------------------------


@pytest.mark.parametrize("scenario", [1, 2, 3, np.int64(2)])
def test_resolve_paper(scenario):
    """Ints 1-3 resolve to the paper scenarios."""
    assert resolve_profile(scenario) == paper_profile(int(scenario))


def test_resolve_random():
    """'random' draws from the rng and requires one."""
    a = resolve_profile("random", np.random.default_rng(4))
    assert a == resolve_profile("random", np.random.default_rng(4))
    assert a.name.startswith("random_")
    with pytest.raises(ValueError, match="rng"):
        resolve_profile("random")


def test_resolve_mapping_and_profile():
    """Mappings go through from_dict; a Profile is returned as is."""
    p = Profile("full", T3, X3, 20.0, 0.7, -0.02, [0.0, 0.05, 0.0], 120.0)
    assert resolve_profile(p.to_dict()) == p
    assert resolve_profile(p) is p
    with pytest.raises(ValueError, match="unknown key"):
        resolve_profile({**p.to_dict(), "speed": 3})


def test_resolve_file_takes_first(tmp_path):
    """A path resolves to the first profile of the file."""
    path = tmp_path / "set.json"
    save_profiles(path, _mixed())
    assert resolve_profile(path) == paper_profile(3)
    assert resolve_profile(str(path)) == paper_profile(3)
    csv_path = tmp_path / "c.csv"
    csv_path.write_text("t_s,pedal_mm\n0,0\n1,5\n")
    assert resolve_profile(csv_path).name == "c"


@pytest.mark.parametrize(
    "spec",
    [
        0,
        4,
        True,
        False,
        "paper",
        "1",
        1.0,
        None,
        [1, 2],
        Path("/nonexistent/x.json"),
        "/nonexistent/x.json",
    ],
)
def test_resolve_rejects(spec):
    """Other specs raise a ValueError listing the accepted forms."""
    with pytest.raises(ValueError, match="accepted") as info:
        resolve_profile(spec, np.random.default_rng(0))
    assert "random" in str(info.value)
