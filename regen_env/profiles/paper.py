"""The paper's three braking scenarios, at 28 m/s over 10 s (section "Simulation Study")."""

from __future__ import annotations

import numbers

import numpy as np

from regen_env.profiles.profile import Profile

PAPER_V0_MPS = 28.0
"""Initial speed of the paper's scenarios [m/s]."""
SCENARIO_1_T_S, SCENARIO_1_PEDAL_MM = (0.0, 10.0), (0.0, 30.0)
"""Scenario 1: slow press from 0 to 30 mm spread over the whole 10 s (3 mm/s)."""
SCENARIO_2_T_S, SCENARIO_2_PEDAL_MM = (0.0, 6.0, 10.0), (0.0, 30.0, 30.0)
"""Scenario 2: faster press to 30 mm (5 mm/s), held constant after the 6th second."""
SCENARIO_3_T_S, SCENARIO_3_PEDAL_MM = (0.0, 3.0, 5.0, 8.0, 10.0), (0.0, 30.0, 0.0, 30.0, 0.0)
"""Scenario 3: press (3 s) and release (2 s) twice; pressing takes longer than releasing."""

PAPER_SCENARIOS: dict[int, tuple[tuple[float, ...], tuple[float, ...]]] = {
    1: (SCENARIO_1_T_S, SCENARIO_1_PEDAL_MM),
    2: (SCENARIO_2_T_S, SCENARIO_2_PEDAL_MM),
    3: (SCENARIO_3_T_S, SCENARIO_3_PEDAL_MM),
}
"""Breakpoints (t_s, pedal_mm) of the paper's three scenarios, keyed by scenario number."""


def paper_profile(scenario: int) -> Profile:
    """Return one of the paper's scenarios at v0 = 28 m/s over 10 s.

    Breakpoints (t [s] -> stroke [mm]): 1: (0, 10) -> (0, 30); 2: (0, 6, 10) -> (0, 30, 30);
    3: (0, 3, 5, 8, 10) -> (0, 30, 0, 30, 0). Friction and grade are left at the preset's
    defaults.

    Args:
        scenario: 1, 2 or 3.

    Returns:
        The profile named ``"paper_{scenario}"``.

    Raises:
        ValueError: ``scenario`` is not 1, 2 or 3.

    """
    if (
        isinstance(scenario, bool)
        or not isinstance(scenario, numbers.Integral)
        or int(scenario) not in PAPER_SCENARIOS
    ):
        raise ValueError(f"scenario must be one of {sorted(PAPER_SCENARIOS)}, got {scenario!r}")
    t_s, pedal_mm = PAPER_SCENARIOS[int(scenario)]
    return Profile(f"paper_{int(scenario)}", np.array(t_s), np.array(pedal_mm), v0_mps=PAPER_V0_MPS)
