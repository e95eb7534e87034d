"""Hydraulic brakes: actuator delay and lag, front/rear split, per-wheel ABS, standstill hold.

The ECU requests one total brake torque (all four wheels, N m, eq. 36's braking case). The
plant delays and lags it (pressure build-up: a first-order lag whose rise is limited to
``build_rate_nmps``, so a step to full pressure takes 150-200 ms), splits it front/rear by
the calibrated distribution factor tau (Table A1, ``brakes.front_share``), half per wheel, and
lets a slip-threshold ABS modulate each wheel: dump pressure while the wheel slip is below
-slip_release, re-apply above -slip_reapply, hold in between (3-phase control). Below
``min_speed_mps`` ABS is inactive. At standstill with a brake request the ESP holds the car with
at least ``hold_torque_nm`` until the throttle passes ``hold_release_throttle``.
"""

from __future__ import annotations

from ecu.calib.vehicle import Brakes
from plant_sim.plant_config import AbsParams, BrakeActuatorParams

__all__ = ["BrakeSystem"]


class BrakeSystem:
    """Brake actuator + ABS; :meth:`step` returns the friction torque per wheel."""

    def __init__(
        self, brakes: Brakes, actuator: BrakeActuatorParams, abs_params: AbsParams, step_s: float
    ) -> None:
        self.front_share = brakes.front_share
        self.max_total_torque_nm = brakes.max_total_torque_nm
        self.actuator = actuator
        self.abs = abs_params
        self.step_s = step_s
        self.delay_steps = round(actuator.delay_s / step_s)
        tc = actuator.time_constant_s
        self._lag = 1.0 if tc == 0 else step_s / (tc + step_s)
        self._build_step = actuator.build_rate_nmps * step_s
        self.wheel_torque_nm = [0.0] * 4
        self.reset()

    def reset(self) -> None:
        self._buf = [0.0] * (self.delay_steps + 1)
        self._idx = 0
        self.actual_total_nm = 0.0  # lagged total torque before ABS and hold
        self.abs_factor = [1.0] * 4
        self.abs_active = False
        self.hold_active = False
        self.standstill = True
        for i in range(4):
            self.wheel_torque_nm[i] = 0.0

    @property
    def applied_total_nm(self) -> float:
        """Torque actually applied at the four wheels after ABS and hold [N m]."""
        w = self.wheel_torque_nm
        return w[0] + w[1] + w[2] + w[3]

    def step(
        self,
        request_total_nm: float,
        throttle: float,
        vehicle_speed_mps: float,
        wheel_slip: list[float],
    ) -> list[float]:
        """One step. ``wheel_slip``: measured longitudinal slip per wheel (ABS input)."""
        req = request_total_nm
        if req < 0.0:
            req = 0.0
        elif req > self.max_total_torque_nm:
            req = self.max_total_torque_nm
        buf = self._buf
        buf[self._idx] = req
        self._idx = (self._idx + 1) % len(buf)
        rise = self._lag * (buf[self._idx] - self.actual_total_nm)
        self.actual_total_nm += rise if rise <= self._build_step else self._build_step
        total = self.actual_total_nm
        act = self.actuator
        self.standstill = standstill = abs(vehicle_speed_mps) < act.standstill_speed_mps
        if throttle >= act.hold_release_throttle:
            self.hold_active = False
        elif standstill and request_total_nm > 0.0:
            self.hold_active = True
        if self.hold_active and total < act.hold_torque_nm:
            total = act.hold_torque_nm
        half_f = 0.5 * self.front_share * total
        half_r = 0.5 * (1.0 - self.front_share) * total
        out = self.wheel_torque_nm
        f = self.abs_factor
        ab = self.abs
        active = False
        if vehicle_speed_mps > ab.min_speed_mps and total > 0.0:
            dump = ab.dump_rate_per_s * self.step_s
            apply = ab.apply_rate_per_s * self.step_s
            for i in range(4):
                s = wheel_slip[i]
                fi = f[i]
                if s < -ab.slip_release:
                    fi = fi - dump if fi > dump else 0.0
                elif s > -ab.slip_reapply:
                    fi = fi + apply if fi < 1.0 - apply else 1.0
                f[i] = fi
                if fi < 1.0:
                    active = True
        else:
            f[0] = f[1] = f[2] = f[3] = 1.0
        self.abs_active = active
        out[0] = f[0] * half_f
        out[1] = f[1] * half_f
        out[2] = f[2] * half_r
        out[3] = f[3] * half_r
        return out
