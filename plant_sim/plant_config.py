"""Schema of the plant-only section ``plant:`` of the shared vehicle calibration file.

The shared sections (Table A1/A2: mass, geometry, MF constants of the ECU model, engine map,
gear ratios, brake split) are read through :mod:`ecu.calib.vehicle`; this module validates what
only the simulator needs: the fuller per-axle tyre model, relaxation lengths, suspension load
transfer, EPS, gearbox and converter, brake actuator and ABS. Load with :func:`load_plant`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ecu.calib.loader import ConfigError, from_mapping, rng
from ecu.calib.vehicle import VehicleCalibration, load_vehicle

__all__ = [
    "AbsParams",
    "BrakeActuatorParams",
    "ConverterParams",
    "EpsParams",
    "GearboxParams",
    "IdleControlParams",
    "LockupParams",
    "LowSpeedParams",
    "PlantParams",
    "SafeStopParams",
    "SuspensionParams",
    "TractionControlParams",
    "TyreParams",
    "Tyres",
    "load_plant",
]


def _check_table(xs: list[float], name: str, *, lo: float | None = None) -> None:
    if len(xs) < 2 or any(b <= a for a, b in zip(xs, xs[1:], strict=False)):
        raise ConfigError("must be at least 2 strictly increasing values", field_path=name)
    if lo is not None and xs[0] != lo:
        raise ConfigError(f"must start at {lo:g}", field_path=name)


@dataclass(frozen=True)
class TyreParams:
    """Magic Formula (Pacejka 2002 form, no camber, no shifts) of one axle's tyres.

    Pure slip: D = mu * (pD1 + pD2 dfz) Fz, C = pC1, E = pE1 + pE2 dfz,
    K_x = Fz (pKx1 + pKx2 dfz) exp(pKx3 dfz), K_y = pKy1 Fz0 sin(2 atan(Fz / (pKy2 Fz0))),
    B = K / (C D), with dfz = (Fz - Fz0) / Fz0 and mu the road adhesion. Combined slip:
    G_xa = cos(rCx1 atan(rBx1 cos(atan(rBx2 kappa)) alpha)),
    G_yk = cos(rCy1 atan(rBy1 cos(atan(rBy2 alpha)) kappa)).
    """

    nominal_load_n: float = field(metadata=rng(gt=0))
    pCx1: float = field(metadata=rng(gt=1.0, lt=2.0))
    pDx1: float = field(metadata=rng(gt=0, le=1.0))
    pDx2: float = field(metadata=rng(ge=-0.5, le=0.0))
    pEx1: float = field(metadata=rng(le=1.0))
    pEx2: float
    pKx1: float = field(metadata=rng(gt=0))
    pKx2: float
    pKx3: float
    pCy1: float = field(metadata=rng(gt=1.0, lt=2.0))
    pDy1: float = field(metadata=rng(gt=0, le=1.0))
    pDy2: float = field(metadata=rng(ge=-0.5, le=0.0))
    pEy1: float = field(metadata=rng(le=1.0))
    pEy2: float
    pKy1: float = field(metadata=rng(gt=0))
    pKy2: float = field(metadata=rng(gt=0))
    rBx1: float = field(metadata=rng(gt=0))
    rBx2: float = field(metadata=rng(ge=0))
    rCx1: float = field(metadata=rng(gt=0, lt=1.5))
    rBy1: float = field(metadata=rng(gt=0))
    rBy2: float = field(metadata=rng(ge=0))
    rCy1: float = field(metadata=rng(gt=0, lt=1.5))
    relaxation_length_long_m: float = field(metadata=rng(gt=0.01, le=2.0))
    relaxation_length_lat_m: float = field(metadata=rng(gt=0.01, le=2.0))

    def validate(self) -> None:
        # The road adhesion mu must bound the tyre: friction coefficient <= mu at every load
        # Fz >= 0 (dfz >= -1), so the peak factor must not exceed 1 at zero load.
        if self.pDx1 - self.pDx2 > 1.0 + 1e-12:
            raise ConfigError(
                "pDx1 - pDx2 must be <= 1 (peak <= mu Fz at all loads)", field_path="pDx2"
            )
        if self.pDy1 - self.pDy2 > 1.0 + 1e-12:
            raise ConfigError(
                "pDy1 - pDy2 must be <= 1 (peak <= mu Fz at all loads)", field_path="pDy2"
            )
        for e1, e2, name in ((self.pEx1, self.pEx2, "pEx2"), (self.pEy1, self.pEy2, "pEy2")):
            if max(e1 - e2, e1 + 2.0 * e2) > 1.0:
                raise ConfigError("curvature factor E must stay <= 1 up to 3 Fz0", field_path=name)
        if self.pKx1 - self.pKx2 <= 0 or self.pKx1 + 2.0 * self.pKx2 <= 0:
            raise ConfigError("slip stiffness must stay positive up to 3 Fz0", field_path="pKx2")


@dataclass(frozen=True)
class Tyres:
    front: TyreParams
    rear: TyreParams


@dataclass(frozen=True)
class LowSpeedParams:
    """Slip damping that takes over from the speed-proportional relaxation decay near 0 m/s.

    Below ``threshold_mps`` an extra slip proportional to the slip velocity (Pacejka's
    low-speed damping) is blended in with weight 0.5 (1 + cos(pi |Vx| / threshold)), sized
    from the damping ratios of the tyre spring (stiffness / relaxation length) against a
    quarter of the vehicle mass (body modes) or the wheel inertia (spin mode).
    """

    threshold_mps: float = field(metadata=rng(gt=0, le=5.0))
    damping_ratio_long: float = field(metadata=rng(ge=0, le=3.0))
    damping_ratio_lat: float = field(metadata=rng(ge=0, le=3.0))


@dataclass(frozen=True)
class SuspensionParams:
    """Quasi-static load transfer (roll-centre heights) with a first-order suspension lag."""

    roll_centre_height_front_m: float = field(metadata=rng(ge=0, le=0.5))
    roll_centre_height_rear_m: float = field(metadata=rng(ge=0, le=0.5))
    load_transfer_time_constant_s: float = field(metadata=rng(gt=0, le=1.0))
    roll_gradient_rad_per_mps2: float = field(metadata=rng(ge=0, le=0.05))
    pitch_gradient_rad_per_mps2: float = field(metadata=rng(ge=0, le=0.05))


@dataclass(frozen=True)
class EpsParams:
    """Steering actuator: transport delay, first-order lag, rate and angle limits."""

    delay_s: float = field(metadata=rng(ge=0, le=0.5))
    time_constant_s: float = field(metadata=rng(ge=0, le=1.0))
    rate_limit_deg_per_s: float = field(metadata=rng(gt=0))
    max_angle_deg: float = field(metadata=rng(gt=0))


@dataclass(frozen=True)
class IdleControlParams:
    """PI idle-speed controller adding throttle to hold the engine at ``idle_rpm``."""

    kp_per_rpm: float = field(metadata=rng(ge=0))
    ki_per_rpm_s: float = field(metadata=rng(ge=0))
    max_throttle: float = field(metadata=rng(ge=0, le=0.5))


@dataclass(frozen=True)
class GearboxParams:
    """Shift schedule over throttle (vehicle speed thresholds per gear change) and timing.

    ``upshift_speed_kph[i]`` are the speeds of the shift from gear i+1 to i+2 at the throttle
    positions ``throttle``; ``downshift_speed_kph[i]`` those of the shift from gear i+2 back to
    i+1 (lower: the hysteresis).
    """

    throttle: list[float] = field(metadata=rng(ge=0, le=1))
    upshift_speed_kph: list[list[float]]
    downshift_speed_kph: list[list[float]]
    shift_time_s: float = field(metadata=rng(gt=0, le=2.0))
    min_time_in_gear_s: float = field(metadata=rng(ge=0, le=5.0))

    def validate(self) -> None:
        _check_table(self.throttle, "throttle", lo=0.0)
        if self.throttle[-1] != 1.0:
            raise ConfigError("must end at 1", field_path="throttle")
        n = len(self.throttle)
        if len(self.upshift_speed_kph) != len(self.downshift_speed_kph):
            raise ConfigError(
                "needs as many rows as upshift_speed_kph", field_path="downshift_speed_kph"
            )
        for name, tab in (
            ("upshift_speed_kph", self.upshift_speed_kph),
            ("downshift_speed_kph", self.downshift_speed_kph),
        ):
            if any(len(row) != n for row in tab):
                raise ConfigError(f"every row needs {n} values (one per throttle)", field_path=name)
            if any(v <= 0 for row in tab for v in row):
                raise ConfigError("speeds must be > 0", field_path=name)
        for i, (up, dn) in enumerate(
            zip(self.upshift_speed_kph, self.downshift_speed_kph, strict=True)
        ):
            if any(d >= u for u, d in zip(up, dn, strict=True)):
                raise ConfigError(
                    f"row {i}: downshift speed must be below the upshift speed (hysteresis)",
                    field_path="downshift_speed_kph",
                )
        for name, tab in (
            ("upshift_speed_kph", self.upshift_speed_kph),
            ("downshift_speed_kph", self.downshift_speed_kph),
        ):
            for j in range(n):
                col = [row[j] for row in tab]
                if any(b <= a for a, b in zip(col, col[1:], strict=False)):
                    raise ConfigError(
                        "speeds must rise with the gear at every throttle", field_path=name
                    )


@dataclass(frozen=True)
class ConverterParams:
    """Torque converter: K-factor [rpm/sqrt(N m)] and torque ratio over speed ratio.

    Pump torque = (n_engine / K)^2. Beyond the last tabulated speed ratio the capacity 1/K^2
    falls linearly to zero at speed ratio 1 (no torque without slip); in overrun (turbine
    faster than pump) the converter couples with torque ratio 1 and the capacity at the
    inverse speed ratio.
    """

    speed_ratio: list[float] = field(metadata=rng(ge=0, lt=1))
    k_factor_rpm_per_sqrt_nm: list[float] = field(metadata=rng(gt=0))
    torque_ratio: list[float] = field(metadata=rng(ge=1, le=4))

    def validate(self) -> None:
        _check_table(self.speed_ratio, "speed_ratio", lo=0.0)
        n = len(self.speed_ratio)
        for name in ("k_factor_rpm_per_sqrt_nm", "torque_ratio"):
            if len(getattr(self, name)) != n:
                raise ConfigError(f"needs {n} values (one per speed ratio)", field_path=name)


@dataclass(frozen=True)
class LockupParams:
    """Converter lock-up clutch: engagement conditions and capacity ramp."""

    min_gear: int = field(metadata=rng(ge=1))
    engage_speed_kph: float = field(metadata=rng(gt=0))
    release_speed_kph: float = field(metadata=rng(gt=0))
    max_torque_nm: float = field(metadata=rng(gt=0))
    engage_time_s: float = field(metadata=rng(gt=0, le=5.0))
    release_brake_torque_nm: float = field(metadata=rng(ge=0))

    def validate(self) -> None:
        if self.release_speed_kph >= self.engage_speed_kph:
            raise ConfigError(
                "must be below engage_speed_kph (hysteresis)", field_path="release_speed_kph"
            )


@dataclass(frozen=True)
class TractionControlParams:
    """Engine-torque traction control (ASR) on the driven rear wheels' slip."""

    enabled: bool
    slip_on: float = field(metadata=rng(gt=0, lt=2))
    slip_off: float = field(metadata=rng(gt=0, lt=2))
    cut_rate_per_s: float = field(metadata=rng(gt=0))
    restore_rate_per_s: float = field(metadata=rng(gt=0))
    min_speed_mps: float = field(metadata=rng(gt=0, le=5.0))

    def validate(self) -> None:
        if self.slip_off >= self.slip_on:
            raise ConfigError("must be below slip_on (hysteresis)", field_path="slip_off")


