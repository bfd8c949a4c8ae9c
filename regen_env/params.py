"""Model parameters: frozen dataclasses with units in the field names, and named presets.

Every value the physics uses lives here once. Values from the paper's Table 1 are marked
"Table 1"; everything else is ours, chosen for a 1.6 t dual-motor EV, with the reason next
to it. Derived quantities (wheelbase, axle inertia, motor base speed, ...) are properties,
never second defaults.

Overrides by dotted path (the env's ``params`` keyword) are :mod:`regen_env.overrides`.
An invalid value raises a ``ValueError`` that names the field.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any

from regen_env.profiles import MAX_GRADE_RAD, MAX_MU, MAX_SPEED_MPS


def _fail(owner: str, name: str, message: str) -> None:
    raise ValueError(f"{owner}.{name}: {message}")


def _check_real(owner: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        _fail(owner, name, f"must be a real number, got {value!r}")
    if not math.isfinite(float(value)):
        _fail(owner, name, f"must be finite, got {value!r}")
    return float(value)


def _validate(obj: Any, owner: str, positive: tuple[str, ...] = (),
              non_negative: tuple[str, ...] = ()) -> None:
    """Check every float field is a finite real number, and the sign rules given."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.type in ("float", float):
            _check_real(owner, f.name, value)
    for name in positive:
        if getattr(obj, name) <= 0:
            _fail(owner, name, f"must be > 0, got {getattr(obj, name)!r}")
    for name in non_negative:
        if getattr(obj, name) < 0:
            _fail(owner, name, f"must be >= 0, got {getattr(obj, name)!r}")


@dataclass(frozen=True)
class VehicleParams:
    """Chassis, inertia and resistance data of the car."""

    mass_kg: float = 1623.0
    """Curb mass with driver [kg] (Table 1)."""
    cg_to_front_axle_m: float = 1.09
    """Distance l_f from the centre of gravity to the front axle [m] (Table 1)."""
    cg_to_rear_axle_m: float = 1.07
    """Distance l_r from the centre of gravity to the rear axle [m] (Table 1)."""
    cg_height_m: float = 0.627
    """Height h of the centre of gravity [m] (Table 1)."""
    yaw_inertia_kg_m2: float = 2166.0
    """Yaw moment of inertia I_z [kg m^2] (Table 1)."""
    wheel_radius_m: float = 0.327
    """Effective rolling radius r_eff [m] (Table 1)."""
    wheel_inertia_kg_m2: float = 0.563
    """Spin inertia J of one wheel [kg m^2] (Table 1); an axle has two."""
    drag_coefficient: float = 0.29
    """Aerodynamic drag coefficient C_d [-] (a current compact EV)."""
    frontal_area_m2: float = 2.2
    """Frontal area A [m^2] (a current compact EV)."""
    air_density_kg_per_m3: float = 1.225
    """Air density rho [kg/m^3] (ISA sea level, 15 degC)."""
    rolling_resistance_coeff: float = 0.010
    """Rolling resistance coefficient f_r [-] (low-rolling-resistance tyres on asphalt)."""
    max_payload_kg: float = 500.0
    """Largest payload a profile may add [kg] (gross vehicle mass of about 2.1 t)."""
    gravity_mps2: float = 9.81
    """Gravitational acceleration g [m/s^2]."""
    abs_adhesion_use: float = 0.85
    """Share of the road's friction mu F_z the ABS lets a braking wheel use [-]. Where a
    wheel would slip deeper than the slip at which its Dugoff tire gives this share of
    mu F_z (about 10 % on a loaded front axle on dry asphalt, 3-5 % on the rear or at low
    mu), its brake torque is released, friction first, so it keeps rolling at that slip
    (docs: "Braking at the adhesion limit"). 1 switches the ABS off: wheels may lock."""

    def __post_init__(self) -> None:
        """Validate every field; raise ValueError naming the field."""
        if not 0.5 < self.abs_adhesion_use <= 1.0:
            _fail("vehicle", "abs_adhesion_use",
                  f"must be in (0.5, 1], got {self.abs_adhesion_use!r}")
        _validate(self, "vehicle",
                  positive=("mass_kg", "cg_to_front_axle_m", "cg_to_rear_axle_m", "cg_height_m",
                            "yaw_inertia_kg_m2", "wheel_radius_m", "wheel_inertia_kg_m2",
                            "gravity_mps2"),
                  non_negative=("drag_coefficient", "frontal_area_m2", "air_density_kg_per_m3",
                                "rolling_resistance_coeff", "max_payload_kg"))

    @property
    def wheelbase_m(self) -> float:
        """Wheelbase L = l_f + l_r [m]."""
        return self.cg_to_front_axle_m + self.cg_to_rear_axle_m

    @property
    def axle_inertia_kg_m2(self) -> float:
        """Spin inertia of one axle, J_axle = 2 J [kg m^2]."""
        return 2.0 * self.wheel_inertia_kg_m2

    @property
    def aero_drag_n_per_mps2(self) -> float:
        """Drag force per squared speed, 1/2 rho C_d A [N/(m/s)^2]."""
        return 0.5 * self.air_density_kg_per_m3 * self.drag_coefficient * self.frontal_area_m2


