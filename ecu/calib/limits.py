"""One set of limits from the planner to the output monitor (DESIGN.md §9, issue #16).

:class:`Limits` is derived once per run from the vehicle file, the control calibration (its
``monitor`` section, after a scenario's ``ecu:`` overrides were applied to it) and the planning
calibration, and every layer reads its numbers from it:

* the output monitor (:mod:`ecu.safety.monitor`) enforces them as they are (ISO 11270 lateral
  acceleration and jerk, steering-wheel angle and rate, wheel-torque range and rates);
* the MPC and the planners stay ``margin`` (a fraction, stated in ``control.yaml``) inside
  them: :meth:`Limits.mpc_steer_step_rad`, :meth:`Limits.mpc_steer_envelope_rad`,
  :meth:`Limits.mpc_torque_step_nm`; the speed plan keeps its own, lower, numbers
  (:attr:`Limits.planned_lateral_accel_max_mps2`, :attr:`Limits.planned_lateral_jerk_max_mps3`)
  so that the MPC has room for its corrections.

Lateral quantities from the steering-wheel angle use the steady-state single-track gain
(linear tyres, stability factor K)::

    a_y = u^2 delta_sw / (G L (1 + K u^2))          (the monitor's estimate)

so that ``|da_y/dt| <= j`` is a per-cycle steering increment ``j Ts G L (1 + K u^2) / u^2``.
For a path followed at steady state, ``delta_sw = G L (1 + K u^2) kappa``, the same estimate
gives ``a_y = u^2 kappa`` and ``da_y/dt = u^3 dkappa/ds`` at constant speed: the bounds the
speed plan keeps (:meth:`Limits.curvature_speed_cap_mps`,
:meth:`Limits.curvature_rate_speed_cap_mps`).

Pure numbers: no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ecu.calib.control_config import ControlConfig, MonitorLimits
from ecu.calib.planning_config import PlanningConfig
from ecu.calib.vehicle import VehicleCalibration

__all__ = ["LateralGeometry", "Limits"]


@dataclass(frozen=True)
class LateralGeometry:
    """Vehicle numbers of the steady-state lateral acceleration estimate."""

    steering_ratio: float
    wheelbase_m: float
    stability_factor_s2pm2: float

    @classmethod
    def from_vehicle(cls, vehicle: VehicleCalibration) -> LateralGeometry:
        c, t = vehicle.chassis, vehicle.tyre_single_track
        l = c.wheelbase_m  # noqa: E741
        k = abs(t.By * t.Cy)  # slope of eq. 37 at zero slip per unit load
        fzf = c.mass_kg * vehicle.gravity_mps2 * c.cog_to_rear_axle_m / l
        fzr = c.mass_kg * vehicle.gravity_mps2 * c.cog_to_front_axle_m / l
        cf, cr = k * fzf, k * fzr
        kst = c.mass_kg * (c.cog_to_rear_axle_m / cf - c.cog_to_front_axle_m / cr) / (l * l)
        return cls(vehicle.steering.ratio, l, kst)

    def gain(self, speed_mps: float) -> float:
        """Steady-state a_y per rad of steering-wheel angle [m/s^2/rad]."""
        u2 = speed_mps * speed_mps
        return u2 / (
            self.steering_ratio
            * self.wheelbase_m
            * max(1.0 + self.stability_factor_s2pm2 * u2, 0.1)
        )

    def lateral_accel(self, steer_wheel_angle_rad: float, speed_mps: float) -> float:
        return self.gain(speed_mps) * steer_wheel_angle_rad


@dataclass(frozen=True)
class Limits:
    """The run's limits (module docstring). SI units; built by :meth:`derive`."""

    sample_time_s: float
    geometry: LateralGeometry
    margin: float
    """The MPC and the planners stay this fraction inside every limit the monitor enforces."""
    # --- enforced by the output monitor
    steer_wheel_angle_max_rad: float
    steer_wheel_rate_max_radps: float
    wheel_torque_min_nm: float
    wheel_torque_max_nm: float
    wheel_torque_rate_up_nmps: float
    wheel_torque_rate_down_nmps: float
    lateral_accel_max_mps2: float
    """ISO 11270 lateral-acceleration envelope of the monitor (steady-state estimate)."""
    lateral_jerk_max_mps3: float
    """ISO 11270 lateral-jerk envelope of the monitor."""
    envelope_speed_max_mps: float
    # --- planned (the speed planner's own numbers)
    planned_lateral_accel_max_mps2: float
    """The speed plan's ``v^2 |kappa|`` bound (below the monitor's envelope)."""
    planned_lateral_jerk_max_mps3: float
    """The speed plan's ``v^3 |dkappa/ds|`` bound (below the monitor's jerk limit less the
    margin: the MPC's corrections need the rest)."""
    accel_max_mps2: float
    decel_max_mps2: float
    """Comfort braking of the speed plan (positive)."""
    emergency_decel_mps2: float
    """Braking the speed plan may use to make a course feasible (positive)."""
    long_jerk_max_mps3: float
    """ISO 15622 longitudinal jerk bound of the ACC (positive)."""
    friction_usage: float
    """Share of mu g the friction circle of the speed plan may use."""

    # ------------------------------------------------------------------ construction
    @classmethod
    def derive(
        cls,
        vehicle: VehicleCalibration,
        control: ControlConfig,
        planning: PlanningConfig,
        planned_lateral_accel_max_mps2: float,
        planner_lateral_jerk_margin: float,
    ) -> Limits:
        """The run's limits: ``control.monitor`` (overrides already applied), the speed
        planner's calibration, the vehicle's lateral geometry; the planners plan to
        ``planned_lateral_accel_max_mps2`` and to ``planner_lateral_jerk_margin`` times the
        monitor's lateral jerk (ecu.yaml ``driving``)."""
        lim = cls.for_monitor(control.monitor, vehicle, control.sample_time_s)
        sp = planning.speed
        acc = control.acc
        return replace(
            lim,
            planned_lateral_accel_max_mps2=float(planned_lateral_accel_max_mps2),
            planned_lateral_jerk_max_mps3=min(
                planner_lateral_jerk_margin * lim.lateral_jerk_max_mps3,
                lim.inside * lim.lateral_jerk_max_mps3,
            ),
            accel_max_mps2=sp.accel_max_mps2,
            decel_max_mps2=sp.decel_max_mps2,
            emergency_decel_mps2=sp.emergency_decel_mps2,
            long_jerk_max_mps3=min(acc.jerk_max_mps3, -acc.jerk_min_mps3),
            friction_usage=sp.friction_usage,
        )

    @classmethod
    def for_monitor(
        cls, monitor: MonitorLimits, vehicle: VehicleCalibration, sample_time_s: float
    ) -> Limits:
        """The limits of the control layer alone (no planner numbers: those are NaN, and
        :meth:`derive` fills them)."""
        m = monitor
        nan = math.nan
        return cls(
            sample_time_s=float(sample_time_s),
            geometry=LateralGeometry.from_vehicle(vehicle),
            margin=m.planning_margin,
            steer_wheel_angle_max_rad=math.radians(m.steer_wheel_angle_max_deg),
            steer_wheel_rate_max_radps=math.radians(m.steer_wheel_rate_max_degps),
            wheel_torque_min_nm=m.wheel_torque_min_nm,
            wheel_torque_max_nm=m.wheel_torque_max_nm,
            wheel_torque_rate_up_nmps=m.wheel_torque_rate_up_nmps,
            wheel_torque_rate_down_nmps=m.wheel_torque_rate_down_nmps,
            lateral_accel_max_mps2=m.lateral_accel_max_mps2,
            lateral_jerk_max_mps3=m.lateral_jerk_max_mps3,
            envelope_speed_max_mps=m.envelope_speed_max_mps,
            planned_lateral_accel_max_mps2=nan,
            planned_lateral_jerk_max_mps3=nan,
            accel_max_mps2=nan,
            decel_max_mps2=nan,
            emergency_decel_mps2=nan,
            long_jerk_max_mps3=nan,
            friction_usage=nan,
        )

    # ------------------------------------------------------------------ monitor's numbers
    @property
    def inside(self) -> float:
        """Factor of the MPC's and the planners' bounds on the monitor's limits."""
        return 1.0 - self.margin

    def envelope_speed(self, speed_mps: float) -> tuple[float, bool]:
        """The speed the lateral envelope is evaluated at, and whether the measured one was
        implausible (non-finite or above ``envelope_speed_max_mps``: the most conservative
        envelope is used)."""
        speed = abs(speed_mps)
        if not speed <= self.envelope_speed_max_mps:  # also NaN
            return self.envelope_speed_max_mps, True
        return speed, False

    def steer_envelope_rad(self, speed_mps: float) -> float:
        """Largest |steering-wheel angle| the monitor lets through at this speed: the
        actuator limit and the lateral-acceleration envelope."""
        gain = self.geometry.gain(self.envelope_speed(speed_mps)[0])
        env = self.steer_wheel_angle_max_rad
        if gain > 0.0:
            env = min(env, self.lateral_accel_max_mps2 / gain)
        return env

    def steer_rate_step_rad(self) -> float:
        """The actuator's steering-wheel rate limit per cycle."""
        return self.steer_wheel_rate_max_radps * self.sample_time_s

    def steer_jerk_step_rad(self, speed_mps: float) -> float:
        """The lateral-jerk envelope per cycle (inf at standstill)."""
        gain = self.geometry.gain(self.envelope_speed(speed_mps)[0])
        return self.lateral_jerk_max_mps3 * self.sample_time_s / gain if gain > 0.0 else math.inf

    def steer_step_rad(self, speed_mps: float) -> float:
        """Largest steering-wheel increment per cycle the monitor lets through."""
        return min(self.steer_rate_step_rad(), self.steer_jerk_step_rad(speed_mps))

    # ------------------------------------------------------------------ inside them
    def mpc_steer_envelope_rad(self, speed_mps: float) -> float:
        return self.inside * self.steer_envelope_rad(speed_mps)

    def mpc_steer_step_rad(self, speed_mps: float) -> float:
        return self.inside * self.steer_step_rad(speed_mps)

    def mpc_torque_range_nm(self) -> tuple[float, float]:
        return self.inside * self.wheel_torque_min_nm, self.inside * self.wheel_torque_max_nm

    def mpc_torque_step_nm(self) -> tuple[float, float]:
        """(decrease, increase) per cycle, both positive."""
        ts = self.sample_time_s
        return (
            self.inside * self.wheel_torque_rate_down_nmps * ts,
            self.inside * self.wheel_torque_rate_up_nmps * ts,
        )

    # ------------------------------------------------------------------ speed caps
    def curvature_speed_cap_mps(self, curvature_1pm: np.ndarray) -> np.ndarray:
        """``v^2 |kappa| <= a_y,max``: the speed cap per point (inf on a straight)."""
        k = np.abs(np.asarray(curvature_1pm, dtype=float))
        with np.errstate(divide="ignore"):
            return np.where(k > 0.0, np.sqrt(self.planned_lateral_accel_max_mps2 / k), np.inf)

    def curvature_rate_speed_cap_mps(self, curvature_rate_1pm2: np.ndarray) -> np.ndarray:
        """``v^3 |dkappa/ds| <= j_lat``: the lateral jerk at steady state along the path
        (module docstring), as a speed cap per point (inf where the curvature is constant)."""
        k = np.abs(np.asarray(curvature_rate_1pm2, dtype=float))
        with np.errstate(divide="ignore"):
            return np.where(k > 0.0, np.cbrt(self.planned_lateral_jerk_max_mps3 / k), np.inf)
