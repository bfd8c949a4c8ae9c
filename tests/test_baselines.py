"""The baselines against the DP: none beats it (or the DP says where it is not the optimum),
greedy is the DP where the trajectory does not depend on the split, and the predictive
baseline is causal and greedy where its forecast is exact."""

from __future__ import annotations

import numpy as np
import pytest
from dp_helpers import (
    N_PAPER,
    REPLAY_REL,
    _model,
    _rate_feasible,
    _replayed_j,
    _simulate_sequences,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dp_expert.baselines import (
    FixedBeta,
    IdealBeta,
    best_fixed_beta,
    controller_plan,
    fixed_beta_for,
    greedy_plan,
    n_stages,
    predictive_plan,
    rate_forecast,
)
from dp_expert.dp import DPSolver
from dp_expert.rollout import replay_outputs
from regen_env import kernel as K
from regen_env.profiles import FAMILIES, Profile, paper_profile, random_profile

# --- 5. no baseline beats the DP ------------------------------------------------------------


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), family=st.sampled_from(FAMILIES),
       max_step=st.sampled_from([3, None]))
def test_baselines_never_beat_the_dp(seed: int, family: str, max_step: int | None) -> None:
    model = _model(N_PAPER, max_step)
    rng = np.random.default_rng(seed)
    profile = random_profile(rng, family=family)
    result = DPSolver(model).solve(profile)
    dp_energy = _replayed_j(model, profile, result.plan)
    bound = dp_energy + REPLAY_REL * abs(dp_energy)

    plans = {
        "fixed_beta": controller_plan(model, profile, FixedBeta(model)),
        "ideal_beta": controller_plan(model, profile, IdealBeta(model)),
        "greedy": greedy_plan(model, profile),
        "best_fixed_beta": best_fixed_beta(model, profile)[1],
        "predictive": predictive_plan(model, profile),
    }
    for name, plan in plans.items():
        assert _rate_feasible(plan, max_step), name
        assert _replayed_j(model, profile, plan) <= bound, name

    # Random rate-feasible walks (or uniform levels without a limit), all in one batch.
    n_k = n_stages(model, profile)
    if max_step is None:
        walks = rng.integers(0, N_PAPER, (16, n_k))
    else:
        steps = rng.integers(-max_step, max_step + 1, (16, n_k))
        walks = np.clip(np.cumsum(steps, axis=1), 0, N_PAPER - 1)
        # Clipping a walk never lengthens a step, so every walk stays rate-feasible.
        assert all(_rate_feasible(w, max_step) for w in walks)
    energy = _simulate_sequences(model, profile, walks)
    assert np.all(energy <= bound)