@dataclass(frozen=True)
class TireParams:
    """Dugoff tire stiffnesses, per axle (two tires together)."""

    long_stiffness_front_n: float = 1.5e5
    """Longitudinal slip stiffness C_x of the front axle [N per unit slip] (about 19 F_z per
    tire at the static load)."""
    long_stiffness_rear_n: float = 1.5e5
    """Longitudinal slip stiffness C_x of the rear axle [N per unit slip]."""
    cornering_stiffness_front_n_per_rad: float = 1.0e5
    """Cornering stiffness C_alpha of the front axle [N/rad] (compact-car tyres)."""
    cornering_stiffness_rear_n_per_rad: float = 1.1e5
    """Cornering stiffness C_alpha of the rear axle [N/rad] (slightly stiffer: understeer)."""

    def __post_init__(self) -> None:
        """Validate every field; raise ValueError naming the field."""
        _validate(self, "tire", positive=tuple(f.name for f in dataclasses.fields(self)))


@dataclass(frozen=True)
class MotorParams:
    """One axle's electric machine, its fixed gear and its efficiency.

    The efficiency map is generated from the loss model below (copper ~ T^2, iron ~ omega,
    windage ~ omega^3, constant), unless ``efficiency_map_file`` names a CSV or NPZ map
    (see :mod:`regen_env.motor_map`).
    """

    peak_torque_nm: float = 250.0
    """Peak motor-shaft torque up to base speed [N m] (a 100 kW PMSM class)."""
    rated_power_kw: float = 100.0
    """Constant-power limit above base speed [kW]."""
    max_speed_rpm: float = 12000.0
    """Maximum motor speed [rpm]; zero torque above it."""
    gear_ratio: float = 9.0
    """Fixed reduction G between motor and wheel [-] (omega_m = G omega_wheel)."""
    copper_loss_w_per_nm2: float = 0.08
    """Copper loss coefficient [W/(N m)^2]: 5 kW at peak torque."""
    iron_loss_w_per_rad_s: float = 1.2
    """Iron loss coefficient [W/(rad/s)]: 1.5 kW at maximum speed."""
    windage_loss_w_per_rad3_s3: float = 2.5e-7
    """Windage/friction loss coefficient [W/(rad/s)^3]: 0.5 kW at maximum speed."""
    constant_loss_w: float = 200.0
    """Speed- and torque-independent loss (inverter, cooling pump) [W]."""
    efficiency_floor: float = 0.05
    """Smallest map value [-]: where the loss model exceeds the shaft power (near zero torque or
    speed) the generator is taken to deliver this fraction instead of drawing from the battery;
    the energy there is negligible."""
    efficiency_map_file: str | None = None
    """Path of a CSV or NPZ efficiency map to use instead of the loss model."""

    def __post_init__(self) -> None:
        """Validate every field; raise ValueError naming the field."""
        owner = "motor"
        _validate(self, owner,
                  positive=("peak_torque_nm", "rated_power_kw", "max_speed_rpm", "gear_ratio"),
                  non_negative=("copper_loss_w_per_nm2", "iron_loss_w_per_rad_s",
                                "windage_loss_w_per_rad3_s3", "constant_loss_w"))
        if not 0.0 < self.efficiency_floor <= 1.0:
            _fail(owner, "efficiency_floor", f"must be in (0, 1], got {self.efficiency_floor!r}")
        if self.base_speed_rad_s >= self.max_speed_rad_s:
            _fail(owner, "rated_power_kw", "base speed (power / peak torque) must be below "
                  "max_speed_rpm")
        if self.efficiency_map_file is not None and not isinstance(self.efficiency_map_file, str):
            _fail(owner, "efficiency_map_file", "must be a path string or None")

    @property
    def max_speed_rad_s(self) -> float:
        """Maximum motor speed [rad/s]."""
        return self.max_speed_rpm * 2.0 * math.pi / 60.0

    @property
    def base_speed_rad_s(self) -> float:
        """Base speed where the constant-power region starts [rad/s]."""
        return self.rated_power_kw * 1e3 / self.peak_torque_nm

    @property
    def peak_wheel_torque_nm(self) -> float:
        """Peak torque at the wheels of this axle, G times the shaft peak [N m]."""
        return self.gear_ratio * self.peak_torque_nm


