"""The safeguards on a road whose grip comes back (agents.holds.EpisodeMemory).

On an ice patch every level brakes alike, so the refiner kept the policy's level and the
arbiter followed score gaps of 1e-4 down; when the grip came back, the level was too low
for the interval (no rate limit) or for many (D = 3). Both now also forecast the grip
observed before the patch. Hand values of the memory, the forecast on another mu against a
profile of that mu, bad values, constructed patches where the safeguards lost, and
causality: what lies ahead on the road does not change a decision. The memory's other
half, the deepest stroke (which the arbiter's press scenario goes back to), by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
from safeguard_helpers import D3, FREE, const_policy, observation, plan_kj

from agents.arbiter import arbitrated_plan
from agents.holds import PUMP_MM, EpisodeMemory
from agents.refiner import TOLERANCE, refined_decider
from dp_expert.baselines import (
    FixedBeta,
    controller_plan,
    hold_forecast,
    interval_energies,
    rate_forecast,
)
from dp_expert.rollout import decider_plan
from regen_env import kernel as K
from regen_env.profiles import Profile

T = np.round(np.arange(0.0, 10.51, 0.1), 10)
DRY, ICE = 0.86, 0.13


def _patch(t0: float, t1: float) -> np.ndarray:
    return np.where((T >= t0) & (T < t1), ICE, DRY)


# A press to 44 mm over 4 s, the last 2.4 s of it on ice; the grip returns at 4.7 s, in the
# middle of the interval decided at 4.5 s (as in the seed-8888 draw's random_8888_28).
PRESS = np.clip((T - 0.8) * 11.5, 0.0, 44.0)
PRESS_ON_ICE = Profile("press_on_ice", T[:76], PRESS[:76], v0_mps=22.0,
                       mu_points=_patch(2.3, 4.7)[:76])
# A light hold on a descent with 2.8 s of ice in it (as the seed-7777 draw's random_7777_93).
HOLD = np.clip((T - 0.5) * 16.0, 0.0, 16.0)
HOLD_ON_ICE = Profile("hold_on_ice", T, HOLD, v0_mps=33.0, grade_rad=-0.045, load_kg=100.0,
                      mu_points=np.where((T >= 5.36) & (T < 8.14), 0.12, 0.96))


def test_grip_memory_by_hand() -> None:
    grip = EpisodeMemory()
    grip(observation(0.0, 0.9))
    assert grip.highest == grip.present == pytest.approx(0.9) and grip.earlier_grip is None
    grip(observation(0.5, 0.2))  # onto ice
    assert grip.present == pytest.approx(0.2) and grip.earlier_grip == pytest.approx(0.9)
    grip(observation(1.0, 0.5))  # partly back: the best grip seen is still the forecast's
    assert grip.earlier_grip == pytest.approx(0.9) and grip.present == pytest.approx(0.5)
    grip(observation(1.5, 0.9))  # back: nothing to come back to
    assert grip.earlier_grip is None
    grip(observation(1.5, 0.2))  # the same time again: the same episode, onto ice once more
    assert grip.earlier_grip == pytest.approx(0.9)
    grip(observation(0.0, 0.3))  # an earlier time: a new episode, which has seen only 0.3
    assert grip.highest == pytest.approx(0.3) and grip.earlier_grip is None
    grip(observation(0.5, 0.6))  # grip that rises is not a patch that ends
    assert grip.earlier_grip is None


def test_the_deepest_stroke_by_hand() -> None:
    # the arbiter's press scenario goes back to it (agents.arbiter.scenario_strokes)
    seen = EpisodeMemory()
    assert seen.peak_mm == 0.0
    for t_s, pedal_mm, peak_mm in [(0.0, 5.0, 5.0), (0.5, 30.0, 30.0), (1.0, 0.0, 30.0),
                                   (1.5, 12.0, 30.0), (0.0, 3.0, 3.0)]:  # the last: a new episode
        seen(observation(t_s, 0.9, pedal_mm))
        assert seen.peak_mm == peak_mm


@pytest.mark.parametrize(
    ("strokes_mm", "pumped"),
    [([0.0, 20.0, 10.0, 15.1], [False, False, False, True]),  # out of a trough at 10 mm
     ([0.0, 20.0, 10.0, 15.0], [False] * 4),  # not more than PUMP_MM out of it
     ([0.0, 20.0, 0.0, 30.0], [False] * 4),  # a trough at rest is a new press
     ([0.0, 20.0, 15.5, 40.0], [False] * 4),  # a trough under PUMP_MM below the peak
     ([0.0, 20.0, 12.0, 12.0, 17.5, 3.0], [False, False, False, False, True, True]),  # flat
     ([0.0, 20.0, 25.0, 12.0, 18.0], [False, False, False, False, True]),  # below a later peak
     ([0.0, 10.0, 4.0, 8.9], [False] * 4),  # 6 mm below the peak, 4.9 mm out of it
     ([0.0, 20.0, 10.0, 10.5, 0.0, 15.1], [False] * 6)])  # at rest between: a new press
def test_a_pumping_driver_by_hand(strokes_mm: list[float], pumped: list[bool]) -> None:
    # PUMP_MM = 5: pumped once the stroke rises more than 5 mm out of a trough above rest
    # that lay more than 5 mm below the deepest stroke before it; it stays so
    assert PUMP_MM == 5.0
    seen = EpisodeMemory()
    got = []
    for k, x in enumerate(strokes_mm):
        seen(observation(0.5 * k, 0.9, x))
        got.append(seen.pumped)
    assert got == pumped
    seen(observation(0.0, 0.9, 0.0))  # an earlier time: a new episode
    assert not seen.pumped


def test_a_forecast_on_another_mu_is_a_profile_of_that_mu_bit_for_bit() -> None:
    car = FREE.new_batch(1, PRESS_ON_ICE.t_s.size)
    FREE.load(car, 0, PRESS_ON_ICE, 0)
    for _ in range(6):  # to 3.0 s: on the ice
        car.command[0] = 224
        FREE.step(car)
    now = float(car.state[0, K.S_T])
    pedal = (np.array([now, now + 0.5]), np.array([30.0, 33.0]))
    levels = np.arange(0, 225, 16)
    states = np.repeat(car.state, levels.size, axis=0)
    dry_road = Profile("dry", T[:76], PRESS[:76], v0_mps=22.0, mu=DRY)
    on_dry, after = FREE.branch(PRESS_ON_ICE, states, levels, pedal, mu=DRY)
    expected, expected_after = FREE.branch(dry_road, states, levels, pedal)
    np.testing.assert_array_equal(on_dry, expected)
    np.testing.assert_array_equal(after, expected_after)
    on_ice, _ = FREE.branch(PRESS_ON_ICE, states, levels, pedal)
    assert on_dry.max() > 2.0 * on_ice.max()  # the premise: the grip is what binds there


@pytest.mark.parametrize(("mu", "match"), [
    (0.0, r"mu must satisfy 0 < mu <= 1.5, got 0.0"),
    (1.6, r"mu must satisfy 0 < mu <= 1.5, got 1.6"),
    (float("nan"), "mu must be finite"),
    (True, "mu must be a real number, got bool"),
    ("0.9", "mu must be a real number, got str"),
])
def test_a_bad_mu_is_named(mu: object, match: str) -> None:
    states = np.zeros((1, K.N_STATE))
    pedal = (np.array([0.0, 0.5]), np.array([10.0, 10.0]))
    with pytest.raises(ValueError, match=match):
        FREE.branch(PRESS_ON_ICE, states, np.zeros(1, np.int64), pedal, mu=mu)  # type: ignore[arg-type]


def test_a_mu_without_a_pedal_is_refused() -> None:
    with pytest.raises(ValueError, match="mu replaces the road of a hypothetical pedal"):
        FREE.branch(PRESS_ON_ICE, np.zeros((1, K.N_STATE)), np.zeros(1, np.int64), mu=0.5)


def test_the_refiner_is_ready_when_the_grip_comes_back() -> None:
    # Level 116 all along. At 4.5 s, on the ice, both present forecasts accept 116 (every
    # level brakes alike there), yet in that interval the grip returns and 116 stores
    # 10 kJ less than the top level: the refiner without the grip's forecast kept 116 and
    # ended below fixed beta. Ready for the dry road's grip, it takes a level within the
    # tolerance there, and the episode stores at least what max_front's does.
    fixed = plan_kj(FREE, PRESS_ON_ICE, controller_plan(FREE, PRESS_ON_ICE, FixedBeta(FREE)))
    top = plan_kj(FREE, PRESS_ON_ICE, controller_plan(FREE, PRESS_ON_ICE, lambda obs: 224))
    plan = decider_plan(FREE, PRESS_ON_ICE, refined_decider(FREE, PRESS_ON_ICE, const_policy(116)))
    car = FREE.new_batch(1, PRESS_ON_ICE.t_s.size)
    FREE.load(car, 0, PRESS_ON_ICE, 0)
    for level in plan[:9]:  # to the decision at 4.5 s
        car.command[0] = level
        FREE.step(car)
    assert car.obs[0, K.OBS_MU] == pytest.approx(ICE)
    for forecast in (hold_forecast, rate_forecast):  # the premise: the old rule keeps 116
        levels, energy = interval_energies(FREE, PRESS_ON_ICE, car, forecast)
        assert energy[116] >= (1.0 - TOLERANCE) * energy.max()
    levels, true_j = interval_energies(FREE, PRESS_ON_ICE, car)
    assert true_j[116] < true_j[224] - 10e3
    assert plan[9] > 200  # decided at 4.5 s, for the interval the grip returns in
    assert plan[3] == 116  # on the dry road before the patch, the policy's own level
    assert plan_kj(FREE, PRESS_ON_ICE, plan) >= max(top, fixed)


def test_the_arbiter_keeps_max_front_through_a_patch() -> None:
    # max_front's own level arbitrated: on the ice the candidates' scores differed by 1e-4,
    # and the arbiter stepped down to level 31 and stayed there, 16 kJ below max_front
    # alone, until the grip came back. With the grip's return among the scenarios, it ramps on
    # (through the decision at 8.0 s; after the patch the hold planner may step down).
    top_plan = controller_plan(D3, HOLD_ON_ICE, lambda obs: 224)
    plan = arbitrated_plan(D3, HOLD_ON_ICE, const_policy(224))
    assert plan_kj(D3, HOLD_ON_ICE, plan) >= plan_kj(D3, HOLD_ON_ICE, top_plan) - 1e-6
    assert np.all(np.diff(plan[:17]) >= 0)


def test_the_road_ahead_does_not_change_a_decision() -> None:
    # Two roads alike up to 2.1 s: one stays dry, on the other ice begins at 2.1 s, inside
    # the interval decided at 2.0 s. The decisions taken up to 2.0 s (stages 0..4) read the
    # same road, so they must be the same: a forecast on the interval's coming road would
    # see the ice and, with every level alike there, keep the policy's 116 (a fork that
    # reads mu at its pedal's end fails here). The arbiter's forecasts are forks on the same
    # pedal_into (tests/test_road_mu.py: a forecast holds the road the car is on); its
    # early decisions ramp alike on either road, so they could not tell.
    dry = Profile("dry", T[:76], PRESS[:76], v0_mps=22.0, mu_points=np.full(76, DRY))
    ice_ahead = Profile("ice_ahead", T[:76], PRESS[:76], v0_mps=22.0,
                        mu_points=np.where(T >= 2.1, ICE, DRY)[:76])
    plans = [decider_plan(FREE, prof, refined_decider(FREE, prof, const_policy(116)))
             for prof in (dry, ice_ahead)]
    np.testing.assert_array_equal(plans[0][:5], plans[1][:5])
    assert plans[0][4] != 116  # the premise: on the dry road the refiner moves the policy
    assert not np.array_equal(plans[0], plans[1])  # the later road does matter
