"""A road whose friction changes within a profile (``Profile.mu_points``, family ``ice_patch``).

Hand values at the grip limit on the patch, causality (what lies ahead on the road does not
change the past), the constant case bit for bit, the observation, forecasts that hold the
present road, files, and the family's documented distribution.
"""

from __future__ import annotations

import numpy as np
import pytest
from physics_helpers import (
    NO_RESISTANCE,
    PAPER,
    SINKS,
    TOP,
    assert_ledger_closes,
    model_for,
    profile,
    run_episode,
)

from regen_env import kernel as K
from regen_env.profiles import (
    Profile,
    RandomProfileConfig,
    load_profiles,
    random_profile,
    save_profiles,
)
from regen_env.profiles.families import ICE_PATCH

T = np.round(np.arange(0.0, 8.01, 0.1), 10)
PRESS = np.where(T < 0.5, 0.0, 30.0)  # 30 mm (z = 0.40) from 0.5 s: above what ice gives
ON_ICE = (T >= 3.0) & (T < 6.0)
MU_DRY, MU_ICE = 0.9, 0.15


def ice(**kw) -> Profile:
    return profile("ice", T, PRESS, v0_mps=25.0, mu_points=np.where(ON_ICE, MU_ICE, MU_DRY), **kw)


def decelerations(ep) -> np.ndarray:
    v = np.r_[ep.state[0, 0, K.S_VX], ep.out[:, 0, K.O_SPEED]]
    return -np.diff(v) / 0.5


def test_on_the_patch_the_car_brakes_at_what_the_abs_takes_of_the_ice():
    # Without drag and rolling resistance, a demand above the ice's grip is limited to the
    # share vehicle.abs_adhesion_use of mu g (components.allocation_bounds); on dry road
    # the 30 mm press is met: z g.
    model = model_for(NO_RESISTANCE, None)
    ep = run_episode(model, [ice()], commands=TOP, max_steps=16)
    dec = decelerations(ep)
    use = PAPER.vehicle.abs_adhesion_use
    on_ice = dec[7:11]  # intervals 3.5-5.5 s: wholly on the patch
    assert on_ice == pytest.approx(use * MU_ICE * 9.81, rel=0.02)
    z = K.braking_intensity(30.0)
    assert dec[2:5] == pytest.approx(z * 9.81, rel=0.02)  # before the patch
    assert dec[13:15] == pytest.approx(z * 9.81, rel=0.02)  # after it
    assert_ledger_closes(ep.ledger())


def test_a_constant_mu_points_row_is_the_scalar_mu_bit_for_bit():
    model = model_for({}, 3)
    const = profile("c", T, PRESS, v0_mps=25.0, mu_points=np.full(T.size, 0.7))
    scalar = profile("c", T, PRESS, v0_mps=25.0, mu=0.7)
    a = run_episode(model, [const], commands=np.arange(0, 225, 11), max_steps=16)
    b = run_episode(model, [scalar], commands=np.arange(0, 225, 11), max_steps=16)
    np.testing.assert_array_equal(a.state[..., :K.S_DONE], b.state[..., :K.S_DONE])
    np.testing.assert_array_equal(a.out, b.out)
    np.testing.assert_array_equal(a.obs, b.obs)


def test_the_road_ahead_does_not_change_the_past():
    # The patch's first edge runs from the 2.9 s breakpoint to the 3.0 s one: every
    # interval that ends by 2.9 s is the dry road's to the bit, and later ones differ.
    model = model_for({}, 3)
    dry = profile("ice", T, PRESS, v0_mps=25.0, mu_points=np.full(T.size, MU_DRY))
    a = run_episode(model, [ice()], commands=TOP, max_steps=16)
    b = run_episode(model, [dry], commands=TOP, max_steps=16)
    np.testing.assert_array_equal(a.out[:5], b.out[:5])  # intervals ending at 0.5 ... 2.5 s
    assert not np.array_equal(a.out[6], b.out[6])


def test_the_observation_reports_the_present_mu():
    ep = run_episode(model_for({}, None), [ice()], commands=TOP, max_steps=16)
    t_obs = ep.obs[:, 0, K.OBS_T].astype(float)
    expected = np.interp(t_obs, T, np.where(ON_ICE, MU_ICE, MU_DRY))
    np.testing.assert_allclose(ep.obs[:, 0, K.OBS_MU], expected, rtol=1e-6)
    assert set(np.round(ep.obs[:, 0, K.OBS_MU].astype(float), 6)) >= {MU_DRY, MU_ICE}


def test_the_ledger_closes_and_no_sink_decreases_across_the_patch():
    model = model_for({}, None)
    rng = np.random.default_rng(5)
    ep = run_episode(model, [ice(), ice(steer_rad=np.full(T.size, 0.03))],
                     commands=rng.integers(0, 225, (20, 2)), max_steps=20)
    for k in range(ep.out.shape[0]):
        assert_ledger_closes(ep.ledger(k))
    for key in SINKS:
        series = np.array([ep.ledger(k)[key] for k in range(ep.out.shape[0])])
        assert np.all(np.diff(series, axis=0) >= -1e-9), key


