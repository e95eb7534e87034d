"""Rear-wheel-drive powertrain: engine map, idle control, torque converter with lock-up,
5-speed automatic with a shift schedule, open differential (Table A2).

Engine: steady-state torque from the shared engine map (throttle x rpm, bilinear, the same
table the ECU inverts in eq. 53), a PI idle-speed controller that adds throttle below
``idle_rpm``, fuel cut above ``max_rpm``, one rotational state (engine + pump inertia).

Converter: pump torque (n_e / K(SR))^2, turbine torque TR(SR) x pump torque, SR = turbine /
pump speed; overrun couples 1:1. A lock-up clutch (friction, capacity ramped in over
``engage_time_s``) slips the engine onto the turbine and then locks: the engine inertia is then
reflected onto the rear axle (i^2 J_e, solved in :class:`~plant_sim.vehicle.TwoTrackVehicle`).

Gearbox: upshift/downshift vehicle speeds over throttle with hysteresis, a minimum time in gear,
one gear at a time; during a shift (``shift_time_s``) the lock-up is open and the ratio moves
linearly from the old to the new gear (inertia phase; the converter absorbs the speed step).

Driveline: differential ratio and efficiency eta (losses reduce the torque in either
direction of power flow).
"""

from __future__ import annotations

import bisect
import math

from ecu.calib.vehicle import VehicleCalibration
from plant_sim.plant_config import PlantParams

__all__ = ["AutomaticPowertrain", "interp1"]

_RPM_PER_RADPS = 30.0 / math.pi