def _curves(n: int, seed: int) -> list[Profile]:
    """Braking in a curve near the grip limit: v0 16-24 m/s, steer ramped to 0.03-0.08 rad
    with the pedal ramped to 18 mm, mu 0.3-1.0. Braking the rear axle there can make the
    car slide, which changes every later stage."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 8.0, 17)
    out = []
    for i in range(n):
        v0, steer, mu = rng.uniform(16, 24), rng.uniform(0.03, 0.08), rng.uniform(0.3, 1.0)
        ramp = np.clip(t / rng.uniform(1.0, 4.0), 0.0, 1.0)
        out.append(Profile(f"curve_{i}", t, 18.0 * ramp, v0_mps=v0, mu=mu,
                           steer_rad=steer * ramp))
    return out


@pytest.mark.parametrize("max_step", [3, None])
def test_dp_in_a_curve_is_at_or_above_every_rival_or_says_it_is_not(
        max_step: int | None) -> None:
    # The level-only DP assumes the trajectory barely depends on the split. In a curve it
    # does: without a rate limit, holding a middle level stored twice the DP's fixed point
    # on some of these. The solver now checks its fixed point against the constant levels
    # 0, N/2 and N - 1, restarts from a better one and reports it (dominated, not
    # converged); no baseline beats what it returns.
    model = _model(N_PAPER, max_step)
    solver = DPSolver(model)
    dominated = 0
    for profile in _curves(8, seed=0):
        result = solver.solve(profile)
        dp_j = _replayed_j(model, profile, result.plan)
        assert dp_j == pytest.approx(result.predicted_j, rel=1e-12)
        n_k = n_stages(model, profile)
        rivals = {f"const_{lvl}": controller_plan(model, profile, lambda obs, lvl=lvl: lvl)
                  for lvl in (0, N_PAPER // 2, N_PAPER - 1)}
        rivals |= {"fixed_beta": controller_plan(model, profile, FixedBeta(model)),
                   "ideal_beta": controller_plan(model, profile, IdealBeta(model)),
                   "greedy": greedy_plan(model, profile)}
        for name, plan in rivals.items():
            assert plan.shape == (n_k,)
            assert _replayed_j(model, profile, plan) <= dp_j * (1 + 1e-9), (profile.name, name)
        if result.dominated:
            dominated += 1
            assert not result.converged
    if max_step is None:
        assert dominated >= 4  # the check is what keeps the DP on top here
    else:
        assert dominated == 0  # the rate limit keeps the split from moving the car much


def test_evaluate_warns_where_the_dp_is_dominated() -> None:
    from train.evaluate import dp_warning

    def results(flags: list[bool]) -> dict:
        return {"profiles": [{"name": f"p{i}", "agents": {"dp": {"dp_dominated": flag}}}
                             for i, flag in enumerate(flags)]}

    assert dp_warning(results([False, False])) == ""
    warning = dp_warning(results([False, True, True]))
    assert "2 profile(s) (p1, p2)" in warning and "dp_dominated" in warning
    assert "and 2 more" in dp_warning(results([True] * 7))


@pytest.mark.parametrize("scenario", [1, 2, 3])
def test_dp_is_not_dominated_in_straight_line_braking(scenario: int) -> None:
    for max_step in (3, None):
        result = DPSolver(_model(N_PAPER, max_step)).solve(paper_profile(scenario))
        assert result.converged and not result.dominated


# --- 6. greedy is optimal when the trajectory does not depend on the split ----------------

STIFF = (("tire.long_stiffness_front_n", 1e9), ("tire.long_stiffness_rear_n", 1e9),
         ("vehicle.drag_coefficient", 0.0), ("vehicle.rolling_resistance_coeff", 0.0))


@pytest.mark.parametrize("scenario", [1, 2, 3])
def test_greedy_equals_dp_without_rate_limit_on_split_free_trajectory(scenario: int) -> None:
    # With rigid tires the wheels roll without slip, so the car's trajectory is fixed by the
    # total demanded torque alone and not by its front/rear split. Without a rate limit the
    # problem then separates into independent stages, and the per-stage best (greedy) is the
    # DP's optimum.
    model = _model(N_PAPER, None, STIFF)
    profile = paper_profile(scenario)
    result = DPSolver(model).solve(profile)
    assert result.converged
    greedy = greedy_plan(model, profile)
    dp_energy = _replayed_j(model, profile, result.plan)
    greedy_energy = _replayed_j(model, profile, greedy)
    if not np.array_equal(greedy, result.plan):
        # Plans may differ only at exact ties (e.g. stages where every level stores the
        # same energy); then the energies agree, and the DP's own rewards tie there.
        assert greedy_energy == pytest.approx(dp_energy, rel=1e-9)
        diff = np.flatnonzero(greedy != result.plan)
        r = result.stage_rewards_j
        np.testing.assert_allclose(r[diff, greedy[diff]], r[diff, result.plan[diff]],
                                   rtol=1e-9, atol=1e-6)
    assert greedy_energy == pytest.approx(dp_energy, rel=1e-9)



# --- 7. the predictive baseline is causal, and greedy where its forecast is exact ---------

@pytest.mark.parametrize("max_step", [3, None])
def test_predictive_plan_never_reads_the_future_pedal(max_step: int | None) -> None:
    # Two drivers who do the same for 2 s, then one eases off to a light brake and the other
    # stamps on the pedal. Decisions at stages 0..4 (t = 0, 0.5, ..., 2 s) see only the
    # pedal up to 2 s.
    model = _model(N_PAPER, max_step)
    t = np.array([0.0, 1.0, 2.0, 3.0, 5.0])
    a = Profile("a", t, np.array([0.0, 10.0, 20.0, 2.0, 2.0]), v0_mps=25.0)
    b = Profile("b", t, np.array([0.0, 10.0, 20.0, 60.0, 60.0]), v0_mps=25.0)
    plan_a, plan_b = predictive_plan(model, a), predictive_plan(model, b)
    np.testing.assert_array_equal(plan_a[:5], plan_b[:5])
    if max_step is None:  # it does react once the pedals differ (with D = 3 both ramp on)
        assert not np.array_equal(plan_a, plan_b)
    assert _rate_feasible(plan_a, max_step) and _rate_feasible(plan_b, max_step)


def test_rate_forecast_by_hand() -> None:
    obs = np.zeros(K.N_OBS, np.float32)
    obs[[K.OBS_T, K.OBS_PEDAL, K.OBS_PEDAL_RATE]] = [1.0, 10.0, 10.0]
    # 10 mm now, rising 10 mm/s -> 15 mm at 1.5 s
    t, x = rate_forecast(obs, 1.5)
    np.testing.assert_allclose(t, [1.0, 1.5])
    np.testing.assert_allclose(x, [10.0, 15.0])
    # a release forecast below zero is clamped at a released pedal, a press at 80 mm
    obs[K.OBS_PEDAL_RATE] = -30.0
    np.testing.assert_allclose(rate_forecast(obs, 1.5)[1], [10.0, 0.0])
    obs[K.OBS_PEDAL_RATE] = 200.0
    np.testing.assert_allclose(rate_forecast(obs, 1.5)[1], [10.0, 80.0])
    # the kernel's observation carries the backward difference the forecast extrapolates
    model = _model(N_PAPER, 3)
    ramp = Profile("ramp", np.array([0.0, 1.0, 2.0]), np.array([0.0, 10.0, 10.0]),
                   v0_mps=20.0)
    batch = model.new_batch(1, 3)
    model.load(batch, 0, ramp)
    model.observe(batch)
    for _ in range(2):
        model.step(batch)
    assert batch.obs[0, K.OBS_T] == pytest.approx(1.0)
    assert batch.obs[0, K.OBS_PEDAL_RATE] == pytest.approx(10.0)  # (10 - 5) mm / 0.5 s


@pytest.mark.parametrize("max_step", [3, None])
def test_predictive_equals_greedy_on_a_held_pedal(max_step: int | None) -> None:
    # A pedal held from t = 0: the rate forecast is the truth in every interval, so the
    # causal controller makes the greedy choice (with the same tie rule) at every stage.
    model = _model(N_PAPER, max_step)
    held = Profile("held", np.array([0.0, 6.0]), np.array([16.0, 16.0]), v0_mps=25.0)
    plan = predictive_plan(model, held)
    np.testing.assert_array_equal(plan, greedy_plan(model, held, prefer_high=True))
    if max_step is None:
        assert 0 < plan[0] < N_PAPER - 1  # an interior split, not a tie at the top
        # and it does not simply copy greedy: when a press starts, the pedal is still at 0
        # (every level ties: the top one), while greedy knows how far it will go
        press = Profile("press", np.array([0.0, 0.5, 6.0]), np.array([0.0, 25.0, 25.0]),
                        v0_mps=25.0)
        assert predictive_plan(model, press)[0] == N_PAPER - 1
        assert greedy_plan(model, press, prefer_high=True)[0] < N_PAPER - 1


def test_plans_and_controller_levels_the_env_would_refuse_are_refused() -> None:
    # From a user's probe: a plan of 99s was clipped to the grid, -5 to 0, 2.6 truncated to
    # 2, a plan longer than the profile cut, a controller's 99 or 2.5 applied, an
    # initial_plan of floats truncated, and a controller of a 7-level model drove an
    # 11-level one to level 6 of 10 at most.
    from dp_expert.rollout import controller_plan, replay
    from regen_env.model import VehicleModel
    from regen_env.params import get_preset

    model = VehicleModel(get_preset("paper"), 11, 2)
    prof = paper_profile(2)
    n_k = 20
    for plan, message in ((np.full(n_k, 99), r"plans: level 99 \(plan 0, stage 0\) outside "
                                             r"\[0, 10\]"),
                          (np.full(n_k, -5), r"plans: level -5 \(plan 0, stage 0\)"),
                          (np.full(n_k, 2.6), "plans: must be integer levels, got dtype "
                                              "float64"),
                          (np.full(50, 3), r"plans: need shape \(P, L\), a level for each of "
                                           r"the first L <= 20")):
        with pytest.raises(ValueError, match=message):
            replay(model, prof, plan)
    assert replay(model, prof, np.full(5, 3))[1].shape == (5,)  # a prefix: its stages
    for level, message in ((99, "level 99 outside"), (2.5, "must be an integer level")):
        with pytest.raises(ValueError, match=f"controller at t = 0.00 s of 'paper_2': "
                                             f"{message}"):
            controller_plan(model, prof, lambda obs, level=level: level)
    with pytest.raises(ValueError, match="plans: must be integer levels"):
        DPSolver(model).solve(prof, initial_plan=np.full(n_k, 2.6))
    with pytest.raises(ValueError, match=r"controller: built for another model \(7 levels"):
        controller_plan(model, prof, FixedBeta(VehicleModel(get_preset("paper"), 7, 2), 1.0))
    with pytest.raises(ValueError, match="betas: none given"):
        best_fixed_beta(model, prof, betas=[])


FRONT_HEAVY = (("vehicle.cg_to_front_axle_m", 1.0), ("vehicle.cg_to_rear_axle_m", 1.6))
"""Weight forward: beta_min at z = 0.35 is (1.6 + 0.35 h) / 2.6, above the paper's 0.6."""


