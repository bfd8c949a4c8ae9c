"""The stable-baselines3 adapter: PPO and MaskablePPO train on it, masks reach the
policy, VecMonitor wraps it."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from env_helpers import (
    EMERGENCY,
    N_LEVELS,
    TOP,
)

from regen_env.sb3 import RegenBrakingSB3VecEnv

# --- 11. stable-baselines3 ----------------------------------------------------------------


def test_ppo_learns_a_few_steps_on_the_adapter():
    from stable_baselines3 import PPO

    venv = RegenBrakingSB3VecEnv(4, seed=0, profile="random")
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, device="cpu", seed=0)
    model.learn(64)
    assert model.num_timesteps >= 64
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (4,) and np.all((action >= 0) & (action < N_LEVELS))


class _MaskCheckingVecEnv(RegenBrakingSB3VecEnv):
    """Records whether every action given to step() was allowed by the current masks."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.checked = 0
        self.violations = 0

    def step_async(self, actions: np.ndarray) -> None:
        masks = self.action_masks()
        acts = np.asarray(actions).reshape(-1)
        self.violations += int((~masks[np.arange(self.num_envs), acts]).sum())
        self.checked += 1
        super().step_async(actions)


def test_maskable_ppo_respects_masks_from_env_method():
    from sb3_contrib import MaskablePPO
    from sb3_contrib.common.maskable.utils import get_action_masks

    venv = _MaskCheckingVecEnv(4, seed=0, profile="random")
    venv.reset()
    venv.step(np.array([TOP, 0, 10, 2]))
    assert venv.violations == 2  # the checker sees commands outside the band (TOP and 10)
    venv.checked = venv.violations = 0
    masks = venv.action_masks()
    assert masks.shape == (4, N_LEVELS)
    np.testing.assert_array_equal(np.stack(venv.env_method("action_masks")), masks)
    np.testing.assert_array_equal(get_action_masks(venv), masks)
    np.testing.assert_array_equal(venv.env_method("action_masks", indices=[2])[0], masks[2])
    assert not np.array_equal(masks[0], masks[1])
    model = MaskablePPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1,
                        device="cpu", seed=0)
    model.learn(64)
    assert model.num_timesteps >= 64
    assert venv.checked >= 16
    assert venv.violations == 0  # an unmasked policy over 225 levels would hit ~97 % outside


def test_vec_monitor_wraps_the_adapter():
    from stable_baselines3.common.vec_env import VecMonitor

    with pytest.warns(UserWarning, match="already wrapped with a `Monitor`"):
        venv = VecMonitor(RegenBrakingSB3VecEnv(2, seed=0, profile=EMERGENCY))
    venv.reset()
    lengths = np.zeros(2, int)
    episodes = []
    for _ in range(10):
        _, _, dones, infos = venv.step(np.array([TOP, 0]))
        lengths += 1
        for i in np.flatnonzero(dones):
            ep = infos[i]["episode"]
            assert ep["l"] == lengths[i]
            assert ep["r"] == pytest.approx(infos[i]["episode_battery_kj"], rel=1e-5)
            assert ep["r"] == pytest.approx(infos[i]["ledger"]["battery_kj"], rel=1e-5)
            episodes.append(ep)
            lengths[i] = 0
    assert len(episodes) >= 4


def test_evaluate_policy_reads_the_adapters_monitor_episodes():
    # the adapter writes Monitor's `episode` info and says so: evaluate_policy then takes
    # each episode's return from it (not from the rewards a VecNormalize on top scales) and
    # does not warn that no Monitor is there
    import warnings

    import gymnasium as gym
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import VecNormalize

    class Top:
        def predict(self, obs: np.ndarray, **_: Any) -> tuple[np.ndarray, None]:
            return np.full(obs.shape[0], TOP), None

    venv = RegenBrakingSB3VecEnv(2, seed=0, profile=EMERGENCY)
    assert venv.env_is_wrapped(Monitor) == [True, True]
    assert venv.env_is_wrapped(gym.Wrapper) == [True, True]  # as DummyVecEnv([Monitor])
    assert venv.env_is_wrapped(gym.wrappers.TimeLimit) == [False, False]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plain, _ = evaluate_policy(Top(), venv, n_eval_episodes=2)
        scaled, _ = evaluate_policy(Top(), VecNormalize(RegenBrakingSB3VecEnv(
            2, seed=0, profile=EMERGENCY), norm_obs=False, gamma=0.5), n_eval_episodes=2)
    assert plain == scaled > 1.0  # kJ of the episode, not normalised rewards


def test_the_adapter_refuses_actions_that_are_not_one_level_per_car():
    import gymnasium as gym

    venv = RegenBrakingSB3VecEnv(2, seed=0, profile=EMERGENCY)
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.array([1, 2]))
    venv.reset()
    # before, the actions were reshaped to (2, -1) and column 0 kept: [1, 2, 3, 4] drove
    # levels 1 and 3
    for bad in (np.array([1, 2, 3, 4]), np.array([[2, TOP], [1, TOP]]), np.array([1])):
        with pytest.raises(ValueError, match=r"actions: expected 2 integer levels, got shape"):
            venv.step(bad)
    venv.step(np.array([[2], [1]]))  # a column of levels is one level per car
    np.testing.assert_array_equal(venv.venv._batch.applied, [2, 1])