def test_a_forecast_holds_the_road_the_car_is_on():
    # A fork for a hypothetical pedal knows the present mu, not the patch ahead (causal).
    model = model_for({}, None)
    ep = run_episode(model, [ice()], commands=TOP, max_steps=5)  # at 2.5 s: dry, ice ahead
    now = float(ep.state[-1, 0, K.S_T])
    pedal = (np.array([now, now + 3.0]), np.array([30.0, 30.0]))  # it ends on the patch
    batch = model.fork(ice(), ep.state[-1], ep.applied[-1], pedal)
    assert batch.params[0, K.P_MU] == MU_DRY and batch.params[0, K.P_MU_VARIES] == 0.0
    for _ in range(8):
        model.step(batch)
        assert batch.obs[0, K.OBS_MU] == pytest.approx(MU_DRY)
    held = profile("held", T, PRESS, v0_mps=25.0, mu=MU_DRY)
    dry_fork = model.fork(held, ep.state[-1], ep.applied[-1], pedal)
    for _ in range(8):
        model.step(dry_fork)
    np.testing.assert_array_equal(batch.state, dry_fork.state)


@pytest.mark.parametrize(("kw", "match"), [
    ({"mu_points": [0.8, 0.8]}, "mu_points has length 2 but t_s has length 3"),
    ({"mu_points": [0.8, 0.0, 0.8]}, r"0 < mu_points <= 1.5 \(mu_points\[1\]=0.0\)"),
    ({"mu_points": [0.8, 1.6, 0.8]}, r"mu_points\[1\]=1.6"),
    ({"mu_points": [0.8, np.nan, 0.8]}, "mu_points must be finite"),
    ({"mu_points": [0.8, 0.2, 0.2], "mu": 0.5}, r"must equal mu_points\[0\]"),
])
def test_bad_mu_points_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        Profile("p", np.array([0.0, 1.0, 2.0]), np.array([0.0, 10.0, 10.0]), **kw)


def test_mu_is_mu_points_first_and_files_round_trip(tmp_path):
    prof = Profile("p", np.array([0.0, 1.0, 2.0]), np.array([0.0, 10.0, 10.0]),
                   mu_points=[0.8, 0.2, 0.2])
    assert prof.mu == 0.8 and not prof.mu_points.flags.writeable
    save_profiles(tmp_path / "p.json", [prof])
    assert load_profiles(tmp_path / "p.json") == [prof]
    (tmp_path / "p.csv").write_text("t_s,pedal_mm,mu_points\n0,0,0.8\n1,10,0.2\n2,10,0.2\n")
    assert load_profiles(tmp_path / "p.csv")[0].mu_points.tolist() == [0.8, 0.2, 0.2]


def test_ice_patch_family_draws_its_documented_patch():
    starts, lengths, mus = [], [], []
    config = RandomProfileConfig(noise_mm=0.0)
    for seed in range(300):
        prof = random_profile(np.random.default_rng(seed), config, family="ice_patch")
        t, mu = prof.t_s, prof.mu_points
        assert mu is not None and prof.mu == mu[0]
        lo, hi = config.mu
        assert lo <= prof.mu <= hi
        on = np.flatnonzero(mu != prof.mu)
        # one patch: a contiguous run of samples at one mu in ICE_PATCH.mu
        assert on.size and np.all(np.diff(on) == 1), prof.name
        assert np.unique(mu[on]).size == 1
        assert ICE_PATCH.mu[0] <= mu[on[0]] <= ICE_PATCH.mu[1]
        dt = t[1] - t[0]
        starts.append((t[on[0]] - dt / 2) / t[-1])  # the edge lies in (t[on-1], t[on]]
        mus.append(mu[on[0]])
        if on[-1] < t.size - 1:  # a patch that ends inside the profile
            lengths.append(t[on[-1] + 1] - t[on[0]])
        assert np.all(np.isfinite(prof.pedal_mm))
    starts, lengths, mus = np.array(starts), np.array(lengths), np.array(mus)
    f_lo, f_hi = ICE_PATCH.start_fraction
    assert starts.min() >= f_lo - 0.02 and starts.max() <= f_hi + 0.02
    assert abs(starts.mean() - (f_lo + f_hi) / 2) <= 4 * (f_hi - f_lo) / np.sqrt(12 * 300) + 0.01
    l_lo, l_hi = ICE_PATCH.length_s
    assert lengths.min() >= l_lo - 0.11 and lengths.max() <= l_hi + 0.11
    assert lengths.size > 200 and abs(lengths.mean() - (l_lo + l_hi) / 2) <= 0.25
    m_lo, m_hi = ICE_PATCH.mu
    assert abs(mus.mean() - (m_lo + m_hi) / 2) <= 4 * (m_hi - m_lo) / np.sqrt(12 * 300)
