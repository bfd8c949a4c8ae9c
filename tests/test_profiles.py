"""Tests of regen_env.profiles: paper scenarios, validation, generator, files, resolution."""

from __future__ import annotations

import copy
import json
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from regen_env import profiles as P
from regen_env.profiles import (
    FAMILIES,
    MAX_STROKE_MM,
    Profile,
    RandomProfileConfig,
    generator,
    load_profiles,
    paper_profile,
    random_profile,
    random_profiles,
    resolve_profile,
    save_profiles,
)

T3 = [0.0, 1.0, 2.0]
X3 = [0.0, 10.0, 20.0]


def _count_presses(pedal_mm: np.ndarray, floor_mm: float = 5.0) -> int:
    """Count separate press episodes: maximal runs of samples above ``floor_mm``."""
    above = (pedal_mm > floor_mm).astype(int)
    return int(np.sum(np.diff(np.concatenate(([0], above))) == 1))


def _family(profile: Profile) -> str:
    """Return the family encoded in a generated profile's default name."""
    return next(f for f in FAMILIES if profile.name.startswith(f"random_{f}_"))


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


# --- random generator ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def many() -> list[Profile]:
    """Random profiles drawn from one generator, shared by the generator tests."""
    rng = np.random.default_rng(1234)
    return [random_profile(rng) for _ in range(240)]


def test_same_seed_same_profiles():
    """The same seed gives identical profiles, independent of n."""
    a, b = random_profiles(12, seed=7), random_profiles(12, seed=7)
    assert [p.name for p in a] == [f"random_7_{i}" for i in range(12)]
    for pa, pb in zip(a, b, strict=True):
        assert pa == pb
        np.testing.assert_array_equal(pa.pedal_mm, pb.pedal_mm)
    assert random_profiles(5, seed=7) == a[:5]


def test_different_seed_different_profiles():
    """Different seeds give different profiles."""
    a, b = random_profiles(5, seed=1), random_profiles(5, seed=2)
    for pa, pb in zip(a, b, strict=True):
        assert pa.v0_mps != pb.v0_mps
        assert not np.array_equal(pa.t_s, pb.t_s) or not np.array_equal(pa.pedal_mm, pb.pedal_mm)


def test_random_profile_depends_only_on_rng_state():
    """random_profile is a pure function of the rng state."""
    a = random_profile(np.random.default_rng(99), family="creep")
    b = random_profile(np.random.default_rng(99), family="creep")
    assert a == b


def test_all_families_appear_and_fields_in_range(many):
    """All families appear; strokes and conditions stay in range."""
    cfg = RandomProfileConfig()
    assert {_family(p) for p in many} == set(FAMILIES)
    for p in many:
        assert p.pedal_mm.min() >= 0.0 and p.pedal_mm.max() <= MAX_STROKE_MM
        assert p.pedal_mm[0] == 0.0
        assert cfg.duration_s[0] <= p.duration_s <= cfg.duration_s[1]
        assert np.diff(p.t_s).max() <= cfg.sample_dt_s + 1e-12
        for key in ("v0_mps", "mu", "load_kg", "grade_rad"):
            low, high = getattr(cfg, key)
            assert low <= getattr(p, key) <= high, key
        assert p.steer_rad is None


def test_emergency_reaches_55_mm_within_a_second(many):
    """Emergency stops reach 55 mm within 1 s of the press start."""
    emergencies = [p for p in many if _family(p) == "emergency"]
    assert len(emergencies) > 20
    for p in emergencies:
        start = p.t_s[np.argmax(p.pedal_mm > 0.0)]
        window = (p.t_s >= start) & (p.t_s <= start + 1.0)
        assert p.pedal_mm[window].max() >= 55.0, p.name


def test_press_release_has_several_presses(many):
    """press_release profiles have at least two separate presses."""
    cycles = [p for p in many if _family(p) == "press_release"]
    assert len(cycles) > 20
    for p in cycles:
        assert _count_presses(p.pedal_mm) >= 2, p.name
        x = p.pedal_mm
        local_max = (x[1:-1] > x[:-2]) & (x[1:-1] >= x[2:]) & (x[1:-1] > 5.0)
        assert local_max.sum() >= 2, p.name


def test_press_release_releases_faster_than_presses():
    """On average a release takes less time than a press."""
    rng = np.random.default_rng(5)
    shapes = [generator._press_release(rng, 10.0, 0.0) for _ in range(200)]
    # Breakpoints: 0, onset, peak reached, hold end, back at 0, ... (first cycle only).
    press = [t[2] - t[1] for t, _ in shapes]
    release = [t[4] - t[3] for t, _ in shapes]
    assert np.mean(release) < np.mean(press)


def test_creep_is_light_and_ramp_hold_moderate(many):
    """Creep stays light and ramp_hold below its peak range plus noise."""
    for p in many:
        family = _family(p)
        if family == "creep":
            assert p.pedal_mm.max() <= 12.0 + 3 * 0.6 * 3.0
        elif family == "ramp_hold":
            assert p.pedal_mm.max() <= 45.0 + 3 * 0.6 * 3.0


def test_noise_is_present_but_small():
    """The noise changes the stroke by at most its bound."""
    quiet = RandomProfileConfig(noise_mm=0.0)
    a = random_profile(np.random.default_rng(3), quiet, family="emergency")
    b = random_profile(np.random.default_rng(3), family="emergency")
    diff = b.pedal_mm - a.pedal_mm
    assert np.any(diff != 0.0)
    assert np.abs(diff).max() <= 3 * 0.6 + 1e-9
    hold = a.pedal_mm == a.pedal_mm.max()
    assert hold.sum() > 10  # clean emergency holds a flat peak


