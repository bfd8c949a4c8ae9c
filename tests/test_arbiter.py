"""The rollout arbiter (agents.arbiter): causal, and it lifts a losing policy past the rules."""

from __future__ import annotations

import numpy as np
import pytest
from safeguard_helpers import D3, FREE, const_policy, plan_kj

import agents.arbiter as arbiter
from agents.arbiter import (
    HORIZON_INTERVALS,
    PRESS_MM,
    arbitrated_plan,
    scenario_strokes,
)
from dp_expert.baselines import FixedBeta, controller_plan, predictive_plan
from regen_env import kernel as K
from regen_env.model import VehicleModel
from regen_env.profiles import Profile

RAMP_HOLD = Profile("ramp_hold", np.array([0.0, 1.0, 6.0]), np.array([0.0, 30.0, 30.0]),
                    v0_mps=25.0)
SHORT_LIGHT = Profile("short_light", np.array([0.0, 1.0]), np.array([0.8, 0.8]),
                      v0_mps=8.0)  # a 1 s light brake, as the drive cycles' shortest events


def test_scenarios_by_hand() -> None:
    obs = np.zeros(K.N_OBS)
    obs[[K.OBS_T, K.OBS_PEDAL, K.OBS_PEDAL_RATE]] = 2.0, 30.0, -10.0
    held, rate, release, press = scenario_strokes(obs, np.array([2.0, 2.5, 3.0, 5.0]))
    np.testing.assert_allclose(held, 30.0)
    np.testing.assert_allclose(rate, [30.0, 25.0, 20.0, 0.0])  # clamped at 0
    np.testing.assert_allclose(release, [30.0, 15.0, 0.0, 0.0])
    np.testing.assert_allclose(press, [30.0, 30.0 + PRESS_MM / 2, 30.0 + PRESS_MM, 50.0])
    obs[K.OBS_PEDAL] = 75.0
    assert scenario_strokes(obs, np.array([2.0, 5.0]))[3, -1] == 80.0  # the stroke's end
    # after a release from 42 mm the press goes back there; within PRESS_MM of it, as usual
    obs[K.OBS_PEDAL] = 4.0
    np.testing.assert_allclose(scenario_strokes(obs, np.array([2.0, 2.5, 5.0]), 42.0)[3],
                               [4.0, 23.0, 42.0])
    obs[K.OBS_PEDAL] = 30.0
    np.testing.assert_allclose(scenario_strokes(obs, np.array([2.0, 5.0]), 42.0)[3],
                               [30.0, 30.0 + PRESS_MM])
    assert np.array_equal(scenario_strokes(obs, np.array([2.0, 5.0]), 42.0)[:3],
                          scenario_strokes(obs, np.array([2.0, 5.0]))[:3])


# A 30 mm press held for 8.5 s, released to rest for 1.5 s, then pressed to 42 mm (as the
# seed-5151 draw's random_5151_37 and the seed-7777 draw's random_7777_56).
RELEASE_AND_PRESS = Profile("release_and_press", np.array([0.0, 1.5, 10.0, 10.5, 12.0, 13.5, 15.0]),
                            np.array([0.0, 30.0, 30.0, 0.0, 0.0, 42.0, 42.0]), v0_mps=35.0,
                            grade_rad=-0.047, mu=0.41)


