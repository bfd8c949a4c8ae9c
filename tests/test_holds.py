"""The hold planner (agents.holds): causal, by hand, and it lifts max_front above fixed beta."""

from __future__ import annotations

import numpy as np
import pytest
from safeguard_helpers import D3, FREE, const_policy, plan_kj

import agents.holds as holds
from agents.arbiter import TIE_SHARE, arbitrated_plan
from agents.holds import EpisodeMemory, HoldPlanner, hold_choice
from dp_expert.baselines import FixedBeta, controller_plan
from dp_expert.rollout import decider_plan
from regen_env import kernel as K
from regen_env.profiles import MAX_SPEED_MPS, Profile, load_profiles

TOP = D3.n_levels - 1


_top = const_policy(TOP)


def test_the_choice_by_hand() -> None:
    levels = np.array([3, 4, 5, 6, 7])
    # both profiles rate 6 and 7 best (7 within the tie): the one nearest the proposal
    values = np.array([[90.0, 95.0, 99.0, 100.0, 100.0 - 1e-4],
                       [80.0, 85.0, 98.0, 100.0, 100.0]])
    assert hold_choice(levels, values, proposal=3, tie_share=1e-5) == 6
    assert hold_choice(levels, values, proposal=7, tie_share=1e-5) == 7
    # no level best in both: the best worst share (value over the profile's best)
    split = np.array([[100.0, 99.0, 98.0, 97.0, 90.0],
                      [90.0, 98.0, 99.0, 100.0, 100.0]])
    # worst shares 0.90, 0.98, 0.98, 0.97, 0.90: 4 and 5 tie, 5 is nearer 7
    assert hold_choice(levels, split, proposal=7, tie_share=1e-5) == 5
    assert hold_choice(levels, split, proposal=3, tie_share=1e-5) == 4
    # a profile that stores nothing rates every level alike: the other one decides
    idle = np.array([[0.0, 0.0, 0.0, 0.0, 0.0], [90.0, 98.0, 99.0, 100.0, 100.0]])
    assert hold_choice(levels, idle, proposal=3, tie_share=1e-5) == 6
    losing = np.array([[0.0, -1.0, -2.0, -3.0, -4.0], [90.0, 98.0, 99.0, 100.0, 100.0]])
    # no level best in both, and the first profile's best is 0 (its shares would be 0/0):
    # they count as 1, so the second's decide
    assert hold_choice(levels, losing, proposal=3, tie_share=1e-5) == 6


def test_a_model_without_a_rate_limit_is_refused() -> None:
    hold = Profile("hold", np.array([0.0, 1.0, 10.0]), np.array([0.0, 15.0, 15.0]))
    with pytest.raises(ValueError, match="hold planner needs a model with a rate limit"):
        HoldPlanner(FREE, hold, TIE_SHARE)


def _planner_calls(profile: Profile, mu_seen: list[float] | None = None
                   ) -> list[tuple[int, int]]:
    """(proposal, level) of every call of the planner while max_front drives ``profile``.

    ``mu_seen``, if given, gets the road's μ each call observed.
    """
    planner, seen = HoldPlanner(D3, profile, TIE_SHARE), EpisodeMemory()
    calls: list[tuple[int, int]] = []

    def decide(car):  # noqa: ANN001, ANN202
        proposal = min(int(car.applied[0]) + 3, TOP)
        seen(car.obs[0])
        if mu_seen is not None:
            mu_seen.append(float(car.obs[0, K.OBS_MU]))
        calls.append((proposal, planner(car, proposal, seen)))
        return calls[-1][1]

    decider_plan(D3, profile, decide)
    return calls


