"""Output monitor: the last gate between any controller and the actuators.

Independent of the optimiser (it imports nothing of the MPC). Every cycle it

1. chooses the command source along the fallback chain (DESIGN.md §7, §9):
   ``MPC`` (a solved, finite QP solution) -> ``SHIFTED_SOLUTION`` (the last good solution
   shifted by the cycles elapsed since, up to ``max_shifted_steps``) -> ``FALLBACK_CONTROLLER``
   (the stabilising controller below) -> ``HOLD`` (steering held, gentle braking) if even that
   is not finite;
2. clamps the chosen command to the actuator limits, the per-cycle rate limits and the ISO
   11270 lateral envelope. The names and values of :class:`CommandSource` equal the DBC's
   ``CmdSource`` value table (tests/test_dbc_enums.py).

Lateral envelope. The steady-state lateral acceleration of the single-track model for a
steering-wheel angle ``delta_sw`` at speed u is (linear tyres)::

    a_y = u^2 delta_sw / (G L (1 + K u^2)),   K = m (b/C_f - a/C_r) / L^2   [s^2/m^2]

(G steering ratio, L wheelbase, C_f, C_r axle cornering stiffnesses, K the stability
factor). ``|a_y| <= a_y,max`` bounds |delta_sw|, and ``|da_y/dt| <= j_max`` bounds its
per-cycle increment by ``j_max Ts G L (1 + K u^2) / u^2``. The increment limit is the smaller
of this and the actuator rate limit, and it always holds: when the angle window of the
envelope cannot be reached within one cycle (the speed rose), the command moves towards it at
the largest allowed increment.

Stabilising fallback controller (:class:`FallbackController`): pure pursuit on the planned
path in the vehicle frame (look-ahead ``L_d = clip(t_la u, L_min, L_max)``, curvature
``2 y_la / L_d^2``, road-wheel angle ``atan(L kappa)``) plus a P speed loop with the driving
resistance as feed-forward.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntFlag

import numpy as np

from dbc.enums import CmdSource as CommandSource
from ecu.calib.control_config import FallbackConfig, MonitorLimits
from ecu.calib.limits import LateralGeometry, Limits

__all__ = [
    "CLIPPING_FLAGS",
    "CommandSource",
    "FallbackController",
    "LateralGeometry",
    "LimitFlag",
    "LocalPath",
    "MonitoredCommand",
    "OutputMonitor",
]
from ecu.calib.vehicle import VehicleCalibration


class LimitFlag(IntFlag):
    """Which limits clipped the command this cycle. Several may be set at once: each is set
    when its own limit would have changed the command (the angle limits on the request, the
    rate limits on the increment left after the angle limits)."""

    NONE = 0
    STEER_ANGLE = 1
    STEER_RATE = 2
    LATERAL_ACCEL = 4
    LATERAL_JERK = 8
    TORQUE = 16
    TORQUE_RATE = 32
    SPEED_IMPLAUSIBLE = 64
    """Not a clip: the envelope was evaluated at ``envelope_speed_max_mps`` instead of the
    (non-finite or larger) measured speed."""


CLIPPING_FLAGS = (
    LimitFlag.STEER_ANGLE
    | LimitFlag.STEER_RATE
    | LimitFlag.LATERAL_ACCEL
    | LimitFlag.LATERAL_JERK
    | LimitFlag.TORQUE
    | LimitFlag.TORQUE_RATE
)
"""The flags that mean the monitor changed the command it was given (each set only when its
limit clipped that command); the source the fallback chain chose is in
:class:`CommandSource`, not here."""


@dataclass(frozen=True)
class MonitoredCommand:
    steer_wheel_angle_rad: float
    wheel_torque_nm: float
    source: CommandSource
    flags: LimitFlag
    shifted_steps: int
    """Cycles since the MPC solution in use was computed (0 for a fresh one)."""


@dataclass(frozen=True)
class BrakeOverride:
    """A braking request of collision mitigation (AEB) that has authority over the trajectory
    controller's torque: the monitor commands ``wheel_torque_nm`` (``exclusive``: while AEB
    brakes or holds) or ``min(controller torque, wheel_torque_nm)`` (its ramp-out, handing
    back), with the torque floor lowered to ``torque_min_nm`` (the brakes' reach) and the
    stated brake rate ``rate_down_nmps`` instead of its comfort rate (which would hold full
    braking back)."""

    wheel_torque_nm: float
    torque_min_nm: float
    rate_down_nmps: float
    exclusive: bool = True


@dataclass(frozen=True)
class LocalPath:
    """The planned path in the vehicle frame of eq. 34 and the vehicle's place on it."""

    x_m: np.ndarray
    y_m: np.ndarray
    arc_length_m: np.ndarray
    station_m: float
    """Arc length of the vehicle's projection on the path."""


class FallbackController:
    """Pure pursuit + P speed loop (see module docstring). No state, no optimiser."""

    def __init__(self, config: FallbackConfig, vehicle: VehicleCalibration) -> None:
        self.cfg = config
        c = vehicle.chassis
        self._mass = c.mass_kg
        self._wheelbase = c.wheelbase_m
        self._ratio = vehicle.steering.ratio
        self._rw = vehicle.wheels.effective_radius_m
        a = vehicle.aero
        self._drag = 0.5 * a.air_density_kgpm3 * a.drag_coefficient * a.frontal_area_m2
        self._roll = vehicle.resistance.rolling_coefficient * c.mass_kg * vehicle.gravity_mps2

    def lookahead_point(self, path: LocalPath, speed_mps: float) -> tuple[float, float]:
        ld = float(
            np.clip(
                self.cfg.lookahead_time_s * abs(speed_mps),
                self.cfg.lookahead_min_m,
                self.cfg.lookahead_max_m,
            )
        )
        s = path.station_m + ld
        arc = path.arc_length_m
        if s <= arc[-1]:
            return float(np.interp(s, arc, path.x_m)), float(np.interp(s, arc, path.y_m))
        # beyond the end: extend the last segment
        dx, dy = path.x_m[-1] - path.x_m[-2], path.y_m[-1] - path.y_m[-2]
        n = math.hypot(dx, dy) or 1.0
        extra = s - arc[-1]
        return float(path.x_m[-1] + extra * dx / n), float(path.y_m[-1] + extra * dy / n)

    def command(
        self, path: LocalPath, speed_ref_mps: float, speed_mps: float
    ) -> tuple[float, float]:
        """Steering-wheel angle [rad] and wheel torque [N m]."""
        xl, yl = self.lookahead_point(path, speed_mps)
        d2 = xl * xl + yl * yl
        curvature = 2.0 * yl / d2 if d2 > 1e-6 else 0.0
        steer = self._ratio * math.atan(self._wheelbase * curvature)
        accel = float(
            np.clip(
                self.cfg.speed_gain_per_s * (speed_ref_mps - speed_mps),
                self.cfg.accel_min_mps2,
                self.cfg.accel_max_mps2,
            )
        )
        u = max(speed_mps, 0.0)
        resistance = self._drag * u * u + self._roll * math.tanh(u)
        return steer, self._rw * (self._mass * accel + resistance)


class OutputMonitor:
    """Fallback chain + limits (module docstring). One instance per control loop."""

    def __init__(self, limits: Limits, fallback: FallbackConfig, *, hold_torque_nm: float) -> None:
        self.lim = limits
        self.ts = limits.sample_time_s
        self.geometry = limits.geometry
        self.max_shifted_steps = fallback.max_shifted_steps
        self.hold_torque_nm = -abs(hold_torque_nm)
        self.steer_max = limits.steer_wheel_angle_max_rad
        self.steer_step = limits.steer_rate_step_rad()
        self.torque_up = limits.wheel_torque_rate_up_nmps * self.ts
        self.torque_down = limits.wheel_torque_rate_down_nmps * self.ts
        self.reset()

    @classmethod
    def from_limits(
        cls, limits: Limits, fallback: FallbackConfig, vehicle: VehicleCalibration
    ) -> OutputMonitor:
        """The monitor of a run: the run's one set of limits (:mod:`ecu.calib.limits`)."""
        hold = (
            vehicle.chassis.mass_kg * fallback.hold_decel_mps2 * vehicle.wheels.effective_radius_m
        )
        return cls(limits, fallback, hold_torque_nm=hold)

    @classmethod
    def from_config(
        cls,
        limits: MonitorLimits,
        fallback: FallbackConfig,
        vehicle: VehicleCalibration,
        sample_time_s: float,
    ) -> OutputMonitor:
        return cls.from_limits(
            Limits.for_monitor(limits, vehicle, sample_time_s), fallback, vehicle
        )

    def reset(self, steer_wheel_angle_rad: float = 0.0, wheel_torque_nm: float = 0.0) -> None:
        """Start from a known previous command (e.g. the measured steering angle, 0 torque)."""
        s = steer_wheel_angle_rad if math.isfinite(steer_wheel_angle_rad) else 0.0
        t = wheel_torque_nm if math.isfinite(wheel_torque_nm) else 0.0
        self.prev_steer = float(np.clip(s, -self.steer_max, self.steer_max))
        self.prev_torque = float(
            np.clip(t, self.lim.wheel_torque_min_nm, self.lim.wheel_torque_max_nm)
        )
        self._stored: np.ndarray | None = None
        self._age = 0

    @property
    def previous_command(self) -> tuple[float, float]:
        return self.prev_steer, self.prev_torque

    def select(
        self,
        candidate: np.ndarray | None,
        accepted: bool,
        fallback: Callable[[], tuple[float, float]],
    ) -> tuple[float, float, CommandSource, int]:
        """Fallback chain: the unclamped command and where it came from."""
        seq = None if candidate is None else np.asarray(candidate, dtype=float)
        if (
            accepted
            and seq is not None
            and seq.ndim == 2
            and seq.shape[1] == 2
            and seq.shape[0] >= 1
            and np.all(np.isfinite(seq))
        ):
            self._stored = seq.copy()
            self._age = 0
            return float(seq[0, 0]), float(seq[0, 1]), CommandSource.MPC, 0
        if self._stored is not None:
            self._age += 1
            if self._age <= min(self.max_shifted_steps, self._stored.shape[0] - 1):
                row = self._stored[self._age]
                return float(row[0]), float(row[1]), CommandSource.SHIFTED_SOLUTION, self._age
            self._stored = None
        try:
            steer, torque = fallback()
        except (ArithmeticError, ValueError, IndexError):
            steer, torque = math.nan, math.nan
        if math.isfinite(steer) and math.isfinite(torque):
            return float(steer), float(torque), CommandSource.FALLBACK_CONTROLLER, 0
        return self.prev_steer, self.hold_torque_nm, CommandSource.HOLD, 0

    def limit(
        self, steer: float, torque: float, speed_mps: float, brake: BrakeOverride | None = None
    ) -> tuple[float, float, LimitFlag]:
        """Clamp a finite command to the limits (module docstring); ``brake``: an AEB request
        with authority over the torque (:class:`BrakeOverride`)."""
        flags = LimitFlag.NONE
        lim = self.lim
        speed, implausible = lim.envelope_speed(speed_mps)
        if implausible:
            flags |= LimitFlag.SPEED_IMPLAUSIBLE
        gain = self.geometry.gain(speed)
        env = self.steer_max
        step = self.steer_step
        step_j = math.inf
        if gain > 0.0:
            env_ay = lim.lateral_accel_max_mps2 / gain
            step_j = lim.steer_jerk_step_rad(speed)
            if env_ay < env:
                env = env_ay
                if abs(steer) > env_ay:
                    flags |= LimitFlag.LATERAL_ACCEL
            step = min(step, step_j)
        if abs(steer) > self.steer_max:
            flags |= LimitFlag.STEER_ANGLE
        s = min(max(steer, -env), env)
        lo, hi = self.prev_steer - step, self.prev_steer + step
        if s < lo or s > hi:
            # the increment window clips the (envelope-limited) command: flag the limit(s)
            # that the increment exceeds, not what the raw request asked (the angle envelope
            # may already have brought it within one cycle's reach)
            move = abs(s - self.prev_steer)
            if move > self.steer_step:
                flags |= LimitFlag.STEER_RATE
            if move > step_j:
                flags |= LimitFlag.LATERAL_JERK
            s = min(max(s, lo), hi)
        s = min(max(s, -self.steer_max), self.steer_max)
        tmin, tmax = self.lim.wheel_torque_min_nm, self.lim.wheel_torque_max_nm
        down = self.torque_down
        if brake is not None and math.isfinite(brake.wheel_torque_nm):
            tmin = min(tmin, brake.torque_min_nm)
            down = max(down, brake.rate_down_nmps * self.ts)
            # the AEB's authority (handing back: the controller's own torque if it brakes more)
            own = min(max(torque, self.lim.wheel_torque_min_nm), brake.wheel_torque_nm)
            torque = brake.wheel_torque_nm if brake.exclusive else own
        t = min(max(torque, tmin), tmax)
        if t != torque:
            flags |= LimitFlag.TORQUE
        lo_t, hi_t = self.prev_torque - down, self.prev_torque + self.torque_up
        if t < lo_t or t > hi_t:
            flags |= LimitFlag.TORQUE_RATE
            t = min(max(t, lo_t), hi_t)
        t = min(max(t, tmin), tmax)
        return s, t, flags

    def step(
        self,
        candidate: np.ndarray | None,
        accepted: bool,
        speed_mps: float,
        fallback: Callable[[], tuple[float, float]],
        brake: BrakeOverride | None = None,
    ) -> MonitoredCommand:
        """Choose the source, clamp, remember the command as the previous one.

        ``candidate`` is the optimiser's input sequence (Nc, 2) [rad, N m] or None,
        ``accepted`` whether its QP was solved; ``fallback`` computes the stabilising
        controller's command lazily (only when the chain reaches it).
        """
        steer, torque, source, age = self.select(candidate, accepted, fallback)
        if not (math.isfinite(steer) and math.isfinite(torque)):
            # a stored or fallback command can only be non-finite by a bug upstream
            steer, torque, source = self.prev_steer, self.hold_torque_nm, CommandSource.HOLD
        s, t, flags = self.limit(steer, torque, speed_mps, brake)
        self.prev_steer, self.prev_torque = s, t
        return MonitoredCommand(s, t, source, flags, age)
