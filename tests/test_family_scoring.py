"""Evaluation by family: grouping rule and per-family numbers against a hand aggregation."""

from __future__ import annotations

import numpy as np
import pytest

from regen_env.profiles import Profile
from train.scoring import family_summary, family_table, profile_family


def _profile(name: str, family: str | None = None) -> Profile:
    return Profile(name, np.array([0.0, 1.0]), np.array([0.0, 5.0]), family=family)


@pytest.mark.parametrize(
    ("name", "family", "expected"),
    [("staircase_03", None, "staircase"), ("taps-7", None, "taps"), ("udds12", None, "udds"),
     ("city_stop", None, "city_stop"), ("random_3000_4", "taps", "taps"), ("7", None, "7")],
)
def test_profile_family_field_then_name_prefix(name, family, expected):
    assert profile_family(_profile(name, family)) == expected


def _entry(name: str, family: str, **kj: float) -> dict:
    return {"name": name, "family": family,
            "agents": {a: {"battery_kj": v, "friction_kj": 0.0, "ledger": {}, "levels": [0]}
                       for a, v in kj.items()}}


def test_family_summary_equals_the_hand_aggregation():
    entries = [_entry("a_0", "a", dp=10.0, fixed_beta=8.0, x=9.0),
               _entry("a_1", "a", dp=20.0, fixed_beta=18.0, x=17.0),
               _entry("b_0", "b", dp=40.0, fixed_beta=30.0, x=40.0)]
    fam = family_summary(entries)
    assert list(fam) == ["a", "b"]
    # a: 90 % and 85 % of the DP; profile a_1 (17 < 18) is below fixed beta.
    assert fam["a"]["x"] == {"n_profiles": 2, "pct_of_dp_mean": pytest.approx(87.5),
                             "pct_of_dp_min": pytest.approx(85.0), "worst_profile": "a_1",
                             "below_fixed_beta": 1}
    assert fam["a"]["fixed_beta"]["pct_of_dp_mean"] == pytest.approx((80.0 + 90.0) / 2)
    assert fam["b"]["x"]["pct_of_dp_min"] == pytest.approx(100.0)
    assert fam["b"]["fixed_beta"]["below_fixed_beta"] == 0
    rows = {r.split()[0]: r.split() for r in family_table(fam).splitlines()}
    assert rows["a"] == ["a", "2", "85.00/80.00", "87.50/85.00"]


def test_family_summary_needs_the_dp_everywhere():
    entries = [_entry("a_0", "a", dp=10.0, x=9.0), _entry("a_1", "a", x=9.0)]
    assert family_summary(entries) == {}
    assert family_table({}) == ""
