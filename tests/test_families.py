"""The generator's shift families draw what docs/generalisation.md says they draw."""

from __future__ import annotations

import numpy as np
import pytest

from regen_env.overrides import with_overrides
from regen_env.params import get_preset
from regen_env.profiles import (
    ALL_FAMILIES,
    FAMILIES,
    HELDOUT_FAMILIES_FILE,
    SHIFT_FAMILIES,
    Profile,
    RandomProfileConfig,
    random_profile,
)
from regen_env.profiles.families import (
    DESCENT_GRADE_RAD,
    FAMILY_SPECS,
    LOW_MU,
    NOISY_NOISE_MM,
    PAYLOAD_KG,
    breakpoints,
)

QUIET = RandomProfileConfig(noise_mm=0.0)
SEEDS = range(200)


def draws(family: str, config: RandomProfileConfig = QUIET) -> list[Profile]:
    return [random_profile(np.random.default_rng(s), config, family=family) for s in SEEDS]


def test_every_draw_is_tagged_with_its_family_and_round_trips():
    for fam in ALL_FAMILIES:
        prof = random_profile(np.random.default_rng(0), family=fam)
        assert prof.family == fam
        assert Profile.from_dict(prof.to_dict()) == prof


def test_default_mixture_is_the_training_families():
    assert RandomProfileConfig().families == FAMILIES
    assert set(ALL_FAMILIES) == set(FAMILIES) | set(SHIFT_FAMILIES)


def test_staircase_rises_in_three_to_five_steps_of_five_to_twelve_mm():
    steps = []
    for prof in draws("staircase"):
        x = prof.pedal_mm
        assert np.all(np.diff(x) >= -1e-12), prof.name  # a staircase never eases
        # Plateaus: runs of equal samples at least 1 s long (the dwell is 1-2.5 s).
        levels = sorted({round(v, 9) for v in x if v > 0 and np.sum(np.isclose(x, v)) >= 10})
        steps.append(len(levels))
        assert 5.0 - 1e-9 <= levels[0] <= 12.0 + 1e-9
        assert np.all((np.diff(levels) >= 5.0 - 1e-9) & (np.diff(levels) <= 12.0 + 1e-9))
    # Step counts are uniform on {3, 4, 5} where the profile is long enough to show them.
    assert min(steps) >= 2 and max(steps) <= 5
    assert 3.3 <= np.mean(steps) <= 4.3


def test_taps_return_to_rest_between_short_presses():
    counts = []
    for prof in draws("taps"):
        x, dt = prof.pedal_mm, prof.t_s[1]
        pressed = x > 0
        starts = np.flatnonzero(pressed[1:] & ~pressed[:-1])
        ends = np.flatnonzero(~pressed[1:] & pressed[:-1])
        counts.append(starts.size)
        assert x.max() <= 30.0 + 1e-9
        for s in starts:  # a tap lasts at most 0.5 s + 0.3 s
            later = ends[ends >= s]
            assert later.size == 0 or (later[0] - s) * dt <= 0.8 + 2 * dt
    assert 3 <= np.median(counts) <= 8 and max(counts) <= 8


def test_late_press_waits_forty_to_seventy_percent_then_holds():
    for prof in draws("late_press"):
        t, x = prof.t_s, prof.pedal_mm
        first = t[np.argmax(x > 0)]
        assert 0.4 * prof.duration_s - 0.1 <= first <= 0.7 * prof.duration_s + 0.1
        assert 0.0 < x[-1] <= 45.0 + 1e-9
        assert np.all(np.diff(x[t >= first]) >= -1e-12)


def test_easing_presses_hard_then_eases_to_five_to_fifteen_mm():
    for prof in draws("easing"):
        x = prof.pedal_mm
        k = int(np.argmax(x))
        # The peak knot falls between 0.1 s samples: the sample after it is at most one
        # sample of easing (<= 45 mm over >= 4 s) lower.
        assert 30.0 - 1.2 <= x[k] <= 50.0 + 1e-9 and prof.t_s[k] <= 2.1 + 1e-9
        assert np.all(np.diff(x[k:]) <= 1e-12)
        assert 5.0 - 1e-9 <= x[-1] <= 15.0 + 1e-9


