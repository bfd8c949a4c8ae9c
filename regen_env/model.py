"""Packs a preset and pedal profiles into the kernel's arrays, and reads results back.

:class:`VehicleModel` is the bridge between the readable dataclasses of
:mod:`regen_env.params` and the flat arrays of :mod:`regen_env.kernel`. The env, the vector
env and the DP all build one and call :meth:`VehicleModel.step`.
"""

from __future__ import annotations

import numpy as np

from regen_env import batched
from regen_env import kernel as K
from regen_env.levels import check_level, check_levels, kernel_max_step
from regen_env.motor_map import EfficiencyMap, motor_efficiency_map
from regen_env.params import Preset
from regen_env.profiles import DrawnRows, Profile, RandomProfileConfig
from regen_env.profiles.families import PAYLOAD_KG
from regen_env.state import Batch, SubstepTrace, VehicleState, state_view  # noqa: F401


class VehicleModel:
    """One preset, ready for the kernel: shared tables plus a parameter row per profile.

    Args:
        preset: the parameter set.
        n_levels: number N of front torque levels (>= 2).
        max_level_step: rate limit D in levels per control interval, or None for none.
    """

    def __init__(self, preset: Preset, n_levels: int, max_level_step: int | None) -> None:
        """Validate the control settings and pack the preset."""
        check_levels(n_levels, max_level_step)
        self.preset = preset
        self.n_levels = int(n_levels)
        self.max_level_step = None if max_level_step is None else int(max_level_step)
        self.front_map = motor_efficiency_map(preset.front_motor)
        self.rear_map = motor_efficiency_map(preset.rear_motor)
        self.tables, offsets = _pack_tables(self.front_map, self.rear_map, preset)
        self.base_row = self._base_row(offsets)

    @property
    def top_level_torque_nm(self) -> float:
        """Front wheel torque of the highest level: the front EM's peak wheel torque [N m]."""
        return self.preset.front_motor.peak_wheel_torque_nm

    def level_torque_nm(self, level: int | np.ndarray) -> np.ndarray | float:
        """Commanded front wheel torque of a level, i T_f,max / (N - 1) [N m]."""
        return np.asarray(level) * self.top_level_torque_nm / (self.n_levels - 1)

    def _base_row(self, offsets: dict[str, int]) -> np.ndarray:
        p = self.preset
        v, t, fm, rm, bat, sim = p.vehicle, p.tire, p.front_motor, p.rear_motor, p.battery, p.sim
        row = np.zeros(K.N_PARAM)
        row[[K.P_MASS, K.P_LF, K.P_LR, K.P_H, K.P_IZ, K.P_RW, K.P_JAXLE, K.P_KAERO,
             K.P_FROLL, K.P_G]] = [v.mass_kg, v.cg_to_front_axle_m, v.cg_to_rear_axle_m,
                                   v.cg_height_m, v.yaw_inertia_kg_m2, v.wheel_radius_m,
                                   v.axle_inertia_kg_m2, v.aero_drag_n_per_mps2,
                                   v.rolling_resistance_coeff, v.gravity_mps2]
        row[[K.P_CXF, K.P_CXR, K.P_CAF, K.P_CAR]] = [
            t.long_stiffness_front_n, t.long_stiffness_rear_n,
            t.cornering_stiffness_front_n_per_rad, t.cornering_stiffness_rear_n_per_rad]
        for base, motor in ((K.P_F_TPEAK, fm), (K.P_R_TPEAK, rm)):
            row[base:base + 4] = [motor.peak_torque_nm, motor.rated_power_kw * 1e3,
                                  motor.max_speed_rad_s, motor.gear_ratio]
        row[[K.P_RCHG, K.P_QAS, K.P_IMAX]] = [bat.charge_resistance_ohm, bat.capacity_as,
                                               bat.max_charge_current_a]
        row[[K.P_DT_CTRL, K.P_DT_SUB, K.P_V_STOP, K.P_V_FLOOR]] = [
            sim.control_interval_s, sim.substep_s, sim.stop_speed_mps, sim.slip_speed_floor_mps]
        row[K.P_ABS_USE] = v.abs_adhesion_use
        row[[K.P_NLEV, K.P_TLEV, K.P_DMAX]] = [
            self.n_levels, self.top_level_torque_nm,
            kernel_max_step(self.max_level_step)]
        for key, col in (("fmap_ns", K.P_FMAP_NS), ("fmap_nt", K.P_FMAP_NT),
                         ("fmap_off", K.P_FMAP_OFF), ("rmap_ns", K.P_RMAP_NS),
                         ("rmap_nt", K.P_RMAP_NT), ("rmap_off", K.P_RMAP_OFF),
                         ("soc_n", K.P_SOC_N), ("soc_off", K.P_SOC_OFF)):
            row[col] = offsets[key]
        return row

    # --- per profile ------------------------------------------------------------------
    def conditions(self, profile: Profile) -> tuple[float, float, float, float]:
        """(v0 [m/s], mu, grade [rad], payload [kg]) of a profile, preset defaults filled in.

        Raises:
            ValueError: if the payload exceeds the preset's ``vehicle.max_payload_kg`` or the
                initial speed does not exceed ``sim.stop_speed_mps``.
        """
        sc = self.preset.scenario
        load = 0.0 if profile.load_kg is None else profile.load_kg
        if load > self.preset.vehicle.max_payload_kg:
            raise ValueError(f"profile {profile.name!r}: load_kg={load} exceeds "
                             f"vehicle.max_payload_kg={self.preset.vehicle.max_payload_kg}")
        v0 = sc.v0_mps if profile.v0_mps is None else profile.v0_mps
        if v0 <= self.preset.sim.stop_speed_mps:
            raise ValueError(f"profile {profile.name!r}: v0_mps={v0} must exceed "
                             f"sim.stop_speed_mps={self.preset.sim.stop_speed_mps}")
        return (v0, sc.mu if profile.mu is None else profile.mu,
                sc.grade_rad if profile.grade_rad is None else profile.grade_rad, load)

    def check_source(self, source: Profile | RandomProfileConfig) -> None:
        """Reject a profile, or a generator's draws, that this model would reject at reset.

        Raises:
            ValueError: as :meth:`conditions` or :meth:`check_random`.
        """
        if isinstance(source, Profile):
            self.conditions(source)
        else:
            self.check_random(source)

    def check_random(self, config: RandomProfileConfig) -> None:
        """Reject a random-profile generator whose draws the model would reject at reset.

        Raises:
            ValueError: if the generator's smallest v0 does not exceed the stop speed or its
                largest payload exceeds the vehicle's.
        """
        stop, payload = self.preset.sim.stop_speed_mps, self.preset.vehicle.max_payload_kg
        if config.v0_mps[0] <= stop:
            raise ValueError(f"profile 'random': v0_mps from {config.v0_mps[0]} must exceed "
                             f"sim.stop_speed_mps={stop}")
        if config.load_kg[1] > payload:
            raise ValueError(f"profile 'random': load_kg up to {config.load_kg[1]} exceeds "
                             f"vehicle.max_payload_kg={payload}")
        if "payload" in config.families and PAYLOAD_KG[1] > payload:
            raise ValueError(f"profile 'random': family 'payload' draws load_kg up to "
                             f"{PAYLOAD_KG[1]}, above vehicle.max_payload_kg={payload}")

    def new_batch(self, size: int, max_points: int) -> Batch:
        """Allocate the arrays for ``size`` cars with profiles of up to ``max_points``."""
        return Batch(state=np.zeros((size, K.N_STATE)), applied=np.zeros(size, np.int64),
                     command=np.zeros(size, np.int64),
                     params=np.tile(self.base_row, (size, 1)),
                     profile=np.zeros((size, 4, max_points)),
                     out=np.zeros((size, K.N_OUT)), obs=np.zeros((size, K.N_OBS), np.float32))

    def load(self, batch: Batch, b: int, profile: Profile, level: int = 0) -> None:
        """Put car ``b`` at the start of ``profile`` with the applied level ``level``.

        Raises:
            ValueError: if the profile has more breakpoints than the batch holds, or
                conditions :meth:`conditions` rejects.
        """
        n = profile.t_s.size
        if n > batch.profile.shape[2]:
            raise ValueError(f"profile {profile.name!r}: {n} points exceed the batch's "
                             f"{batch.profile.shape[2]}")
        steer = _EMPTY if profile.steer_rad is None else profile.steer_rad
        mu_pts = _EMPTY if profile.mu_points is None else profile.mu_points
        conditions = self._start_conditions(*np.array(self.conditions(profile))[:, None])
        K.start_row(batch.state[b], batch.params[b], self.base_row, batch.profile[b],
                    profile.t_s, profile.pedal_mm, steer, mu_pts, conditions[0])
        batch.out[b] = 0.0
        batch.applied[b] = self.check_level(level, "initial level")

    def load_drawn(self, batch: Batch, rows: np.ndarray, drawn: DrawnRows) -> None:
        """Put car ``rows[j]`` at the start of ``drawn``'s row j, at level 0 (one compiled call).

        What :meth:`load` does with ``drawn.profile(j)``, without building it. The draws'
        conditions are not checked here: :meth:`check_random` has checked their config.

        Raises:
            ValueError: if a draw has more breakpoints than the batch holds.
        """
        if drawn.sizes.size and int(drawn.sizes.max()) > batch.profile.shape[2]:
            raise ValueError(f"drawn profiles of up to {int(drawn.sizes.max())} points exceed "
                             f"the batch's {batch.profile.shape[2]}")
        conditions = self._start_conditions(*(drawn.column(key) for key in (
            "v0_mps", "mu", "grade_rad", "load_kg")))
        K.start_rows(batch.state, batch.params, self.base_row, batch.profile, rows,
                     drawn.t_s, drawn.pedal_mm, drawn.sizes, _EMPTY, drawn.mu_points,
                     drawn.mu_varies, conditions)
        batch.out[rows] = 0.0
        batch.applied[rows] = 0

    def _start_conditions(self, v0: np.ndarray, mu: np.ndarray, grade: np.ndarray,
                          load: np.ndarray) -> np.ndarray:
        """:func:`regen_env.kernel.start_row`'s ``conditions`` of n cars. Shape: (n, 7)."""
        return np.column_stack([v0, mu, grade, load, np.cos(grade), np.sin(grade),
                                np.full(grade.size, self.preset.battery.initial_soc)])

    def load_copies(self, batch: Batch, rows: np.ndarray, profile: Profile,
                    level: int = 0) -> None:
        """Put every car of ``rows`` at the start of the same profile (one load, then copies)."""
        rows = np.asarray(rows)
        if rows.size == 0:
            return
        first = int(rows[0])
        self.load(batch, first, profile, level)
        where: np.ndarray | slice = rows
        if rows[-1] - first == rows.size - 1 and (np.diff(rows) == 1).all():
            where = slice(first, first + rows.size)  # 650 rows: 140 us against 190 by index
        for arr in (batch.state, batch.params, batch.profile, batch.out, batch.applied):
            arr[where] = arr[first]

    def fork(self, profile: Profile, states: np.ndarray, applied: np.ndarray,
             pedal: tuple[np.ndarray, np.ndarray], mu: float | None = None) -> Batch:
        """A batch of copies of cars mid-``profile``, each on a hypothetical pedal, to step.

        Like :meth:`branch`, but the batch is returned for the caller to step as often as it
        likes (commands in ``batch.command``, the rate limit applied by the kernel), with
        its observations filled.

        Args:
            profile: the profile the states come from (its conditions; steering held at
                its value at ``pedal[0][0]``).
            states: kernel state rows. Shape: (B, N_STATE).
            applied: the applied level of each row. Shape: (B,).
            pedal: breakpoints t_s (P,) and stroke (P,) or (B, P) from the present on;
                the profile ends at t_s[-1].
            mu: the road's mu from the present on (None: the profile's at ``pedal[0][0]``;
                :func:`regen_env.batched.pedal_into`).

        Raises:
            ValueError: for a ``mu`` outside a profile's range (not a finite real number
                with 0 < mu <= ``MAX_MU``).
        """
        states = np.asarray(states, np.float64)
        n, n_pts = states.shape[0], pedal[0].size
        batch = self.new_batch(n, max(profile.t_s.size, n_pts))
        self.load_copies(batch, np.arange(n), profile)
        batched.pedal_into(batch, profile, pedal[0], np.broadcast_to(pedal[1], (n, n_pts)), n,
                           mu)
        batch.state[:] = states
        batch.applied[:] = batch.command[:] = np.asarray(applied, np.int64)
        self.observe(batch)
        return batch

    def check_level(self, level: int, what: str) -> int:
        """``level`` as an int, if it is one of this model's levels.

        The one level check (:func:`regen_env.levels.check_level`), its message led by
        ``what``.
        """
        return check_level(level, self.n_levels, what)

    def step(self, batch: Batch, trace: SubstepTrace | None = None) -> None:
        """Advance every car of the batch by one control interval (commands in batch.command).

        With ``trace`` (:meth:`new_trace`), every substep appends a row to it.
        """
        if trace is None:
            K.simulate(batch.state, batch.applied, batch.command, batch.params, batch.profile,
                       self.tables, batch.out, batch.obs)
            return
        K.simulate(batch.state, batch.applied, batch.command, batch.params, batch.profile,
                   self.tables, batch.out, batch.obs, trace.rows, trace.length)

    def step_plans(self, batch: Batch, plans: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """K steps in one compiled call, car b commanded ``plans[b, k]`` at step k.

        Bit for bit K calls of :meth:`step` (:func:`regen_env.batched.replay`). Returns the
        state rows before each step (B, K, N_STATE), the output rows (B, K, N_OUT) and the
        applied levels (B, K).
        """
        return batched.replay(batch.state, batch.applied, plans, batch.params, batch.profile,
                              self.tables, batch.out, batch.obs)

    @staticmethod
    def new_trace(size: int, capacity: int) -> SubstepTrace:
        """An empty substep trace for ``size`` cars of up to ``capacity`` substeps each."""
        return SubstepTrace(np.zeros((size, capacity, K.N_TRACE)), np.zeros(size, np.int64))

    def branch(self, profile: Profile, states: np.ndarray, levels: np.ndarray,
               pedal: tuple[np.ndarray, np.ndarray] | None = None, mu: float | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """One control interval from each of many states, each with its own applied level.

        The DP's stage rewards, the greedy candidates and the guard's scenarios are all such
        branches: every row is simulated in one compiled call
        (:func:`regen_env.batched.branch`, which shares the car's parameter row and profile
        among the rows; on a hypothetical ``pedal``, a batch of copies of the car, in chunks
        of ``BRANCH_CHUNK``), from a state of ``profile`` (a row of :meth:`replay`'s states
        or of a batch's ``state``) with the level applied as it is (the caller's
        transitions respect the rate limit).

        Args:
            profile: the profile the states come from (its conditions and pedal).
            states: kernel state rows. Shape: (B, N_STATE).
            levels: the applied level of each row. Shape: (B,).
            pedal: instead of the profile's pedal, breakpoints (t_s (P,), stroke (P,) or
                (B, P)) for the interval, the steering held at its value at t_s[0].
            mu: with ``pedal``, the road's mu over the interval (None: the profile's at
                t_s[0]; :func:`regen_env.batched.pedal_into`).

        Returns:
            (battery energy of the interval [J], shape (B,); the states after it, (B, N_STATE)).

        Raises:
            ValueError: for a ``mu`` without a ``pedal``, or one outside a profile's range
                (not a finite real number with 0 < mu <= ``MAX_MU``).
        """
        if mu is not None and pedal is None:
            raise ValueError("branch: mu replaces the road of a hypothetical pedal; give the "
                             "pedal too")
        states = np.asarray(states, np.float64)
        energy, after, _ = self._branch(profile, states, None, levels, pedal, keep=True, mu=mu)
        assert after is not None
        return energy, after

    def branch_energy(self, profile: Profile, states: np.ndarray, rows: np.ndarray,
                      levels: np.ndarray) -> np.ndarray:
        """:meth:`branch`'s energies for ``levels[i]`` applied from ``states[rows[i]]`` [J].

        The DP's cells: each thread copies a cell's state row into its work space and the
        states after the cells are not kept, so memory stays at the outputs' on fine grids.
        Shape: (B,).
        """
        return self.branch_outputs(profile, states, rows, levels)[0]

    def branch_outputs(self, profile: Profile, states: np.ndarray, rows: np.ndarray,
                       levels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`branch_energy` [J] and each branch's front EM torque peak [N m].

        The peak is ``kernel.O_EMF_PEAK``. Shapes: (B,), (B,).
        """
        energy, _, peak = self._branch(profile, np.asarray(states, np.float64),
                                       np.asarray(rows, np.int64), levels, None, keep=False)
        return energy, peak

    def _branch(self, profile: Profile, states: np.ndarray, index: np.ndarray | None,
                levels: np.ndarray, pedal: tuple[np.ndarray, np.ndarray] | None,
                keep: bool, mu: float | None = None
                ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        levels = np.ascontiguousarray(levels, np.int64)
        if pedal is not None:
            return self._branch_on_pedal(profile, states, levels, pedal, keep, mu)
        n_rows = levels.size
        index = np.arange(n_rows) if index is None else np.ascontiguousarray(index, np.int64)
        states = np.ascontiguousarray(states, np.float64)
        car = self.new_batch(1, max(profile.t_s.size, 2))  # one car: the rows all branches share
        self.load(car, 0, profile)
        energy, peak, after = batched.branch(states, index, levels, car.params[0],
                                             car.profile[0], self.tables, keep)
        return energy, after if keep else None, peak

    def _branch_on_pedal(self, profile: Profile, states: np.ndarray, levels: np.ndarray,
                         pedal: tuple[np.ndarray, np.ndarray], keep: bool, mu: float | None
                         ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """:meth:`_branch` on hypothetical pedals: a batch of cars, each its own pedal."""
        n_rows = levels.size
        energy, peak = np.empty(n_rows), np.empty(n_rows)
        after = np.empty((n_rows, K.N_STATE)) if keep else None
        batch = self.new_batch(min(max(n_rows, 1), BRANCH_CHUNK),
                               max(profile.t_s.size, pedal[0].size))
        self.load_copies(batch, np.arange(batch.size), profile)
        for start in range(0, n_rows, BRANCH_CHUNK):
            rows = slice(start, min(start + BRANCH_CHUNK, n_rows))
            m = rows.stop - rows.start
            strokes = np.broadcast_to(pedal[1], (n_rows, pedal[0].size))[rows]
            batched.pedal_into(batch, profile, pedal[0], strokes, m, mu)
            batch.state[:m] = states[rows]
            batch.state[m:, K.S_DONE] = 1.0  # unused rows of the last chunk stay as they are
            batch.applied[:m] = levels[rows]
            batch.command[:m] = levels[rows]
            self.step(batch)
            energy[rows] = batch.out[:m, K.O_BATT]
            peak[rows] = batch.out[:m, K.O_EMF_PEAK]
            if after is not None:
                after[rows] = batch.state[:m]
        return energy, after, peak

    def observe(self, batch: Batch) -> None:
        """Fill batch.obs from the current state (at reset)."""
        K.observe(batch.state, batch.applied, batch.params, batch.profile, self.tables,
                  batch.obs)


_EMPTY = np.empty(0)
"""``steer_rad`` (``mu_points``) of a profile without steering (with a constant mu), for
:func:`regen_env.kernel.start_row`."""
BRANCH_CHUNK = 8192
"""Rows of :meth:`VehicleModel.branch` on a hypothetical pedal simulated per kernel call (a
batch of that many copies of the car, about 2 MB of state): bounds the memory of long
forecasts."""


def _pack_tables(front: EfficiencyMap, rear: EfficiencyMap,
                 preset: Preset) -> tuple[np.ndarray, dict[str, int]]:
    parts: list[np.ndarray] = []
    offsets: dict[str, int] = {}
    pos = 0
    for key, emap in (("fmap", front), ("rmap", rear)):
        offsets[f"{key}_ns"], offsets[f"{key}_nt"] = emap.speed_rad_s.size, emap.torque_nm.size
        offsets[f"{key}_off"] = pos
        flat = emap.packed()
        parts.append(flat)
        pos += flat.size
    soc = np.asarray(preset.battery.soc_points)
    offsets["soc_n"], offsets["soc_off"] = soc.size, pos
    parts += [soc, np.asarray(preset.battery.open_circuit_voltage_v)]
    return np.concatenate(parts).astype(np.float64), offsets