@dataclass(frozen=True)
class BrakeActuatorParams:
    """Hydraulic brake actuator: transport delay, first-order lag with a build-up rate limit
    (the pressure cannot rise faster than the pump/booster delivers), standstill hold."""

    delay_s: float = field(metadata=rng(ge=0, le=0.5))
    time_constant_s: float = field(metadata=rng(ge=0, le=1.0))
    build_rate_nmps: float = field(metadata=rng(gt=0))
    """Largest rise of the total brake torque [N m/s] (release is not limited)."""
    standstill_speed_mps: float = field(metadata=rng(gt=0, le=0.5))
    hold_torque_nm: float = field(metadata=rng(ge=0))
    hold_release_throttle: float = field(metadata=rng(gt=0, le=1))


@dataclass(frozen=True)
class AbsParams:
    """Per-wheel slip-threshold ABS: dump below -slip_release, re-apply above -slip_reapply."""

    slip_release: float = field(metadata=rng(gt=0, lt=1))
    slip_reapply: float = field(metadata=rng(gt=0, lt=1))
    dump_rate_per_s: float = field(metadata=rng(gt=0))
    apply_rate_per_s: float = field(metadata=rng(gt=0))
    min_speed_mps: float = field(metadata=rng(ge=0))

    def validate(self) -> None:
        if self.slip_reapply >= self.slip_release:
            raise ConfigError("must be below slip_release (hysteresis)", field_path="slip_reapply")


