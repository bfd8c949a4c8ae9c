"""The forecast refiner's move forecasts (agents.refiner.move_energy): a foot that moves."""

from __future__ import annotations

import numpy as np
import pytest
from safeguard_helpers import const_policy, observation, plan_kj

import agents.refiner
from agents.holds import EpisodeMemory
from agents.refiner import (
    MOVE_STEP_MM,
    MOVE_TOLERANCE,
    MOVE_WINDOW_S,
    REVERSAL_MM,
    move_energy,
    refine,
    refined_decider,
    unsteady,
)
from dp_expert.baselines import hold_forecast, interval_energies, ramp_to, rate_forecast
from dp_expert.rollout import decider_plan
from regen_env import kernel as K
from regen_env.model import VehicleModel
from regen_env.params import get_preset
from regen_env.profiles import Profile

FREE = VehicleModel(get_preset("paper"), 225, None)


def test_moves_by_hand() -> None:
    seen = EpisodeMemory()
    for t, x in ((0.0, 0.0), (0.5, 10.0), (1.0, 7.0)):
        seen(observation(t, 0.9, x))
    np.testing.assert_allclose(seen.moves_mm, [10.0, -3.0])
    seen(observation(1.0, 0.9, 6.0))  # the same time again: its stroke replaced
    np.testing.assert_allclose(seen.moves_mm, [10.0, -4.0])
    seen(observation(0.0, 0.9, 5.0))  # an earlier time: a new episode
    assert seen.moves_mm.size == 0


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


# A foot that pumps: from rest to 30 mm, then back down to 18 and up to 30 mm every second
# (observed every 0.5 s), at a speed where a level too low for the press sends the front
# axle's share to its friction brake.
PUMP_T = np.array([0.0, 0.5, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5, 7.5, 8.0])
PUMP = Profile("pump", PUMP_T,
               np.array([0.0, 0.0, 30.0, 18.0, 30.0, 18.0, 30.0, 18.0, 30.0, 30.0]),
               v0_mps=25.0)


def test_once_unsteady_the_level_is_within_the_tolerance_on_the_moves() -> None:
    # The guarantee, decision by decision, with a policy far below the pedal (level 30):
    # once a fall of more than 2 mm has been observed, outside a hold the level chosen
    # stores at least 1 - MOVE_TOLERANCE of the best mean over the last 2 s of moves,
    # where the held and rate forecasts accept such a level; the pumping foot's rule may
    # only raise it after that. Before the first fall, the plain rule.
    decide = refined_decider(FREE, PUMP, const_policy(30))
    seen = EpisodeMemory()
    car = FREE.new_batch(1, PUMP.t_s.size)
    FREE.load(car, 0, PUMP, 0)
    FREE.observe(car)
    n_moves = round(MOVE_WINDOW_S / FREE.preset.sim.control_interval_s)
    guarded = moved = kept = 0
    for _ in range(16):
        seen(car.obs[0])
        level = decide(car)
        levels, held = interval_energies(FREE, PUMP, car, hold_forecast)
        _, rate = interval_energies(FREE, PUMP, car, rate_forecast)
        plain = refine(levels, np.stack([held, rate]), 30)
        if unsteady(seen.moves_mm):
            _, mean = move_energy(FREE, PUMP, car, seen.moves_mm[-n_moves:])
            within = mean >= (1 - MOVE_TOLERANCE) * mean.max()
            chosen = refine(levels, np.stack([held, rate]), 30, guard=within)
            assert within[chosen] and level >= chosen
            guarded += 1
            moved += chosen != plain
            kept += level == chosen
        else:
            assert level == plain
        car.command[0] = level
        FREE.step(car)
    assert guarded >= 10 and moved >= 3  # the premise: the plain rule's level is outside
    assert kept >= 3  # and the move forecasts' level is not always raised after


def test_the_move_forecasts_store_more_on_a_pumping_foot(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # The same foot and policy with the move forecasts accepting every level (the refiner
    # before them): the presses out of each trough cost energy the moves foresee.
    with_moves = plan_kj(FREE, PUMP, decider_plan(FREE, PUMP,
                                                  refined_decider(FREE, PUMP, const_policy(30))))
    monkeypatch.setattr(agents.refiner, "MOVE_TOLERANCE", 1.0)
    without = plan_kj(FREE, PUMP, decider_plan(FREE, PUMP,
                                               refined_decider(FREE, PUMP, const_policy(30))))
    assert with_moves > without + 1.0  # kJ, of about 400 (the DP: 415)
