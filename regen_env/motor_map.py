r"""Electric-machine efficiency maps (eq. 21-22): generated from a loss model, or loaded.

A map gives the generating efficiency eta(T_m, omega_m) on a grid of motor-shaft speed
[rad/s] and torque [N m]. The kernel interpolates the map's *losses* P_shaft (1 - eta)
bilinearly and clips at the grid's edges (:func:`regen_env.powertrain.map_efficiency`):
losses are smooth where eta is not (near zero torque it drops steeply to the floor), and
at the grid's own points the map's values come back exactly. Generated power is
P_e = T_m * omega_m * eta, so nothing ever divides by eta.

File formats (both describe the same three arrays):

- NPZ with arrays ``speed_rad_s`` (S,), ``torque_nm`` (T,) and ``efficiency`` (S, T).
- CSV whose first row is ``speed_rad_s\torque_nm,T_0,T_1,...`` and whose every further row
  is ``omega_i,eta(omega_i,T_0),eta(omega_i,T_1),...``.

Axes must be finite, non-negative and strictly increasing with at least two points; every
efficiency must lie in (0, 1]. Anything else raises ``ValueError`` naming the file. A map
whose axes end below the motor's top speed or peak torque is accepted with a
:class:`MapCoverageWarning`: past its edges the kernel holds the edge's losses.
"""

from __future__ import annotations

import csv
import io
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from regen_env.atomic import atomic_write, atomic_write_text
from regen_env.params import MotorParams


class MapCoverageWarning(UserWarning):
    """A motor's efficiency map ends below the speeds or torques the motor reaches."""


CSV_CORNER = "speed_rad_s\\torque_nm"
"""Top-left cell of a CSV map."""


