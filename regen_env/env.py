"""The ``regen_env/RegenBraking-v0`` Gymnasium environment (single car)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from regen_env import kernel as K
from regen_env.components import allocation_bounds
from regen_env.config import ACTION_TYPES, EnvConfig
from regen_env.env_input import (
    RESET_OPTIONS,
    JsonSpec,
    box_action_level,
    box_to_level,
    check_options,
    initial_level,
)
from regen_env.info import empty_interval, info_dict, ledger_kj
from regen_env.levels import feasible_levels
from regen_env.model import Batch, SubstepTrace, VehicleModel
from regen_env.profiles import (
    MAX_DURATION_S,
    MAX_GRADE_RAD,
    MAX_MU,
    Profile,
    profile_source,
    random_profile,
)
from regen_env.render import (
    RENDER_MODES,
    EpisodeRenderer,
    check_render_mode,
    close_window,
    show_frame,
)

OBSERVATION_NAMES = ("speed_mps", "pedal_mm", "pedal_rate_mm_per_s", "demand_torque_nm",
                     "braking_intensity", "applied_level_frac", "time_s", "mu",
                     "slip_front", "slip_rear", "soc", "grade_rad", "front_em_limit_nm",
                     "rear_em_limit_nm")
"""Names of the observation entries, in order (the table in the env docstring)."""

__all__ = ["ACTION_TYPES", "OBSERVATION_NAMES", "RegenBrakingEnv", "box_to_level",
           "observation_bounds"]

TRACE_MARGIN = 1024
"""Substeps a recording env keeps free before a step (an interval has about ten; a step's
substeps never outgrow the trace)."""


def observation_bounds(model: VehicleModel) -> tuple[np.ndarray, np.ndarray]:
    """Finite (low, high) of the observation for a model (float32, shape (N_OBS,))."""
    p = model.preset
    dt = p.sim.control_interval_s
    demand = (p.vehicle.mass_kg + p.vehicle.max_payload_kg) * K.braking_intensity(80.0) \
        * p.vehicle.gravity_mps2 * p.vehicle.wheel_radius_m
    low = [0.0, 0.0, -80.0 / dt, 0.0, 0.0, 0.0, 0.0, 0.0, K.SLIP_MIN, K.SLIP_MIN, 0.0,
           -MAX_GRADE_RAD, 0.0, 0.0]
    high = [K.V_MAX_OBS, 80.0, 80.0 / dt, demand, K.braking_intensity(80.0), 1.0,
            MAX_DURATION_S, MAX_MU, K.SLIP_MAX, K.SLIP_MAX, 1.0, MAX_GRADE_RAD,
            p.front_motor.peak_wheel_torque_nm, p.rear_motor.peak_wheel_torque_nm]
    # float32 rounding must not put a valid value outside: widen by one ulp
    return (np.nextafter(np.array(low, np.float32), np.float32(-np.inf)),
            np.nextafter(np.array(high, np.float32), np.float32(np.inf)))


class RegenBrakingEnv(JsonSpec, gym.Env):
    """Regenerative brake blending on a dual-motor EV, one control interval per step.

    ## Description
    A driver follows a brake pedal profile. Each step (one control interval, 0.5 s by
    default) the agent picks the front electric motor's torque level; the allocator turns it
    into front/rear EM and friction torques that meet the driver's demand, as far as the
    road allows, within the ECE R13-H braking rules, and the battery stores what the motors
    regenerate. The model is a 3-DOF single-track car with wheel spin, Dugoff tires, an
    ideal ABS, EM efficiency maps and a battery with internal resistance
    (`regen_env.kernel`; docs/model.md). The task is the paper's: put as much of the braking
    energy into the battery as possible.

    ## Action Space
    `Discrete(n_levels)`: level i commands a front wheel torque i * T_f,max / (N - 1),
    T_f,max being the front EM's peak wheel torque. The applied level moves at most
    `max_level_step` levels per step from the previous applied level (the EM's response:
    every controller is subject to it; `action_masks()` lists the levels it allows, for
    sb3-contrib's MaskablePPO). An integer outside [0, N - 1], a non-integer or a bool raises
    `ValueError`. With `action_type="box"`, the action is `Box(-1, 1, (1,))` mapped linearly
    onto the levels and rounded; finite values outside [-1, 1] are clipped (as Gymnasium's
    `ClipAction` would), NaN and ±inf raise. An action array has shape () or (1,).

    ## Observation Space
    `Box(14,)`, float32, causal (nothing about the future pedal):

    | idx | name | unit | min | max |
    |-----|------|------|-----|-----|
    | 0 | speed_mps | m/s, planar speed of the centre of gravity | 0 | 100 (clipped) |
    | 1 | pedal_mm | mm | 0 | 80 |
    | 2 | pedal_rate_mm_per_s | mm/s, over the last interval | -80/dt | 80/dt |
    | 3 | demand_torque_nm | N m at the wheels | 0 | 1.4 g r (m + max payload) |
    | 4 | braking_intensity | g (eq. 1) | 0 | 1.4 |
    | 5 | applied_level_frac | level / (N - 1) | 0 | 1 |
    | 6 | time_s | s | 0 | 3600 |
    | 7 | mu | -, of the road under the car now (a profile's `mu_points` may change it) | 0 | 1.5 |
    | 8, 9 | slip_front, slip_rear | - (along each wheel's heading) | -0.99 | 1 |
    | 10 | soc | - | 0 | 1 |
    | 11 | grade_rad | rad | -0.3 | 0.3 |
    | 12, 13 | front/rear_em_limit_nm | N m at the wheels | 0 | EM peak wheel torque |

    ## Rewards
    The energy stored in the battery during the step, in kJ, times `reward_scale` (default
    1: no scaling; ~17 kJ a step, ~350 kJ an episode, so RL libraries' default critics want
    `reward_scale=0.01`). `info["battery_kj"]` stays in kJ.

    ## Starting State
    At the profile's v0 (preset default 28 m/s), wheels rolling freely, SOC from the preset,
    applied level 0 (or `options["initial_level"]`). `profile="random"` draws a new profile
    from the generator at every reset, seeded by `reset(seed=...)`.

    ## Episode End
    `terminated` when the car has stopped: its planar speed sqrt(v_x^2 + v_y^2) has fallen
    to `sim.stop_speed_mps`; the substep that crosses it is shortened until it ends within
    0.1 % of that speed. A car sliding sideways or spinning (v_x may pass through zero or
    turn negative) goes on until then. `truncated` at the end of the pedal profile (no
    `TimeLimit` is needed: the profile is the horizon).

    ## Info
    The same flat keys at reset and at every step, all numbers (`regen_env.info.INFO_KEYS`),
    so libraries that batch infos (Gymnasium's vector envs, Minari's
    `DataCollector(record_infos=True)`, TorchRL) take them as they are: `applied_level`,
    `battery_kj` (this step), `time_s`, `beta` (front share of the brake torque applied at
    the wheels, interval means), the interval-mean torques `front_em_nm`,
    `front_friction_nm`, `rear_em_nm`, `rear_friction_nm`, the driver's demand `demand_nm`
    and the torque applied `applied_nm` (N m), `cut_frac` (how much of the command the
    allocator could not apply, as a fraction of T_f,max, in [0, 1]), `demand_met` (applied
    over demanded torque, in [0, 1]: below 1 where the demand exceeds what the road allows
    or the ABS releases torque), `abs_active_frac` (the fraction of the interval with the
    ABS releasing torque), `speed_mps` (planar, >= 0), and the cumulative energy ledger in
    kJ as `ledger_*` (`ledger_battery_kj`, `ledger_kinetic_kj`, ..., its detail too; every
    sink in it grows step by step). At reset the step quantities are an empty interval's
    (zeros, `demand_met` 1). `env.unwrapped.ledger()` gives the ledger nested
    (`regen_env.info.ledger_kj`), `env.unwrapped.profile` the episode's profile.
    `record_substeps()` keeps a trace of every physics substep (`substep_trace()`).

    ## Rendering
    `render_mode=None` (default), `"rgb_array"` (`render()` returns the episode so far as
    an 800 x 600 RGB frame: pedal and demand, front EM / rear EM / friction torque, beta
    inside the ECE band, stored energy and speed; `regen_env.render`) or `"human"` (the
    same in a matplotlib window, redrawn every step). `metadata["render_fps"]` is one frame
    per control interval (2), so `gymnasium.wrappers.RecordVideo` plays the episode in real
    time (it needs `moviepy`: `pip install 'regen-env[video]'`). A frame takes ~80 ms
    (`regen bench`).

    ## Arguments
    `gymnasium.make("regen_env/RegenBraking-v0", preset=..., profile=..., n_levels=...,
    max_level_step=..., params=..., action_type=..., render_mode=...)`, the fields of
    `regen_env.config.EnvConfig` (which holds their defaults and validates them; the env
    keeps it as `env.unwrapped.config`). `profile` is 1, 2, 3 (the paper's scenarios),
    "random" or `{"random": {generator settings}}`, a profile dict, or a path to a profile
    file (`regen_env.profiles`); `params` overrides preset values by dotted path
    (`{"vehicle.mass_kg": 1800}`); `max_level_step=None` removes the rate limit.
    `reset(options={"profile": ...})` switches the profile for this and later resets.

    ## Version History
    * v0: initial version. Revised physics (same id, the numbers moved by < 0.2 % on the
      paper's scenarios): dissipative steering dynamics, the adhesion limit and an ABS,
      the grade term in the load transfer, the stop on the planar speed; `beta` is the
      share of the applied (was: demanded) torque; new info keys `demand_met`,
      `abs_active_frac`, `allocation.applied_nm`. `render_mode` (`rgb_array`, `human`);
      `reset` refuses unknown options and non-integer `initial_level`s. One flat info
      layout at reset and step (was: `{profile, applied_level}` at reset, nested
      `allocation` and `ledger` dicts at steps; now `front_em_nm`, ..., `ledger_*`, the
      nested ledger from `ledger()`, the profile from `profile`).
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 2}

    def __init__(self, preset: str = EnvConfig.preset, profile: Any = EnvConfig.profile,
                 n_levels: int = EnvConfig.n_levels,
                 max_level_step: int | None = EnvConfig.max_level_step,
                 params: dict | None = None,
                 action_type: str = EnvConfig.action_type,
                 reward_scale: float = EnvConfig.reward_scale,
                 render_mode: str | None = None) -> None:
        """Build the model and spaces; see the class docstring for the arguments.

        An unknown keyword argument is Python's TypeError, not a ValueError: libraries
        probe with one and catch that (TorchRL's ``GymEnv`` passes ``frameskip``).
        """
        self.render_mode = check_render_mode(render_mode)
        self.config = EnvConfig(preset, profile, n_levels, max_level_step, params or {},
                                action_type, reward_scale)
        # one frame per control interval
        self.metadata = {**type(self).metadata,
                         "render_fps": 1.0 / self.config.model.preset.sim.control_interval_s}
        self._renderer = EpisodeRenderer() if self.render_mode else None
        self._reward_per_j = self.config.reward_per_j  # a float: the step's hot path
        self.model = self.config.model
        self.action_type = action_type
        self.n_levels = self.model.n_levels
        self.action_space = (spaces.Discrete(self.n_levels) if action_type == "discrete"
                             else spaces.Box(-1.0, 1.0, (1,), np.float32))
        low, high = observation_bounds(self.model)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._source = self.config.source
        self.model.check_source(self._source)
        self._batch: Batch | None = None
        self._trace: SubstepTrace | None = None
        self.profile: Profile | None = None

    # --- Gymnasium API --------------------------------------------------------------
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode (options: ``profile``, ``initial_level``)."""
        super().reset(seed=seed)
        options = check_options(options, RESET_OPTIONS)
        level = initial_level(self.model, options)
        if "profile" in options:
            self._source = profile_source(options["profile"])
            self.model.check_source(self._source)
        self.profile = (self._source if isinstance(self._source, Profile)
                        else random_profile(self.np_random, self._source))
        n = self.profile.t_s.size
        if self._batch is None or self._batch.profile.shape[2] < n:
            self._batch = self.model.new_batch(1, max(n, 16))
        self.model.load(self._batch, 0, self.profile, level)
        self.model.observe(self._batch)
        if self._trace is not None:
            self._trace.length[:] = 0
        if self._renderer is not None:
            self._renderer.reset(self.profile.name)
            self._record_frame(None)
        return self._batch.obs[0].copy(), self._info(None)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Advance one control interval with the commanded front torque level."""
        b = self._batch
        if b is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        b.command[0] = self._to_level(action)
        if self._trace is not None and self._trace.rows.shape[1] - self._trace.length[0] < \
                TRACE_MARGIN:
            self._trace = self._trace.grown(2 * self._trace.rows.shape[1])
        self.model.step(b, self._trace)
        out = b.out[0].tolist()
        terminated = out[K.O_STOPPED] > 0.0
        truncated = out[K.O_TRUNC] > 0.0 and not terminated
        info = self._info(out)
        if self._renderer is not None:
            self._record_frame(out, info["ledger_battery_kj"])
        return (b.obs[0].copy(), out[K.O_BATT] * self._reward_per_j, terminated, truncated,
                info)

    def render(self) -> np.ndarray | None:
        """The episode so far: an RGB frame (``"rgb_array"``) or a window (``"human"``).

        In human mode reset() and step() redraw the window (Gymnasium's convention), so
        this returns None without drawing the same frame again. None without a render mode
        (with Gymnasium's warning).
        """
        if self._renderer is None:
            gym.logger.warn("render() without a render_mode: pass render_mode='rgb_array' "
                            "or 'human' to gymnasium.make")
            return None
        if self._batch is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        if self.render_mode == "human":
            return None  # drawn by the reset or step that made the latest frame
        return self._renderer.frame()

    def _record_frame(self, out: list[float] | None, battery_kj: float = 0.0) -> None:
        """Add the step just taken (or the reset's state, ``out`` None) to the renderer."""
        assert self._batch is not None and self._renderer is not None
        b = self._batch
        obs, prm = b.obs[0], b.params[0]
        lo, hi, _ = allocation_bounds(prm, float(obs[K.OBS_Z]))
        o = out if out is not None else [0.0] * K.N_OUT
        self._renderer.add(
            time_s=float(b.state[0, K.S_T]), pedal_mm=float(obs[K.OBS_PEDAL]),
            demand_knm=(o[K.O_TTOT] if out is not None else float(obs[K.OBS_DEMAND])) * 1e-3,
            front_em_knm=o[K.O_TEM_F] * 1e-3, rear_em_knm=o[K.O_TEM_R] * 1e-3,
            friction_knm=(o[K.O_TFR_F] + o[K.O_TFR_R]) * 1e-3, beta=o[K.O_BETA],
            beta_lo=lo, beta_hi=min(hi, 1.0), speed_mps=float(obs[K.OBS_V]),
            battery_kj=battery_kj)
        if self.render_mode == "human":
            show_frame(self._renderer.frame())

    def close(self) -> None:
        """Close the human-mode window, if any."""
        if self.render_mode == "human":
            close_window()
        super().close()

    def _to_level(self, action: Any) -> int:
        if self.action_type == "box":
            return box_action_level(action, self.n_levels)
        if type(action) in (int, np.int64) and 0 <= action < self.n_levels:  # fast path
            return int(action)
        if isinstance(action, np.ndarray) and action.shape in ((), (1,)):
            action = action.reshape(-1)[0]
        return self.model.check_level(action, "action")

    def _info(self, out: list[float] | None) -> dict:
        """The info of the step just taken, or of the reset (``out`` None): the same keys.

        At reset the step quantities are those of an empty interval
        (:func:`regen_env.info.empty_interval`), as the vector env reports an autoreset.
        """
        b = self._batch
        assert b is not None  # reset() or step() made it
        if out is None:
            out = empty_interval(b.state[:1], b.params[:1])[0].tolist()
        return info_dict(out, int(b.applied[0]), float(b.state[0, K.S_T]))

    def ledger(self) -> dict:
        """The cumulative energy ledger so far, nested (``regen_env.info.ledger_dict``).

        The info carries the same numbers flat (``ledger_*`` keys).
        """
        if self._batch is None:
            raise gym.error.ResetNeeded("call reset() before ledger()")
        return ledger_kj(self._batch.state[0], self._batch.params[0])

    def record_substeps(self, on: bool = True) -> None:
        """Keep (or stop keeping) a trace of every physics substep of the episode.

        The rows (:meth:`substep_trace`) hold what each substep applied: time, the demanded
        and applied braking intensity, the ECE R13-H band and beta, the four torques, speed,
        slips and the ABS (columns ``regen_env.kernel.T_*``), so the band and beta can be
        compared where they are computed.
        """
        self._trace = self.model.new_trace(1, 4 * TRACE_MARGIN) if on else None

    def substep_trace(self) -> np.ndarray:
        """The substeps since the last reset (see :meth:`record_substeps`). Shape: (S, N_TRACE).

        Raises:
            ValueError: if the trace is not being recorded.
        """
        if self._trace is None:
            raise ValueError("substep_trace: call record_substeps() first")
        return self._trace.of(0).copy()

    def action_masks(self) -> np.ndarray:
        """Levels the rate limit lets the next step reach (bool, shape (n_levels,))."""
        if self._batch is None:
            return np.ones(self.n_levels, dtype=bool)
        return feasible_levels(int(self._batch.applied[0]), self.n_levels,
                               self.model.max_level_step)
