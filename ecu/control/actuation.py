"""Actuator mapping: wheel torque -> drive torque, brake torque and throttle (eqs. 36, 53).

* Eq. 36: a positive wheel torque T_w is drive torque at the rear (driven) axle; a negative
  one is brake torque, split ``tau`` front / ``1 - tau`` rear (``brakes.front_share`` of the
  vehicle file), clamped to ``brakes.max_total_torque_nm``.
* Eq. 53: the throttle position comes from the 2-D engine map of the vehicle file inverted in
  torque at the engine speed: engine speed ``omega_e = omega_r i_g i_0`` (driven-wheel speed
  times gearbox and differential ratios), engine torque ``T_e = T_w / (i_g i_0 eta)``.
  The forward map is bilinear in (throttle, rpm); at a given rpm the torque column is
  interpolated linearly in rpm, which keeps it strictly increasing in throttle, and is then
  inverted by linear interpolation - the exact inverse of the forward table lookup.
* Engine speed below idle (converter / clutch slipping) or above the limit is clamped to
  the map and flagged; requests above the full-load curve saturate the throttle at 1, requests
  below the closed-throttle curve at 0, both flagged. Gear 0 (neutral) or an unknown gear
  gives no drive torque and is flagged.
* Engine drag compensation (default on, a deviation from the paper's plain sign split): a
  request between the closed-throttle engine drag and zero, or below it, keeps the throttle
  closed and asks the brakes only for the part the engine drag does not already deliver,
  so the wheels see the requested torque instead of the request plus the engine drag.

All functions are vectorised over arrays of requests; :meth:`Actuation.command` is the scalar
entry point the control facade uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntFlag

import numpy as np

from ecu.calib.control_config import ActuationConfig
from ecu.calib.vehicle import EngineMap, VehicleCalibration

RPM_PER_RADPS = 60.0 / (2.0 * math.pi)


class ActuationFlag(IntFlag):
    NONE = 0
    ENGINE_SPEED_BELOW_IDLE = 1
    ENGINE_SPEED_ABOVE_MAX = 2
    TORQUE_ABOVE_MAP = 4
    TORQUE_BELOW_MAP = 8
    NO_DRIVE_GEAR = 16
    BRAKE_SATURATED = 32
    INVALID_INPUT = 64


class ThrottleMap:
    """Engine map of the vehicle file: forward T_e(throttle, rpm) and its inverse (eq. 53)."""

    def __init__(self, engine_map: EngineMap) -> None:
        self.rpm = np.asarray(engine_map.rpm, dtype=float)
        self.throttle_grid = np.asarray(engine_map.throttle, dtype=float)
        self.table = engine_map.table()  # (n_throttle, n_rpm)

    def columns(self, rpm: np.ndarray) -> np.ndarray:
        """Torque column interpolated at each rpm, shape (N, n_throttle)."""
        return self._columns(np.atleast_1d(rpm))

    def _columns(self, rpm: np.ndarray) -> np.ndarray:
        """Torque column interpolated at each rpm, shape (N, n_throttle)."""
        r = np.clip(np.asarray(rpm, dtype=float), self.rpm[0], self.rpm[-1])
        j = np.clip(np.searchsorted(self.rpm, r, side="right") - 1, 0, self.rpm.size - 2)
        t = (r - self.rpm[j]) / (self.rpm[j + 1] - self.rpm[j])
        return (1.0 - t)[:, None] * self.table[:, j].T + t[:, None] * self.table[:, j + 1].T

    def torque(self, throttle: np.ndarray, rpm: np.ndarray) -> np.ndarray:
        """Forward map: engine torque [N m] at throttle [0..1] and engine speed [rpm]."""
        thr = np.clip(np.atleast_1d(np.asarray(throttle, dtype=float)), 0.0, 1.0)
        return self.torque_at_columns(
            thr, self._columns(np.broadcast_to(np.atleast_1d(rpm), thr.shape))
        )

    def torque_at_columns(self, throttle: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Forward map on precomputed columns (:meth:`columns`)."""
        g = self.throttle_grid
        k = np.clip(np.searchsorted(g, throttle, side="right") - 1, 0, g.size - 2)
        f = (throttle - g[k]) / (g[k + 1] - g[k])
        rows = np.arange(throttle.size)
        return (1.0 - f) * cols[rows, k] + f * cols[rows, k + 1]

    def limits(self, rpm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closed-throttle (drag) and full-load torque [N m] at each rpm."""
        cols = self._columns(np.atleast_1d(rpm))
        return cols[:, 0], cols[:, -1]

    def throttle(
        self, engine_torque_nm: np.ndarray, rpm: np.ndarray, cols: np.ndarray | None = None
    ):
        """Inverse map: throttle for a torque at an rpm, clamped to [0, 1].

        ``cols`` may pass the torque columns at those rpm (:meth:`columns`) if already known.
        Returns ``(throttle, above_map, below_map)``.
        """
        tq = np.atleast_1d(np.asarray(engine_torque_nm, dtype=float))
        if cols is None:
            cols = self._columns(np.broadcast_to(np.atleast_1d(rpm), tq.shape))
        below = tq < cols[:, 0]
        above = tq > cols[:, -1]
        tq_c = np.clip(tq, cols[:, 0], cols[:, -1])
        k = np.clip(np.sum(cols <= tq_c[:, None], axis=1) - 1, 0, cols.shape[1] - 2)
        rows = np.arange(tq.size)
        c0, c1 = cols[rows, k], cols[rows, k + 1]
        f = (tq_c - c0) / (c1 - c0)
        g = self.throttle_grid
        thr = g[k] + f * (g[k + 1] - g[k])
        return np.clip(thr, 0.0, 1.0), above, below


@dataclass(frozen=True)
class ActuatorCommand:
    """What goes on the bus for one wheel-torque request (all torques at the wheels)."""

    wheel_torque_nm: float
    """The request."""
    drive_torque_nm: float
    """Positive drive torque requested from the powertrain (eq. 36), >= 0."""
    brake_torque_nm: float
    """Total brake torque, >= 0 (eq. 36)."""
    brake_torque_front_nm: float
    brake_torque_rear_nm: float
    throttle: float
    """Throttle position 0..1 (eq. 53)."""
    engine_speed_rpm: float
    """Engine speed used for the map (clamped to idle..max)."""
    engine_torque_nm: float
    """Engine torque the map gives at that throttle."""
    powertrain_wheel_torque_nm: float
    """Wheel torque the engine delivers at that throttle (negative: engine drag)."""
    flags: ActuationFlag


class Actuation:
    """Wheel-torque request -> actuator commands (module docstring)."""

    def __init__(self, vehicle: VehicleCalibration, config: ActuationConfig) -> None:
        pt = vehicle.powertrain
        self.map = ThrottleMap(pt.engine.map)
        self.gear_ratios = np.asarray(pt.gear_ratios, dtype=float)
        self.final_drive = pt.differential_ratio
        self.efficiency = pt.driveline_efficiency
        self.idle_rpm = pt.engine.idle_rpm
        self.max_rpm = pt.engine.max_rpm
        self.brake_front_share = vehicle.brakes.front_share
        self.brake_max_nm = vehicle.brakes.max_total_torque_nm
        self.drag_compensation = config.engine_drag_compensation

    def split(self, wheel_torque_nm, wheel_speed_rear_radps, gear):
        """Vectorised mapping; returns a dict of arrays (keys as :class:`ActuatorCommand`)."""
        tw = np.atleast_1d(np.asarray(wheel_torque_nm, dtype=float))
        om = np.broadcast_to(
            np.atleast_1d(np.asarray(wheel_speed_rear_radps, dtype=float)), tw.shape
        )
        gr = np.broadcast_to(np.atleast_1d(np.asarray(gear)), tw.shape)
        flags = np.zeros(tw.shape, dtype=np.int64)
        bad = ~(np.isfinite(tw) & np.isfinite(om))
        flags[bad] |= ActuationFlag.INVALID_INPUT
        tw = np.where(np.isfinite(tw), tw, 0.0)  # no request if the request is not a number
        om = np.where(np.isfinite(om), om, 0.0)  # unknown speed: the map's idle column
        n_gears = self.gear_ratios.size
        in_gear = (gr >= 1) & (gr <= n_gears)
        flags[~in_gear] |= ActuationFlag.NO_DRIVE_GEAR
        ig = np.where(in_gear, self.gear_ratios[np.clip(gr, 1, n_gears) - 1], 0.0)
        ratio = ig * self.final_drive
        rpm_raw = om * ratio * RPM_PER_RADPS
        lo_rpm = max(self.idle_rpm, self.map.rpm[0])
        hi_rpm = min(self.max_rpm, self.map.rpm[-1])
        flags[in_gear & (rpm_raw < lo_rpm)] |= ActuationFlag.ENGINE_SPEED_BELOW_IDLE
        flags[in_gear & (rpm_raw > hi_rpm)] |= ActuationFlag.ENGINE_SPEED_ABOVE_MAX
        rpm = np.clip(rpm_raw, lo_rpm, hi_rpm)
        cols = self.map.columns(rpm)
        te_min, te_max = cols[:, 0], cols[:, -1]
        k = np.where(in_gear, ratio * self.efficiency, 0.0)  # wheel torque per engine N m
        tw_min, tw_max = te_min * k, te_max * k  # engine-deliverable wheel torque range
        if self.drag_compensation:
            engine_part = np.where(in_gear, np.clip(tw, tw_min, tw_max), 0.0)
            brake = np.maximum(np.where(in_gear, tw_min, 0.0) - tw, 0.0)
            drive_req = np.maximum(engine_part, 0.0)
        else:
            engine_part = np.where(in_gear & (tw >= 0.0), np.clip(tw, tw_min, tw_max), tw_min)
            brake = np.maximum(-tw, 0.0)
            drive_req = np.where(in_gear, np.maximum(tw, 0.0), 0.0)
        flags[in_gear & (tw > tw_max)] |= ActuationFlag.TORQUE_ABOVE_MAP
        flags[in_gear & (tw >= 0.0) & (tw < tw_min)] |= ActuationFlag.TORQUE_BELOW_MAP
        flags[~in_gear & (tw > 0.0)] |= ActuationFlag.TORQUE_ABOVE_MAP
        with np.errstate(divide="ignore", invalid="ignore"):
            te_req = np.where(in_gear, engine_part / np.where(k > 0, k, 1.0), te_min)
        throttle, _, _ = self.map.throttle(te_req, rpm, cols)
        # exact end stops (the division above may round just inside them)
        throttle = np.where(
            engine_part >= tw_max, 1.0, np.where(engine_part <= tw_min, 0.0, throttle)
        )
        throttle = np.where(in_gear, throttle, 0.0)
        drive_req = np.minimum(drive_req, np.maximum(tw_max, 0.0))
        sat = brake > self.brake_max_nm
        flags[sat] |= ActuationFlag.BRAKE_SATURATED
        brake = np.minimum(brake, self.brake_max_nm)
        te = self.map.torque_at_columns(throttle, cols)
        return {
            "wheel_torque_nm": tw,
            "drive_torque_nm": drive_req,
            "brake_torque_nm": brake,
            "brake_torque_front_nm": self.brake_front_share * brake,
            "brake_torque_rear_nm": (1.0 - self.brake_front_share) * brake,
            "throttle": throttle,
            "engine_speed_rpm": rpm,
            "engine_torque_nm": te,
            "powertrain_wheel_torque_nm": np.where(in_gear, te * k, 0.0),
            "flags": flags,
        }

    def command(
        self, wheel_torque_nm: float, wheel_speed_rear_radps: float, gear: int
    ) -> ActuatorCommand:
        """Scalar mapping of one request."""
        d = self.split(wheel_torque_nm, wheel_speed_rear_radps, int(gear))
        kw = {k: float(v[0]) for k, v in d.items() if k != "flags"}
        return ActuatorCommand(**kw, flags=ActuationFlag(int(d["flags"][0])))