def interp1(xs: list[float], ys: list[float], x: float) -> float:
    """Piecewise-linear interpolation, clamped to the end values (scalar, fast)."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    j = bisect.bisect_right(xs, x) - 1
    t = (x - xs[j]) / (xs[j + 1] - xs[j])
    return ys[j] + t * (ys[j + 1] - ys[j])


class AutomaticPowertrain:
    """Engine, converter, gearbox and differential. Call :meth:`drive_torque` before the
    vehicle step and :meth:`advance` after it, once per plant step."""

    def __init__(self, vehicle: VehicleCalibration, plant: PlantParams, step_s: float) -> None:
        pt = vehicle.powertrain
        eng = pt.engine
        self.step_s = step_s
        self.gear_ratios = list(pt.gear_ratios)
        self.n_gears = len(self.gear_ratios)
        self.final_drive_ratio = pt.differential_ratio
        self.efficiency = pt.driveline_efficiency
        self.engine_inertia_kgm2 = eng.inertia_kgm2
        self.idle_rpm = eng.idle_rpm
        self.max_rpm = eng.max_rpm
        self.max_power_kw = eng.max_power_kw
        self._map_rpm = [float(v) for v in eng.map.rpm]
        self._map_thr = [float(v) for v in eng.map.throttle]
        self._map_tq = [[float(v) for v in row] for row in eng.map.torque_nm]
        self.wheel_radius_m = vehicle.wheels.effective_radius_m
        self.idle = plant.idle_control
        gb = plant.gearbox
        self._sched_thr = list(gb.throttle)
        self._up_mps = [[v / 3.6 for v in row] for row in gb.upshift_speed_kph]
        self._down_mps = [[v / 3.6 for v in row] for row in gb.downshift_speed_kph]
        self.shift_time_s = gb.shift_time_s
        self.min_time_in_gear_s = gb.min_time_in_gear_s
        cv = plant.converter
        self._sr = list(cv.speed_ratio)
        # capacity C = (60 / (2 pi K))^2 in N m / (rad/s)^2; falls to 0 at SR = 1
        self._cap = [(_RPM_PER_RADPS / k) ** 2 for k in cv.k_factor_rpm_per_sqrt_nm]
        self._sr.append(1.0)
        self._cap.append(0.0)
        self._tr = list(cv.torque_ratio) + [1.0]
        self.lockup = plant.lockup
        self.traction = plant.traction_control
        self.reset()

    # ---- state ---------------------------------------------------------------------------
    def gear_for_speed(self, speed_mps: float, throttle: float) -> int:
        """The gear the shift schedule holds at a steady speed and throttle."""
        g = 1
        while g < self.n_gears and speed_mps > interp1(
            self._sched_thr, self._up_mps[g - 1], throttle
        ):
            g += 1
        return g

    def reset_rolling(self, speed_mps: float, throttle: float = 0.25) -> None:
        """Settle for a car rolling at ``speed_mps``: scheduled gear, lock-up as scheduled,
        engine at the turbine speed (never below idle)."""
        gear = self.gear_for_speed(speed_mps, throttle)
        w_t = self.gear_ratios[gear - 1] * self.final_drive_ratio * speed_mps / self.wheel_radius_m
        rpm = max(self.idle_rpm, w_t * _RPM_PER_RADPS)
        self.reset(gear, rpm)
        lu = self.lockup
        if gear >= lu.min_gear and speed_mps * 3.6 > lu.engage_speed_kph:
            self.lockup_state = "locked"
            self.lockup_capacity_nm = lu.max_torque_nm
            self.engine_speed_radps = w_t

    def reset(self, gear: int = 1, engine_speed_rpm: float | None = None) -> None:
        if not 1 <= gear <= self.n_gears:
            raise ValueError(f"gear must be 1..{self.n_gears}, got {gear!r}")
        self.gear = gear
        self._ratio = self.gear_ratios[gear - 1]
        self.shift_target = gear
        self.shift_progress = 0.0  # 0 = not shifting
        self.time_in_gear_s = 0.0
        rpm = self.idle_rpm if engine_speed_rpm is None else engine_speed_rpm
        self.engine_speed_radps = rpm / _RPM_PER_RADPS
        self.lockup_state = "open"  # open | slipping | locked
        self.lockup_capacity_nm = 0.0
        self._idle_i = 0.0
        self.throttle_effective = 0.0
        self.engine_torque_nm = 0.0
        self.pump_torque_nm = 0.0
        self.turbine_torque_nm = 0.0
        self.lockup_torque_nm = 0.0
        self.axle_torque_nm = 0.0
        self.driver_throttle = 0.0
        self.traction_factor = 1.0  # ASR engine-torque factor (1 = no intervention)
        self.traction_active = False

    @property
    def engine_speed_rpm(self) -> float:
        return self.engine_speed_radps * _RPM_PER_RADPS

    @property
    def shifting(self) -> bool:
        return self.shift_progress > 0.0

    @property
    def total_ratio(self) -> float:
        """Current gearbox x differential ratio (blended during a shift)."""
        return self._ratio * self.final_drive_ratio

    def engine_map_torque(self, throttle: float, rpm: float) -> float:
        """Bilinear interpolation of the shared engine map [N m] (clamped to its range)."""
        xs, ts, tab = self._map_rpm, self._map_thr, self._map_tq
        if rpm <= xs[0]:
            j, fx = 0, 0.0
        elif rpm >= xs[-1]:
            j, fx = len(xs) - 2, 1.0
        else:
            j = bisect.bisect_right(xs, rpm) - 1
            fx = (rpm - xs[j]) / (xs[j + 1] - xs[j])
        if throttle <= 0.0:
            i, ft = 0, 0.0
        elif throttle >= 1.0:
            i, ft = len(ts) - 2, 1.0
        else:
            i = bisect.bisect_right(ts, throttle) - 1
            ft = (throttle - ts[i]) / (ts[i + 1] - ts[i])
        r0, r1 = tab[i], tab[i + 1]
        a = r0[j] + fx * (r0[j + 1] - r0[j])
        b = r1[j] + fx * (r1[j + 1] - r1[j])
        return a + ft * (b - a)

    def turbine_speed_radps(self, omega_rl: float, omega_rr: float) -> float:
        return self._ratio * self.final_drive_ratio * 0.5 * (omega_rl + omega_rr)

    # ---- per step ------------------------------------------------------------------------
    def drive_torque(
        self,
        throttle: float,
        brake_request_nm: float,
        omega_rl: float,
        omega_rr: float,
        rear_slip: float = 0.0,
    ) -> tuple[float, float]:
        """Torque into the rear differential [N m] and the inertia coupled to the rear axle.

        Updates the engine torque (map, idle control, fuel cut, traction control on the
        larger driven-wheel slip ``rear_slip``) and the converter torques from the speeds at
        the start of the step.
        """
        dt = self.step_s
        self.driver_throttle = throttle
        we = self.engine_speed_radps
        rpm = we * _RPM_PER_RADPS
        # idle-speed PI (integrator clamped: anti-windup)
        idle = self.idle
        err = self.idle_rpm - rpm
        ii = self._idle_i + idle.ki_per_rpm_s * err * dt
        ii = 0.0 if ii < 0.0 else (idle.max_throttle if ii > idle.max_throttle else ii)
        self._idle_i = ii
        thr_idle = idle.kp_per_rpm * err + ii
        thr_idle = 0.0 if thr_idle < 0.0 else min(thr_idle, idle.max_throttle)
        thr = throttle if throttle > thr_idle else thr_idle
        if rpm > self.max_rpm:
            thr = 0.0  # fuel cut
        self.throttle_effective = thr
        te = self.engine_map_torque(thr, rpm)
        tc = self.traction
        if tc.enabled:
            f = self.traction_factor
            if rear_slip > tc.slip_on:
                f = max(0.0, f - tc.cut_rate_per_s * dt)
            elif rear_slip < tc.slip_off:
                f = min(1.0, f + tc.restore_rate_per_s * dt)
            self.traction_factor = f
            self.traction_active = f < 1.0
            if te > 0.0:
                te *= f
        self.engine_torque_nm = te
        # lock-up clutch request
        lu = self.lockup
        v_out = 0.25 * (omega_rl + omega_rr) * 2.0 * self.wheel_radius_m
        want = (
            self.gear >= lu.min_gear
            and self.shift_progress == 0.0
            and brake_request_nm < lu.release_brake_torque_nm
            and v_out * 3.6
            > (lu.release_speed_kph if self.lockup_state != "open" else lu.engage_speed_kph)
        )
        if not want:
            self.lockup_state = "open"
            self.lockup_capacity_nm = 0.0
        elif self.lockup_state == "open":
            self.lockup_state = "slipping"
        i_tot = self._ratio * self.final_drive_ratio
        eta = self.efficiency
        if self.lockup_state == "locked":
            if abs(te) > lu.max_torque_nm:
                self.lockup_state = "slipping"
                self.lockup_capacity_nm = lu.max_torque_nm
            else:
                self.pump_torque_nm = 0.0
                self.turbine_torque_nm = 0.0
                self.lockup_torque_nm = te
                t_axle = i_tot * te * (eta if te >= 0.0 else 1.0 / eta)
                self.axle_torque_nm = t_axle
                return t_axle, i_tot * i_tot * self.engine_inertia_kgm2
        # converter (and slipping lock-up clutch)
        wt = i_tot * 0.5 * (omega_rl + omega_rr)
        if we >= wt:
            if we > 1e-6:
                sr = wt / we if wt > 0.0 else 0.0
                tp = interp1(self._sr, self._cap, sr) * we * we
                tt = interp1(self._sr, self._tr, sr) * tp
            else:
                tp = tt = 0.0
        else:
            sr_inv = we / wt if we > 0.0 else 0.0
            tp = -interp1(self._sr, self._cap, sr_inv) * wt * wt
            tt = tp
        if self.lockup_state == "slipping":
            cap = self.lockup_capacity_nm
            tlu = cap if we > wt else (-cap if we < wt else 0.0)
        else:
            tlu = 0.0
        self.pump_torque_nm = tp
        self.turbine_torque_nm = tt
        self.lockup_torque_nm = tlu
        tin = tt + tlu
        t_axle = i_tot * tin * (eta if tin >= 0.0 else 1.0 / eta)
        self.axle_torque_nm = t_axle
        return t_axle, 0.0

    def advance(self, omega_rl: float, omega_rr: float) -> None:
        """After the vehicle step: engine speed, lock-up state machine and gear logic."""
        dt = self.step_s
        wt = self._ratio * self.final_drive_ratio * 0.5 * (omega_rl + omega_rr)
        if self.lockup_state == "locked":
            self.engine_speed_radps = wt
        else:
            we_old = self.engine_speed_radps
            we = (
                we_old
                + dt
                * (self.engine_torque_nm - self.pump_torque_nm - self.lockup_torque_nm)
                / self.engine_inertia_kgm2
            )
            if we < 0.0:
                we = 0.0
            if self.lockup_state == "slipping":
                lu = self.lockup
                cap = self.lockup_capacity_nm + lu.max_torque_nm / lu.engage_time_s * dt
                self.lockup_capacity_nm = min(cap, lu.max_torque_nm)
                # lock when the slip changes sign within the step or is negligible
                if (we - wt) * (we_old - wt) <= 0.0 or abs(we - wt) < 0.5:
                    self.lockup_state = "locked"
                    we = wt
            self.engine_speed_radps = we
        self._gear_logic(omega_rl, omega_rr, dt)

    def _gear_logic(self, omega_rl: float, omega_rr: float, dt: float) -> None:
        if self.shift_progress > 0.0:
            self.shift_progress += dt / self.shift_time_s
            r_old = self.gear_ratios[self.gear - 1]
            r_new = self.gear_ratios[self.shift_target - 1]
            if self.shift_progress >= 1.0:
                self.gear = self.shift_target
                self._ratio = r_new
                self.shift_progress = 0.0
                self.time_in_gear_s = 0.0
            else:
                self._ratio = r_old + self.shift_progress * (r_new - r_old)
            return
        self.time_in_gear_s += dt
        if self.time_in_gear_s < self.min_time_in_gear_s:
            return
        v = 0.5 * (omega_rl + omega_rr) * self.wheel_radius_m  # output-shaft speed sensor
        thr = self.driver_throttle
        g = self.gear
        if g < self.n_gears and v > interp1(self._sched_thr, self._up_mps[g - 1], thr):
            self._start_shift(g + 1)
        elif g > 1 and v < interp1(self._sched_thr, self._down_mps[g - 2], thr):
            self._start_shift(g - 1)

    def _start_shift(self, target: int) -> None:
        self.shift_target = target
        self.shift_progress = 1e-12  # > 0 marks a shift in progress
        self.lockup_state = "open"
        self.lockup_capacity_nm = 0.0