@dataclass(frozen=True)
class SafeStopParams:
    """Gateway reaction to lost commands: hold steering, ramp out drive, brake to standstill."""

    decel_mps2: float = field(metadata=rng(gt=0, le=6.0))
    drive_ramp_time_s: float = field(metadata=rng(gt=0, le=5.0))
    kp: float = field(metadata=rng(ge=0, le=10.0))
    ki_per_s: float = field(metadata=rng(ge=0, le=20.0))


@dataclass(frozen=True)
class PlantParams:
    """Everything under ``plant:`` in the vehicle file."""

    step_s: float = field(metadata=rng(gt=0, le=0.002))
    tyres: Tyres
    low_speed: LowSpeedParams
    suspension: SuspensionParams
    eps: EpsParams
    idle_control: IdleControlParams
    gearbox: GearboxParams
    converter: ConverterParams
    lockup: LockupParams
    traction_control: TractionControlParams
    brake_actuator: BrakeActuatorParams
    abs: AbsParams
    safe_stop: SafeStopParams


def plant_params(vehicle: VehicleCalibration) -> PlantParams:
    """Validate the ``plant`` section of an already loaded calibration."""
    if not vehicle.plant:
        raise ConfigError(
            "missing section 'plant' (plant simulator parameters)", field_path="plant"
        )
    params = from_mapping(PlantParams, vehicle.plant, "plant")
    n_shifts = len(vehicle.powertrain.gear_ratios) - 1
    if len(params.gearbox.upshift_speed_kph) != n_shifts:
        raise ConfigError(
            f"needs {n_shifts} rows (one per gear change of a {n_shifts + 1}-speed box)",
            field_path="plant.gearbox.upshift_speed_kph",
        )
    return params


def load_plant(path: str | Path) -> tuple[VehicleCalibration, PlantParams]:
    """Load the vehicle file and validate its plant section (errors name file and field)."""
    vehicle = load_vehicle(path)
    try:
        return vehicle, plant_params(vehicle)
    except ConfigError as exc:
        msg = str(exc)
        prefix = f"{exc.field_path}: "
        if msg.startswith(prefix):
            msg = msg[len(prefix) :]
        raise ConfigError(msg, source=path, field_path=exc.field_path) from None