@pytest.mark.parametrize(("overrides", "expected"), [
    ((), 0.6),  # (l_r + 0.35 h) / L = 0.597 for the paper's car
    (FRONT_HEAVY, 0.7),
    ((("vehicle.cg_to_front_axle_m", 1.6), ("vehicle.cg_to_rear_axle_m", 1.0)), 0.5),
])
def test_the_fixed_beta_is_the_cars_smallest_sweep_value_meeting_eq_9(overrides, expected):
    vehicle = _model(N_PAPER, 3, overrides).preset.vehicle
    need = (vehicle.cg_to_rear_axle_m + 0.35 * vehicle.cg_height_m) / vehicle.wheelbase_m
    assert fixed_beta_for(vehicle) == expected
    assert expected - 0.05 < need <= expected  # by hand: the next step down misses it
    assert FixedBeta(_model(N_PAPER, 3, overrides)).beta == expected


def test_the_cars_fixed_beta_spares_the_friction_a_fixed_0_6_spends():
    # on a front-heavy car 0.6 sits below eq. 9's band: the allocator tops the front up
    # with friction, and the baseline throws energy away that the car's own beta stores
    model = _model(N_PAPER, None, FRONT_HEAVY)
    prof = paper_profile(1)
    friction = K.O_LEDGER + K.LEDGER_KEYS.index("friction_kj")
    battery, spent = {}, {}
    for beta in (None, 0.6):
        plan = controller_plan(model, prof, FixedBeta(model, beta))
        battery[beta] = _replayed_j(model, prof, plan)
        spent[beta] = replay_outputs(model, prof, plan)[1][-1, friction]  # cumulative [kJ]
    assert spent[None] < 0.2 * spent[0.6]
    assert battery[None] > 1.01 * battery[0.6]
