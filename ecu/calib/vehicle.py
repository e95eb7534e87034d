"""Schema of the shared vehicle calibration file (``ecu/calib/data/vehicles/*.yaml``).

The ECU (prediction model, throttle map of eq. 53) and the plant simulator read the same file,
as a real calibration is shared between a controller and its test bench. The plant-only
section ``plant`` is kept as parsed here and validated by ``plant_sim`` itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ecu.calib.loader import ConfigError, load_dataclass, rng


@dataclass(frozen=True)
class Chassis:
    mass_kg: float = field(metadata=rng(gt=0))
    yaw_inertia_kgm2: float = field(metadata=rng(gt=0))
    cog_to_front_axle_m: float = field(metadata=rng(gt=0))
    cog_to_rear_axle_m: float = field(metadata=rng(gt=0))
    length_m: float = field(metadata=rng(gt=0))
    width_m: float = field(metadata=rng(gt=0))
    cog_height_m: float = field(metadata=rng(gt=0))
    track_front_m: float = field(metadata=rng(gt=0))
    track_rear_m: float = field(metadata=rng(gt=0))
    roll_stiffness_front_share: float = field(metadata=rng(ge=0, le=1))

    @property
    def wheelbase_m(self) -> float:
        return self.cog_to_front_axle_m + self.cog_to_rear_axle_m


@dataclass(frozen=True)
class Wheels:
    effective_radius_m: float = field(metadata=rng(gt=0))
    front_inertia_kgm2: float = field(metadata=rng(gt=0))
    rear_inertia_kgm2: float = field(metadata=rng(gt=0))


@dataclass(frozen=True)
class TyreSingleTrack:
    """Pure-slip Magic Formula constants of eq. 37 (Table A1)."""

    Bx: float
    Cx: float = field(metadata=rng(gt=0))
    By: float
    Cy: float = field(metadata=rng(gt=0))


@dataclass(frozen=True)
class Steering:
    ratio: float = field(metadata=rng(gt=0))


@dataclass(frozen=True)
class Aero:
    air_density_kgpm3: float = field(metadata=rng(gt=0))
    frontal_area_m2: float = field(metadata=rng(gt=0))
    drag_coefficient: float = field(metadata=rng(ge=0))
    lift_coefficient: float = field(metadata=rng(ge=-2, le=2))
    downforce_front_share: float = field(metadata=rng(ge=0, le=1))


@dataclass(frozen=True)
class Resistance:
    rolling_coefficient: float = field(metadata=rng(ge=0, le=0.1))


@dataclass(frozen=True)
class Brakes:
    front_share: float = field(metadata=rng(ge=0, le=1))
    max_total_torque_nm: float = field(metadata=rng(gt=0))


@dataclass(frozen=True)
class EngineMap:
    """Steady-state engine torque over throttle position x engine speed."""

    rpm: list[float] = field(metadata=rng(gt=0))
    throttle: list[float] = field(metadata=rng(ge=0, le=1))
    torque_nm: list[list[float]]

    def validate(self) -> None:
        rpm = np.asarray(self.rpm)
        thr = np.asarray(self.throttle)
        if rpm.size < 2 or np.any(np.diff(rpm) <= 0):
            raise ConfigError("must be at least 2 strictly increasing speeds", field_path="rpm")
        if thr.size < 2 or np.any(np.diff(thr) <= 0) or thr[0] != 0.0 or thr[-1] != 1.0:
            raise ConfigError(
                "must rise strictly from 0 to 1 (closed to wide-open throttle)",
                field_path="throttle",
            )
        if len(self.torque_nm) != thr.size or any(len(r) != rpm.size for r in self.torque_nm):
            raise ConfigError(
                f"must be {thr.size} rows (throttle) of {rpm.size} values (rpm)",
                field_path="torque_nm",
            )
        tab = self.table()
        if np.any(np.diff(tab, axis=0) <= 0):
            raise ConfigError(
                "torque must rise strictly with throttle at every speed (eq. 53 inverts it)",
                field_path="torque_nm",
            )

    def table(self) -> np.ndarray:
        """Torque table [N m], shape (n_throttle, n_rpm)."""
        return np.asarray(self.torque_nm, dtype=float)


@dataclass(frozen=True)
class Engine:
    max_power_kw: float = field(metadata=rng(gt=0))
    idle_rpm: float = field(metadata=rng(gt=0))
    max_rpm: float = field(metadata=rng(gt=0))
    inertia_kgm2: float = field(metadata=rng(gt=0))
    map: EngineMap

    def validate(self) -> None:
        if self.max_rpm <= self.idle_rpm:
            raise ConfigError("must exceed idle_rpm", field_path="max_rpm")


@dataclass(frozen=True)
class Powertrain:
    layout: Literal["rear_wheel_drive"]
    differential_ratio: float = field(metadata=rng(gt=0))
    driveline_efficiency: float = field(metadata=rng(gt=0, le=1))
    gear_ratios: list[float] = field(metadata=rng(gt=0))
    engine: Engine

    def validate(self) -> None:
        g = self.gear_ratios
        if not g or any(b >= a for a, b in zip(g, g[1:], strict=False)):
            raise ConfigError("must be non-empty and strictly decreasing", field_path="gear_ratios")


@dataclass(frozen=True)
class VehicleCalibration:
    name: str
    gravity_mps2: float = field(metadata=rng(gt=9, lt=10.5))
    chassis: Chassis
    wheels: Wheels
    tyre_single_track: TyreSingleTrack
    road_friction_nominal: float = field(metadata=rng(gt=0, le=1.5))
    steering: Steering
    aero: Aero
    resistance: Resistance
    brakes: Brakes
    powertrain: Powertrain
    plant: dict[str, Any] = field(default_factory=dict)
    """Plant-only parameters, validated by plant_sim."""


def load_vehicle(path: str | Path) -> VehicleCalibration:
    """Load and validate a vehicle calibration file."""
    return load_dataclass(VehicleCalibration, path)
