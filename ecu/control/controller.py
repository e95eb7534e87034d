"""Control-layer facade: plan + vehicle state -> monitored actuator commands (paper §3).

``Controller.step(state, plan)`` runs, in this order:

1. the reference generator (:class:`ReferenceGenerator`): projects the vehicle on the plan,
   marches along the plan's arc length in time with the plan's speed (``t(s) = int ds/v``),
   interpolates the Np future points and transforms them into the local driver frame of
   eq. 34: the MPC's references are their lateral coordinates and the plan speed there;
2. the trajectory MPC selected by configuration (``ltv_mpc`` or ``linear_mpc_2dof``);
3. the output monitor (fallback chain, actuator/rate limits, lateral envelope);
4. the actuator mapping (eq. 36 torque split, eq. 53 throttle).

No clock and no bus: the caller measures wall time around ``step``; OSQP's own solve and run
times are returned. A missing or invalid plan, a non-finite state or a failed QP never raise
here: the monitor's chain continues (shifted solution, fallback controller, HOLD) and the
output says which path produced the command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ecu.calib.control_config import ControlConfig, load_control_config
from ecu.calib.limits import Limits
from ecu.calib.vehicle import VehicleCalibration, load_vehicle
from ecu.control.actuation import Actuation, ActuationFlag
from ecu.control.factory import make_controller
from ecu.control.interface import MpcReference, MpcSolution
from ecu.control.model import N_STATES, ModelParameters, S, discretise
from ecu.planning.plan import Plan
from ecu.safety.monitor import (
    BrakeOverride,
    CommandSource,
    FallbackController,
    LimitFlag,
    LocalPath,
    OutputMonitor,
)
from ecu.solvers.qp import QpInfo, QpStatus


@dataclass(frozen=True)
class VehicleState:
    """What the ECU knows from the bus this cycle (SI units, world frame, ISO signs)."""

    x_m: float
    y_m: float
    yaw_rad: float
    speed_long_mps: float
    speed_lat_mps: float
    yaw_rate_radps: float
    wheel_speed_front_radps: float
    wheel_speed_rear_radps: float
    steer_wheel_angle_rad: float
    gear: int
    engine_speed_rpm: float

    def model_state(self) -> np.ndarray:
        """State vector of :mod:`ecu.control.model` (world pose)."""
        x = np.empty(N_STATES)
        x[S.U] = self.speed_long_mps
        x[S.V] = self.speed_lat_mps
        x[S.PSI] = self.yaw_rad
        x[S.R] = self.yaw_rate_radps
        x[S.OMEGA_F] = self.wheel_speed_front_radps
        x[S.OMEGA_R] = self.wheel_speed_rear_radps
        x[S.X] = self.x_m
        x[S.Y] = self.y_m
        return x

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(self.model_state())))

    def predicted(self, x: np.ndarray) -> VehicleState:
        """This state with the model quantities of ``x`` (an :mod:`ecu.control.model` state)."""
        return replace(
            self,
            x_m=float(x[S.X]),
            y_m=float(x[S.Y]),
            yaw_rad=float(x[S.PSI]),
            speed_long_mps=float(x[S.U]),
            speed_lat_mps=float(x[S.V]),
            yaw_rate_radps=float(x[S.R]),
            wheel_speed_front_radps=float(x[S.OMEGA_F]),
            wheel_speed_rear_radps=float(x[S.OMEGA_R]),
        )


@dataclass(frozen=True)
class Reference:
    """MPC references and the plan in the vehicle frame (for the fallback controller)."""

    mpc: MpcReference
    x_local_m: np.ndarray
    """Longitudinal coordinates of the Np reference points (eq. 34 frame)."""
    station_m: np.ndarray
    """Arc length along the plan of the Np reference points."""
    path: LocalPath
    lateral_error_m: float
    """Signed distance of the vehicle from the plan, positive when left of it."""


class ReferenceGenerator:
    """Plan -> Np-step references (module docstring, step 1). Vectorised, no loops."""

    def __init__(self, horizon: int, sample_time_s: float, march_speed_floor_mps: float):
        self.horizon = horizon
        self.ts = sample_time_s
        self.floor = march_speed_floor_mps
        self._cache_plan: Plan | None = None
        self._arc = self._tcum = np.zeros(1)

    def _prepare(self, plan: Plan) -> None:
        """Per-plan arrays (cached): points without repeats, arc length, time along it."""
        if plan is self._cache_plan:
            return
        x, y, v = plan.x_m, plan.y_m, plan.speed_mps
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all(np.isfinite(v))):
            raise ValueError("plan has non-finite points or speeds")
        keep = np.concatenate(([True], np.hypot(np.diff(x), np.diff(y)) > 1e-9))
        if np.count_nonzero(keep) < 2:
            raise ValueError("plan has fewer than two distinct points")
        x, y, v = x[keep], y[keep], v[keep]
        arc = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
        vf = np.maximum(v, self.floor)
        dt = np.diff(arc) / (0.5 * (vf[1:] + vf[:-1]))
        self._xyv = (x, y, v)
        self._arc = arc
        self._tcum = np.concatenate(([0.0], np.cumsum(dt)))
        self._cache_plan = plan

    def generate(self, plan: Plan, x_m: float, y_m: float, yaw_rad: float) -> Reference:
        """References for a vehicle at (x_m, y_m, yaw_rad); raises ValueError on a bad plan."""
        self._prepare(plan)
        arc, tcum = self._arc, self._tcum
        px, py, pv = self._xyv
        # projection on the polyline
        dx, dy = np.diff(px), np.diff(py)
        seg2 = dx * dx + dy * dy
        t = np.clip(((x_m - px[:-1]) * dx + (y_m - py[:-1]) * dy) / seg2, 0.0, 1.0)
        qx, qy = px[:-1] + t * dx, py[:-1] + t * dy
        k = int(np.argmin((qx - x_m) ** 2 + (qy - y_m) ** 2))
        seg_len = math.sqrt(seg2[k])
        s0 = arc[k] + t[k] * seg_len
        lat_err = (dx[k] * (y_m - qy[k]) - dy[k] * (x_m - qx[k])) / seg_len
        # march in time along the plan
        t0 = np.interp(s0, arc, tcum)
        tq = t0 + self.ts * np.arange(1, self.horizon + 1)
        v_end = max(float(pv[-1]), self.floor)
        s = np.where(tq <= tcum[-1], np.interp(tq, tcum, arc), arc[-1] + (tq - tcum[-1]) * v_end)
        ex, ey = dx[-1] / math.sqrt(seg2[-1]), dy[-1] / math.sqrt(seg2[-1])
        beyond = np.maximum(s - arc[-1], 0.0)
        xs = np.interp(s, arc, px) + beyond * ex
        ys = np.interp(s, arc, py) + beyond * ey
        speed = np.interp(s, arc, pv)
        # eq. 34
        c, sn = math.cos(yaw_rad), math.sin(yaw_rad)
        xl = c * (xs - x_m) + sn * (ys - y_m)
        yl = -sn * (xs - x_m) + c * (ys - y_m)
        path = LocalPath(
            x_m=c * (px - x_m) + sn * (py - y_m),
            y_m=-sn * (px - x_m) + c * (py - y_m),
            arc_length_m=arc,
            station_m=float(s0),
        )
        return Reference(MpcReference(yl, speed), xl, s, path, float(lat_err))


@dataclass(frozen=True)
class ControlOutput:
    """One control cycle's commands and status (the ECU loop puts these on the bus)."""

    steer_wheel_angle_rad: float
    wheel_torque_nm: float
    drive_torque_nm: float
    brake_torque_nm: float
    brake_torque_front_nm: float
    brake_torque_rear_nm: float
    throttle: float
    source: CommandSource
    qp_status: QpStatus
    qp_iterations: int
    qp_solve_time_s: float
    """OSQP's own solve time (the caller measures the whole step)."""
    qp_run_time_s: float
    """OSQP's update + solve time."""
    limit_flags: LimitFlag
    actuation_flags: ActuationFlag
    shifted_steps: int
    lateral_error_m: float
    mpc: MpcSolution | None = None
    reference: Reference | None = None


