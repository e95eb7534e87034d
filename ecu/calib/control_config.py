"""Schema of the control-layer calibration (``ecu/calib/data/ecu/control.yaml``).

Loaded through the shared validating loader of :mod:`ecu.calib.loader`. Vehicle parameters (mass,
tyres, engine map, ...) are NOT here: they come from the shared vehicle file
(:mod:`ecu.calib.vehicle`). This file holds what belongs to the controller: horizons,
weights, the MPC input/increment bounds of Table A1, the output monitor's own actuator limits
and lateral envelope, the fallback controller's gains, the ACC MPC and solver settings. Every
field is required: the YAML is the only source of the values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from ecu.calib.loader import ConfigError, load_dataclass, rng
from ecu.calib.osqp_settings import OsqpSettings


@dataclass(frozen=True)
class InputBounds:
    """Input and per-step increment bounds of the MPC (Table A1, eqs. 51-52)."""

    steer_wheel_angle_max_deg: float = field(metadata=rng(gt=0, le=720))
    wheel_torque_min_nm: float = field(metadata=rng(lt=0))
    wheel_torque_max_nm: float = field(metadata=rng(gt=0))
    steer_wheel_increment_max_deg: float = field(metadata=rng(gt=0))
    wheel_torque_increment_min_nm: float = field(metadata=rng(lt=0))
    wheel_torque_increment_max_nm: float = field(metadata=rng(gt=0))

    @property
    def steer_max_rad(self) -> float:
        return math.radians(self.steer_wheel_angle_max_deg)

    @property
    def steer_increment_max_rad(self) -> float:
        return math.radians(self.steer_wheel_increment_max_deg)


@dataclass(frozen=True)
class PredictionModelConfig:
    """Numerical choices of the 5-DOF prediction model (ecu.control.model)."""

    speed_floor_mps: float = field(metadata=rng(gt=0, le=5))
    """Small-speed floor of the slip definitions (eqs. 41-42) so the model has no u = 0 pole."""
    slip_norm_epsilon: float = field(metadata=rng(gt=0, le=1e-3))
    """Regularisation of the combined slip norm of eq. 43 (smooth at zero slip)."""
    combined_slip_cap: float = field(metadata=rng(gt=0, lt=1))
    """Cap on sigma in the longitudinal abscissa sigma/(1-sigma) of eqs. 44-45."""
    include_driving_resistance: bool
    """Add aerodynamic drag and rolling resistance to eq. 35 (deviation; false = paper)."""


@dataclass(frozen=True)
class LtvMpcConfig:
    """LTV-MPC on the 5-DOF model (eqs. 46-52). Weights in SI-scaled QP units."""

    lateral_position_weight: float = field(metadata=rng(ge=0))
    """Weight on (y_ref - y)^2, per m^2 (eq. 48 Q)."""
    speed_weight: float = field(metadata=rng(ge=0))
    """Weight on (u_ref - u)^2, per (m/s)^2."""
    steer_weight: float = field(metadata=rng(ge=0))
    """Weight on the absolute steering-wheel angle^2, per rad^2 (eq. 48 R on U)."""
    torque_weight: float = field(metadata=rng(ge=0))
    """Weight on the absolute wheel torque^2, per (kN m)^2."""
    steer_increment_weight: float = field(metadata=rng(ge=0))
    """Weight on the per-step steering increment^2, per rad^2."""
    torque_increment_weight: float = field(metadata=rng(ge=0))
    """Weight on the per-step wheel-torque increment^2, per (kN m)^2."""
    model: PredictionModelConfig


@dataclass(frozen=True)
class Linear2DofConfig:
    """Comparison controller: linear bicycle MPC (lateral) + P speed loop (paper §5.2)."""

    lateral_position_weight: float = field(metadata=rng(ge=0))
    steer_weight: float = field(metadata=rng(ge=0))
    steer_increment_weight: float = field(metadata=rng(ge=0))
    speed_floor_mps: float = field(metadata=rng(gt=0))
    speed_gain_per_s: float = field(metadata=rng(gt=0))
    """P speed loop: commanded acceleration = gain * (u_ref - u)."""
    accel_min_mps2: float = field(metadata=rng(lt=0))
    accel_max_mps2: float = field(metadata=rng(gt=0))


@dataclass(frozen=True)
class MacadamConfig:
    """MacAdam's optimal preview driver model (refs. 6, 7; paper §5.2 comparison,
    ecu.control.macadam).

    Steering: the linear 2-DOF model's previewed lateral error over the preview time T is
    minimised by a steering angle held over T; the driver's transport delay and first-order
    (neuromuscular) lag act on it. Speed: the P loop of the linear MPC variant.
    """

    preview_time_s: float = field(metadata=rng(gt=0, le=10))
    """T: how far ahead (in time along the reference) the driver looks."""
    preview_points: int = field(metadata=rng(ge=1, le=200))
    """1: single-point preview (the error at t + T); n > 1: the error at n equally spaced
    instants of (0, T], equally weighted (MacAdam's discrete preview window)."""
    transport_delay_s: float = field(metadata=rng(ge=0, le=1))
    """Driver's dead time tau (rounded to whole control cycles)."""
    lag_time_constant_s: float = field(metadata=rng(ge=0, le=2))
    """First-order lag between the driver's decision and the steering wheel (0 = none)."""
    speed_floor_mps: float = field(metadata=rng(gt=0))
    speed_gain_per_s: float = field(metadata=rng(gt=0))
    """P speed loop: commanded acceleration = gain * (u_ref - u)."""
    accel_min_mps2: float = field(metadata=rng(lt=0))
    accel_max_mps2: float = field(metadata=rng(gt=0))


@dataclass(frozen=True)
class ReferenceConfig:
    """Reference generator: plan -> Np-step lateral position (eq. 34 frame) and speed."""

    march_speed_floor_mps: float = field(metadata=rng(gt=0))
    """Speed floor when marching along the plan in time (a stop plan stays finite)."""


@dataclass(frozen=True)
class MonitorLimits:
    """The output monitor's own actuator limits, independent of the optimiser's bounds."""

    steer_wheel_angle_max_deg: float = field(metadata=rng(gt=0, le=720))
    steer_wheel_rate_max_degps: float = field(metadata=rng(gt=0))
    """Per-cycle increment / cycle time (Table A1: 15 deg per 20 ms)."""
    wheel_torque_min_nm: float = field(metadata=rng(lt=0))
    wheel_torque_max_nm: float = field(metadata=rng(gt=0))
    wheel_torque_rate_down_nmps: float = field(metadata=rng(gt=0))
    """Largest decrease per second (Table A1: 500 N m per 20 ms)."""
    wheel_torque_rate_up_nmps: float = field(metadata=rng(gt=0))
    """Largest increase per second (Table A1: 300 N m per 20 ms)."""
    lateral_accel_max_mps2: float = field(metadata=rng(gt=0))
    """ISO 11270 lateral acceleration envelope (steady-state estimate, see ecu.safety.monitor)."""
    lateral_jerk_max_mps3: float = field(metadata=rng(gt=0, le=1000))
    """ISO 11270 lateral jerk envelope."""
    envelope_speed_max_mps: float = field(metadata=rng(gt=0))
    """Largest plausible speed: the envelope uses it for a non-finite or larger measured
    speed (the most conservative envelope)."""
    planning_margin: float = field(metadata=rng(ge=0, lt=0.5))
    """The MPC and the planners stay this fraction inside the monitor's limits
    (:mod:`ecu.calib.limits`): in normal driving the monitor never clips."""


@dataclass(frozen=True)
class FallbackConfig:
    """Fallback chain and the stabilising controller (pure pursuit + P speed)."""

    max_shifted_steps: int = field(metadata=rng(ge=0))
    """Cycles the previous MPC solution may be replayed (shifted) before the fallback."""
    lookahead_time_s: float = field(metadata=rng(gt=0))
    lookahead_min_m: float = field(metadata=rng(gt=0))
    lookahead_max_m: float = field(metadata=rng(gt=0))
    speed_gain_per_s: float = field(metadata=rng(gt=0))
    accel_min_mps2: float = field(metadata=rng(lt=0))
    accel_max_mps2: float = field(metadata=rng(gt=0))
    hold_decel_mps2: float = field(metadata=rng(gt=0))
    """Deceleration of the HOLD command (steering held, gentle braking)."""

    def validate(self) -> None:
        if self.lookahead_max_m < self.lookahead_min_m:
            raise ConfigError("must be >= lookahead_min_m", field_path="lookahead_max_m")


@dataclass(frozen=True)
class ActuationConfig:
    """Torque split (eq. 36) and throttle map (eq. 53) options."""

    engine_drag_compensation: bool
    """Requests below the closed-throttle engine drag are met by the brakes (deviation)."""


@dataclass(frozen=True)
class AccConfig:
    """ACC MPC of the following mode (eqs. 29-33)."""

    sample_time_s: float = field(metadata=rng(gt=0, le=1))
    prediction_horizon: int = field(metadata=rng(ge=2, le=1000))
    control_horizon: int = field(metadata=rng(ge=1, le=1000))
    time_headway_s: float = field(metadata=rng(gt=0))
    standstill_gap_m: float = field(metadata=rng(ge=0))
    """Extra distance at standstill beyond the vehicle length Lv (deviation, paper: 0)."""
    headway_error_weight: float = field(metadata=rng(ge=0))
    relative_speed_weight: float = field(metadata=rng(ge=0))
    accel_weight: float = field(metadata=rng(ge=0))
    jerk_weight: float = field(metadata=rng(ge=0))
    accel_min_mps2: float = field(metadata=rng(lt=0))
    accel_max_mps2: float = field(metadata=rng(gt=0))
    jerk_min_mps3: float = field(metadata=rng(lt=0))
    jerk_max_mps3: float = field(metadata=rng(gt=0))
    set_speed_gain_per_s: float = field(metadata=rng(gt=0))
    """Cruise law capping the command at the set speed: a <= k (v_set - v_h)."""
    fallback_gap_gain_per_s2: float = field(metadata=rng(gt=0))
    """Fallback law if the QP fails: a = -k_d * headway_error + k_v * relative_speed."""
    fallback_speed_gain_per_s: float = field(metadata=rng(gt=0))
    osqp: OsqpSettings

    def validate(self) -> None:
        if self.control_horizon > self.prediction_horizon:
            raise ConfigError("must be <= prediction_horizon", field_path="control_horizon")


@dataclass(frozen=True)
class ControlConfig:
    """Everything the control layer is calibrated with."""

    controller: Literal["ltv_mpc", "linear_mpc_2dof", "macadam_preview"]
    sample_time_s: float = field(metadata=rng(gt=0, le=1))
    prediction_horizon: int = field(metadata=rng(ge=2, le=500))
    control_horizon: int = field(metadata=rng(ge=1, le=500))
    bounds: InputBounds
    ltv_mpc: LtvMpcConfig
    linear_mpc_2dof: Linear2DofConfig
    macadam_preview: MacadamConfig
    osqp: OsqpSettings
    reference: ReferenceConfig
    monitor: MonitorLimits
    fallback: FallbackConfig
    actuation: ActuationConfig
    acc: AccConfig

    def validate(self) -> None:
        if self.control_horizon > self.prediction_horizon:
            raise ConfigError("must be <= prediction_horizon", field_path="control_horizon")
        b, m, ts = self.bounds, self.monitor, self.sample_time_s
        # The optimiser's bounds must lie inside the monitor's limits, or the monitor would
        # routinely overrule a correct MPC solution.
        checks = (
            (
                "bounds.steer_wheel_angle_max_deg",
                b.steer_wheel_angle_max_deg,
                m.steer_wheel_angle_max_deg,
            ),
            ("bounds.wheel_torque_max_nm", b.wheel_torque_max_nm, m.wheel_torque_max_nm),
            ("bounds.wheel_torque_min_nm", -b.wheel_torque_min_nm, -m.wheel_torque_min_nm),
            (
                "bounds.steer_wheel_increment_max_deg",
                b.steer_wheel_increment_max_deg,
                m.steer_wheel_rate_max_degps * ts,
            ),
            (
                "bounds.wheel_torque_increment_max_nm",
                b.wheel_torque_increment_max_nm,
                m.wheel_torque_rate_up_nmps * ts,
            ),
            (
                "bounds.wheel_torque_increment_min_nm",
                -b.wheel_torque_increment_min_nm,
                m.wheel_torque_rate_down_nmps * ts,
            ),
        )
        for name, inner, outer in checks:
            if inner > outer * (1 + 1e-9):
                raise ConfigError(
                    f"exceeds the output monitor's limit ({inner:g} > {outer:g})",
                    field_path=name,
                )
        horizon_s = self.prediction_horizon * ts
        if self.macadam_preview.preview_time_s > horizon_s * (1 + 1e-9):
            raise ConfigError(
                f"exceeds the reference horizon prediction_horizon x sample_time_s = "
                f"{horizon_s:g} s",
                field_path="macadam_preview.preview_time_s",
            )
        if self.fallback.max_shifted_steps > self.control_horizon - 1:
            raise ConfigError(
                f"must be <= control_horizon - 1 = {self.control_horizon - 1}",
                field_path="fallback.max_shifted_steps",
            )


def load_control_config(path: str | Path) -> ControlConfig:
    """Load and validate ``ecu/calib/data/ecu/control.yaml``."""
    return load_dataclass(ControlConfig, path)