def test_the_planner_stands_aside_outside_steady_holds() -> None:
    # a press that never stays in a 4 mm band, and a hold on a road whose mu fell below an
    # earlier one
    press = Profile("press", np.array([0.0, 12.0]), np.array([2.0, 62.0]), v0_mps=30.0)
    assert all(p == level for p, level in _planner_calls(press))
    t = np.array([0.0, 1.0, 2.0, 2.5, 20.0])
    icy = Profile("icy", t, np.array([0.0, 14.0, 14.0, 14.0, 14.0]), v0_mps=25.0,
                  mu_points=np.array([0.9, 0.9, 0.9, 0.5, 0.5]))
    assert all(p == level for p, level in _planner_calls(icy))
    same = Profile("same", t, icy.pedal_mm, v0_mps=25.0, mu=0.5)  # mu 0.5 throughout
    assert any(p != level for p, level in _planner_calls(same))  # the premise: it acts


def test_the_planner_lowers_a_level_only_once_the_hold_has_lasted(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # A light hold on mu 0.5 driven from level 60, above what the hold wants: the
    # planner would lower it as soon as it sees the hold, but waits LOWER_AFTER_S (a foot
    # drifting deeper sat in such holds, then pressed on), then lowers as it would have
    hold = Profile("hold", np.array([0.0, 1.0, 20.0]), np.array([0.0, 14.0, 14.0]),
                   v0_mps=25.0, mu=0.5)

    def calls() -> list[tuple[float, float | None, int, int]]:
        planner, seen, out = HoldPlanner(D3, hold, TIE_SHARE), EpisodeMemory(), []

        def decide(car):  # noqa: ANN001, ANN202
            seen(car.obs[0])
            proposal = int(car.applied[0])  # the arbiter keeps the level
            level = planner(car, proposal, seen)
            out.append((float(car.obs[0, K.OBS_T]), planner._hold_since_s, proposal, level))
            return level

        decider_plan(D3, hold, decide, initial_level=60)
        return out

    monkeypatch.setattr(holds, "LOWER_AFTER_S", 0.0)
    at_once = calls()
    monkeypatch.undo()
    waited = calls()
    first = next(k for k, (_, _, p, level) in enumerate(at_once) if level < p)
    t, since, *_ = at_once[first]
    assert t == since  # the premise: it lowers as soon as it sees the hold
    assert waited[:first] == at_once[:first]
    for t, since, p, level in waited:
        assert level >= p or t - since >= holds.LOWER_AFTER_S - 1e-9
    lag = round(holds.LOWER_AFTER_S / D3.preset.sim.control_interval_s)
    assert waited[first + lag][3] == at_once[first][3] < waited[first + lag][2]


ROAD_T = np.array([0.0, 1.0, 2.0, 2.5, 10.0, 10.5, 20.0])


@pytest.mark.parametrize("mu_points", [
    np.array([0.9, 0.9, 0.9, 0.3, 0.3, 0.9, 0.9]),  # ice from 2.0-2.5 s to 10.0-10.5 s
    np.array([0.5, 0.5, 0.5, 0.5, 0.5, 0.9, 0.9]),  # grip that rises over 10.0-10.5 s
], ids=["patch_ends", "grip_rises"])
def test_the_planner_acts_again_once_the_grip_is_the_best_observed(
        mu_points: np.ndarray, monkeypatch: pytest.MonkeyPatch) -> None:
    # A light hold: on a road of less grip than observed earlier the planner stands aside
    # (the arbiter's scenarios of the grip coming back decide); where μ is the largest
    # observed so far, after a patch or a rise, it plans again (μ linear between points).
    profile = Profile("road", ROAD_T, np.array([0.0, *[14.0] * 6]), v0_mps=25.0,
                      mu_points=mu_points)
    mu_seen: list[float] = []
    calls = _planner_calls(profile, mu_seen)
    on_best = np.array(mu_seen) >= np.maximum.accumulate(mu_seen)  # μ the largest so far
    assert all(p == level for (p, level), best in zip(calls, on_best, strict=True) if not best)
    assert any(p != level for p, level in calls[21:])  # from 10.5 s on it plans again
    if mu_points[3] < mu_points[0]:  # the premise: on the patch it would plan, if let
        assert not on_best[13:21].any()
        monkeypatch.setattr(holds.EpisodeMemory, "earlier_grip", property(lambda self: None))
        assert any(p != level for p, level in _planner_calls(profile)[13:21])


def test_the_planner_never_reads_the_future_pedal() -> None:
    # A light hold that goes on, and the same hold pressed harder from t = 9 s: the plans
    # agree on every interval decided before 9 s.
    t = np.array([0.0, 1.0, 9.0, 10.0, 20.0])
    held = Profile("held", t, np.array([0.0, 14.0, 14.0, 14.0, 14.0]), v0_mps=28.0,
                   grade_rad=-0.06)
    pressed = Profile("pressed", t, np.array([0.0, 14.0, 14.0, 40.0, 40.0]), v0_mps=28.0,
                      grade_rad=-0.06)
    a, b = arbitrated_plan(D3, held, _top), arbitrated_plan(D3, pressed, _top)
    decided_before = int(9.0 / D3.preset.sim.control_interval_s) + 1
    np.testing.assert_array_equal(a[:decided_before], b[:decided_before])
    assert not np.array_equal(a, b)
    # the premise: the planner moves levels before 9 s (the arbiter alone ramps on)
    calls = _planner_calls(held)[:decided_before]
    assert any(p != level for p, level in calls)


def test_the_planner_stands_aside_faster_than_a_profile_may_start() -> None:
    # A light hold down a steep descent from 59.5 m/s: the car passes the 60 m/s a held
    # profile may start at (this raised a ValueError in the planner).
    fast = Profile("fast", np.array([0.0, 1.0, 12.0]), np.array([0.0, 2.0, 2.0]),
                   v0_mps=59.5, grade_rad=-0.3)
    planner, seen = HoldPlanner(D3, fast, TIE_SHARE), EpisodeMemory()
    speeds: list[float] = []

    def decide(car):  # noqa: ANN001, ANN202
        speeds.append(float(car.obs[0, K.OBS_V]))
        proposal = min(int(car.applied[0]) + 3, TOP)
        seen(car.obs[0])
        assert planner(car, proposal, seen) == proposal or speeds[-1] <= MAX_SPEED_MPS
        return proposal

    decider_plan(D3, fast, decide)
    assert max(speeds) > MAX_SPEED_MPS  # the premise


def test_the_planner_holds_the_present_steer_angle() -> None:
    # a hold in a curve: the held profiles carry the steering, and the planner acts
    t = np.array([0.0, 1.0, 20.0])
    curve = Profile("curve", t, np.array([0.0, 14.0, 14.0]), v0_mps=25.0, mu=0.5,
                    grade_rad=-0.06, steer_rad=np.array([0.0, 0.03, 0.03]))
    assert any(p != level for p, level in _planner_calls(curve))


@pytest.mark.parametrize("name", ["descent_0", "low_mu_1"])
def test_it_lifts_max_front_above_fixed_beta_on_a_light_hold(
        name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # Long light holds of the held-out families (14 mm for 25 s on -0.065 rad; a hold on
    # mu 0.1-0.3), where max_front, and the arbiter over it, store less than fixed beta.
    profile = next(p for p in load_profiles("heldout") if p.name == name)
    fixed = FixedBeta(D3)
    floor = plan_kj(D3, profile,
                    controller_plan(D3, profile, lambda o: int(fixed.levels(o[None])[0])))
    planned = plan_kj(D3, profile, arbitrated_plan(D3, profile, _top))
    monkeypatch.setattr(holds.HoldPlanner, "__call__", lambda self, car, proposal, seen: proposal)
    alone = plan_kj(D3, profile, arbitrated_plan(D3, profile, _top))
    assert alone < floor - 0.1  # the premise: without the planner it loses to fixed beta
    assert planned > floor