def test_family_weights_and_forced_family():
    """Family weights and a forced family choose the family."""
    cfg = RandomProfileConfig(families=("creep", "emergency"), family_weights=(1.0, 0.0))
    rng = np.random.default_rng(0)
    assert {_family(random_profile(rng, cfg)) for _ in range(30)} == {"creep"}
    assert _family(random_profile(rng, cfg, family="ramp_hold")) == "ramp_hold"
    assert random_profile(rng, cfg, name="mine").name == "mine"
    with pytest.raises(ValueError, match="family"):
        random_profile(rng, cfg, family="panic")


@given(seed=st.integers(0, 2**63 - 1), family=st.sampled_from((None, *FAMILIES)))
@settings(max_examples=60, deadline=None)
def test_any_seed_gives_a_valid_profile(seed, family):
    """Any seed gives a valid profile that survives a dict round trip."""
    cfg = RandomProfileConfig()
    p = random_profile(np.random.default_rng(seed), cfg, family=family)
    assert Profile.from_dict(p.to_dict()) == p
    assert 0.0 <= p.pedal_mm.min() and p.pedal_mm.max() <= MAX_STROKE_MM
    assert cfg.v0_mps[0] <= p.v0_mps <= cfg.v0_mps[1]
    assert cfg.mu[0] <= p.mu <= cfg.mu[1]


@given(
    duration=st.tuples(st.floats(0.05, 30.0), st.floats(0.0, 30.0)),
    dt=st.floats(0.01, 1.0),
    noise=st.floats(0.0, 5.0),
    seed=st.integers(0, 2**32),
)
@settings(max_examples=40, deadline=None)
def test_any_valid_config_gives_valid_profiles(duration, dt, noise, seed):
    """Any valid config gives valid profiles for every family."""
    low, high = duration[0], duration[0] + duration[1]
    cfg = RandomProfileConfig(duration_s=(low, high), sample_dt_s=dt, noise_mm=noise)
    for family in FAMILIES:
        p = random_profile(np.random.default_rng(seed), cfg, family=family)
        assert p.pedal_mm.max() <= MAX_STROKE_MM and len(p.t_s) >= 2


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"duration_s": (5.0, 4.0)}, "duration_s"),
        ({"duration_s": (0.0, 4.0)}, "duration_s"),
        ({"duration_s": (1.0,)}, "duration_s"),
        ({"v0_mps": (10.0, 70.0)}, "v0_mps"),
        ({"mu": (0.0, 1.0)}, "mu"),
        ({"mu": (0.5, "1")}, "mu"),
        ({"load_kg": (-1.0, 10.0)}, "load_kg"),
        ({"grade_rad": (-0.5, 0.0)}, "grade_rad"),
        ({"sample_dt_s": 0.0}, "sample_dt_s"),
        ({"sample_dt_s": np.nan}, "sample_dt_s"),
        ({"noise_mm": -0.1}, "noise_mm"),
        ({"families": ()}, "families"),
        ({"families": ("creep", "panic")}, "families"),
        ({"families": ("creep", "creep")}, "families"),
        ({"families": "creep"}, "families"),
        ({"family_weights": (1.0, 1.0)}, "family_weights"),
        ({"family_weights": (1.0, -1.0, 1.0, 1.0)}, "family_weights"),
        ({"family_weights": (0.0, 0.0, 0.0, 0.0)}, "family_weights"),
    ],
)
def test_invalid_config(kwargs, field):
    """An invalid config raises a ValueError naming the field."""
    with pytest.raises(ValueError, match=field):
        RandomProfileConfig(**kwargs)


@pytest.mark.parametrize(("n", "seed"), [(-1, 0), (2, -1), (True, 0), (2, 1.5)])
def test_random_profiles_rejects(n, seed):
    """random_profiles needs non-negative int n and seed."""
    with pytest.raises(ValueError):
        random_profiles(n, seed)


# --- files --------------------------------------------------------------------------------


def _mixed() -> list[Profile]:
    """Return profiles without optional fields, with all of them, and a random one."""
    return [
        paper_profile(3),
        Profile("full", T3, X3, 20.0, 0.7, -0.02, [0.0, 0.05, 0.0], 120.0),
        random_profile(np.random.default_rng(0)),
    ]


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


def test_generator_draws_pass_the_checked_constructor_unchanged() -> None:
    # The generator builds its profiles unchecked (Profile.trusted): every draw must be
    # one the checked constructor accepts and rebuilds equal, with read-only arrays.
    from regen_env.profiles import ALL_FAMILIES

    config = RandomProfileConfig(families=ALL_FAMILIES)
    for profile in random_profiles(300, 17, config):
        checked = Profile(profile.name, profile.t_s, profile.pedal_mm, profile.v0_mps,
                          profile.mu, profile.grade_rad, profile.steer_rad, profile.load_kg,
                          profile.family)
        assert checked == profile
        assert not profile.t_s.flags.writeable and not profile.pedal_mm.flags.writeable
        assert profile.t_s.dtype == np.float64 == profile.pedal_mm.dtype


@pytest.mark.parametrize("weights", [None, (1.0, 3.0, 0.5, 2.0)])
def test_family_index_draws_what_generator_choice_draws(weights) -> None:
    from regen_env.profiles.generator import _draw_index, _linspace

    p = None if weights is None else np.asarray(weights) / sum(weights)
    for seed in range(200):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        assert _draw_index(a, 4, weights) == int(b.choice(4, p=p))
        assert a.random() == b.random()  # and leaves the stream where choice leaves it
    for stop, n in ((6.0, 61), (13.37, 135), (0.3, 2)):
        np.testing.assert_array_equal(_linspace(stop, n), np.linspace(0.0, stop, n))
