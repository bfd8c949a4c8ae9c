"""The forecast refiner on a pedal held still (agents.refiner.STILL_MM): the best level."""

from __future__ import annotations

import numpy as np
from safeguard_helpers import FREE, const_policy, plan_kj

from agents.holds import HOLD_S
from agents.refiner import STILL_MM, refined_decider
from dp_expert.baselines import FixedBeta, controller_plan, hold_forecast, interval_energies
from dp_expert.rollout import decider_plan
from regen_env import kernel as K
from regen_env.profiles import Profile

# a hand-built hold: pressed to 14 mm in 1 s, then held still, level road, mu 0.6, 15 m/s
STILL = Profile("still", np.array([0.0, 1.0, 12.0]), np.array([0.0, 14.0, 14.0]),
                v0_mps=15.0, mu=0.6)


def test_on_a_pedal_held_still_the_refiner_takes_the_best_level() -> None:
    # A policy far above the best level (75): once the hold is detected, every decision
    # is the held pedal's best level (the forecast there is the pedal itself), not the
    # accepted level nearest the policy's, which was fixed beta's.
    decide = refined_decider(FREE, STILL, const_policy(75))
    car = FREE.new_batch(1, STILL.t_s.size)
    FREE.load(car, 0, STILL, 0)
    FREE.observe(car)
    fixed, held = FixedBeta(FREE), 0
    for _ in range(20):
        t, level = float(car.obs[0, K.OBS_T]), decide(car)
        if t >= 1.0 + HOLD_S:
            levels, energy = interval_energies(FREE, STILL, car, hold_forecast)
            assert level == levels[np.argmax(energy)]
            held += level != fixed(car.obs[0])  # the premise: not fixed beta's level
        car.command[0] = level
        FREE.step(car)
    assert held >= 5
    plan = controller_plan(FREE, STILL, fixed)
    refined = decider_plan(FREE, STILL, refined_decider(FREE, STILL, const_policy(75)))
    assert plan_kj(FREE, STILL, refined) > plan_kj(FREE, STILL, plan)
    assert STILL_MM < 0.6  # below the generator's default tremor (0.6 mm std)