@dataclass(frozen=True)
class BatteryParams:
    """Traction battery: open-circuit voltage table, charging resistance, limits (eq. 24-26)."""

    capacity_kwh: float = 60.0
    """Usable energy content [kWh]."""
    nominal_voltage_v: float = 360.0
    """Nominal voltage, used to turn capacity into charge [V]: within the open-circuit
    voltage table's range (a nominal voltage alone changes the charge, not the voltages)."""
    charge_resistance_ohm: float = 0.1
    """Internal resistance R_chg while charging [ohm]."""
    soc_points: tuple[float, ...] = (0.0, 0.2, 0.8, 1.0)
    """State-of-charge breakpoints of the open-circuit voltage table [-]."""
    open_circuit_voltage_v: tuple[float, ...] = (320.0, 350.0, 370.0, 395.0)
    """Open-circuit voltage U_oc at ``soc_points`` [V] (NMC-like curve around 360 V)."""
    initial_soc: float = 0.6
    """State of charge at reset [-]."""
    max_charge_current_a: float = 400.0
    """Charging current limit [A] (about 2.4C, about 150 kW): regeneration above it goes to
    the friction brakes."""

    def __post_init__(self) -> None:
        """Validate every field; raise ValueError naming the field."""
        owner = "battery"
        _validate(self, owner, positive=("capacity_kwh", "nominal_voltage_v",
                                         "charge_resistance_ohm", "max_charge_current_a"))
        soc = _real_tuple(owner, "soc_points", self.soc_points)
        volts = _real_tuple(owner, "open_circuit_voltage_v", self.open_circuit_voltage_v)
        if len(soc) != len(volts) or len(soc) < 2:
            _fail(owner, "open_circuit_voltage_v", "needs as many values as soc_points (>= 2)")
        if any(b <= a for a, b in zip(soc, soc[1:], strict=False)) or soc[0] > 0 or soc[-1] < 1:
            _fail(owner, "soc_points", "must increase strictly and cover [0, 1]")
        if min(volts) <= 0:
            _fail(owner, "open_circuit_voltage_v", "must be > 0")
        if any(b < a for a, b in zip(volts, volts[1:], strict=False)):  # a cell's U_oc rises
            _fail(owner, "open_circuit_voltage_v", "must not decrease as soc_points increase")
        if not 0.0 <= self.initial_soc < 1.0:
            _fail(owner, "initial_soc", f"must be in [0, 1), got {self.initial_soc!r}")
        if not min(volts) <= self.nominal_voltage_v <= max(volts):
            _fail(owner, "nominal_voltage_v", f"must lie within open_circuit_voltage_v "
                  f"({min(volts)}-{max(volts)} V), got {self.nominal_voltage_v!r}: scale "
                  f"the table with it (it sets the charge a kWh holds, not the voltages)")

    @property
    def capacity_as(self) -> float:
        """Charge capacity [A s]."""
        return self.capacity_kwh * 3.6e6 / self.nominal_voltage_v


def _real_tuple(owner: str, name: str, value: Any) -> tuple[float, ...]:
    if isinstance(value, str) or not hasattr(value, "__iter__"):
        _fail(owner, name, f"must be a sequence of numbers, got {value!r}")
    return tuple(_check_real(owner, name, v) for v in value)


@dataclass(frozen=True)
class ScenarioParams:
    """Defaults for the profile fields a profile leaves out (docs/contracts.md)."""

    v0_mps: float = 28.0
    """Initial speed [m/s] (the paper's setup)."""
    mu: float = 0.9
    """Tire-road friction coefficient [-] (dry asphalt)."""
    grade_rad: float = 0.0
    """Road grade, positive uphill [rad] (the paper's scenarios are level)."""

    def __post_init__(self) -> None:
        """Validate every field with the bounds a profile's own fields have."""
        _validate(self, "scenario", positive=("v0_mps", "mu"))
        if self.v0_mps > MAX_SPEED_MPS:
            _fail("scenario", "v0_mps", f"must be <= {MAX_SPEED_MPS} m/s, got {self.v0_mps!r}")
        if self.mu > MAX_MU:
            _fail("scenario", "mu", f"must be <= {MAX_MU}, got {self.mu!r}")
        if abs(self.grade_rad) > MAX_GRADE_RAD:
            _fail("scenario", "grade_rad", f"must satisfy |grade| <= {MAX_GRADE_RAD} rad")


