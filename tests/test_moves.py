"""The forecast refiner's move forecasts (agents.refiner.move_energy): a foot that moves."""

from __future__ import annotations

import numpy as np
import pytest
from safeguard_helpers import FREE, const_policy, observation, plan_kj

import agents.refiner
from agents.holds import HOLD_S, EpisodeMemory
from agents.refiner import (
    MOVE_STEP_MM,
    MOVE_TOLERANCE,
    MOVE_WINDOW_S,
    REVERSAL_MM,
    TOLERANCE,
    move_energy,
    pump_peak,
    refine,
    refined_decider,
    reversal_peak,
    unsteady,
)
from dp_expert.baselines import hold_forecast, interval_energies, ramp_to, rate_forecast
from dp_expert.rollout import decider_plan
from regen_env import kernel as K
from regen_env.profiles import Profile


def test_recent_moves_by_hand() -> None:
    seen = EpisodeMemory()
    assert seen.recent_moves_mm(4).size == 0
    for t, x in ((0.0, 0.0), (0.5, 10.0), (1.0, 7.0)):
        seen(observation(t, 0.9, x))
    np.testing.assert_allclose(seen.recent_moves_mm(4), [10.0, -3.0])  # fewer early on
    np.testing.assert_allclose(seen.recent_moves_mm(1), [-3.0])
    seen(observation(1.0, 0.9, 6.0))  # the same time again: its stroke replaced
    np.testing.assert_allclose(seen.recent_moves_mm(4), [10.0, -4.0])
    seen(observation(0.0, 0.9, 5.0))  # an earlier time: a new episode
    assert seen.recent_moves_mm(4).size == 0


def test_unsteady_by_hand() -> None:
    assert not unsteady(np.array([]))
    assert not unsteady(np.array([30.0, -REVERSAL_MM, 1.0]))  # a fall of 2 mm: tremor
    assert unsteady(np.array([30.0, -REVERSAL_MM - 0.01]))
    assert not unsteady(np.array([30.0, 25.0]))  # presses only


def test_move_energy_is_the_mean_of_one_ramp_per_rounded_move() -> None:
    prof = Profile("p", np.array([0.0, 1.0, 3.0, 6.0]), np.array([0.0, 30.0, 22.0, 40.0]),
                   v0_mps=22.0)
    car = FREE.new_batch(1, prof.t_s.size)
    FREE.load(car, 0, prof, 0)
    FREE.observe(car)
    for _ in range(4):  # to 2.0 s, 26 mm
        car.command[0] = 60
        FREE.step(car)
    x = float(car.obs[0, K.OBS_PEDAL])
    moves = np.array([5.1, 4.95, -3.0, 100.0])  # 5.1 and 4.95 both round to 5.0 mm
    levels, mean = move_energy(FREE, prof, car, moves)
    targets = [x + 5.0, x + 5.0, x - 3.0, 80.0]  # each rounded move; the last within 80 mm
    by_hand = np.mean([interval_energies(FREE, prof, car, ramp_to(s))[1] for s in targets],
                      axis=0)
    np.testing.assert_allclose(mean, by_hand, rtol=1e-12)
    assert levels.size == FREE.n_levels
    assert MOVE_STEP_MM == 0.25  # what the rounding above assumes


def test_refine_with_a_guard_by_hand() -> None:
    levels = np.arange(5)
    energy = np.array([[100.0, 200.0, 300.0, 299.5, 150.0]])
    guard = np.array([False, False, False, True, True])
    assert refine(levels, energy, 0, 0.003) == 2
    assert refine(levels, energy, 0, 0.003, guard=guard) == 3  # both: only level 3
    assert refine(levels, energy, 4, 0.003, guard=guard) == 3
    # none of the forecasts' levels is the guard's: the guard's alone, nearest the policy
    assert refine(levels, energy, 0, 0.003, guard=np.array([1, 1, 0, 0, 0], bool)) == 0
    assert refine(levels, energy, 4, 0.003, guard=np.array([1, 1, 0, 0, 0], bool)) == 1
    # the guard first, then the grip's preference among what is left
    prefer = np.array([False, False, True, False, True])
    assert refine(levels, energy, 0, 0.003, prefer=prefer, guard=guard) == 3  # none left
    assert refine(levels, energy, 0, 0.9, prefer=prefer, guard=guard) == 4


# A foot that pumps: from rest to 30 mm, then back down to 18 and up to 30 mm every second
# (observed every 0.5 s), at a speed where a level too low for the press sends the front
# axle's share to its friction brake.
PUMP_T = np.array([0.0, 0.5, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5, 7.5, 8.0])
PUMP = Profile("pump", PUMP_T,
               np.array([0.0, 0.0, 30.0, 18.0, 30.0, 18.0, 30.0, 18.0, 30.0, 30.0]),
               v0_mps=25.0)


