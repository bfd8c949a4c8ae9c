"""Native batched env: every sub-env in one kernel call (no Python loop over cars).

:class:`RegenBrakingVectorEnv` is the ``gymnasium.make_vec`` entry point of
``regen_env/RegenBraking-v0``. It follows Gymnasium 1.x's vector API: ``autoreset_mode``
``NEXT_STEP`` (the default: the step after a sub-env ends resets it, its action ignored,
reward 0, no flags) or ``SAME_STEP`` (the ended sub-env is reset within the step; its last
observation and info are in ``infos["final_obs"]`` and ``infos["final_info"]``); reset and
step infos in Gymnasium's layout (one array per key with a ``_key`` mask,
:mod:`regen_env.vector_info`), equal to ``SyncVectorEnv``'s over the single env; a seed
sequence must have ``num_envs`` entries; ``step()`` before ``reset()`` raises. Gymnasium's
``make_vec`` refuses ``vector_kwargs`` for a vector entry point: pass ``autoreset_mode`` as
a keyword argument. ``max_episode_steps`` truncates each sub-env as Gymnasium's
``TimeLimit`` truncates the single env. The native env does not render: a ``render_mode``
is refused, naming ``vectorization_mode="sync"``, which renders every sub-env. Copies and
pickles keep each sub-env's generator. For stable-baselines3 use
:class:`regen_env.sb3.RegenBrakingSB3VecEnv`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, overload

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from regen_env import kernel as K
from regen_env.config import EnvConfig
from regen_env.env import observation_bounds
from regen_env.env_input import (
    RESET_MASK,
    RESET_OPTIONS,
    JsonSpec,
    box_to_level,
    check_autoreset_mode,
    check_max_steps,
    check_options,
    initial_level,
    is_int,
    reset_mask,
    seeds_per_env,
)
from regen_env.info import empty_interval, info_dict
from regen_env.levels import check_level_array, feasible_levels
from regen_env.profiles import DrawnRows, Profile, draw_rows, profile_source
from regen_env.profiles.draw import generator_pointers
from regen_env.vector_info import masked, merge

MIN_PROFILE_POINTS = 2
"""Initial width of the batch's profile buffer under random draws [breakpoints]: the first
draws widen it to what they need (``_fit``). A fixed profile's buffer is as wide as the
profile. Each car's rows are only as wide as its profiles, so the cars' profiles stay in
cache (a buffer of 512 points made a step on paper profile 1, 2 points, 10 % slower, and
its reset bursts copied 4 MB)."""


class RowProfiles(Sequence[Profile | None]):
    """The sub-envs' current profiles, a random draw built as a Profile when first read.

    A reset of random sub-envs only needs the draws' arrays (``VehicleModel.load_drawn``);
    building each Profile cost as much again as drawing it (docs/speed.md).
    """

    def __init__(self, n: int) -> None:
        """No profile yet for any of the ``n`` sub-envs."""
        self._items: list[Profile | tuple[DrawnRows, int] | None] = [None] * n

    def __len__(self) -> int:
        """The number of sub-envs."""
        return len(self._items)

    @overload
    def __getitem__(self, i: int) -> Profile | None: ...
    @overload
    def __getitem__(self, i: slice) -> list[Profile | None]: ...

    def __getitem__(self, i: int | slice) -> Profile | None | list[Profile | None]:
        """Sub-env i's profile (a slice: a list of them)."""
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        item = self._items[i]
        if isinstance(item, tuple):
            drawn, j = item
            item = self._items[i] = drawn.profile(j)
        return item

    def __setitem__(self, i: int, profile: Profile) -> None:
        """Sub-env i drives ``profile``."""
        self._items[i] = profile

    def put_drawn(self, rows: np.ndarray, drawn: DrawnRows) -> None:
        """Sub-env ``rows[j]`` drives ``drawn``'s row j."""
        for j, i in enumerate(rows.tolist()):
            self._items[i] = (drawn, j)


