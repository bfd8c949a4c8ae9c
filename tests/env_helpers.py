"""Helpers of the env tests: the paper's level grid, edge-case profiles, episode runners."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from regen_env.env import RegenBrakingEnv

N_LEVELS = 225
TOP = N_LEVELS - 1
STOP_SPEED_MPS = 0.3  # preset "paper", sim.stop_speed_mps
LEDGER_KEYS = ("kinetic_kj", "potential_kj", "battery_kj", "battery_loss_kj", "motor_loss_kj",
               "friction_kj", "aero_kj", "rolling_kj", "tire_slip_kj")
SINK_KEYS = LEDGER_KEYS[2:]
ALLOCATION_KEYS = ("front_em_nm", "front_friction_nm", "rear_em_nm", "rear_friction_nm")
EMERGENCY = {"name": "emergency", "t_s": [0.0, 10.0], "pedal_mm": [60.0, 60.0], "v0_mps": 5.0}
"""A hard stop from 5 m/s: the car stops within about a second, long before the profile ends."""
EXTREME = {"name": "extreme", "t_s": [0.0, 0.1, 4.0], "pedal_mm": [0.0, 80.0, 80.0],
           "v0_mps": 60.0, "mu": 1.5, "grade_rad": -0.3, "load_kg": 500.0}
"""Every condition at its accepted limit: fastest, heaviest, steepest downhill, full stroke."""
ICY = {"name": "icy", "t_s": [0.0, 0.5, 6.0], "pedal_mm": [0.0, 70.0, 70.0],
       "v0_mps": 30.0, "mu": 0.1}
"""Hard braking on ice: without an ABS the wheels slip deep."""


def _step_all(env: gym.Env, actions: list[Any]) -> list[tuple]:
    """Step through the actions, recording (obs, reward, terminated, truncated, info)."""
    return [env.step(a) for a in actions]


def _assert_same(a: Any, b: Any, where: str = "") -> None:
    """Recursive exact equality of obs/info structures (dicts, arrays, scalars)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


def _random_episode(env: RegenBrakingEnv, rng: np.random.Generator, max_steps: int = 200,
                    **reset_kw: Any) -> tuple[np.ndarray, dict, list[tuple]]:
    obs, info = env.reset(**reset_kw)
    info = info | {"profile_name": env.unwrapped.profile.name}  # (not an info key: a str)
    steps = []
    for _ in range(max_steps):
        step = env.step(int(rng.integers(0, env.n_levels)))
        steps.append(step)
        if step[2] or step[3]:
            return obs, info, steps
    raise AssertionError(f"episode did not end within {max_steps} steps")


def _band(center: int, d: int, n: int = N_LEVELS) -> np.ndarray:
    """The levels within d of center: the mask a rate limit D = d gives."""
    return np.abs(np.arange(n) - center) <= d


def same_vector_infos(ours: dict, theirs: dict, where: str) -> None:
    """Exact equality of two vector infos: keys, `_key` masks, values and dtypes."""
    assert set(ours) == set(theirs), f"{where}: keys {sorted(set(ours) ^ set(theirs))}"
    for key, value in theirs.items():
        if isinstance(value, dict):
            same_vector_infos(ours[key], value, f"{where}.{key}")
        elif key == "final_obs":
            for a, b in zip(ours[key], value, strict=True):
                assert (a is None and b is None) or np.array_equal(a, b), where
        else:
            np.testing.assert_array_equal(ours[key], value, err_msg=f"{where}.{key}")
            assert np.asarray(ours[key]).dtype == np.asarray(value).dtype, f"{where}.{key}"
