"""The ECU process: one 20 ms control task, data flowing rx -> tactical -> planning -> control
-> tx (DESIGN.md §4).

Each cycle: drain the received frames (never waits), decode and supervise them, update the
controller state, run the tactical layer, hand a planning request to the planner worker when
due (every ``planning_period_s`` and at once on a tactical event) and pick up its newest plan,
run the control layer (MPC, output monitor, actuator mapping), send every command frame and
the plan/debug and diagnostic frames, and the status frame last.

Two ways to run: ``realtime`` (absolute 20 ms deadlines on the monotonic clock) and
``lockstep`` (one cycle per ``SIM_Sync`` frame of the plant, on simulated time; the plan
requested at step k is waited for at step k + 1, so runs are reproducible).
"""

from __future__ import annotations

import faulthandler
import json
import math
import resource
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TextIO

import can
import numpy as np

from dbc.codec import CanDatabase, FramePacker, Reject
from ecu.calib.control_config import load_control_config
from ecu.calib.ecu_config import EcuConfig
from ecu.calib.planning_config import load_planning_config
from ecu.calib.road import Road, load_road
from ecu.calib.vehicle import VehicleCalibration, load_vehicle
from ecu.control.acc import AccMpc
from ecu.control.controller import Controller, ControlOutput, VehicleState
from ecu.io.plan_points import POINT_COUNT, plan_points
from ecu.io.rx import RxLayer
from ecu.planning.lane_change import LaneChangeProfile, plan_lane_change, plan_return
from ecu.planning.path import RoadObstacle
from ecu.planning.plan import Plan, PlanKind
from ecu.planning.planner import ExternalSpeedProfile, PlannerSetup, PlannerWorker, PlanningRequest
from ecu.runtime.loop import (
    CycleScheduler,
    MonotonicClock,
    StealMeter,
    collect_in_slack,
    harden,
    rusage_delta,
    steal_delta_ms,
)
from ecu.safety.monitor import CLIPPING_FLAGS, CommandSource, LimitFlag
from ecu.safety.plausibility import InputPlausibility, projection
from ecu.safety.supervision import ControllerState, FaultCode, Supervisor
from ecu.tactical.state_machine import (
    HostState,
    LaneInfo,
    RoadObject,
    TacticalDecision,
    TacticalLayer,
    TacticalState,
)

_TACTICAL_TO_PLAN = {
    TacticalState.LANE_KEEP: PlanKind.LANE_KEEP,
    TacticalState.FOLLOW: PlanKind.FOLLOW,
    TacticalState.LANE_CHANGE: PlanKind.LANE_CHANGE,
    TacticalState.LANE_KEEP_PASS: PlanKind.LANE_KEEP_PASS,
    TacticalState.RETURN_BACK: PlanKind.RETURN_BACK,
}
ASSUMED_OBJECT_LENGTH_M = 4.8
MONITOR_LIMIT_SIGNALS = {
    "MonSteerAngle": LimitFlag.STEER_ANGLE,
    "MonSteerRate": LimitFlag.STEER_RATE,
    "MonLatAccel": LimitFlag.LATERAL_ACCEL,
    "MonLatJerk": LimitFlag.LATERAL_JERK,
    "MonTorque": LimitFlag.TORQUE,
    "MonTorqueRate": LimitFlag.TORQUE_RATE,
}
"""``ADAS_Diag`` pages 4-6: the cycles in which each output-monitor limit clipped."""
DIAG_PAGES = 7
STEER_REQUEST_MAX_RAD = math.radians(500.0)
"""``ADAS_SteerCmd.SteerWheelAngleReq``'s DBC range (a held angle sent in a fault cycle)."""


@dataclass(frozen=True)
class Overrides:
    """Per-run settings from the command line (the scenario's ``ecu`` section)."""

    desired_speed_mps: float | None = None
    lateral_accel_max_mps2: float | None = None
    lateral_jerk_max_mps3: float | None = None
    """The output monitor's lateral jerk envelope instead of the calibration's (scenario)."""
    controller: str | None = None
    planning: bool = True
    overtaking: bool = True


@dataclass
class CycleStats:
    compute_s: float = 0.0
    qp_solve_s: float = 0.0
    deadline_misses: int = 0
    own_overruns: int = 0
    """Deadline misses with more CPU time than the budget: the ECU's own compute."""
    platform_stalls: int = 0
    """Deadline misses within the CPU budget: the process was not running in time."""
    fallback_cycles: int = 0
    qp_failures: int = 0
    planner_failures: int = 0
    planner_late: int = 0
    cycles: int = 0
    monitor_interventions: int = 0
    """Engaged cycles in which the output monitor clipped the command it was given."""
    monitor_limits: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(MONITOR_LIMIT_SIGNALS, 0)
    )
    """Per ``ADAS_Diag`` signal of :data:`MONITOR_LIMIT_SIGNALS`: cycles its limit clipped."""
    plans_adopted: int = 0
    plan_reports: int = 0
    """Plans sent as ``ADAS_PlanPoint`` frames (at most one per the frame's cycle time)."""
    stage_s: dict[str, float] = field(default_factory=dict)
    """Last cycle's compute time per stage (keys :data:`CYCLE_STAGES`), seconds."""
    cycle_exceptions: int = 0
    """Exceptions caught inside a cycle (or the lockstep receive path): ``ADAS_Diag``
    ``CycleExceptions``; each latches FAULT with INTERNAL_ERROR."""


CYCLE_STAGES = ("rx", "tactical", "planning", "control", "tx")
"""The stages of one cycle, in data-flow order: receive/decode/supervise, tactical layer and
ACC, planning hand-off (submit a request, pick up the newest plan), MPC and monitor, transmit."""


