"""stable-baselines3 adapter for the batched simulator (needs the ``train`` extra).

SB3 does not accept Gymnasium vector envs: it has its own ``VecEnv`` API (4-tuple ``step``,
same-step autoreset with ``terminal_observation`` in the info of a finished env, reset infos
in ``reset_infos``). :class:`RegenBrakingSB3VecEnv` gives SB3 that API on top of
:class:`regen_env.vector_env.RegenBrakingVectorEnv`, so PPO trains on one kernel call per
step::

    from stable_baselines3 import PPO
    from regen_env.sb3 import RegenBrakingSB3VecEnv
    venv = RegenBrakingSB3VecEnv(num_envs=64, profile="random", seed=0)
    PPO("MlpPolicy", venv).learn(10_000)

Per-env infos stay empty dicts except for finished envs, which carry
``terminal_observation``, ``TimeLimit.truncated``, ``episode_battery_kj``, ``ledger`` and
``episode`` (``{"r": return, "l": steps, "t": seconds since the env was built}``, as
SB3's ``Monitor`` writes it, and ``env_is_wrapped(Monitor)`` says so), so SB3 logs
``rollout/ep_rew_mean`` and ``evaluate_policy`` works without a ``VecMonitor`` (one on top
writes the same values, and SB3 warns that a Monitor is there already).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from regen_env import kernel as K
from regen_env.env_input import RESET_MASK
from regen_env.info import ledger_dict
from regen_env.vector_env import RegenBrakingVectorEnv


class RegenBrakingSB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over the native batched env.

    Args:
        num_envs: number of cars.
        seed: seed of the sub-envs' profile generators (sub-env i uses seed + i).
        **env_kwargs: keyword arguments of ``RegenBraking-v0`` (preset, profile, ...).
    """

    def __init__(self, num_envs: int, seed: int | None = None, **env_kwargs: Any) -> None:
        """Build the batched env and the SB3 spaces."""
        self.venv = RegenBrakingVectorEnv(num_envs=num_envs, **env_kwargs)
        super().__init__(num_envs, self.venv.single_observation_space,
                         self.venv.single_action_space)
        self._seed = seed
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(num_envs)
        self._battery_kj = np.zeros(num_envs)
        self._lengths = np.zeros(num_envs, np.int64)
        self._t_start = time.time()
        self._started = False

    def reset(self) -> np.ndarray:
        """Reset every car, with the seeds and options SB3 set, each used once.

        Seeds come from ``seed()`` (or the constructor), options from ``set_options()``,
        as SB3's ``DummyVecEnv`` uses them.

        Raises:
            ValueError: for options that differ between cars (the batched env resets all
                cars with one options dict), a ``reset_mask`` (SB3's reset resets every
                car), or options that the env refuses.
        """
        seed = self._seeds[0] if any(s is not None for s in self._seeds) else self._seed
        options = [dict(o) for o in self._options]
        if any(o != options[0] for o in options):
            raise ValueError("set_options: the batched env takes one options dict for every "
                             "car; got different ones")
        if RESET_MASK in options[0]:
            raise ValueError("set_options: reset_mask: SB3's reset() resets every car")
        obs, _ = self.venv.reset(seed=seed, options=options[0] or None)
        self._seed = None
        self._started = True
        self._reset_seeds()
        self._reset_options()
        self._returns[:] = 0.0
        self._battery_kj[:] = 0.0
        self._lengths[:] = 0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions for ``step_wait``."""
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        """Advance all cars; finished ones are reset at once (SB3's same-step autoreset).

        Raises:
            ValueError: for actions that are not one level per car (shape (num_envs,) or
                (num_envs, 1)), or, Box, not one number per car.
            gymnasium.error.ResetNeeded: before the first ``reset()``.
        """
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        actions = np.asarray(self._actions)
        if self.venv.action_type == "discrete" and actions.shape == (self.num_envs, 1):
            actions = actions[:, 0]  # a column of levels, as some SB3 code passes them
        levels = self.venv.levels(actions)  # any other shape is refused, naming it
        rewards, terminated, truncated = self.venv.advance(levels)
        self._returns += rewards
        self._battery_kj += self.venv._batch.out[:, K.O_BATT] * 1e-3
        self._lengths += 1
        dones = terminated | truncated
        obs = self.venv.observations
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        done_idx = np.flatnonzero(dones)
        if done_idx.size:
            ledgers = ledger_dict(self.venv._batch.out[done_idx, K.O_LEDGER:])
            for j, i in enumerate(done_idx):
                infos[i] = {"terminal_observation": obs[i].copy(),
                            "TimeLimit.truncated": bool(truncated[i]),
                            "episode_battery_kj": float(self._battery_kj[i]),
                            # as SB3's Monitor reports it: return, length, wall time [s]
                            "episode": {"r": float(self._returns[i]),
                                        "l": int(self._lengths[i]),
                                        "t": round(time.time() - self._t_start, 6)},
                            "ledger": _pick(ledgers, j)}
            self.venv.load_rows(done_idx)
            self.venv.model.observe(self.venv._batch)
            obs = self.venv.observations
            self._returns[done_idx] = 0.0
            self._battery_kj[done_idx] = 0.0
            self._lengths[done_idx] = 0
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        """Nothing to release."""

    def action_masks(self) -> np.ndarray:
        """Rate-feasible levels per car (for sb3-contrib's MaskablePPO)."""
        return self.venv.action_masks()

    # --- attribute plumbing SB3 expects ---------------------------------------------------
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute of the batched env, repeated per selected sub-env."""
        return [getattr(self.venv, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the batched env (shared by all sub-envs)."""
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method per sub-env; ``action_masks`` gives each sub-env's own mask."""
        idx = list(self._indices(indices))
        if method_name == "action_masks":
            masks = self.venv.action_masks()
            return [masks[i] for i in idx]
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """Whether each car is wrapped in ``wrapper_class``, as if by SB3's ``Monitor``.

        Each car writes the ``episode`` info a Monitor would, so it counts as wrapped in
        Monitor and in its bases (``gym.Wrapper``), as ``DummyVecEnv`` answers for a
        Monitor-wrapped env: ``evaluate_policy`` then reads the episodes' returns from it
        (unchanged by a ``VecNormalize`` on top) and does not warn that no Monitor is there.
        """
        wrapped = isinstance(wrapper_class, type) and issubclass(Monitor, wrapper_class)
        return [wrapped for _ in self._indices(indices)]

    def _indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)


def _pick(ledger: dict, j: int) -> dict:
    """Entry j of a batched ledger dict, as floats."""
    out: dict = {k: float(v[j]) for k, v in ledger.items() if k != "detail"}
    out["detail"] = {k: float(v[j]) for k, v in ledger["detail"].items()}
    return out


__all__: Sequence[str] = ["RegenBrakingSB3VecEnv"]