def _turns(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The strokes at the local maxima and minima of a piecewise-linear pedal (plateaus
    count once)."""
    keep = np.r_[True, np.diff(x) != 0]
    y = x[keep]
    d = np.sign(np.diff(y))
    turn = np.flatnonzero(d[1:] != d[:-1]) + 1
    return y[turn[d[turn - 1] > 0]], y[turn[d[turn - 1] < 0]]


def test_pumping_presses_up_to_eight_times_and_never_rests_between():
    counts = []
    for prof in draws("pumping"):
        t, x = prof.t_s, prof.pedal_mm
        first = np.argmax(x > 0)
        assert 0.2 <= t[first] <= 1.0 + 0.1 + 1e-9  # the first sample after the onset
        assert np.all(x[first:] > 0.0), prof.name  # eases, never back to rest
        peaks, troughs = _turns(x)
        # The 0.1 s samples cut a knot's corner by at most one sample of the steeper
        # side's slope (<= 37 mm over >= 0.5 s).
        assert np.all((peaks >= 20.0 - 7.5) & (peaks <= 40.0 + 1e-9)), prof.name
        assert np.all((troughs >= 3.0 - 1e-9) & (troughs <= 12.0 + 7.5)), prof.name
        counts.append(peaks.size + (x[-1] > x[-2]))  # a press cut by the profile's end
    # 3-8 pumps of 1-2.5 s each: as many as fit in the 6-14 s profile after the rest.
    assert min(counts) >= 2 and max(counts) <= 8
    assert 3.0 <= np.mean(counts) <= 6.5


def test_wander_starts_on_the_pedal_and_moves_by_minus_two_to_six_mm_a_step():
    moves, counts = [], []
    for seed in SEEDS:
        t, x = breakpoints(FAMILY_SPECS["wander"].shape, np.random.default_rng(seed), 9.0, 0.0)
        assert t[0] == 0.0 and 0.5 <= x[0] <= 3.0  # on the pedal from the start
        gaps, step = np.diff(t[:-1]), np.diff(x[:-1])
        assert np.all((gaps >= 0.5) & (gaps <= 1.0))
        inside = (x[1:-1] > 0.5) & (x[1:-1] < 50.0)  # the moves not cut by the bounds
        assert np.all((step[inside] >= -2.0) & (step[inside] <= 6.0))
        assert np.all((x >= 0.5) & (x <= 50.0)) and x[-1] == x[-2]  # the last one held
        moves.extend(step[inside])
        counts.append(step.size)
    assert min(counts) >= 8 and max(counts) <= 20
    assert abs(np.mean(moves) - 2.0) < 0.3 and np.min(moves) < -1.8 and np.max(moves) > 5.8
    for prof in draws("wander"):  # the sampled stroke, noise off
        assert 0.5 - 1e-9 <= prof.pedal_mm[0] <= 3.0 + 1e-9


@pytest.mark.parametrize(
    ("family", "field", "bounds"),
    [("descent", "grade_rad", DESCENT_GRADE_RAD), ("low_mu", "mu", LOW_MU),
     ("payload", "load_kg", PAYLOAD_KG)],
)
def test_conditions_families_draw_their_range_uniformly(family, field, bounds):
    values = np.array([getattr(p, field) for p in draws(family)])
    lo, hi = bounds
    assert values.min() >= lo and values.max() <= hi
    # Uniform: mean at the middle, std (hi - lo)/sqrt(12), within 4 standard errors.
    se = (hi - lo) / np.sqrt(12 * len(values))
    assert abs(values.mean() - (lo + hi) / 2) <= 4 * se
    assert abs(values.std() - (hi - lo) / np.sqrt(12)) <= 0.15 * (hi - lo) / np.sqrt(12)


def test_descent_is_twice_as_long_and_a_light_hold():
    lo, hi = RandomProfileConfig().duration_s
    for prof in draws("descent"):
        assert 2 * lo - 0.1 <= prof.duration_s <= 2 * hi + 0.1
        assert 5.0 - 1e-9 <= prof.pedal_mm[-1] <= 20.0 + 1e-9


def test_noisy_family_adds_noise_of_its_documented_std():
    spec = SHIFT_FAMILIES["noisy"]
    residuals = []
    for s in SEEDS:
        prof = random_profile(np.random.default_rng(s), QUIET, family="noisy")
        rng = np.random.default_rng(s)  # replay the draws up to the clean stroke
        duration = float(rng.uniform(*QUIET.duration_s))
        clean = np.interp(prof.t_s, *breakpoints(spec.shape, rng, duration, NOISY_NOISE_MM))
        keep = (clean > 3 * 3 * NOISY_NOISE_MM) & (prof.pedal_mm < 80.0)
        residuals.append(prof.pedal_mm[keep] - clean[keep])
    res = np.concatenate(residuals)
    assert abs(res.mean()) < 0.2
    # Unit-std noise clipped at 3 std keeps 0.986 of the std.
    assert 0.9 * NOISY_NOISE_MM <= res.std() <= 1.05 * NOISY_NOISE_MM


def test_family_weights_set_the_mixture():
    config = RandomProfileConfig(families=("staircase", "taps"), family_weights=(1.0, 3.0))
    fams = [random_profile(np.random.default_rng(s), config).family for s in range(800)]
    share = fams.count("taps") / len(fams)
    assert abs(share - 0.75) <= 4 * np.sqrt(0.75 * 0.25 / len(fams))


def test_bad_families_are_refused_by_name():
    with pytest.raises(ValueError, match="'stairs'"):
        RandomProfileConfig(families=("stairs",))
    with pytest.raises(ValueError, match="family must be one of"):
        random_profile(np.random.default_rng(0), family="stairs")
    with pytest.raises(ValueError, match="family must be a non-empty str"):
        Profile("p", np.array([0.0, 1.0]), np.array([0.0, 1.0]), family="")


def test_payload_family_refused_for_a_car_that_cannot_carry_it():
    from regen_env.model import VehicleModel

    small = with_overrides(get_preset("paper"), {"vehicle.max_payload_kg": 200.0})
    model = VehicleModel(small, 11, 3)
    model.check_random(RandomProfileConfig(families=("taps",), load_kg=(0.0, 100.0)))
    with pytest.raises(ValueError, match="family 'payload'"):
        model.check_random(RandomProfileConfig(families=("payload",), load_kg=(0.0, 100.0)))


def test_heldout_family_set_holds_only_shift_families():
    from collections import Counter

    from regen_env.profiles import load_profiles

    path = HELDOUT_FAMILIES_FILE
    counts = Counter(p.family for p in load_profiles(path))
    assert counts == dict.fromkeys(SHIFT_FAMILIES, 5)
    assert not set(counts) & set(FAMILIES)


def test_cli_profiles_draws_the_named_families(tmp_path):
    import subprocess
    import sys

    from regen_env.profiles import load_profiles, random_profiles

    out = tmp_path / "p.json"

    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "train.cli", "profiles", "--out", str(out),
                               *args], capture_output=True, text=True, check=False)

    proc = cli("--n", "12", "--seed", "9", "--families", "staircase,taps",
               "--family-weights", "1,3")
    assert proc.returncode == 0, proc.stderr
    config = RandomProfileConfig(families=("staircase", "taps"), family_weights=(1.0, 3.0))
    assert load_profiles(out) == random_profiles(12, 9, config)
    for args, message in ((("--families", "stairs"), "'stairs'"),
                          (("--families", "taps", "--family-weights", "x"), "--family-weights"),
                          (("--family-weights", "1,2"), "family_weights must be 4")):
        proc = cli(*args)
        assert proc.returncode == 2 and message in proc.stderr
        assert "Traceback" not in proc.stderr