class EcuApp:
    def __init__(
        self,
        config: EcuConfig,
        vehicle: VehicleCalibration,
        road: Road,
        bus: can.BusABC,
        *,
        lockstep: bool,
        overrides: Overrides | None = None,
        planner_mode: str | None = None,
        log: TextIO | None = None,
        timer: Callable[[], float] = time.perf_counter,
        err: TextIO | None = None,
    ) -> None:
        self.cfg = config
        self.err = err if err is not None else sys.stderr
        """Where a caught exception's traceback goes (once per kind)."""
        self.timer = timer
        """Measures each cycle's compute time (injected in tests: no wall-clock thresholds)."""
        self._latency_s = 0.0 if lockstep else config.loop.actuation_latency_s
        """Measurement-to-actuation time the MPC compensates (lockstep: none, by protocol)."""
        self._clock: MonotonicClock | None = None
        self._tx_at_s: float | None = None
        """Realtime: the monotonic time at which this cycle's frames are sent."""
        self.vehicle = vehicle
        self.road = road
        self.bus = bus
        self.lockstep = lockstep
        self.ov = overrides or Overrides()
        self.log = log if log is not None else sys.stdout
        self.db = CanDatabase()
        consumed = {
            s.name: s.cycle_time_s for s in self.db.specs.values() if "ADAS_ECU" in s.receivers
        }
        self.supervisor = Supervisor(config.supervision, consumed)
        self.plausibility = InputPlausibility(road, config.plausibility)
        self._implausible_logged: set[str] = set()
        self._exception_kinds: set[tuple[str, str, str, int]] = set()
        self.rx = RxLayer(bus, self.db, self.supervisor, plausibility=self._plausible)
        self.tactical = TacticalLayer(
            config.tactical, LaneInfo(road.lanes.count, road.lanes.width_m)
        )
        control_cfg = load_control_config(config.path(config.control_config))
        if self.ov.controller is not None:
            control_cfg = replace(control_cfg, controller=self.ov.controller)
        self.lat_accel_max = (
            self.ov.lateral_accel_max_mps2
            if self.ov.lateral_accel_max_mps2 is not None
            else config.driving.lateral_accel_max_mps2
        )
        # the output monitor's lateral envelope must admit what the planner may plan (ISO 11270
        # defaults are for lane keeping; the paper's tests plan up to 0.5 g), plus a margin
        envelope = self.lat_accel_max * config.driving.monitor_lateral_margin
        if envelope > control_cfg.monitor.lateral_accel_max_mps2:
            control_cfg = replace(
                control_cfg, monitor=replace(control_cfg.monitor, lateral_accel_max_mps2=envelope)
            )
        if self.ov.lateral_jerk_max_mps3 is not None:
            control_cfg = replace(
                control_cfg,
                monitor=replace(
                    control_cfg.monitor, lateral_jerk_max_mps3=self.ov.lateral_jerk_max_mps3
                ),
            )
        self.controller = Controller(control_cfg, vehicle)
        self.acc = AccMpc(control_cfg.acc, vehicle.chassis.length_m)
        self.planning_cfg = load_planning_config(config.path(config.planning_config))
        self.planner = PlannerWorker(
            PlannerSetup(road.spec, self.planning_cfg, vehicle),
            deterministic=lockstep,
            mode=planner_mode,
        )
        self.packer = FramePacker(self.db)
        self.desired_speed_mps = (
            self.ov.desired_speed_mps
            if self.ov.desired_speed_mps is not None
            else config.driving.desired_speed_mps
        )
        ch = vehicle.chassis
        self.host_length_m = ch.length_m
        # body box centred between the axles (equal overhangs): front bumper ahead of the CoG
        self.front_bumper_dx_m = (
            0.5 * (ch.cog_to_front_axle_m - ch.cog_to_rear_axle_m) + 0.5 * ch.length_m
        )
        self.stats = CycleStats()
        self.plan: Plan | None = None
        self._s_hint: float | None = None
        self._last_plan_request_s = -math.inf
        self._awaiting_plan = False
        self._lane_change: LaneChangeProfile | None = None
        self._last_tactical = TacticalState.LANE_KEEP
        self._last_state = ControllerState.OFF
        self._last_fault = FaultCode.NONE
        self._last_out: ControlOutput | None = None
        self._last_cmd = (0.0, 0.0, 0.0, 0.0)  # steer, drive, brake, throttle
        self._diag_page = 0
        self._plan_points_period_s = self.db.specs["ADAS_PlanPoint"].cycle_time_s
        self._plan_report_due = False
        """A plan was adopted this cycle (its points are sent in this cycle's frames)."""
        self._plan_report_s = -math.inf
        self._step_echo = 0
        self._stop = False
        self._engaged = False
        self._decision: TacticalDecision | None = None
        self._road_pose: tuple[float, float, float] | None = None
        self._acc_out = None
        self._acc_station = 0.0

    # ------------------------------------------------------------------ logging
    def emit(self, event: str, **fields: object) -> None:
        rec = {"event": event, **fields}
        self.log.write(json.dumps(rec, default=str) + "\n")
        self.log.flush()

    def stop(self) -> None:
        self._stop = True

    # ------------------------------------------------------------------ state from the bus
    def vehicle_state(self) -> VehicleState | None:
        L = self.rx.latest
        need = (
            "LOC_Pose",
            "LOC_Motion",
            "IMU_Data",
            "ESP_WheelSpeeds",
            "EPS_Status",
            "PCM_Powertrain",
        )
        if any(n not in L for n in need):
            return None
        pose, mot, imu, ws, eps, pcm = (L[n] for n in need)
        w_front = 0.5 * (ws["WheelSpeedFL"] + ws["WheelSpeedFR"])
        w_rear = 0.5 * (ws["WheelSpeedRL"] + ws["WheelSpeedRR"])
        ws_monitor = self.supervisor.monitors.get("ESP_WheelSpeeds")
        if ws_monitor is not None and not ws_monitor.valid:
            # invalid wheel speeds (a safe stop is running): free rolling at the body speed, not
            # the last accepted (stale) values the MPC would fight
            w_front = w_rear = mot["VelLong"] / self.vehicle.wheels.effective_radius_m
        return VehicleState(
            x_m=pose["PosX"],
            y_m=pose["PosY"],
            yaw_rad=mot["Heading"],
            speed_long_mps=mot["VelLong"],
            speed_lat_mps=mot["VelLat"],
            yaw_rate_radps=imu["YawRate"],
            wheel_speed_front_radps=w_front,
            wheel_speed_rear_radps=w_rear,
            steer_wheel_angle_rad=eps["SteerWheelAngle"],
            gear=int(pcm["Gear"]),
            engine_speed_rpm=pcm["EngineSpeed"] * 30.0 / math.pi,
        )

    def _plausible(self, name: str, values: dict[str, float], now_s: float) -> FaultCode | None:
        """The receive layer's plausibility hook (:mod:`ecu.safety.plausibility`): the fault code of
        an implausible frame (its first per message logged with the reason), else None. A
        check that raises rejects the frame (never used) and is contained as any exception."""
        try:
            fault = self.plausibility.check(name, values, now_s)
        except Exception as exc:  # noqa: BLE001 - DESIGN.md §9: no frame may crash the loop
            self._contain(exc, now_s, f"plausibility check of {name}")
            return FaultCode.LOC_IMPLAUSIBLE if name.startswith("LOC") else FaultCode.INPUT_RANGE
        if fault is not None and name not in self._implausible_logged:
            self._implausible_logged.add(name)
            self.emit(
                "input_implausible",
                t=round(now_s, 3),
                message=name,
                fault=fault.name,
                reason=self.plausibility.last_reason,
            )
        return fault

    def road_pose(self, st: VehicleState) -> tuple[float, float, float]:
        """(station, offset, heading relative to the road) of the CoG. The local search from
        the previous station finds a true foot point while the host moves less than its window
        between cycles; after a longer gap (an outage of the localisation) it would stop at
        the window's edge: then the projection is searched globally."""
        s, L = self.road.to_road(st.x_m, st.y_m, s_hint=self._s_hint)
        if self._s_hint is not None:
            xw, yw = self.road.to_world(s, L)
            tol = self.cfg.plausibility.projection_tolerance_m
            if not math.hypot(float(xw) - st.x_m, float(yw) - st.y_m) <= tol:
                s, L, _ = projection(self.road, st.x_m, st.y_m, None)
        self._s_hint = s
        rel = math.remainder(st.yaw_rad - float(self.road.heading(s)), 2.0 * math.pi)
        return float(s), float(L), rel

    def road_objects(self, st: VehicleState, s_host: float) -> list[RoadObject]:
        out = []
        c, sn = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        for tr in self.rx.radar_tracks:
            xh = self.front_bumper_dx_m + tr.range_m + 0.5 * ASSUMED_OBJECT_LENGTH_M
            yh = tr.lateral_offset_m
            X = st.x_m + c * xh - sn * yh
            Y = st.y_m + sn * xh + c * yh
            try:
                s, L = self.road.to_road(X, Y, s_hint=s_host + xh)
            except ValueError:
                continue
            v = max(st.speed_long_mps + tr.rel_speed_mps, 0.0)
            out.append(RoadObject(tr.track_id, float(s), float(L), v, ASSUMED_OBJECT_LENGTH_M))
        return out

    # ------------------------------------------------------------------ planning
    def _request(
        self,
        now_s: float,
        st: VehicleState,
        pose: tuple[float, float, float],
        d: TacticalDecision,
        objects: list[RoadObject],
        ctrl: ControllerState,
    ) -> PlanningRequest:
        s, L, rel = pose
        speed_cap = self.desired_speed_mps
        if ctrl == ControllerState.DEGRADED:
            speed_cap *= self.cfg.degraded.speed_factor
        kind = _TACTICAL_TO_PLAN[d.state]
        if not self.ov.planning:
            kind = PlanKind.LANE_KEEP if kind == PlanKind.FOLLOW else kind
        ext = self._acc_profile() if kind == PlanKind.FOLLOW else None
        obstacles = tuple(
            RoadObstacle(
                station_m=o.station_m,
                offset_m=o.offset_m,
                length_m=o.length_m,
                speed_mps=o.speed_mps,
                object_id=o.track_id,
            )
            for o in objects
        )
        lane_change = (
            self._lane_change if kind in (PlanKind.LANE_CHANGE, PlanKind.RETURN_BACK) else None
        )
        return PlanningRequest(
            stamp_s=now_s,
            station_m=s,
            offset_m=L,
            speed_mps=max(st.speed_long_mps, 0.0),
            # the path starts along the host's course (yaw + sideslip), not its body axis: the
            # sideslip of a cornering car fed as path heading made every replan start a few
            # mrad outward, and the plans drifted to the outer edge of long bends
            heading_rel_rad=rel + _sideslip_rad(st),
            kind=kind,
            target_lane=d.target_lane,
            lane_change=lane_change,
            obstacles=obstacles,
            speed_cap_mps=speed_cap,
            external_speed=ext,
            lateral_accel_max_mps2=self.lat_accel_max * self.cfg.driving.planner_lateral_margin,
            lead_gap_m=(d.lead.station_m - s - 0.5 * (d.lead.length_m + self.host_length_m))
            if d.lead is not None
            else math.nan,
            path_planning=self.ov.planning,
        )

    def _acc_step(self, st: VehicleState, s: float, d: TacticalDecision | None) -> None:
        """The following-mode MPC (eqs. 29-33) runs every control cycle while there is a lead
        (its jerk bounds are per 20 ms step); the planner takes its newest speed profile."""
        if d is None or d.lead is None or d.state != TacticalState.FOLLOW:
            if self._acc_out is not None:
                self.acc.reset(accel_mps2=0.0)
            self._acc_out = None
            return
        if self.acc.cfg.time_headway_s != d.desired_headway_s:
            self.acc.cfg = replace(self.acc.cfg, time_headway_s=d.desired_headway_s)
        try:
            self._acc_out = self.acc.step(
                max(st.speed_long_mps, 0.0),
                d.lead.station_m - s,
                max(d.lead.speed_mps, 0.0),
                set_speed_mps=self.desired_speed_mps,
            )
            self._acc_station = s
        except ValueError as exc:
            self._acc_out = None
            self.emit("acc_rejected", error=str(exc))

    def _acc_profile(self) -> ExternalSpeedProfile | None:
        out = self._acc_out
        if out is None:
            return None
        s = self._acc_station
        v = np.maximum(out.speed_profile_mps, 0.0)
        ts = self.acc.cfg.sample_time_s
        stations = s + np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * ts)))
        # stations must increase even when the profile stops
        stations = s + np.maximum.accumulate(stations - s + 1e-3 * np.arange(stations.size))
        return ExternalSpeedProfile(stations, v)

    def _on_tactical_event(self, d: TacticalDecision, pose, st: VehicleState) -> None:
        s, L, _ = pose
        lc_cfg = self.planning_cfg.lane_change
        if d.state == TacticalState.LANE_CHANGE:
            gap = math.inf
            v_obs = 0.0
            if d.lead is not None:
                gap = d.lead.station_m - s - 0.5 * (d.lead.length_m + self.host_length_m)
                v_obs = d.lead.speed_mps
            self._lane_change = plan_lane_change(
                self.road.lanes,
                host_station_m=s,
                host_offset_m=L,
                host_speed_mps=max(st.speed_long_mps, 0.0),
                target_lane=d.target_lane,
                config=lc_cfg,
                gap_m=gap,
                obstacle_speed_mps=v_obs,
            )
        elif d.state == TacticalState.RETURN_BACK:
            self._lane_change = plan_return(
                self.road.lanes,
                host_station_m=s,
                host_offset_m=L,
                host_speed_mps=max(st.speed_long_mps, 0.0),
                original_lane=d.target_lane,
                config=lc_cfg,
            )
        else:
            self._lane_change = None

    def _plan_step(self, now_s: float, st, pose, d, objects, ctrl) -> None:
        """Collect the newest plan; submit a request when due. Never blocks."""
        self._collect_plan(wait=False)
        due = now_s - self._last_plan_request_s >= self.cfg.loop.planning_period_s - 1e-9
        if d.event or due or self.plan is None:
            try:
                self.planner.submit(self._request(now_s, st, pose, d, objects, ctrl))
                self._last_plan_request_s = now_s
                self._awaiting_plan = True
            except ValueError as exc:
                self.stats.planner_failures += 1
                self.emit("planner_request_rejected", t=now_s, error=str(exc))

    def _collect_plan(self, wait: bool) -> None:
        if wait:
            plan = self.planner.latest(wait=True, timeout_s=30.0)
            self._awaiting_plan = False
        else:
            plan = self.planner.latest()
        if plan is not None and plan is not self.plan:
            if plan.fallback or plan.speed_fallback:
                self.stats.planner_failures += 1
            self.plan = plan
            self.stats.plans_adopted += 1
            self._plan_report_due = True

    def _standstill_hold(self, out, st, d, ctrl, standstill: bool):
        """Stop-and-go: behind a stopped lead (or at the end of a safe stop) close to
        standstill, brake to a stop and hold (the MPC's torque loop has no integral action
        against the converter's creep torque, and a stopped car must not roll)."""
        p = self.cfg.standstill
        near_stop = st.speed_long_mps < p.engage_speed_mps
        stopped_lead = (
            d is not None
            and d.lead is not None
            and d.state == TacticalState.FOLLOW
            and d.lead.speed_mps < p.lead_stopped_speed_mps
        )
        stopping = ctrl == ControllerState.SAFE_STOP and (near_stop or standstill)
        if not ((stopped_lead and near_stop) or stopping):
            return out
        return replace(
            out,
            drive_torque_nm=0.0,
            throttle=0.0,
            brake_torque_nm=max(out.brake_torque_nm, p.hold_brake_torque_nm),
        )

    def _stop_plan(self, st: VehicleState, pose) -> Plan | None:
        """SAFE_STOP: the current path, with a smooth stop profile at the safe-stop decel."""
        if self.plan is None:
            return None
        s0 = pose[0]
        v0 = max(st.speed_long_mps, 0.0)
        a = self.cfg.safe_stop.decel_mps2
        ds = np.maximum(self.plan.station_m - s0, 0.0)
        v = np.sqrt(np.maximum(v0 * v0 - 2.0 * a * ds, 0.0))
        return replace(self.plan, speed_mps=v, kind=PlanKind.STOP)

    # ------------------------------------------------------------------ one cycle
    def cycle(self, now_s: float, step_echo: int, t_start: float) -> None:
        """One control cycle (:meth:`_cycle`). No exception leaves it (DESIGN.md §9: no frame,
        however valid its CRC, may crash or stall the 20 ms loop): one raised inside is
        counted (``ADAS_Diag.CycleExceptions``), logged (its traceback on stderr once per
        kind), and latches FAULT with INTERNAL_ERROR (the ECU's own state is unknown: its
        commands are disabled at once and the vehicle's gateway takes over); the cycle's
        command, diagnostic and status frames are still sent, and the loop goes on."""
        self._step_echo = step_echo & 0xFF  # also for the fault frames
        try:
            self._cycle(now_s, step_echo, t_start)
        except Exception as exc:  # noqa: BLE001 - contained, counted and reported
            self._contain(exc, now_s, "cycle")
            self._send_fault_frames(now_s)

    def _contain(self, exc: BaseException, now_s: float, where: str) -> None:
        """Count a caught exception, latch INTERNAL_ERROR, log it (traceback once per kind:
        where, type and the raising line). Never raises."""
        self.stats.cycle_exceptions += 1
        self.supervisor.immediate_fault(FaultCode.INTERNAL_ERROR)
        try:
            frames = traceback.extract_tb(exc.__traceback__)
            last = frames[-1] if frames else None
            raised_at = (last.filename, last.lineno or 0) if last is not None else ("", 0)
            kind = (where, type(exc).__name__, *raised_at)
            if kind in self._exception_kinds:
                return
            self._exception_kinds.add(kind)
            self.err.write(
                f"ecu: exception in the {where} at t = {now_s:.3f} s: counted, FAULT "
                "(INTERNAL_ERROR); further ones of this kind are only counted\n"
                + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
            )
            self.err.flush()
            self.emit(
                "cycle_exception",
                t=round(now_s, 3),
                where=where,
                error=f"{type(exc).__name__}: {exc}",
                at=f"{kind[2]}:{kind[3]}",
                count=self.stats.cycle_exceptions,
            )
        except Exception:  # noqa: BLE001, S110 - a failing log must not end the loop either
            pass

    def _send_fault_frames(self, now_s: float) -> None:
        """The frames of a cycle abandoned by an exception: commands disabled (steering held),
        the diagnostic page, the status FAULT / INTERNAL_ERROR with the step's echo."""
        self._engaged = False
        self._plan_report_due = False
        self.stats.cycles += 1
        try:
            steer = self._last_cmd[0]
            if not abs(steer) <= STEER_REQUEST_MAX_RAD:  # also NaN
                steer = 0.0
            self._last_cmd = (steer, 0.0, 0.0, 0.0)
            echo, hold = self._step_echo, int(CommandSource.HOLD)
            frames = {
                "ADAS_SteerCmd": {"SteerReqEnable": 0, "CmdSource": hold,
                                  "SteerWheelAngleReq": steer, "StepEcho": echo},
                "ADAS_TorqueCmd": {"TorqueReqEnable": 0, "StepEcho": echo},
                "ADAS_Diag": self._diag_values(),
                "ADAS_Status": {"ControllerState": int(ControllerState.FAULT),
                                "FaultCode": int(FaultCode.INTERNAL_ERROR),
                                "DeadlineMissCount": min(self.stats.deadline_misses, 255),
                                "StepEcho": echo, "CmdSource": hold},
            }  # fmt: skip
            for name, values in frames.items():  # the status frame last, as in every cycle
                self.bus.send(self.packer.encode(name, values))
            if (self._last_state, self._last_fault) != (
                ControllerState.FAULT,
                FaultCode.INTERNAL_ERROR,
            ):
                self._last_state, self._last_fault = ControllerState.FAULT, FaultCode.INTERNAL_ERROR
                self.emit("controller_state", t=round(now_s, 3), state="FAULT",
                          fault="INTERNAL_ERROR", invalid=[])  # fmt: skip
        except Exception as exc:  # noqa: BLE001 - e.g. the bus refuses frames: counted, logged
            self._contain(exc, now_s, "fault frames")

    def _cycle(self, now_s: float, step_echo: int, t_start: float) -> None:
        self._step_echo = step_echo & 0xFF
        stage = self.stats.stage_s
        if not self.lockstep:
            self.rx.drain(now_s)
        st = self.vehicle_state()
        standstill = bool(self.rx.latest.get("ESP_Brake", {}).get("Standstill", 0))
        eps = self.rx.latest.get("EPS_Status")
        if eps is not None and int(eps.get("EpsFault", 0)) and self._engaged:
            self.supervisor.immediate_fault(FaultCode.ACTUATOR_FAULT)
        if self.rx.spoofed_total >= self.cfg.spoofed_frames_to_fault:
            self.supervisor.immediate_fault(FaultCode.SPOOFED_COMMAND)
        sup = self.supervisor.update(now_s, standstill)
        ctrl = sup.state
        out: ControlOutput | None = None
        decision = self._decision
        t_mark = self.timer()
        stage["rx"] = t_mark - t_start
        stage["tactical"] = stage["planning"] = stage["control"] = 0.0
        if st is not None and st.is_finite():
            pose = self.road_pose(st)
            self._road_pose = pose
            objects = self.road_objects(st, pose[0])
            self.tactical.overtaking_allowed = (
                self.cfg.tactical.overtaking_enabled
                and ctrl != ControllerState.DEGRADED
                and self.ov.planning
                and self.ov.overtaking
            )
            host = HostState(
                pose[0],
                pose[1],
                max(st.speed_long_mps, 0.0),
                self.host_length_m,
                self.desired_speed_mps,
            )
            decision = self.tactical.step(now_s, host, objects)
            self._decision = decision
            if decision.event:
                self._on_tactical_event(decision, pose, st)
            self._acc_step(st, pose[0], decision)
            t_now = self.timer()
            stage["tactical"], t_mark = t_now - t_mark, t_now
            self._plan_step(now_s, st, pose, decision, objects, ctrl)
            t_now = self.timer()
            stage["planning"], t_mark = t_now - t_mark, t_now
            engaged = ctrl in (
                ControllerState.ACTIVE,
                ControllerState.DEGRADED,
                ControllerState.SAFE_STOP,
            )
            if engaged and not self._engaged:
                # the solver is warm from the shadow cycles; only the output monitor's rate
                # limits start again from what the vehicle does now
                self.controller.monitor.reset(st.steer_wheel_angle_rad, 0.0)
            self._engaged = engaged
            if engaged:
                plan = self._stop_plan(st, pose) if ctrl == ControllerState.SAFE_STOP else self.plan
                out = self.controller.step(st, plan, latency_s=self._latency_s)
                out = self._standstill_hold(out, st, decision, ctrl, standstill)
            elif self.plan is not None and ctrl == ControllerState.OFF:
                # shadow mode (as openpilot's controls run while disengaged): the MPC follows
                # the vehicle so that engaging does not start from a cold solve (~15 ms);
                # nothing it computes is sent
                self.controller.step(st, self.plan, latency_s=self._latency_s)
            t_now = self.timer()
            stage["control"], t_mark = t_now - t_mark, t_now
        else:
            self._engaged = False
        compute = self.timer() - t_start
        late = not self.lockstep and compute > self.cfg.loop.compute_budget_s
        if out is not None and not late:
            self._last_out = out
            self._last_cmd = (
                out.steer_wheel_angle_rad,
                out.drive_torque_nm,
                out.brake_torque_nm,
                out.throttle,
            )
            if out.source != CommandSource.MPC:
                self.stats.fallback_cycles += 1
            if out.source != CommandSource.MPC and out.mpc is None:
                self.stats.qp_failures += 1
            self._count_monitor(out.limit_flags)
        elif out is None and st is not None:
            self._last_cmd = (st.steer_wheel_angle_rad, 0.0, 0.0, 0.0)
        self.supervisor.execution(
            qp_fallback=out is not None and out.source != CommandSource.MPC,
            deadline_miss=late,
            planner_failed=self.plan is not None and self.plan.fallback,
        )
        held_s = self._hold_for_tx_phase()
        self._transmit(now_s, ctrl, sup.fault, decision, out)
        t_now = self.timer()
        stage["tx"] = t_now - t_mark - held_s
        self.stats.compute_s = t_now - t_start - held_s
        self.stats.qp_solve_s = out.qp_solve_time_s if out is not None else 0.0
        self.stats.cycles += 1
        if ctrl != self._last_state or sup.fault != self._last_fault:
            self.emit(
                "controller_state",
                t=round(now_s, 3),
                state=ctrl.name,
                fault=sup.fault.name,
                invalid=list(sup.invalid),
            )
            self._last_state, self._last_fault = ctrl, sup.fault
        if decision is not None and decision.state != self._last_tactical:
            self.emit(
                "tactical_state",
                t=round(now_s, 3),
                state=decision.state.name,
                target_lane=decision.target_lane,
                headway_s=round(decision.headway_s, 2),
            )
            self._last_tactical = decision.state

    # ------------------------------------------------------------------ transmit
    def _hold_for_tx_phase(self) -> float:
        """Realtime: wait until the cycle's transmit instant (``loop.tx_phase_s`` after its
        start) so that the command frames keep their 20 ms period however the compute time
        varies; work that ends later sends at once. Returns the seconds waited (not compute)."""
        if self._tx_at_s is None or self._clock is None:
            return 0.0
        if self._tx_at_s <= self._clock.now():
            return 0.0
        t0 = self.timer()
        self._clock.sleep_until(self._tx_at_s)
        return self.timer() - t0

    def _transmit(self, now_s: float, ctrl, fault, d, out) -> None:
        enable = ctrl in (
            ControllerState.ACTIVE,
            ControllerState.DEGRADED,
            ControllerState.SAFE_STOP,
        )
        steer, drive, brake, throttle = self._last_cmd
        source = int(out.source) if out is not None else int(CommandSource.HOLD)
        send = self.bus.send
        enc = self.packer.encode
        echo = self._step_echo
        send(
            enc(
                "ADAS_SteerCmd",
                {
                    "SteerReqEnable": int(enable),
                    "CmdSource": source,
                    "SteerWheelAngleReq": steer,
                    "StepEcho": echo,
                },
            )
        )
        send(
            enc(
                "ADAS_TorqueCmd",
                {
                    "TorqueReqEnable": int(enable),
                    "DriveTorqueReq": drive,
                    "BrakeTorqueReq": brake,
                    "ThrottleReq": throttle,
                    "StepEcho": echo,
                },
            )
        )
        plan_vals: dict[str, float] = {"TargetLane": d.target_lane if d else 0}
        if self.plan is not None and self._road_pose is not None:
            s = self._road_pose[0]
            plan_vals["TargetOffset"] = float(np.interp(s, self.plan.station_m, self.plan.offset_m))
            plan_vals["TargetSpeed"] = float(np.interp(s, self.plan.station_m, self.plan.speed_mps))
            plan_vals["PlanAge"] = max(0.0, now_s - self.plan.stamp_s)
        if d is not None and d.lead is not None and self._road_pose is not None:
            plan_vals["LeadValid"] = 1
            plan_vals["LeadGap"] = (
                d.lead.station_m - self._road_pose[0] - 0.5 * (d.lead.length_m + self.host_length_m)
            )
        send(enc("ADAS_Plan", plan_vals))
        for vals in self._plan_point_values(now_s):
            send(enc("ADAS_PlanPoint", vals))
        send(enc("ADAS_Diag", self._diag_values()))
        send(
            enc(
                "ADAS_Status",
                {
                    "TacticalState": int(d.state) if d else 0,
                    "ControllerState": int(ctrl),
                    "FaultCode": int(fault),
                    # wall-clock figures would make lockstep logs differ run to run: 0 there
                    "CycleComputeTime": 0.0 if self.lockstep else self.stats.compute_s,
                    "QpSolveTime": 0.0 if self.lockstep else self.stats.qp_solve_s,
                    "DeadlineMissCount": min(self.stats.deadline_misses, 255),
                    "StepEcho": echo,
                    "CmdSource": source,
                    "PlanValid": int(self.plan is not None and self.plan.valid),
                },
            )
        )

    def _count_monitor(self, flags: LimitFlag) -> None:
        """Count an engaged cycle's output-monitor clipping (``ADAS_Diag`` pages 4-6). Only
        the clipping flags count: which source the fallback chain chose is not a clip (it is
        counted in FallbackCycles), nor is an implausible speed; a clipped fallback or HOLD
        command is. The reset on engaging is no intervention; the first engaged cycle counts
        only if the monitor clipped that cycle's command."""
        clipped = LimitFlag(flags) & CLIPPING_FLAGS
        if not clipped:
            return
        self.stats.monitor_interventions += 1
        for name, flag in MONITOR_LIMIT_SIGNALS.items():
            if clipped & flag:
                self.stats.monitor_limits[name] += 1

    def _plan_point_values(self, now_s: float) -> list[dict[str, float]]:
        """The ``ADAS_PlanPoint`` frames' values of a plan adopted this cycle: its 8 points
        (:func:`ecu.io.plan_points.plan_points`) from the host's station now, the cycle the plan
        takes effect. Bus load: the DBC budgets 8 frames per 100 ms, and a plan can follow the
        last reported one sooner (a tactical event's plan right after a periodic one, or a
        realtime planner's jitter): such a plan is not reported, never deferred (a report is
        always sent in the cycle its plan takes effect). PlanSeq counts every adopted plan, so
        an unreported one shows as a gap in PlanSeq."""
        due, self._plan_report_due = self._plan_report_due, False
        plan, pose = self.plan, self._road_pose
        if not due or plan is None or not plan.valid or pose is None:
            return []
        if now_s - self._plan_report_s < self._plan_points_period_s - 1e-9:
            return []
        try:
            pts = plan_points(plan, pose[0])
        except ValueError as exc:
            self.emit("plan_points_rejected", t=round(now_s, 3), error=str(exc))
            return []
        self._plan_report_s = now_s
        self.stats.plan_reports += 1
        seq = (self.stats.plans_adopted - 1) % 256
        return [
            {
                "PointIndex": i,
                "PlanSeq": seq,
                "PointStation": float(pts.station_m[i]),
                "PointOffset": float(pts.offset_m[i]),
                "PointSpeed": float(pts.speed_mps[i]),
            }
            for i in range(POINT_COUNT)
        ]

    def _diag_values(self) -> dict[str, float]:
        """This cycle's ``ADAS_Diag`` page (they rotate, one per cycle): only its counters
        are gathered."""
        page = self._diag_page
        self._diag_page = (page + 1) % DIAG_PAGES
        vals = {k: min(v, 65535) for k, v in self._diag_page_counters(page).items()}
        vals["DiagPage"] = page
        return vals

    def _diag_page_counters(self, page: int) -> dict[str, int]:
        st, mon = self.stats, self.stats.monitor_limits
        if page in (0, 1):
            rej = self.rx.reject_counts()
            if page == 0:
                return {
                    "RxCrcErrors": rej[Reject.CRC],
                    "RxCounterErrors": rej[Reject.COUNTER],
                    "RxLengthErrors": rej[Reject.LENGTH] + rej[Reject.MALFORMED],
                }
            return {
                "RxRangeErrors": rej[Reject.RANGE],
                "RxTimeouts": self.rx.timeouts(),
                "RxUnknownIds": rej[Reject.UNKNOWN_ID],
            }
        if page == 2:
            return {
                "SpoofedFrames": self.rx.spoofed_total,
                "QpFailures": st.qp_failures,
                "DeadlineMisses": st.deadline_misses,
            }
        if page == 3:
            return {
                "FallbackCycles": st.fallback_cycles,
                "PlannerFailures": st.planner_failures,
                "PlannerLate": st.planner_late,
            }
        if page == 4:
            return {
                "MonitorInterventions": st.monitor_interventions,
                "MonSteerAngle": mon["MonSteerAngle"],
                "MonSteerRate": mon["MonSteerRate"],
            }
        if page == 5:
            return {
                "MonLatAccel": mon["MonLatAccel"],
                "MonLatJerk": mon["MonLatJerk"],
                "MonTorque": mon["MonTorque"],
            }
        return {
            "MonTorqueRate": mon["MonTorqueRate"],
            "CycleExceptions": st.cycle_exceptions,
            "RxImplausible": self.rx.implausible_total,
        }

    def send_disengage(self, fault: FaultCode = FaultCode.SHUTDOWN) -> None:
        """Final frames on shutdown: commands disabled, status says why."""
        steer = self._last_cmd[0]
        self.bus.send(
            self.packer.encode(
                "ADAS_SteerCmd",
                {
                    "SteerReqEnable": 0,
                    "SteerWheelAngleReq": steer,
                    "CmdSource": int(CommandSource.HOLD),
                },
            )
        )
        self.bus.send(self.packer.encode("ADAS_TorqueCmd", {"TorqueReqEnable": 0}))
        self.bus.send(
            self.packer.encode(
                "ADAS_Status",
                {"ControllerState": int(ControllerState.OFF), "FaultCode": int(fault)},
            )
        )

    # ------------------------------------------------------------------ the loops
    def run_realtime(self, duration_s: float | None = None) -> None:
        clock = MonotonicClock()
        sched = CycleScheduler(clock, self.cfg.loop.cycle_time_s)
        t0 = sched.t0
        self._clock = clock
        tx_phase_s = self.cfg.loop.tx_phase_s
        stall_trace_s = self.cfg.loop.stall_trace_s
        steal = StealMeter()
        steal_before = steal.read()  # since the end of the previous cycle: sleep, wake, work
        while not self._stop:
            slot = sched.wait_next()
            woke_s = clock.now()
            self._tx_at_s = slot.deadline_s + tx_phase_s if tx_phase_s > 0 else None
            t_start = self.timer()
            now_s = slot.deadline_s - t0
            if slot.skipped:
                # the process did not run (stopped, starved): the inputs' freshness is judged
                # from now on, not across the ECU's own gap (counted as a deadline miss)
                self.supervisor.excuse_stall(slot.skipped * sched.period_s)
            if stall_trace_s is not None:
                faulthandler.dump_traceback_later(
                    max(stall_trace_s - (clock.now() - slot.deadline_s), 1e-3)
                )
            ru_start = resource.getrusage(resource.RUSAGE_THREAD)
            self.cycle(now_s, self.rx.sync_step or 0, t_start)
            if stall_trace_s is not None:
                faulthandler.cancel_dump_traceback_later()
            missed = sched.finish(slot)
            steal_after = steal.read()
            if missed:
                self.stats.deadline_misses += 1
                ru = rusage_delta(ru_start, resource.getrusage(resource.RUSAGE_THREAD))
                self._classify_miss(
                    now_s, slot.deadline_s, woke_s, clock.now(), ru,
                    steal_delta_ms(steal_before, steal_after),
                )  # fmt: skip
            steal_before = steal_after
            if self.cfg.loop.gc_in_slack:
                collect_in_slack(clock, slot.deadline_s + sched.period_s)
            if duration_s is not None and now_s >= duration_s:
                break

    def _classify_miss(
        self,
        now_s: float,
        slot_start: float,
        woke_s: float,
        end_s: float,
        rusage: dict[str, float],
        steal_ms: list[float],
    ) -> None:
        """A missed deadline is the ECU's own overrun when the cycle used more CPU time than
        its budget; otherwise the process was not running (woken late, descheduled): a
        platform stall. Both count in DeadlineMissCount; the log line says which and where
        the time went (stages, the thread's rusage, steal time per CPU).

        Only a hint: a virtual machine's guest charges the time its host did not run the CPU
        as CPU time of the running thread, and steal time need not show it. The bench's
        platform witnesses (hil_tests/platform_monitor.py, docs/timing.md) tell the two apart
        from outside."""
        cpu_ms = rusage["user_ms"] + rusage["sys_ms"]  # the loop thread's CPU time this cycle
        own = cpu_ms > self.cfg.loop.compute_budget_s * 1e3
        if own:
            self.stats.own_overruns += 1
        else:
            self.stats.platform_stalls += 1
        self.emit(
            "deadline_miss",
            t=round(now_s, 3),
            monotonic_s=round(slot_start, 4),
            cause="compute" if own else "platform_stall",
            woke_late_ms=round((woke_s - slot_start) * 1e3, 2),
            compute_ms=round(self.stats.compute_s * 1e3, 2),
            cpu_ms=round(cpu_ms, 2),
            cycle_ms=round((end_s - slot_start) * 1e3, 2),
            stages_ms={k: round(v * 1e3, 2) for k, v in self.stats.stage_s.items()},
            thread=rusage,
            steal_ms=steal_ms,
        )

    def run_lockstep(self, duration_s: float | None = None) -> None:
        """One cycle per SIM_Sync; time is the plant's simulated time."""
        last_step = -1
        waited_since = time.monotonic()
        while not self._stop:
            frame = self.bus.recv(timeout=0.2)
            if frame is None:
                if getattr(self.bus, "exhausted", False):
                    break  # a replayed log has ended
                if time.monotonic() - waited_since > self.cfg.loop.lockstep_sync_timeout_s:
                    self.emit("sync_lost", last_step=last_step)
                    waited_since = time.monotonic()
                continue
            sim_now = (last_step + 1) * self.cfg.loop.cycle_time_s
            try:
                self.rx.handle(frame, sim_now)
            except Exception as exc:  # noqa: BLE001 - DESIGN.md §9: no frame may crash the loop
                self._contain(exc, sim_now, "receive path")
            step = self.rx.sync_step
            if step is None or step <= last_step:
                continue
            last_step = step
            waited_since = time.monotonic()
            now_s = step * self.cfg.loop.cycle_time_s
            if self._awaiting_plan:
                # deterministic planning: the plan requested at step k-1 is used from step k on;
                # waiting for it is not compute time of this cycle
                self._collect_plan(wait=True)
            self.cycle(now_s, step, self.timer())
            if duration_s is not None and now_s >= duration_s:
                break

    def warm_up(self) -> None:
        """Exercise the control QPs once before the loop starts: OSQP's set-up and first
        factorisation (~10 ms) must not land in the cycle that engages."""
        s = np.linspace(0.0, 100.0, 101)
        L = np.full(s.shape, float(self.road.lane_centre_offset_m(0)))
        x, y = self.road.to_world(s, L)
        heading = np.asarray(self.road.heading(s), dtype=float)
        plan = Plan(
            stamp_s=0.0, kind=PlanKind.LANE_KEEP, station_m=s, offset_m=L, x_m=np.asarray(x),
            y_m=np.asarray(y), heading_rad=heading, curvature_1pm=np.zeros(s.shape),
            speed_mps=np.full(s.shape, 15.0),
        )  # fmt: skip
        w = 15.0 / self.vehicle.wheels.effective_radius_m
        st = VehicleState(
            x_m=float(x[0]), y_m=float(y[0]), yaw_rad=float(heading[0]), speed_long_mps=15.0,
            speed_lat_mps=0.0, yaw_rate_radps=0.0, wheel_speed_front_radps=w,
            wheel_speed_rear_radps=w, steer_wheel_angle_rad=0.0, gear=3, engine_speed_rpm=2000.0,
        )  # fmt: skip
        self.controller.step(st, plan)
        self.controller.reset()
        self.acc.prepare((self.cfg.tactical.follow_headway_s, self.cfg.tactical.prepare_headway_s))
        self.acc.step(15.0, 40.0, 12.0, set_speed_mps=self.desired_speed_mps)
        self.acc.reset(accel_mps2=0.0)

    def run(self, duration_s: float | None = None, ready_file: Path | None = None) -> None:
        self.warm_up()
        rep = harden(
            sched_fifo_priority=self.cfg.loop.sched_fifo_priority,
            cpus=set(self.cfg.loop.cpus) or None,
            lock_memory=self.cfg.loop.lock_memory,
        )
        self.emit(
            "start",
            mode="lockstep" if self.lockstep else "realtime",
            road=self.road.name,
            controller=self.controller.config.controller,
            hardening=rep.as_dict(),
        )
        if ready_file is not None:
            ready_file.touch()
        try:
            if self.lockstep:
                self.run_lockstep(duration_s)
            else:
                self.run_realtime(duration_s)
        finally:
            self.send_disengage()
            self.planner.close()
            self.emit(
                "stop",
                cycles=self.stats.cycles,
                deadline_misses=self.stats.deadline_misses,
                own_overruns=self.stats.own_overruns,
                platform_stalls=self.stats.platform_stalls,
                fallback_cycles=self.stats.fallback_cycles,
                monitor_interventions=self.stats.monitor_interventions,
                monitor_limits=self.stats.monitor_limits,
                plans_adopted=self.stats.plans_adopted,
                plan_reports=self.stats.plan_reports,
                rejected={str(k): v for k, v in self.rx.reject_counts().items()},
                spoofed=self.rx.spoofed_total,
                implausible=dict(self.rx.implausible),
                cycle_exceptions=self.stats.cycle_exceptions,
            )


def build_app(
    config: EcuConfig,
    vehicle_path: str,
    map_path: str,
    bus: can.BusABC,
    *,
    lockstep: bool,
    overrides: Overrides | None = None,
    planner_mode: str | None = None,
    log: TextIO | None = None,
) -> EcuApp:
    return EcuApp(
        config,
        load_vehicle(vehicle_path),
        load_road(map_path),
        bus,
        lockstep=lockstep,
        overrides=overrides,
        planner_mode=planner_mode,
        log=log,
    )


def _sideslip_rad(st: VehicleState) -> float:
    """Sideslip angle of the host's velocity (0 below 1 m/s, where it is noise)."""
    if st.speed_long_mps < 1.0:
        return 0.0
    return math.atan2(st.speed_lat_mps, st.speed_long_mps)