def test_while_unsteady_the_level_is_within_the_tolerance_on_the_moves() -> None:
    # The guarantee, decision by decision, with a policy far below the pedal (level 30),
    # the move forecasts rebuilt here one ramp per move: while a fall of more than 2 mm
    # lies within the last 2 s, outside a hold the level chosen stores at least
    # 1 - MOVE_TOLERANCE of the best mean over those moves, and is one the held or rate
    # forecast accepts wherever such a level exists; the pumping foot's and the reversal's
    # rules may only raise it after that. Otherwise, the plain rule.
    decide = refined_decider(FREE, PUMP, const_policy(30))
    car = FREE.new_batch(1, PUMP.t_s.size)
    FREE.load(car, 0, PUMP, 0)
    FREE.observe(car)
    seen, n_moves = EpisodeMemory(), round(MOVE_WINDOW_S / FREE.preset.sim.control_interval_s)
    strokes: list[float] = []
    counts = {"guarded": 0, "moved": 0, "kept": 0}
    for _ in range(16):
        seen(car.obs[0])
        strokes.append(float(car.obs[0, K.OBS_PEDAL]))
        level = decide(car)
        levels, held = interval_energies(FREE, PUMP, car, hold_forecast)
        _, rate = interval_energies(FREE, PUMP, car, rate_forecast)
        forecasts = np.stack([held, rate])
        plain = refine(levels, forecasts, 30)
        moves = np.diff(strokes)[-n_moves:]
        window = np.array(strokes[-(round(HOLD_S / 0.5) + 1):])
        raised = pump_peak(window, seen) is not None or reversal_peak(window) is not None
        if not np.any(moves < -REVERSAL_MM):
            assert level == plain or raised
            car.command[0] = level
            FREE.step(car)
            continue
        x = strokes[-1]
        mean = np.mean([interval_energies(FREE, PUMP, car, ramp_to(float(np.clip(
            x + np.round(m / MOVE_STEP_MM) * MOVE_STEP_MM, 0.0, 80.0))))[1] for m in moves],
            axis=0)
        within = mean >= (1 - MOVE_TOLERANCE) * mean.max()
        accepted = (forecasts >= (1 - TOLERANCE) * forecasts.max(axis=1, keepdims=True)).any(0)
        chosen = refine(levels, forecasts, 30, guard=within)
        assert within[chosen] and (accepted[chosen] or not (accepted & within).any())
        assert level == chosen or (raised and level > chosen)
        counts["guarded"] += 1
        counts["moved"] += chosen != plain
        counts["kept"] += level == chosen
        car.command[0] = level
        FREE.step(car)
    # the premises: the plain rule's level is often outside, and not every level is raised
    assert counts["guarded"] >= 10 and counts["moved"] >= 3 and counts["kept"] >= 3


def test_the_move_forecasts_store_more_on_a_pumping_foot(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # The same foot and policy without the move forecasts (the refiner before them): the
    # presses out of each trough cost energy the moves foresee.
    with_moves = plan_kj(FREE, PUMP, decider_plan(FREE, PUMP,
                                                  refined_decider(FREE, PUMP, const_policy(30))))
    monkeypatch.setattr(agents.refiner, "move_guard", lambda *_: None)
    without = plan_kj(FREE, PUMP, decider_plan(FREE, PUMP,
                                               refined_decider(FREE, PUMP, const_policy(30))))
    assert with_moves > without + 1.0  # kJ, of about 400 (the DP: 415)


def test_the_move_forecasts_never_read_the_future_pedal(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # The pumping foot up to 4.0 s, then pressed to 45 mm or released by 4.5 s: the
    # decisions at t <= 4.0 s (stages 0..8), most of them under the move forecasts (the
    # foot fell by 6 mm at 2.0 s), must agree; the later pedal does matter.
    keep = PUMP_T <= 3.5
    x_4 = float(np.interp(4.0, PUMP_T, PUMP.pedal_mm))
    t_s = np.r_[PUMP_T[keep], 4.0, 4.5, 6.0]
    ends = {"on": [45.0, 45.0], "off": [0.0, 0.0]}
    plans = {name: decider_plan(FREE, prof, refined_decider(FREE, prof, const_policy(30)))
             for name, prof in ((n, Profile(n, t_s, np.r_[PUMP.pedal_mm[keep], x_4, e],
                                            v0_mps=25.0)) for n, e in ends.items())}
    np.testing.assert_array_equal(plans["on"][:9], plans["off"][:9])
    assert not np.array_equal(plans["on"], plans["off"])
    monkeypatch.setattr(agents.refiner, "move_guard", lambda *_: None)  # no guard
    on = Profile("on", t_s, np.r_[PUMP.pedal_mm[keep], x_4, ends["on"]], v0_mps=25.0)
    bare = decider_plan(FREE, on, refined_decider(FREE, on, const_policy(30)))
    assert np.any(bare[:9] != plans["on"][:9])  # the premise: the guard moved them


def test_in_a_hold_the_move_forecasts_do_not_judge(monkeypatch: pytest.MonkeyPatch) -> None:
    # A foot trembling between 20 and 22.6 mm every 0.5 s: unsteady (falls of 2.6 mm) and,
    # once HOLD_S has passed, in a hold, where the tremor forecasts alone judge.
    t_s = np.r_[0.0, 0.5, np.arange(1.0, 9.01, 0.5)]
    x_mm = np.r_[0.0, 0.0, np.where(np.arange(17) % 2, 22.6, 20.0)]
    prof = Profile("trembling_hold", t_s, x_mm, v0_mps=20.0)
    asked: list[tuple[float, bool]] = []
    guard = agents.refiner.move_guard

    def spy(model, profile, car, moves_mm):  # noqa: ANN001, ANN202
        out = guard(model, profile, car, moves_mm)
        asked.append((float(car.obs[0, K.OBS_T]), out is not None))
        return out

    monkeypatch.setattr(agents.refiner, "move_guard", spy)
    decider_plan(FREE, prof, refined_decider(FREE, prof, const_policy(30)))
    held_from = 1.0 + HOLD_S  # pressed from 1.0 s: the detector's band holds from then on
    assert any(on for t, on in asked if t < held_from)  # the premise: unsteady before it
    assert asked and max(t for t, _ in asked) < held_from