MAX_SUBSTEP_S = 0.1
"""Longest substep accepted [s]: twice the default. The substep study asked for up to 250 ms,
but on generated profiles, whose 0.1 s knots end every substep, so no substep it ran was
longer than 0.1 s. On a paper-like profile at 0.25 s a 2 m/s stop took 0.75 s instead of
0.43 s, and at 0.5 s the car sped up again with the tire-slip sink falling by kJ
(2026-12-25, a user's probe; docs/model.md)."""


@dataclass(frozen=True)
class SimParams:
    """Integration and episode-end settings."""

    control_interval_s: float = 0.5
    """Time between two actions [s] (the paper's DP stage)."""
    substep_s: float = 0.05
    """Longest physics substep [s], at most :data:`MAX_SUBSTEP_S`. Substeps end at every
    pedal kink; halving this one changes an episode's battery energy
    by under 0.1 % in 11 of the generator's 15 families, and in the other four by up to
    0.21 % (taps; emergency stops 0.19 %; without a rate limit press_release and ice_patch
    0.12-0.13 %; scripts/physics_checks.py halving-families), 0.245 % for one taps profile
    on other levels, always under 0.3 % (tests/test_dynamics.py); from 25 ms by 0.10 % at
    most (docs/model.md, "Integration and the energy ledger")."""
    stop_speed_mps: float = 0.3
    """Below this speed the car counts as stopped and the episode terminates [m/s]."""
    slip_speed_floor_mps: float = 1.0
    """Floor of the slip and slip-angle denominators [m/s] (as CommonRoad's drift model), at
    least the speed a 1 g stop sheds in one substep, ``vehicle.gravity_mps2 * substep_s``
    (checked by :class:`Preset`)."""

    def __post_init__(self) -> None:
        """Validate every field; raise ValueError naming the field."""
        _validate(self, "sim", positive=tuple(f.name for f in dataclasses.fields(self)))
        if self.substep_s > self.control_interval_s:
            _fail("sim", "substep_s", "must not exceed control_interval_s")
        if self.substep_s > MAX_SUBSTEP_S:
            _fail("sim", "substep_s", f"must be at most {MAX_SUBSTEP_S} s, got "
                  f"{self.substep_s!r}: longer substeps are not verified, and at 0.5 s a "
                  f"slow stop gains energy (docs/model.md, \"Integration and the energy "
                  f"ledger\")")


@dataclass(frozen=True)
class Preset:
    """A complete parameter set for the model."""

    name: str = "paper"
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    tire: TireParams = field(default_factory=TireParams)
    front_motor: MotorParams = field(default_factory=MotorParams)
    rear_motor: MotorParams = field(default_factory=MotorParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    scenario: ScenarioParams = field(default_factory=ScenarioParams)
    sim: SimParams = field(default_factory=SimParams)

    def __post_init__(self) -> None:
        """Check the rules across sections; raise ValueError naming the field.

        The slip-speed floor must be at least the speed a 1 g stop sheds in one substep:
        below it the slip's denominator changes by more than itself within a substep, and
        near a stop the car sped up again with the tire-slip sink falling (0.2 m/s with
        0.1 s substeps, or 0.1 with 0.05 s, at stop speeds of 0.01-0.05 m/s; clean from
        g times the substep on a grid of substeps 0.01-0.1 s, stop speeds 0.01-0.3 m/s,
        five stops and three levels; docs/model.md, "Integration and the energy ledger").
        """
        least = self.vehicle.gravity_mps2 * self.sim.substep_s
        if self.sim.slip_speed_floor_mps < least - 1e-12:
            _fail("sim", "slip_speed_floor_mps", f"must be at least vehicle.gravity_mps2 * "
                  f"sim.substep_s = {least:.4g} m/s (the speed a 1 g stop sheds in a "
                  f"substep), got {self.sim.slip_speed_floor_mps!r}: lower the substep "
                  f"with it")


PRESETS: dict[str, Preset] = {
    "paper": Preset(),
    # The same car without the battery's charging limit: the paper models none.
    "paper_uncapped": Preset(name="paper_uncapped",
                             battery=BatteryParams(max_charge_current_a=1e6)),
}
"""Named parameter sets; ``paper`` is the default of the env."""

_SECTIONS = tuple(f.name for f in dataclasses.fields(Preset) if f.name != "name")


def get_preset(name: str) -> Preset:
    """Return the named preset.

    Raises:
        ValueError: if ``name`` is not a known preset.
    """
    if name not in PRESETS:
        raise ValueError(f"preset: unknown preset {name!r}; known: {sorted(PRESETS)}")
    return PRESETS[name]