def test_after_a_release_the_arbiter_ramps_for_the_stroke_that_comes_back(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # At rest after the release, a press of PRESS_MM rates the levels reached by then as
    # high enough, and the arbiter over a policy that never ramps stopped ramping; the
    # driver then pressed deeper than before. The press back to the deepest stroke rates
    # the ramp as max_front does.
    profile, policy = RELEASE_AND_PRESS, const_policy(0)
    ramp = plan_kj(D3, profile, controller_plan(D3, profile, lambda obs: D3.n_levels - 1))
    usual = arbiter.scenario_strokes
    with monkeypatch.context() as patched:  # the premise: a press of PRESS_MM alone loses
        patched.setattr(arbiter, "scenario_strokes", lambda obs, t_s, peak_mm: usual(obs, t_s))
        assert plan_kj(D3, profile, arbitrated_plan(D3, profile, policy)) < ramp - 1.0
    assert plan_kj(D3, profile, arbitrated_plan(D3, profile, policy)) >= ramp - 1e-6


def test_arbiter_lifts_a_policy_that_never_ramps_to_max_front() -> None:
    # All-rear under D = 3 on a firm press: the front motor idles. Arbitrated, the levels
    # ramp as max_front's do, and the energy is max_front's.
    bare = plan_kj(D3, RAMP_HOLD, controller_plan(D3, RAMP_HOLD, lambda obs: 0))
    ramp = plan_kj(D3, RAMP_HOLD, controller_plan(D3, RAMP_HOLD, lambda obs: D3.n_levels - 1))
    plan = arbitrated_plan(D3, RAMP_HOLD, const_policy(0))
    assert bare < ramp - 5.0  # the premise: alone, the policy loses
    assert plan_kj(D3, RAMP_HOLD, plan) >= ramp - 1e-6
    assert np.all(np.diff(plan[:8]) > 0)  # it ramps


def test_on_a_short_light_brake_the_arbiter_ramps_only_behind_a_policy_that_does() -> None:
    # On a 1 s light brake the front motor at a few levels works at a poor efficiency:
    # predictive (greedy on the forecast pedal) keeps level 0; max_front does not. Behind
    # a policy that keeps 0 the arbiter keeps it too; behind one that ramps it ramps, as
    # under a light foot that drifts deeper (next test), where it must: at the first
    # observation the two look alike. That is the price the drive cycles' shortest events
    # pay (docs/generalisation.md, eighteenth round); until then the arbiter kept 0 here.
    ramp = plan_kj(D3, SHORT_LIGHT, controller_plan(D3, SHORT_LIGHT, lambda obs: D3.n_levels - 1))
    pred = plan_kj(D3, SHORT_LIGHT, predictive_plan(D3, SHORT_LIGHT))
    assert ramp < 0.8 * pred  # the premise
    assert plan_kj(D3, SHORT_LIGHT, arbitrated_plan(D3, SHORT_LIGHT, const_policy(0))) >= (
        pred - 1e-6)
    behind_ramp = arbitrated_plan(D3, SHORT_LIGHT, const_policy(D3.n_levels - 1))
    assert plan_kj(D3, SHORT_LIGHT, behind_ramp) == pytest.approx(ramp, abs=1e-9)


# A foot resting lightly on the pedal from the start and drifting deeper, 2 mm every
# 0.75 s, as the held-out `wander` family draws it (docs/generalisation.md, eighteenth round)
_MOVES = np.arange(1, 15)  # each reached in 0.1 s
WANDER = Profile("wander", np.r_[0.0, np.c_[0.75 * _MOVES, 0.75 * _MOVES + 0.1].ravel()],
                 np.r_[2.5, np.c_[2.5 + 2.0 * (_MOVES - 1), 2.5 + 2.0 * _MOVES].ravel()],
                 v0_mps=30.0)


def test_arbiter_ramps_under_a_light_foot_that_drifts_deeper() -> None:
    # At 2.5 mm level 0 stores most in the coming interval, and the release scenario, which
    # stores almost nothing, rated it best in its own joules: the arbiter held level 0
    # while the DP ramped for the press to come, and under D = 3 it never caught up
    # (below fixed beta). Counted in the held pedal's joules, the release no longer outvotes
    # the press, and the arbiter ramps from the first interval.
    profile = WANDER
    fixed = plan_kj(D3, profile, controller_plan(D3, profile, FixedBeta(D3)))
    plan = arbitrated_plan(D3, profile, const_policy(D3.n_levels - 1))  # BC ramps here
    assert plan[0] == 3 and np.all(np.diff(plan[:8]) == 3)
    assert plan_kj(D3, profile, plan) >= fixed - 1e-6  # (412 kJ against 443 before)


@pytest.mark.parametrize("model", [D3, FREE], ids=["D3", "free"])
def test_arbiter_never_reads_the_future_pedal(model: VehicleModel) -> None:
    # Two drivers do the same for 2 s, then one releases and the other presses on. The
    # decisions up to t = 2 s (stages 0..4) see the same pedal, so they must agree.
    t = np.array([0.0, 1.0, 2.0, 4.0])
    a = Profile("eases", t, np.array([0.0, 20.0, 20.0, 0.0]), v0_mps=25.0)
    b = Profile("presses", t, np.array([0.0, 20.0, 20.0, 60.0]), v0_mps=25.0)
    policy = const_policy(model.n_levels // 2)
    plan_a, plan_b = arbitrated_plan(model, a, policy), arbitrated_plan(model, b, policy)
    np.testing.assert_array_equal(plan_a[:5], plan_b[:5])
    if model is FREE:  # (under D = 3 both ramp on: nothing to tell apart)
        assert not np.array_equal(plan_a, plan_b)  # the later pedal does matter


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ValueError, match="horizon: must be an integer >= 1"):
        arbitrated_plan(D3, RAMP_HOLD, const_policy(0), horizon=0)
    with pytest.raises(ValueError, match=r"policy at t = .*: level 225 outside \[0, 224\]"):
        arbitrated_plan(D3, RAMP_HOLD, const_policy(225))
    assert HORIZON_INTERVALS >= 1


def test_a_fork_steps_as_a_branch_does() -> None:
    # One interval of model.fork + step equals model.branch on the same rows and pedal.
    car = D3.new_batch(1, RAMP_HOLD.t_s.size)
    D3.load(car, 0, RAMP_HOLD, 0)
    for level in (3, 6):
        car.command[0] = level
        D3.step(car)
    rows = np.repeat(car.state, 4, axis=0)
    levels = np.array([3, 6, 9, 8])
    t0 = float(car.state[0, K.S_T])
    pedal = (np.array([t0, t0 + 0.5]), np.array([[20.0, 22.0], [20.0, 30.0], [20.0, 10.0],
                                                  [20.0, 20.0]]))
    energy, after = D3.branch(RAMP_HOLD, rows, levels, pedal)
    fork = D3.fork(RAMP_HOLD, rows, levels, pedal)
    D3.step(fork)
    np.testing.assert_array_equal(fork.out[:, K.O_BATT], energy)
    np.testing.assert_array_equal(fork.state, after)
