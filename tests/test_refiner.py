"""The forecast refiner (agents.refiner): causal, and it lifts a losing policy on held pedals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from safeguard_helpers import D3, FREE, const_policy, observation, plan_kj

from agents.holds import HOLD_BAND_MM, HOLD_MIN_MM, HOLD_S, HoldDetector
from agents.refiner import (
    MOVE_TOLERANCE,
    MOVE_WINDOW_S,
    REVERSAL_MM,
    TOLERANCE,
    move_energy,
    pump_peak,
    refine,
    refined_decider,
    reversal_peak,
    tremor_energy,
    unsteady,
)
from dp_expert.baselines import (
    FixedBeta,
    controller_plan,
    held_at,
    hold_forecast,
    interval_energies,
    ramp_energies,
    ramp_to,
)
from dp_expert.rollout import decider_plan, n_stages
from regen_env import kernel as K
from regen_env.profiles import HELDOUT_FAMILIES_FILE, Profile
from regen_env.profiles.files import load_profiles
from regen_env.state import Batch


def test_refine_by_hand() -> None:
    levels = np.arange(5)
    energy = np.array([[100.0, 200.0, 300.0, 299.5, 150.0]])
    # within 0.3 % of 300 J: levels 2 and 3; the nearest to the policy's level wins
    assert refine(levels, energy, 4, 0.003) == 3
    assert refine(levels, energy, 0, 0.003) == 2
    assert refine(levels, energy, 3, 0.003) == 3  # inside the tolerance: kept
    assert refine(levels, energy, 4, 0.0) == 2  # no tolerance: the best
    assert refine(levels, energy, 0, 0.9) == 0  # a loose one keeps everything
    # the pedal at rest: nothing stored, nothing to tell apart, the policy decides
    assert refine(levels, np.array([[0.0, 0.5, 1.0, 0.2, 0.0]]), 4, 0.003) == 4
    # two forecasts: a level within the tolerance of either one's best is kept
    two = np.array([[100.0, 200.0, 300.0, 299.5, 150.0], [100.0, 200.0, 250.0, 260.0, 400.0]])
    assert refine(levels, two, 4, 0.003) == 4  # the second forecast's best
    assert refine(levels, two, 1, 0.003) == 2  # neither accepts 1: the nearest accepted
    assert refine(levels, two, 0, 0.003) == 2
    # one forecast at rest accepts everything, whatever the other says
    assert refine(levels, np.stack([two[0], np.zeros(5)]), 0, 0.003) == 0
    # a floor (in a hold: fixed beta's level's energy) also rejects levels below it
    assert refine(levels, energy, 3, 0.003, np.array([299.8])) == 2
    assert refine(levels, energy, 4, 0.5, np.array([250.0])) == 3  # 150 J is under it
    assert refine(levels, energy, 4, 0.5, np.array([100.0])) == 4  # 150 J is not
    assert refine(levels, two, 4, 0.003, np.array([299.8, 0.0])) == 4  # the 2nd accepts it
    assert refine(levels, two, 4, 0.003, np.array([299.8, 401.0])) == 2
    # at rest a forecast still accepts everything
    assert refine(levels, np.zeros((1, 5)), 1, 0.003, np.array([5.0])) == 1


def test_hold_detector_by_hand() -> None:
    dt = 0.5
    n = round(HOLD_S / dt) + 1  # observations spanning HOLD_S
    hold = HoldDetector(dt)
    calls = [hold(k * dt, 12.0 + (0.4 * HOLD_BAND_MM if k % 2 else 0.0)) for k in range(n + 3)]
    assert calls == [False] * (n - 1) + [True] * 4  # in the band for HOLD_S: a hold
    assert not hold((n + 3) * dt, 12.0 + 1.2 * HOLD_BAND_MM)  # out of the band
    assert not hold((n + 4) * dt, 12.0)  # and the hold starts over
    assert not HoldDetector(dt)(0.0, 12.0)
    light = HoldDetector(dt)
    assert not any(light(k * dt, 0.5 * HOLD_MIN_MM) for k in range(2 * n))  # not pressed
    again = HoldDetector(dt)
    assert [again(k * dt, 12.0) for k in range(n)][-1]
    assert again((n - 1) * dt, 12.0)  # the same time again: replaced, still a hold
    assert not again(0.0, 12.0)  # back to t = 0: a new episode


@pytest.mark.parametrize("profile", [
    Profile("hold_descent", np.array([0.0, 0.2, 12.0]), np.array([0.0, 12.0, 12.0]),
            v0_mps=25.0, grade_rad=-0.06),
    Profile("hold_ice", np.array([0.0, 0.2, 8.0]), np.array([0.0, 20.0, 20.0]),
            v0_mps=20.0, mu=0.15),
], ids=lambda p: p.name)
def test_refiner_lifts_a_losing_policy_above_fixed_beta_on_a_held_pedal(
        profile: Profile) -> None:
    # All-rear (level 0) on a press held from 0.2 s on: alone it is well below fixed beta.
    # On a held pedal both forecasts are the pedal, so from the second interval on the
    # refiner moves every decision to within TOLERANCE of the interval's best, and the
    # episode ends above fixed beta (which, reading the present demand, is at 0 in the first
    # interval too).
    fixed = plan_kj(FREE, profile, controller_plan(FREE, profile, FixedBeta(FREE)))
    bare = plan_kj(FREE, profile, controller_plan(FREE, profile, lambda obs: 0))
    plan = decider_plan(FREE, profile, refined_decider(FREE, profile, const_policy(0)))
    assert bare < fixed - 3.0  # the premise: alone, the policy loses
    assert plan_kj(FREE, profile, plan) >= fixed
    assert np.all(plan[1:] > 0)  # the front motor works once the pedal is pressed


def test_refined_levels_are_within_the_tolerance_on_a_forecast() -> None:
    # The guarantee, checked decision by decision: on the held or the rate-extrapolated
    # pedal the applied level stores at least 1 - TOLERANCE of that forecast's best.
    from dp_expert.baselines import hold_forecast, rate_forecast

    prof = Profile("press", np.array([0.0, 2.0, 6.0]), np.array([0.0, 40.0, 25.0]),
                   v0_mps=25.0)
    decide = refined_decider(FREE, prof, const_policy(224))
    car = FREE.new_batch(1, prof.t_s.size)
    FREE.load(car, 0, prof, 0)
    FREE.observe(car)
    moved = 0
    for _ in range(10):
        level = decide(car)
        kept = []
        for forecast in (hold_forecast, rate_forecast):
            levels, energy = interval_energies(FREE, prof, car, forecast)
            best = energy.max()
            kept.append(best <= 1.0 or energy[levels == level][0] >= (1 - TOLERANCE) * best)
        assert any(kept)
        moved += level != 224
        car.command[0] = level
        FREE.step(car)
    assert moved >= 3  # the premise: the policy's level is not always acceptable


def test_in_a_hold_the_refined_level_stores_at_least_fixed_betas() -> None:
    # A light hold on a descent, a policy above the best level (35) and fixed beta's (42):
    # within the tolerance alone the refiner keeps it, under fixed beta's level's energy;
    # once the pedal has been held for HOLD_S, never (checked decision by decision on the
    # exact held forecast).
    from dp_expert.baselines import hold_forecast

    prof = Profile("light_hold", np.array([0.0, 0.3, 15.0]), np.array([0.0, 13.5, 13.5]),
                   v0_mps=15.0, grade_rad=-0.06)
    decide = refined_decider(FREE, prof, const_policy(47))
    car = FREE.new_batch(1, prof.t_s.size)
    FREE.load(car, 0, prof, 0)
    FREE.observe(car)
    fixed = FixedBeta(FREE)
    gaps = []
    for _ in range(28):
        level = decide(car)
        levels, energy = interval_energies(FREE, prof, car, hold_forecast)
        beta = energy[levels == fixed(car.obs[0])][0]
        gaps.append((float(car.obs[0, K.OBS_T]), energy[levels == level][0] - beta))
        car.command[0] = level
        FREE.step(car)
    held = [gap for t, gap in gaps if t >= 0.5 + HOLD_S]  # pressed from 0.5 s on
    assert len(held) >= 20 and min(held) >= 0.0
    assert min(gap for t, gap in gaps if 0.5 <= t < 0.5 + HOLD_S) < 0.0  # the premise


def _car_after(prof: Profile, n_intervals: int, level: int) -> Batch:
    """A car driven ``n_intervals`` control intervals into ``prof`` at ``level``."""
    car = FREE.new_batch(1, prof.t_s.size)
    FREE.load(car, 0, prof, 0)
    FREE.observe(car)
    for _ in range(n_intervals):
        car.command[0] = level
        FREE.step(car)
    return car


def test_ramp_energies_are_one_interval_energies_call_per_stroke() -> None:
    prof = Profile("press", np.array([0.0, 2.0, 6.0]), np.array([0.0, 40.0, 25.0]),
                   v0_mps=25.0)
    car = _car_after(prof, 3, 60)  # at 1.5 s: pressed 30 mm, rising
    strokes = np.array([20.0, float(car.obs[0, K.OBS_PEDAL]), 45.0])
    levels, energy = ramp_energies(FREE, prof, car, strokes)
    assert energy.shape == (3, levels.size) and levels.size == FREE.n_levels
    for row, stroke in zip(energy, strokes, strict=True):
        _, one = interval_energies(FREE, prof, car, ramp_to(float(stroke)))
        np.testing.assert_allclose(row, one, rtol=1e-12, atol=1e-9)
    _, held = interval_energies(FREE, prof, car, hold_forecast)  # to itself: the held pedal
    np.testing.assert_allclose(energy[1], held, rtol=1e-12, atol=1e-9)
    assert energy[2].max() > energy[1].max() > energy[0].max()  # a deeper pedal stores more


def test_tremor_energy_weights_each_observed_stroke_by_its_count() -> None:
    prof = Profile("hold", np.array([0.0, 0.3, 8.0]), np.array([0.0, 14.0, 14.0]),
                   v0_mps=20.0)
    car = _car_after(prof, 1, 40)
    _, each = ramp_energies(FREE, prof, car, np.array([12.0, 14.0, 15.5]))
    window = np.array([14.0, 12.0, 14.0, 15.5, 14.0, 12.0, 14.0])  # 2 x 12, 4 x 14, 1 x 15.5
    np.testing.assert_allclose(tremor_energy(FREE, prof, car, window)[1],
                               (2 * each[0] + 4 * each[1] + each[2]) / 7, rtol=1e-12)
    np.testing.assert_allclose(tremor_energy(FREE, prof, car, np.full(7, 14.0))[1], each[1],
                               rtol=1e-12)  # a pedal held still: the held forecast


DESCENT_0 = next(p for p in load_profiles(HELDOUT_FAMILIES_FILE) if p.name == "descent_0")


def test_in_a_trembling_hold_the_refined_level_stores_at_least_fixed_betas_on_the_tremor(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # The held-out descent_0: a 13-15 mm hold on a descent, trembling by about 1 mm, where
    # fixed beta is within 0.12 % of the DP. A policy at level 47 (fixed beta's is 42-49)
    # refined: in the hold, decision by decision, its level stores at least fixed beta's
    # level's mean energy over the window's tremor forecasts, and the episode ends above
    # fixed beta. Judged on the held pedal alone (the rule before 2026-12-25), the tremor
    # makes it lose 0.6 kJ to fixed beta.
    prof = DESCENT_0
    fixed = FixedBeta(FREE)
    fb_kj = plan_kj(FREE, prof, controller_plan(FREE, prof, fixed))
    decide = refined_decider(FREE, prof, const_policy(47))
    hold = HoldDetector(FREE.preset.sim.control_interval_s)
    car = FREE.new_batch(1, prof.t_s.size)
    FREE.load(car, 0, prof, 0)
    FREE.observe(car)
    plan, checked = [], 0
    for _ in range(n_stages(FREE, prof)):
        level = decide(car)
        if hold(float(car.obs[0, K.OBS_T]), float(car.obs[0, K.OBS_PEDAL])):
            energy = tremor_energy(FREE, prof, car, hold.window_mm)[1]
            assert energy[level] >= energy[fixed(car.obs[0])]  # all 225 levels feasible
            assert energy[level] >= (1 - TOLERANCE) * energy.max()
            checked += 1
        plan.append(level)
        car.command[0] = level
        FREE.step(car)
    assert checked >= 40
    assert plan_kj(FREE, prof, np.array(plan)) > fb_kj

    import agents.refiner

    def held_only(model, profile, car, window_mm):  # the pedal held at the present stroke
        return interval_energies(model, profile, car, hold_forecast)

    monkeypatch.setattr(agents.refiner, "tremor_energy", held_only)
    held_plan = decider_plan(FREE, prof, refined_decider(FREE, prof, const_policy(47)))
    assert plan_kj(FREE, prof, held_plan) < fb_kj - 0.3  # the premise (0.60 kJ measured)


def test_reversal_peak_by_hand() -> None:
    dip = REVERSAL_MM + 0.5
    assert reversal_peak(np.array([10.0, 20.0, 20.0 - dip])) == 20.0  # rose, then fell
    assert reversal_peak(np.array([5.0, 10.0, 20.0, 20.0 - dip])) == 20.0  # the last three
    assert reversal_peak(np.array([10.0, 20.0, 20.0 - REVERSAL_MM + 0.5])) is None  # tremor
    assert reversal_peak(np.array([10.0, 20.0, 20.0 - REVERSAL_MM])) is None  # more than 2 mm
    assert reversal_peak(np.array([25.0, 20.0, 20.0 - dip])) is None  # easing: it fell before
    assert reversal_peak(np.array([20.0, 20.0, 20.0 - dip])) is None  # a hold, then a release
    assert reversal_peak(np.array([20.0, 20.0 - dip])) is None  # too few observations
    assert reversal_peak(np.array([])) is None


# A trembling press: up to 26 mm, a 6 mm dip in the interval to 2.0 s, back up at 2.5 s.
TREMBLE_T = np.array([0.0, 1.0, 1.5, 2.0, 2.5, 6.0])
TREMBLE = Profile("tremble", TREMBLE_T, np.array([0.0, 20.0, 26.0, 20.0, 27.0, 27.0]),
                  v0_mps=20.0)


def test_after_a_reversal_the_level_is_at_least_the_peaks_lowest_accepted() -> None:
    # A policy far below the pedal (level 30): at the observation after the dip (2.0 s) the
    # refined level is at least the lowest level within the tolerance on the pedal held
    # at the stroke before the dip; elsewhere the rule leaves the level alone.
    seen = []
    for t, car, level in _refined_steps(TREMBLE, 30, 8):
        if abs(t - 2.0) < 1e-9:
            lowest = _lowest_accepted(car, TREMBLE, 26.0)
            assert level >= lowest > 30  # the premise: the policy's level is below it
            plain = refine(*_forecasts(car), 30)
            assert plain < lowest  # the premise: the forecasts alone keep it lower
        elif t < 2.0:
            assert level == refine(*_forecasts(car), 30)  # no reversal yet: the plain rule
        seen.append(t)
    assert any(abs(t - 2.0) < 1e-9 for t in seen)


def _refined_steps(profile: Profile, policy_level: int, n: int):  # noqa: ANN202
    """Drive ``profile`` behind the refiner of a constant policy: (t, car, level) a step."""
    decide = refined_decider(FREE, profile, const_policy(policy_level))
    car = FREE.new_batch(1, profile.t_s.size)
    FREE.load(car, 0, profile, 0)
    FREE.observe(car)
    for _ in range(n):
        t, level = float(car.obs[0, K.OBS_T]), decide(car)
        yield t, car, level
        car.command[0] = level
        FREE.step(car)


def _lowest_accepted(car: Batch, profile: Profile, stroke_mm: float) -> int:
    """The lowest level within the tolerance on the pedal held at ``stroke_mm``."""
    levels, energy = interval_energies(FREE, profile, car, held_at(stroke_mm))
    return int(levels[energy >= (1 - TOLERANCE) * energy.max()].min())


def _forecasts(car, profile: Profile = TREMBLE) -> tuple[np.ndarray, np.ndarray]:
    from dp_expert.baselines import hold_forecast, rate_forecast

    levels, held = interval_energies(FREE, profile, car, hold_forecast)
    _, rate = interval_energies(FREE, profile, car, rate_forecast)
    return levels, np.stack([held, rate])


def test_pump_peak_by_hand() -> None:
    from agents.holds import EpisodeMemory

    seen = EpisodeMemory()
    for k, x in enumerate([0.0, 30.0, 10.0, 20.0]):  # pumped: out of a trough at 10 mm
        seen(observation(0.5 * k, 0.9, x))
    dip = REVERSAL_MM + 0.5
    assert seen.pumped and seen.peak_mm == 30.0
    assert pump_peak(np.array([20.0, 20.0 - dip]), seen) == 30.0  # falling
    assert pump_peak(np.array([20.0, 20.0 - dip, 25.0]), seen) == 30.0  # out of the fall
    assert pump_peak(np.array([20.0, 20.0 - dip, 25.0, 30.0]), seen) is None  # two on
    assert pump_peak(np.array([20.0, 20.0 - REVERSAL_MM]), seen) is None  # 2 mm: tremor
    assert pump_peak(np.array([20.0]), seen) is None
    assert pump_peak(np.array([20.0, 20.0 - dip]), EpisodeMemory()) is None  # not pumped


# A driver pumping the pedal: to 35 mm, then between 25 and 10 mm every 2 s (observed every
# 0.5 s: 0, 0, 17.5, 35, 22.5, 10, 17.5, 25, 17.5, 10, 17.5, 25, 17.5, 10).
PUMPING_T = np.array([0.0, 0.5, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5, 8.0])
PUMPING = Profile("pumping", PUMPING_T,
                  np.array([0.0, 0.0, 35.0, 10.0, 25.0, 10.0, 25.0, 10.0, 10.0]), v0_mps=25.0)


def test_a_pumping_driver_gets_the_level_for_the_deepest_stroke_on_each_fall() -> None:
    # A policy far below the pedal (level 30). Pumped since 3.0 s (out of the trough at
    # 2.5 s), on each fall (4.0, 4.5, 6.0, 6.5 s: the first a reversal) and the interval
    # after one (3.0, 5.0 s) the level is at least the lowest within the tolerance on the
    # pedal held at the deepest stroke, 35 mm, not the last peak's 25; at 2.5 s, a fall
    # before any trough, the plain rule, among the levels the foot's moves accept (since
    # its fall at 2.0 s, tests/test_moves.py).
    checked, strokes = [], []
    for t, car, level in _refined_steps(PUMPING, 30, 14):
        strokes.append(float(car.obs[0, K.OBS_PEDAL]))
        guard, moves = None, np.diff(strokes)[-round(MOVE_WINDOW_S / 0.5):]
        if unsteady(moves):
            _, moved = move_energy(FREE, PUMPING, car, moves)
            guard = moved >= (1 - MOVE_TOLERANCE) * moved.max()
        plain = refine(*_forecasts(car, PUMPING), 30, guard=guard)
        if any(abs(t - s) < 1e-9 for s in (3.0, 4.0, 4.5, 5.0, 6.0, 6.5)):
            deepest = _lowest_accepted(car, PUMPING, 35.0)
            # the premises: the forecasts alone, or the last peak, keep it lower
            assert level >= deepest > max(plain, _lowest_accepted(car, PUMPING, 25.0))
            checked.append(t)
        elif abs(t - 2.5) < 1e-9:
            assert level == plain
            checked.append(t)
    assert len(checked) == 7


def test_refiner_never_reads_the_future_pedal() -> None:
    # Two drivers do the same for 2 s, then one releases and the other presses on: the
    # decisions up to t = 2 s (stages 0..4) must agree, and the later pedal does matter.
    t = np.array([0.0, 1.0, 2.0, 4.0])
    a = Profile("eases", t, np.array([0.0, 20.0, 20.0, 0.0]), v0_mps=25.0)
    b = Profile("presses", t, np.array([0.0, 20.0, 20.0, 60.0]), v0_mps=25.0)
    plan_a = decider_plan(FREE, a, refined_decider(FREE, a, const_policy(0)))
    plan_b = decider_plan(FREE, b, refined_decider(FREE, b, const_policy(0)))
    np.testing.assert_array_equal(plan_a[:5], plan_b[:5])
    assert not np.array_equal(plan_a, plan_b)
    # the same across a reversal (at 2.0 s): the pedal comes back, or is released, in the
    # very interval the reversal's decision applies to (2.0-2.5 s)
    c = Profile("back", TREMBLE_T, np.array([0.0, 20.0, 26.0, 20.0, 27.0, 27.0]), v0_mps=20.0)
    d = Profile("off", TREMBLE_T, np.array([0.0, 20.0, 26.0, 20.0, 2.0, 0.0]), v0_mps=20.0)
    plan_c = decider_plan(FREE, c, refined_decider(FREE, c, const_policy(30)))
    plan_d = decider_plan(FREE, d, refined_decider(FREE, d, const_policy(30)))
    np.testing.assert_array_equal(plan_c[:5], plan_d[:5])  # decided at t <= 2.0 s
    assert plan_c[4] > 30  # the premise: the reversal raised the policy's level there
    assert not np.array_equal(plan_c, plan_d)
    # and in a trembling hold (the held-out descent_0, a hold from 4.5 s, judged on its
    # tremor forecasts): the same foot up to 8 s, then held on or pressed to 40 mm by 8.5 s
    keep = DESCENT_0.t_s < 8.0
    x_8 = float(np.interp(8.0, DESCENT_0.t_s, DESCENT_0.pedal_mm))  # the same up to 8.0 s
    t_s = np.r_[DESCENT_0.t_s[keep], 8.0, 8.5, 12.0]
    x_mm = np.r_[DESCENT_0.pedal_mm[keep], x_8]
    on, down = (dataclasses.replace(DESCENT_0, name=name, t_s=t_s, pedal_mm=np.r_[x_mm, end])
                for name, end in (("on", [x_mm[-1]] * 2), ("down", [40.0, 40.0])))
    plan_e = decider_plan(FREE, on, refined_decider(FREE, on, const_policy(47)))
    plan_f = decider_plan(FREE, down, refined_decider(FREE, down, const_policy(47)))
    np.testing.assert_array_equal(plan_e[:17], plan_f[:17])  # decided at t <= 8.0 s
    assert np.any(plan_e[10:17] != 47)  # the premise: in the hold the refiner moves it
    assert not np.array_equal(plan_e, plan_f)


def test_bad_arguments_are_named() -> None:
    prof = Profile("p", np.array([0.0, 2.0]), np.array([0.0, 30.0]), v0_mps=20.0)
    with pytest.raises(ValueError, match="without a rate limit.*max_level_step=3"):
        refined_decider(D3, prof, const_policy(0))
    for bad in (-0.1, 1.0, "0.1"):
        with pytest.raises(ValueError, match="tolerance: must be a number in \\[0, 1\\)"):
            refined_decider(FREE, prof, const_policy(0), tolerance=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"policy at t = .*: level 225 outside \[0, 224\]"):
        decider_plan(FREE, prof, refined_decider(FREE, prof, const_policy(225)))
