"""The baseline guard (agents.guard): causal, at or above fixed beta, out of the way when safe."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from safeguard_helpers import D3, FREE, plan_kj

import agents.guard as guard
from agents.base import GuardedAgent, make_agent, run_episode
from agents.guard import PEDAL_ENDS_MM, _safe_choice, guarded_plan, scenario_ends_mm
from dp_expert.baselines import FixedBeta, controller_plan
from dp_expert.rollout import decider_plan, replay_outputs
from regen_env import kernel as K
from regen_env.config import EnvConfig
from regen_env.env import RegenBrakingEnv
from regen_env.model import VehicleModel
from regen_env.profiles import Profile, random_profiles, save_profiles

TOP = FREE.n_levels - 1

# A light hold from rest: under D = 3 the first 3 levels above fixed beta's cost about 330 J
# in the first interval (the front motor is poor at this torque), which ramping on to the
# top level wins back tenfold over the hold (max_front 77.4 kJ, fixed beta 74.1 kJ).
LIGHT_HOLD = Profile("light_hold", np.array([0.0, 0.5, 8.0]), np.array([0.0, 4.0, 4.0]),
                     v0_mps=18.4, mu=0.8)

# Profiles on which always braking the front axle at the top level (max_front) stores less
# than fixed beta: low friction, where the front axle alone is held back by its adhesion
# bound and the rear motor idles (also on ice), and a light brake on a
# wet road.
LOSING = (Profile("low_mu", np.array([0.0, 0.5, 4.0]), np.array([0.0, 15.0, 15.0]),
                  v0_mps=20.0, mu=0.3),
          Profile("wet_light", np.array([0.0, 1.0, 3.0]), np.array([0.0, 15.0, 15.0]),
                  v0_mps=15.0, mu=0.5),
          Profile("ice", np.array([0.0, 0.5, 4.0]), np.array([0.0, 10.0, 10.0]),
                  v0_mps=28.0, mu=0.2))


def _max_front(obs: np.ndarray) -> int:
    return TOP


def _all_rear(obs: np.ndarray) -> int:
    return 0


@pytest.mark.parametrize("profile", LOSING, ids=lambda p: p.name)
def test_guard_keeps_a_losing_controller_at_or_above_fixed_beta(profile: Profile) -> None:
    fixed = plan_kj(FREE, profile, controller_plan(FREE, profile, FixedBeta(FREE)))
    bare = plan_kj(FREE, profile, controller_plan(FREE, profile, _max_front))
    guarded = plan_kj(FREE, profile, guarded_plan(FREE, profile, _max_front))
    assert bare < fixed  # the premise: unguarded, max_front loses here
    assert guarded >= fixed
    assert guarded > bare


def test_guard_lets_safe_choices_through() -> None:
    # A dry road where max_front beats fixed beta in every interval: the guard applies
    # every level the controller asks for.
    profile = random_profiles(1, 7)[0]
    bare = controller_plan(FREE, profile, _max_front)
    np.testing.assert_array_equal(guarded_plan(FREE, profile, _max_front), bare)
    assert plan_kj(FREE, profile, bare) > plan_kj(
        FREE, profile, controller_plan(FREE, profile, FixedBeta(FREE))) + 10.0


@pytest.mark.parametrize("model", [FREE, D3], ids=["no_limit", "D3"])
def test_guarding_fixed_beta_changes_nothing(model: VehicleModel) -> None:
    # The car and its shadow then drive identically: a gain of exactly zero in every
    # scenario, so fixed beta's level is always safe and always applied.
    for profile in random_profiles(3, 21):
        baseline = FixedBeta(model)
        np.testing.assert_array_equal(guarded_plan(model, profile, baseline),
                                      controller_plan(model, profile, baseline))


# LIGHT_HOLD's pedal held long enough for every rollout of a decision (the guard's
# scenarios run past a profile's end, which it cannot see), for the brute force.
LONG_HOLD = Profile("long_hold", np.array([0.0, 0.5, 120.0]), np.array([0.0, 4.0, 4.0]),
                    v0_mps=18.4, mu=0.8)


def _brute_force_gain_j(start: int, prefix: int, level: int, exit_after: int) -> float:
    """The guard's gain at decision ``start`` of LONG_HOLD under D = 3, from whole replays.

    Before ``start`` the car commands ``prefix`` and its shadow drives fixed beta, so the
    two differ there unless ``start`` is 0; then the car applies ``level``, goes on toward
    the top level for ``exit_after`` intervals and returns to fixed beta.
    """
    baseline = FixedBeta(D3)
    stage = [-1]

    def deviate(car) -> int:
        stage[0] += 1
        k = stage[0]
        if k < start:
            return prefix
        if k == start:
            return level
        return TOP if k <= start + exit_after else baseline(car.obs[0])

    plan = decider_plan(D3, LONG_HOLD, deviate)
    _, out, applied = replay_outputs(D3, LONG_HOLD, plan)
    _, out_b, applied_b = replay_outputs(D3, LONG_HOLD,
                                         controller_plan(D3, LONG_HOLD, baseline))
    gain = out[start, K.O_BATT] - out_b[start, K.O_BATT]
    for t in range(start + 1, plan.size):  # until both apply the same level, after the exit
        if t - start > exit_after and applied[t] == applied_b[t]:
            break
        gain += out[t, K.O_BATT] - out_b[t, K.O_BATT]
    return float(gain)


@pytest.mark.parametrize(("start", "prefix"), [(0, TOP), (5, TOP), (5, 0)])
def test_rate_limited_gains_equal_replays_by_brute_force(
        start: int, prefix: int, monkeypatch: pytest.MonkeyPatch) -> None:
    # LONG_HOLD's pedal is one of the guard's scenarios at every decision (at t = 0 the
    # 4 mm one, later the held pedal), so the guard's gain there is two replays'
    # difference, counted to the return: per exit time, and maximised over them. At
    # decision 5 the car (ramping, or held at level 0) and its shadow (fixed beta) apply
    # different levels; from level 0 the car's ramp toward the top meets the shadow's
    # level while it waits, which must not end the count.
    car, shadow = (D3.new_batch(1, LONG_HOLD.t_s.size) for _ in range(2))
    baseline = FixedBeta(D3)
    for cars in (car, shadow):
        D3.load(cars, 0, LONG_HOLD)
        D3.observe(cars)
    for _ in range(start):
        car.command[0], shadow.command[0] = prefix, baseline(shadow.obs[0])
        D3.step(car)
        D3.step(shadow)
    assert start == 0 or car.applied[0] != shadow.applied[0]
    applied = int(car.applied[0])
    levels = np.arange(max(applied - 3, 0), applied + 4)
    row = int(np.flatnonzero(scenario_ends_mm(car.obs[0], 0.5) == 4.0)[0])
    exits = guard.EXIT_INTERVALS
    expected = np.array([[_brute_force_gain_j(start, prefix, int(lv), e) for lv in levels]
                         for e in exits])
    for e, want in zip(exits, expected, strict=True):
        monkeypatch.setattr(guard, "EXIT_INTERVALS", (e,))
        got = guard._scenario_gains(D3, LONG_HOLD, car, shadow, levels, TOP, baseline)
        np.testing.assert_allclose(got[row], want, rtol=1e-9, atol=1e-6, err_msg=f"exit {e}")
    monkeypatch.setattr(guard, "EXIT_INTERVALS", exits)
    got = guard._scenario_gains(D3, LONG_HOLD, car, shadow, levels, TOP, baseline)
    np.testing.assert_allclose(got[row], expected.max(axis=0), rtol=1e-9, atol=1e-6)
    if start == 0:
        assert expected.max(axis=0)[3] > 0.0 > expected[0, 3]  # the exit is what pays


def test_the_guard_does_not_read_where_the_profile_ends() -> None:
    # The same pedal, one profile 4 s long and one 30 s: the observation does not say
    # which, so neither may the guard's decisions.
    short, long = (Profile(f"low_mu_{t}", np.array([0.0, 0.5, t]), np.array([0.0, 15.0, 15.0]),
                           v0_mps=20.0, mu=0.3) for t in (4.0, 30.0))
    plan_short = guarded_plan(D3, short, _max_front)
    np.testing.assert_array_equal(guarded_plan(D3, long, _max_front)[:plan_short.size],
                                  plan_short)


def test_exits_let_a_paying_ramp_through(monkeypatch: pytest.MonkeyPatch) -> None:
    fixed = plan_kj(D3, LIGHT_HOLD, controller_plan(D3, LIGHT_HOLD, FixedBeta(D3)))
    ramp = plan_kj(D3, LIGHT_HOLD, controller_plan(D3, LIGHT_HOLD, _max_front))
    guarded = plan_kj(D3, LIGHT_HOLD, guarded_plan(D3, LIGHT_HOLD, _max_front))
    assert fixed + 3.0 < ramp  # the premise
    assert fixed + 3.0 < guarded <= ramp
    monkeypatch.setattr(guard, "EXIT_INTERVALS", (0,))  # return at once: no ramp is safe
    np.testing.assert_array_equal(guarded_plan(D3, LIGHT_HOLD, _max_front),
                                  controller_plan(D3, LIGHT_HOLD, FixedBeta(D3)))


def test_the_guard_runs_the_arbiter_under_a_rate_limit() -> None:
    # The arbiter decides from the car's state (a Decider); behind the guard its levels
    # stay at or above fixed beta's energy on the light hold.
    from agents.arbiter import arbiter_decider
    from agents.guard import guarded_decisions

    def top(obs: np.ndarray) -> np.ndarray:
        return np.full(obs.shape[0], TOP, np.int64)

    fixed = plan_kj(D3, LIGHT_HOLD, controller_plan(D3, LIGHT_HOLD, FixedBeta(D3)))
    guarded = guarded_decisions(D3, LIGHT_HOLD, arbiter_decider(D3, LIGHT_HOLD, top))
    assert plan_kj(D3, LIGHT_HOLD, guarded) >= fixed
    assert np.all(np.abs(np.diff(np.r_[0, guarded])) <= 3)  # the rate limit holds


def test_guard_never_reads_the_future_pedal() -> None:
    # Two drivers who do the same for 2 s, then one eases off and the other presses on to
    # 40 mm. The guarded controller brakes the rear axle only, which fixed beta beats as
    # soon as braking is hard. Decisions at stages 0..4 (t <= 2 s) see the pedal up to 2 s
    # only; the one at 2.5 s is the first to know which driver it has.
    t = np.array([0.0, 1.0, 2.0, 3.0, 5.0])
    a = Profile("a", t, np.array([0.0, 10.0, 20.0, 2.0, 2.0]), v0_mps=25.0, mu=0.7)
    b = Profile("b", t, np.array([0.0, 10.0, 20.0, 40.0, 40.0]), v0_mps=25.0, mu=0.7)
    plan_a, plan_b = (guarded_plan(FREE, a, _all_rear), guarded_plan(FREE, b, _all_rear))
    np.testing.assert_array_equal(plan_a[:5], plan_b[:5])
    assert plan_a[5] != plan_b[5]


def test_safe_choice_by_hand() -> None:
    levels = np.arange(10, 15)  # fallback (fixed beta) 10, the controller wants 14
    gain = np.array([[0.0, 2.0, 1.0, 3.0, -5.0],   # scenario 1
                     [0.0, 1.0, -3.0, 0.0, 9.0]])  # scenario 2
    # worst gains: 0, 1, -3, 0, -5. With a lead of 4 J and factor 1.1: 14 needs 5.5 J
    # (unsafe), 13 loses nothing (safe, and gains in scenario 1): 13 is applied.
    assert levels[_safe_choice(levels, gain, 4.0, 14, 10, 1.1)] == 13
    # without a lead only 10, 11 and 13 are safe; nearest to 14 is 13
    assert levels[_safe_choice(levels, gain, 0.0, 14, 10, 1.1)] == 13
    # a deviation that can gain nothing in any scenario is not taken, even if safe
    useless = gain.copy()
    useless[:, 3] = 0.0
    assert levels[_safe_choice(levels, useless, 0.0, 14, 10, 1.1)] == 11
    # a lead of 5 J covers 14's worst loss of 5 J with factor 1, not with 1.1
    assert levels[_safe_choice(levels, gain, 5.0, 14, 10, 1.0)] == 14
    assert levels[_safe_choice(levels, gain, 5.0, 14, 10, 1.1)] == 13
    # behind by 1 J: fixed beta's level (worst gain 0) would stay 1 J behind, so a level
    # no worse than that in the worst case is safe too: 13 (worst gain 0 J)
    assert levels[_safe_choice(levels, gain, -1.0, 14, 10, 1.1)] == 13
    # roles swapped (fixed beta 14, the controller wants 10), behind by 2 J: fixed beta's
    # floor is -2 J; 11 (worst gain 0) and 13 (+1 J) reach it, 10 and 12 do not
    assert levels[_safe_choice(levels, gain[:, ::-1], -2.0, 10, 14, 1.1)] == 11
    # once the wheels differ from the shadow's, fixed beta's level itself may lose a
    # fraction of a joule: a bet that loses no more than that is not vetoed for it
    micro = np.array([[-2e-4, -1.9e-4, 5e3], [0.0, 10.0, 1e4]])
    assert _safe_choice(np.arange(1, 4), micro, 0.0, 3, 1, 1.1) == 2


def test_scenario_ends_by_hand() -> None:
    obs = np.zeros(K.N_OBS, np.float32)
    obs[[K.OBS_PEDAL, K.OBS_PEDAL_RATE]] = [10.0, 30.0]
    ends = scenario_ends_mm(obs, 0.5)
    np.testing.assert_allclose(ends[:2], [10.0, 25.0])  # held; continued at 30 mm/s
    np.testing.assert_allclose(ends[2:], PEDAL_ENDS_MM)
    assert PEDAL_ENDS_MM[0] == 0.0 and PEDAL_ENDS_MM[-1] == 80.0
    obs[K.OBS_PEDAL_RATE] = 500.0
    assert scenario_ends_mm(obs, 0.5)[1] == 80.0  # clamped to the stroke


def test_guard_rejects_bad_input_and_runs_under_a_rate_limit(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="loss_factor"):
        guarded_plan(FREE, LOSING[0], _max_front, loss_factor=0.9)
    with pytest.raises(ValueError,
                       match=r"controller at t = .* of 'low_mu': level 225 outside \[0, 224\]"):
        guarded_plan(D3, LOSING[0], lambda obs: TOP + 1)
    from train.evaluate import evaluate

    path = tmp_path / "p.json"
    save_profiles(path, [LOSING[1]])
    for limit in (3, None):
        results = evaluate(path, ["fixed_beta", "max_front_guarded"], tmp_path / f"o{limit}",
                           env=EnvConfig(max_level_step=limit), figures=False,
                           log=lambda _: None)
        runs = results["profiles"][0]["agents"]
        assert runs["max_front_guarded"]["battery_kj"] >= runs["fixed_beta"]["battery_kj"]
        assert json.loads((tmp_path / f"o{limit}" / "results.json").read_text())["summary"]


def test_guarded_agent_replays_the_guarded_plan() -> None:
    agent = make_agent("max_front_guarded")
    assert isinstance(agent, GuardedAgent) and agent.meta is None
    env = RegenBrakingEnv(max_level_step=None)
    run, _ = run_episode(env, LOSING[0], agent)
    assert run["levels"] == guarded_plan(FREE, LOSING[0], _max_front).tolist()
    with pytest.raises(ValueError, match="'bc'.*--models"):
        make_agent("bc_guarded")