class Controller:
    """The control layer (module docstring)."""

    def __init__(
        self, config: ControlConfig, vehicle: VehicleCalibration, limits: Limits | None = None
    ) -> None:
        """``limits``: the run's one set of limits (:meth:`Limits.derive`), shared by the MPC's
        constraints and the output monitor; default: the control calibration's alone."""
        self.config = config
        if limits is None:
            limits = Limits.for_monitor(config.monitor, vehicle, config.sample_time_s)
        self.limits = limits
        mc = config.ltv_mpc.model
        self.params = ModelParameters.from_vehicle(
            vehicle,
            speed_floor_mps=mc.speed_floor_mps,
            slip_norm_epsilon=mc.slip_norm_epsilon,
            combined_slip_cap=mc.combined_slip_cap,
            include_driving_resistance=mc.include_driving_resistance,
        )
        self.mpc = make_controller(config, self.params, limits)
        self.reference = ReferenceGenerator(
            config.prediction_horizon, config.sample_time_s, config.reference.march_speed_floor_mps
        )
        self.monitor = OutputMonitor.from_limits(limits, config.fallback, vehicle)
        self.fallback = FallbackController(config.fallback, vehicle)
        self.actuation = Actuation(vehicle, config.actuation)
        self._started = False

    @classmethod
    def from_files(cls, control_yaml: str | Path, vehicle_yaml: str | Path) -> Controller:
        return cls(load_control_config(control_yaml), load_vehicle(vehicle_yaml))

    def reset(self, state: VehicleState | None = None) -> None:
        """Forget all history; start from the measured steering angle and zero torque."""
        self.mpc.reset()
        steer = state.steer_wheel_angle_rad if state is not None else 0.0
        self.monitor.reset(steer, 0.0)
        self._started = state is not None

    def _mpc_previous(self) -> np.ndarray:
        """The previous command as the MPC's starting input: the torque within the MPC's
        own bounds (an AEB command beyond them would leave its first increment no room)."""
        steer, torque = self.monitor.previous_command
        b = self.config.bounds
        return np.array([steer, min(max(torque, b.wheel_torque_min_nm), b.wheel_torque_max_nm)])

    def step(
        self,
        state: VehicleState,
        plan: Plan | None,
        *,
        latency_s: float = 0.0,
        brake: BrakeOverride | None = None,
    ) -> ControlOutput:
        """One control cycle. ``latency_s``: time from the measurement to the moment the
        command takes effect; the MPC then starts from the state predicted that far ahead
        with the command in flight (the previous one) held, as delay compensation does.
        ``brake``: collision mitigation's braking request (authority over the torque; the
        monitor applies it, the actuation splits it)."""
        if not self._started:
            self.reset(state)
        finite = state.is_finite()
        if finite and latency_s > 0.0:
            x_now = state.model_state()
            u_held = np.array(self.monitor.previous_command)
            state = state.predicted(discretise(x_now, u_held, self.params, latency_s)[0])
            finite = state.is_finite()
        ref: Reference | None = None
        if finite and plan is not None and plan.valid:
            try:
                ref = self.reference.generate(plan, state.x_m, state.y_m, state.yaw_rad)
            except (ValueError, FloatingPointError):
                ref = None
        sol: MpcSolution | None = None
        qp = QpInfo()
        if ref is not None and np.all(np.isfinite(ref.mpc.lateral_m)):
            try:
                sol = self.mpc.step(state.model_state(), ref.mpc, self._mpc_previous())
                qp = sol.qp
            except (np.linalg.LinAlgError, ValueError, FloatingPointError):
                self.mpc.reset()
                sol, qp = None, QpInfo(status=QpStatus.SOLVER_ERROR)

        def fallback() -> tuple[float, float]:
            if ref is None or not finite:
                return math.nan, math.nan
            return self.fallback.command(
                ref.path, float(ref.mpc.speed_mps[0]), state.speed_long_mps
            )

        cmd = self.monitor.step(
            None if sol is None else sol.inputs,
            sol is not None and sol.ok,
            state.speed_long_mps,
            fallback,
            brake,
        )
        act = self.actuation.command(cmd.wheel_torque_nm, state.wheel_speed_rear_radps, state.gear)
        return ControlOutput(
            steer_wheel_angle_rad=cmd.steer_wheel_angle_rad,
            wheel_torque_nm=cmd.wheel_torque_nm,
            drive_torque_nm=act.drive_torque_nm,
            brake_torque_nm=act.brake_torque_nm,
            brake_torque_front_nm=act.brake_torque_front_nm,
            brake_torque_rear_nm=act.brake_torque_rear_nm,
            throttle=act.throttle,
            source=cmd.source,
            qp_status=qp.status,
            qp_iterations=qp.iterations,
            qp_solve_time_s=qp.solve_time_s,
            qp_run_time_s=qp.run_time_s,
            limit_flags=cmd.flags,
            actuation_flags=act.flags,
            shifted_steps=cmd.shifted_steps,
            lateral_error_m=ref.lateral_error_m if ref is not None else math.nan,
            mpc=sol,
            reference=ref,
        )