@dataclass(frozen=True)
class EfficiencyMap:
    """Generating efficiency of one machine on a (speed, torque) grid."""

    speed_rad_s: np.ndarray
    """Motor speed axis [rad/s]. Shape: (S,)."""
    torque_nm: np.ndarray
    """Motor torque axis [N m]. Shape: (T,)."""
    efficiency: np.ndarray
    """Efficiency eta in (0, 1]. Shape: (S, T)."""
    source: str = "generated"
    """Where the map came from (a file path or "loss model"), for error messages."""

    def __post_init__(self) -> None:
        """Convert to read-only float64 arrays and validate; raise ValueError naming the source."""
        for name in ("speed_rad_s", "torque_nm", "efficiency"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        for name in ("speed_rad_s", "torque_nm"):
            axis = getattr(self, name)
            if axis.ndim != 1 or axis.size < 2:
                self._fail(f"{name} must be 1-D with at least 2 points, got shape {axis.shape}")
            if not np.all(np.isfinite(axis)) or axis[0] < 0 or np.any(np.diff(axis) <= 0):
                self._fail(f"{name} must be finite, >= 0 and strictly increasing")
        shape = (self.speed_rad_s.size, self.torque_nm.size)
        if self.efficiency.shape != shape:
            self._fail(f"efficiency must have shape {shape} (speed, torque), "
                       f"got {self.efficiency.shape}")
        eta = self.efficiency
        if not np.all(np.isfinite(eta)) or np.any(eta <= 0) or np.any(eta > 1):
            self._fail("efficiency values must lie in (0, 1]")

    def _fail(self, message: str) -> None:
        raise ValueError(f"efficiency map {self.source}: {message}")

    def loss_table(self) -> np.ndarray:
        """Losses P_shaft (1 - eta) at the grid's points [W]. Shape: (S, T).

        Where the shaft power is zero (a zero torque or speed axis value) eta says nothing
        about the loss; it is extrapolated linearly from the two nearest points along the
        torque axis (the zero-speed column along the speed axis), floored at 0.
        """
        w, t = np.meshgrid(self.speed_rad_s, self.torque_nm, indexing="ij")
        shaft = w * t
        loss = shaft * (1.0 - self.efficiency)
        for j in np.flatnonzero(self.torque_nm == 0.0):
            loss[:, j] = _extrapolate(self.torque_nm, loss.T, int(j))
        for i in np.flatnonzero(self.speed_rad_s == 0.0):
            loss[i, :] = _extrapolate(self.speed_rad_s, loss, int(i))
        return np.maximum(loss, 0.0)

    def packed(self) -> np.ndarray:
        """The map as the kernel reads it: speed and torque axes, eta, losses, smallest eta."""
        return np.concatenate([self.speed_rad_s, self.torque_nm, self.efficiency.ravel(),
                               self.loss_table().ravel(), [float(self.efficiency.min())]])

    def efficiency_at(self, torque_nm: np.ndarray | float,
                      speed_rad_s: np.ndarray | float) -> np.ndarray:
        """Interpolate the map with the kernel's own routine (for plots and tests)."""
        from regen_env.powertrain import map_efficiency  # the kernel owns the one routine

        flat = self.packed()
        ns, nt = self.efficiency.shape
        t, w = np.broadcast_arrays(np.asarray(torque_nm, dtype=np.float64),
                                   np.asarray(speed_rad_s, dtype=np.float64))
        out = np.empty(t.shape)
        for idx in np.ndindex(t.shape):
            out[idx] = map_efficiency(flat, 0, ns, nt, float(w[idx]), float(t[idx]))
        return out


def _extrapolate(axis: np.ndarray, rows: np.ndarray, k: int) -> np.ndarray:
    """Row k of ``rows`` (indexed along ``axis``) from its two nearest neighbours, linearly."""
    a, b = (k + 1, k + 2) if k + 2 < axis.size else (k - 1, k - 2)
    if not 0 <= b < axis.size:  # a two-point axis: hold the neighbour
        return rows[a].copy()
    slope = (rows[b] - rows[a]) / (axis[b] - axis[a])
    return rows[a] + slope * (axis[k] - axis[a])


def loss_model_map(motor: MotorParams, n_speed: int = 49, n_torque: int = 41) -> EfficiencyMap:
    """Generate a map from the motor's loss model: eta = 1 - P_loss / P_shaft, floored.

    P_loss = k_cu T^2 + k_fe omega + k_w omega^3 + P_0. Where the losses exceed the shaft power
    (near zero torque or speed) the map takes ``motor.efficiency_floor``.
    """
    speed = np.linspace(0.0, motor.max_speed_rad_s, n_speed)
    torque = np.linspace(0.0, motor.peak_torque_nm, n_torque)
    w, t = np.meshgrid(speed, torque, indexing="ij")
    loss = (motor.copper_loss_w_per_nm2 * t**2 + motor.iron_loss_w_per_rad_s * w
            + motor.windage_loss_w_per_rad3_s3 * w**3 + motor.constant_loss_w)
    shaft = t * w
    with np.errstate(divide="ignore", invalid="ignore"):
        eta = np.where(shaft > 0, 1.0 - loss / np.where(shaft > 0, shaft, 1.0), 0.0)
    eta = np.clip(eta, motor.efficiency_floor, 1.0)
    return EfficiencyMap(speed, torque, eta, source="loss model")


def motor_efficiency_map(motor: MotorParams) -> EfficiencyMap:
    """The motor's map: its file if one is named, else the loss model."""
    if not motor.efficiency_map_file:
        return loss_model_map(motor)
    emap = load_efficiency_map(motor.efficiency_map_file)
    top_speed, top_torque = float(emap.speed_rad_s[-1]), float(emap.torque_nm[-1])
    if top_speed < motor.max_speed_rad_s * (1 - 1e-9) or top_torque < motor.peak_torque_nm * (
            1 - 1e-9):
        warnings.warn(f"efficiency map {emap.source}: covers speeds up to {top_speed:g} rad/s "
                      f"and torques up to {top_torque:g} N m, but the motor reaches "
                      f"{motor.max_speed_rad_s:g} rad/s and {motor.peak_torque_nm:g} N m; "
                      f"beyond the map its edge's losses are used", MapCoverageWarning,
                      stacklevel=2)
    return emap


def load_efficiency_map(path: str | os.PathLike) -> EfficiencyMap:
    """Load a CSV or NPZ map (formats in the module docstring).

    Raises:
        ValueError: naming the file, if it is missing, malformed or has invalid values.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"efficiency map {p}: file not found")
    suffix = p.suffix.lower()
    if suffix == ".npz":
        return _load_npz(p)
    if suffix == ".csv":
        return _load_csv(p)
    raise ValueError(f"efficiency map {p}: unsupported extension {suffix!r} (use .csv or .npz)")


def _load_npz(p: Path) -> EfficiencyMap:
    try:
        with np.load(p, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception as exc:  # zip, pickle or format errors: a corrupt or foreign file
        raise ValueError(f"efficiency map {p}: not a readable NPZ file ({exc})") from exc
    missing = {"speed_rad_s", "torque_nm", "efficiency"} - set(arrays)
    if missing:
        raise ValueError(f"efficiency map {p}: missing arrays {sorted(missing)}")
    return EfficiencyMap(arrays["speed_rad_s"], arrays["torque_nm"], arrays["efficiency"],
                         source=str(p))


def _load_csv(p: Path) -> EfficiencyMap:
    with p.open(newline="") as fh:
        rows = [r for r in csv.reader(fh) if r]
    if len(rows) < 3 or rows[0][0].strip() != CSV_CORNER:
        raise ValueError(f"efficiency map {p}: first cell must be {CSV_CORNER!r} and at least "
                         "two speed rows must follow")
    try:
        torque = [float(v) for v in rows[0][1:]]
        body = [[float(v) for v in r] for r in rows[1:]]
    except ValueError as exc:
        raise ValueError(f"efficiency map {p}: non-numeric cell ({exc})") from exc
    if any(len(r) != len(torque) + 1 for r in body):
        raise ValueError(f"efficiency map {p}: every row needs {len(torque) + 1} cells")
    table = np.array(body)
    return EfficiencyMap(table[:, 0], np.array(torque), table[:, 1:], source=str(p))


def save_efficiency_map(emap: EfficiencyMap, path: str | os.PathLike) -> None:
    """Write a map as CSV or NPZ (chosen by the extension), atomically.

    A CSV cut at a line boundary would load as a smaller valid map, so it is written whole
    or not at all (:func:`regen_env.atomic.atomic_write`).
    """
    p = Path(path)
    if p.suffix.lower() == ".npz":
        atomic_write(p, lambda fh: np.savez(fh, speed_rad_s=emap.speed_rad_s,
                                            torque_nm=emap.torque_nm,
                                            efficiency=emap.efficiency))
        return
    text = io.StringIO(newline="")
    writer = csv.writer(text)
    writer.writerow([CSV_CORNER, *map(repr, emap.torque_nm.tolist())])
    for w, row in zip(emap.speed_rad_s.tolist(), emap.efficiency.tolist(), strict=True):
        writer.writerow([repr(w), *map(repr, row)])
    atomic_write_text(p, text.getvalue())
