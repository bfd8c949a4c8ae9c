"""The random profile generator: determinism, the default families' shapes and ranges, any
valid config gives valid profiles, bad configs are named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from profile_helpers import _count_presses, _family

from regen_env.profiles import (
    FAMILIES,
    HELDOUT_FAMILIES_FILE,
    MAX_STROKE_MM,
    Profile,
    RandomProfileConfig,
    random_profile,
    random_profiles,
)
from regen_env.profiles.draw import _draw_code
from regen_env.profiles.families import FAMILY_SPECS, breakpoints, clean_stroke
from regen_env.profiles.generator import ALL_FAMILIES, _tables

ROOT = Path(__file__).resolve().parents[1]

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
    shape = FAMILY_SPECS["press_release"].shape
    shapes = [breakpoints(shape, rng, 10.0, 0.0) for _ in range(200)]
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



def test_generator_draws_pass_the_checked_constructor_unchanged() -> None:
    # The generator builds its profiles unchecked (Profile.trusted): every draw must be
    # one the checked constructor accepts and rebuilds equal, with read-only arrays.
    from regen_env.profiles import ALL_FAMILIES

    config = RandomProfileConfig(families=ALL_FAMILIES)
    for profile in random_profiles(300, 17, config):
        checked = Profile(profile.name, profile.t_s, profile.pedal_mm, profile.v0_mps,
                          profile.mu, profile.grade_rad, profile.steer_rad, profile.load_kg,
                          profile.family, profile.mu_points)
        assert checked == profile
        assert not profile.t_s.flags.writeable and not profile.pedal_mm.flags.writeable
        assert profile.t_s.dtype == np.float64 == profile.pedal_mm.dtype
        if profile.mu_points is not None:  # the ice patch's
            assert not profile.mu_points.flags.writeable
            assert profile.mu_points.dtype == np.float64


@pytest.mark.parametrize("weights", [None, (1.0, 3.0, 0.5, 2.0)])
def test_family_draw_draws_what_generator_choice_draws(weights) -> None:
    config = RandomProfileConfig(families=ALL_FAMILIES[2:6], family_weights=weights)
    tables = _tables(config)
    p = None if weights is None else np.asarray(weights) / sum(weights)
    for seed in range(200):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        code = _draw_code(a, tables.codes, tables.cdf)
        assert ALL_FAMILIES[code] == config.families[int(b.choice(4, p=p))]
        assert a.random() == b.random()  # and leaves the stream where choice leaves it


def test_times_are_numpy_linspace(many) -> None:
    for prof in many[:40]:
        np.testing.assert_array_equal(prof.t_s, np.linspace(0.0, prof.duration_s,
                                                            prof.t_s.size))


@pytest.mark.parametrize("code", range(len(ALL_FAMILIES)))
def test_codes_run_their_family_shapes(code) -> None:
    # clean_stroke's chain of codes against FAMILY_SPECS' shapes: same breakpoints, same
    # stream position afterwards
    shape = FAMILY_SPECS[ALL_FAMILIES[code]].shape
    for seed in range(20):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        t, x = np.empty(64), np.empty(64)
        n = clean_stroke(code, a, 9.0, 0.6, t, x)
        t_ref, x_ref = breakpoints(shape, b, 9.0, 0.6)
        np.testing.assert_array_equal(t[:n], t_ref)
        np.testing.assert_array_equal(x[:n], x_ref)
        assert a.random() == b.random()


def test_shift_family_draws_are_those_of_the_stored_heldout_set(tmp_path) -> None:
    # regen_env/profiles/heldout_families.json was drawn by the NumPy generator the compiled draw
    # replaced; redrawing it with the script that made it must give the same file
    import runpy

    from regen_env.profiles import load_profiles

    script = runpy.run_path(str(ROOT / "scripts" / "make_heldout_families.py"))
    script["main"](str(tmp_path / "heldout.json"))
    assert load_profiles(tmp_path / "heldout.json") == \
        load_profiles(HELDOUT_FAMILIES_FILE)


def test_random_profile_needs_a_generator() -> None:
    with pytest.raises(ValueError, match="rng must be a numpy.random.Generator"):
        random_profile(np.random.RandomState(0))  # type: ignore[arg-type]


def test_generator_handed_over_by_pointers_draws_as_the_generator_itself() -> None:
    # draw.generator_at rebuilds numba's Generator from the bit generator's addresses; it
    # must draw what numba's own handover of the same generator draws, and leave NumPy's
    # state where that leaves it
    from numba import njit

    from regen_env.profiles.draw import generator_at, generator_pointers

    def body(rng, n):  # noqa: ANN001, ANN202
        out = np.empty(3 * n)
        for i in range(n):
            out[3 * i] = rng.uniform(0.2, 1.0)
            out[3 * i + 1] = rng.integers(2, 9)
            out[3 * i + 2] = rng.standard_normal()
        return out

    direct = njit(body)
    via_pointers = njit(lambda ptrs, n: direct(generator_at(ptrs), n))
    for seed in range(5):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        np.testing.assert_array_equal(via_pointers(generator_pointers(a), 50), direct(b, 50))
        assert a.bit_generator.state == b.bit_generator.state


def test_generator_pointers_are_read_once_per_generator() -> None:
    from regen_env.profiles.draw import generator_pointers

    rng = np.random.default_rng(3)
    assert generator_pointers(rng) is generator_pointers(rng)
    other = generator_pointers(np.random.default_rng(3))
    assert other[0] != generator_pointers(rng)[0]  # its own state
    np.testing.assert_array_equal(other[1:], generator_pointers(rng)[1:])  # PCG64's functions


@pytest.mark.parametrize("config", [
    RandomProfileConfig(),
    RandomProfileConfig(families=tuple(ALL_FAMILIES), family_weights=(1.0,) * len(ALL_FAMILIES)),
    RandomProfileConfig(families=("descent", "taps", "noisy"), duration_s=(2.0, 30.0),
                        mu=(0.1, 1.0), sample_dt_s=0.05),
])
def test_batched_draws_are_the_single_draws(config: RandomProfileConfig) -> None:
    # a vector env's resets draw all rows in one call (draw_rows); every row must be the
    # profile random_profile draws from the same generator, which must end in the same state
    from regen_env.profiles import draw_rows
    from regen_env.profiles.draw import generator_pointers

    batch = [np.random.default_rng(s) for s in range(40)]
    single = [np.random.default_rng(s) for s in range(40)]
    for _ in range(3):  # several draws per generator: the states carry on
        drawn = draw_rows(np.stack([generator_pointers(r) for r in batch]), config)
        assert drawn.t_s.shape[1] == _tables(config).max_points
        for j, rng in enumerate(single):
            assert drawn.profile(j) == random_profile(rng, config)
    for a, b in zip(batch, single, strict=True):
        assert a.bit_generator.state == b.bit_generator.state
    # the widest draw fits: max_points is attained by the longest family at the top length
    longest = RandomProfileConfig(duration_s=(9.0, 9.0), families=("descent",))
    sizes = draw_rows(np.stack([generator_pointers(r) for r in batch[:2]]), longest).sizes
    assert sizes.tolist() == [_tables(longest).max_points] * 2 == [181, 181]