class RegenBrakingVectorEnv(JsonSpec, VectorEnv):
    """``num_envs`` cars simulated together; keyword arguments as ``RegenBrakingEnv``.

    With ``profile="random"`` every sub-env draws its own profile at each reset, from its
    own generator seeded by ``reset(seed=...)`` (seed + i for sub-env i). A fixed profile is
    shared by all sub-envs.
    """

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, preset: str = EnvConfig.preset,
                 profile: Any = EnvConfig.profile, n_levels: int = EnvConfig.n_levels,
                 max_level_step: int | None = EnvConfig.max_level_step,
                 params: dict | None = None,
                 action_type: str = EnvConfig.action_type,
                 reward_scale: float = EnvConfig.reward_scale,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 max_episode_steps: int | None = None, render_mode: str | None = None) -> None:
        """Build the model, spaces and batch; see ``RegenBrakingEnv`` for the arguments.

        ``max_episode_steps`` and ``render_mode`` are the ones ``gymnasium.make_vec`` passes
        on (module doc).
        """
        if not is_int(num_envs, 1):
            raise ValueError(f"num_envs: must be an integer >= 1, got {num_envs!r}")
        num_envs = int(num_envs)
        if render_mode is not None:
            raise ValueError(f"render_mode: the native vector env does not render, got "
                             f"{render_mode!r}; gymnasium.make_vec(..., vectorization_mode="
                             f"'sync') renders every sub-env")
        self.render_mode = None
        self.max_episode_steps = check_max_steps(max_episode_steps)
        self.autoreset_mode = check_autoreset_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.config = EnvConfig(preset, profile, n_levels, max_level_step, params or {},
                                action_type, reward_scale)
        self.model = self.config.model
        self.num_envs = num_envs
        self.n_levels = self.model.n_levels
        self.action_type = action_type
        low, high = observation_bounds(self.model)
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = (spaces.Discrete(self.n_levels) if action_type == "discrete"
                                    else spaces.Box(-1.0, 1.0, (1,), np.float32))
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._source = self.config.source
        self.model.check_source(self._source)
        width = self._source.t_s.size if isinstance(self._source, Profile) else \
            MIN_PROFILE_POINTS
        self._batch = self.model.new_batch(num_envs, width)
        self._rngs: list[np.random.Generator] = []
        self._row_seeds: list[int] = []
        self._seed_rows([None] * num_envs)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._elapsed = np.zeros(num_envs, dtype=np.int64)  # steps since each car's reset
        self._started = False
        self.profiles = RowProfiles(num_envs)
        """Each sub-env's current profile (None before the first reset)."""

    def _seed_rows(self, seeds: Sequence[int | None], rows: np.ndarray | None = None) -> None:
        """Seed the sub-envs ``rows`` (all by default), one seed each, as Gymnasium does.

        A seed gives ``np.random.default_rng(seed)``; None a fresh generator the first time
        and the row's own generator after that (``env.reset(seed=None)`` goes on drawing).
        :attr:`np_random_seed` is each row's seed, the entropy drawn for an unseeded one,
        as ``gymnasium.utils.seeding.np_random`` reports it.
        """
        rows = np.arange(self.num_envs) if rows is None else rows
        # new lists: a shallow copy of the env (copy.copy) keeps the old ones and its seeds
        self._rngs, self._row_seeds = list(self._rngs), list(self._row_seeds)
        for i, seed in zip(rows.tolist(), seeds, strict=True):
            if seed is None and i < len(self._rngs):
                continue
            sequence = np.random.SeedSequence(seed)
            rng, entropy = np.random.default_rng(sequence), sequence.entropy
            assert isinstance(entropy, int)  # an int seed's, or the one drawn for None
            if i < len(self._rngs):
                self._rngs[i], self._row_seeds[i] = rng, entropy
            else:
                self._rngs.append(rng)
                self._row_seeds.append(entropy)
        self._point_at_generators()

    def _point_at_generators(self) -> None:
        """The compiled draw's addresses of the sub-envs' generators (after any change)."""
        self._pointers = np.stack([generator_pointers(rng) for rng in self._rngs])

    @property
    def np_random_seed(self) -> tuple[int, ...]:  # type: ignore[override]  # as SyncVectorEnv's
        """Each sub-env's seed, as ``SyncVectorEnv`` reports its sub-envs'."""
        return tuple(self._row_seeds)

    def __getstate__(self) -> dict[str, Any]:
        """The env without its generators' addresses (``copy``, ``pickle``)."""
        state = self.__dict__.copy()
        del state["_pointers"]  # a copy's draws must advance its own generators
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """The env again, its generators' addresses read from the copied generators."""
        self.__dict__.update(state)
        self._point_at_generators()

    def _fit(self, n_points: int) -> None:
        """Widen the batch's profile buffer to ``n_points`` breakpoints, keeping every car."""
        old = self._batch
        if n_points <= old.profile.shape[2]:
            return
        new = self.model.new_batch(self.num_envs, n_points)
        for name in ("state", "applied", "command", "params", "out", "obs"):
            getattr(new, name)[:] = getattr(old, name)
        new.profile[:, :, :old.profile.shape[2]] = old.profile
        new.profile[:, :, old.profile.shape[2]:] = old.profile[:, :, -1:]  # padding holds
        self._batch = new

    # --- shared with the SB3 adapter ------------------------------------------------------
    def load_rows(self, rows: np.ndarray | range) -> None:
        """Start a new episode in the given sub-envs (new random profile if random)."""
        self._elapsed[rows] = 0
        source = self._source
        if isinstance(source, Profile):
            self._fit(source.t_s.size)
            self.model.load_copies(self._batch, np.asarray(rows), source)
            for i in rows:
                self.profiles[i] = source
            return
        rows = np.asarray(rows, np.int64)
        if rows.size == 0:
            return
        drawn = draw_rows(self._pointers[rows], source)
        self._fit(int(drawn.sizes.max()))
        self.model.load_drawn(self._batch, rows, drawn)
        self.profiles.put_drawn(rows, drawn)

    def levels(self, actions: Any) -> np.ndarray:
        """Validated levels of a batch of actions. Shape: (num_envs,).

        Box actions may also come as shape (num_envs,), one value per sub-env.

        Raises:
            ValueError: for a wrong shape, non-integer or out-of-range levels, a Box value
                that is NaN or infinite (naming the sub-env).
        """
        arr = np.asarray(actions)
        if self.action_type == "box":
            if arr.shape not in ((self.num_envs,), (self.num_envs, 1)):
                raise ValueError(f"actions: expected shape ({self.num_envs}, 1) or "
                                 f"({self.num_envs},), got {arr.shape}")
            if arr.dtype.kind not in "iuf":
                raise ValueError(f"actions: Box actions must be numbers, got dtype {arr.dtype}")
            return np.array([box_to_level(float(a), self.n_levels, f"actions: sub-env {i}")
                             for i, a in enumerate(arr.reshape(-1))])
        if arr.shape != (self.num_envs,) or arr.dtype.kind not in "iu":
            raise ValueError(f"actions: expected {self.num_envs} integer levels, got "
                             f"shape {arr.shape} dtype {arr.dtype}")
        return check_level_array(arr, self.n_levels, "actions")

    def advance(self, levels: np.ndarray,
                frozen: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One kernel call for every sub-env; ``frozen`` rows are not advanced.

        Returns:
            (rewards [kJ], terminated, truncated), each of shape (num_envs,).
        """
        b = self._batch
        b.command[:] = levels
        if frozen is not None and frozen.any():
            b.state[frozen, K.S_DONE] = 1.0  # the kernel leaves stopped cars alone
            self.model.step(b)
            b.state[frozen, K.S_DONE] = 0.0
        else:
            self.model.step(b)
        out = b.out
        terminated = out[:, K.O_STOPPED] > 0.0
        truncated = (out[:, K.O_TRUNC] > 0.0) & ~terminated
        rewards = out[:, K.O_BATT] * self.config.reward_per_j
        if self.max_episode_steps is not None:
            self._elapsed += 1 if frozen is None else ~frozen  # a frozen row was just reset
            truncated |= self._elapsed >= self.max_episode_steps  # as TimeLimit: both can hold
        if frozen is not None:
            terminated &= ~frozen
            truncated &= ~frozen
            rewards[frozen] = 0.0
        return rewards, terminated, truncated

    def batch_info(self, rows: np.ndarray | None = None) -> dict[str, Any]:
        """The info of every sub-env as a dict of arrays (``RegenBrakingEnv``'s keys).

        ``rows`` (a boolean mask) take the reset's values instead: an empty interval's
        (:func:`regen_env.info.empty_interval`).
        """
        b = self._batch
        out = b.out.copy()
        if rows is not None and rows.any():
            out[rows] = empty_interval(b.state[rows], b.params[rows])
        return info_dict(out.T, b.applied.copy(), b.state[:, K.S_T].copy())

    @property
    def observations(self) -> np.ndarray:
        """The current batch observation (a copy). Shape: (num_envs, N_OBS)."""
        return self._batch.obs.copy()

    # --- Gymnasium VectorEnv API ---------------------------------------------------------------
    def reset(self, *, seed: int | list[int] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Reset every sub-env; ``options`` as the single env's, applied to every sub-env.

        ``options["profile"]`` switches the profile of all; ``options["initial_level"]``
        starts all at that level (autoresets start at 0, as ``SyncVectorEnv``'s do).
        ``options["reset_mask"]`` (a bool array, one per sub-env) resets only those, with
        their entries of ``seed``, as ``SyncVectorEnv`` does; the info holds only theirs.

        Raises:
            ValueError: for a seed that is not None, an integer >= 0 or a sequence of
                ``num_envs`` of them (or None), an unknown or invalid option, and for a
                ``reset_mask`` with ``profile`` (the sub-envs share one profile source).
        """
        options = check_options(options, (*RESET_OPTIONS, RESET_MASK))
        level = initial_level(self.model, options)
        mask = reset_mask(options, self.num_envs, self._started)
        rows = np.flatnonzero(mask)
        if seed is not None:
            seeds = seeds_per_env(seed, self.num_envs)
            self._seed_rows([seeds[i] for i in rows], rows)
        if "profile" in options:
            self._source = profile_source(options["profile"])
            self.model.check_source(self._source)
        self.load_rows(rows)
        self._batch.applied[rows] = level
        self._autoreset[rows] = False
        self._started = True
        self.model.observe(self._batch)
        return self.observations, masked(self.batch_info(mask), mask)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Advance all sub-envs one control interval (``autoreset_mode``, module doc).

        Raises:
            gymnasium.error.ResetNeeded: before the first ``reset()``.
        """
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        levels = self.levels(actions)
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            return self._step_same(levels)
        frozen = self._autoreset.copy()
        if frozen.any():
            self.load_rows(np.flatnonzero(frozen))
        rewards, terminated, truncated = self.advance(levels, frozen)
        self._autoreset = terminated | truncated
        every = np.ones(self.num_envs, dtype=bool)  # reset and step infos share their keys
        return (self.observations, rewards, terminated, truncated,
                masked(self.batch_info(frozen), every))

    def _step_same(self, levels: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """SAME_STEP autoreset: ended sub-envs start their next episode within the step."""
        rewards, terminated, truncated = self.advance(levels)
        done = terminated | truncated
        infos = masked(self.batch_info(), ~done)
        if done.any():
            obs = self.observations
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = obs[i]
            final = {"final_obs": final_obs, "_final_obs": done.copy(),
                     "final_info": masked(self.batch_info(), done), "_final_info": done.copy()}
            self.load_rows(np.flatnonzero(done))
            self.model.observe(self._batch)
            infos = merge(merge(infos, final), masked(self.batch_info(done), done))
        return self.observations, rewards, terminated, truncated, infos

    def action_masks(self) -> np.ndarray:
        """Rate-feasible levels of every sub-env. Shape: (num_envs, n_levels), bool."""
        return feasible_levels(self._batch.applied, self.n_levels, self.model.max_level_step)
