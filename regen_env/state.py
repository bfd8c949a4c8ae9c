"""The kernel's arrays as objects: a batch of cars, a substep trace, one car's state by name.

Code outside ``regen_env`` holds these and passes them back to the model; it reads a
state row through :func:`state_view`, never by column.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from regen_env import kernel as K


@dataclass(frozen=True)
class Batch:
    """The kernel's arrays for B cars (shapes in :mod:`regen_env.kernel`)."""

    state: np.ndarray
    applied: np.ndarray
    command: np.ndarray
    params: np.ndarray
    profile: np.ndarray
    out: np.ndarray
    obs: np.ndarray

    @property
    def size(self) -> int:
        """Number of cars B."""
        return self.state.shape[0]

    @property
    def stopped(self) -> np.ndarray:
        """Which cars have stopped (their episode ended by the stop event). Shape: (B,)."""
        return self.state[:, K.S_DONE] != 0.0

    @property
    def energy_j(self) -> np.ndarray:
        """Battery energy each car stored in the last control interval [J]. Shape: (B,)."""
        return self.out[:, K.O_BATT]


@dataclass(frozen=True)
class SubstepTrace:
    """Per-substep rows (columns ``kernel.T_*``) recorded by :meth:`VehicleModel.step`."""

    rows: np.ndarray
    """The rows; beyond ``length`` unused. Shape: (B, capacity, N_TRACE)."""
    length: np.ndarray
    """Rows recorded per car. Shape: (B,), int64."""

    def of(self, b: int) -> np.ndarray:
        """The rows of car ``b``. Shape: (length[b], N_TRACE)."""
        return self.rows[b, :self.length[b]]

    def grown(self, capacity: int) -> SubstepTrace:
        """A copy with room for ``capacity`` rows per car."""
        rows = np.zeros((self.rows.shape[0], capacity, self.rows.shape[2]))
        rows[:, :self.rows.shape[1]] = self.rows
        return SubstepTrace(rows, self.length.copy())


@dataclass(frozen=True)
class VehicleState:
    """One car's dynamic state, by name (a read-only view of a kernel state row)."""

    time_s: float
    """Time since reset [s]."""
    vx_mps: float
    """Longitudinal speed of the centre of gravity in the body frame [m/s]."""
    vy_mps: float
    """Lateral speed of the centre of gravity in the body frame [m/s]."""
    yaw_rate_rad_s: float
    """Yaw rate r [rad/s]."""
    wheel_front_rad_s: float
    """Spin of the front wheels [rad/s]."""
    wheel_rear_rad_s: float
    """Spin of the rear wheels [rad/s]."""
    soc: float
    """Battery state of charge [-]."""
    x_m: float
    """Position along the road [m]."""
    y_m: float
    """Position across the road [m]."""
    heading_rad: float
    """Heading psi [rad]."""
    accel_x_mps2: float
    """Acceleration along the body's x axis in the last substep [m/s^2]."""
    stopped: bool
    """Whether the episode has ended by the stop event."""

    @property
    def speed_mps(self) -> float:
        """Planar speed sqrt(v_x^2 + v_y^2) [m/s] (what the env reports)."""
        return math.sqrt(self.vx_mps * self.vx_mps + self.vy_mps * self.vy_mps)  # as the kernel


def state_view(row: np.ndarray) -> VehicleState:
    """The named view of a kernel state row (e.g. one of ``dp_expert.rollout.replay``'s)."""
    return VehicleState(
        time_s=float(row[K.S_T]), vx_mps=float(row[K.S_VX]), vy_mps=float(row[K.S_VY]),
        yaw_rate_rad_s=float(row[K.S_R]), wheel_front_rad_s=float(row[K.S_WF]),
        wheel_rear_rad_s=float(row[K.S_WR]), soc=float(row[K.S_SOC]), x_m=float(row[K.S_X]),
        y_m=float(row[K.S_Y]), heading_rad=float(row[K.S_PSI]),
        accel_x_mps2=float(row[K.S_AX]), stopped=bool(row[K.S_DONE] != 0.0))
