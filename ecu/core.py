"""The ECU's logic for one 20 ms cycle, pure: ``EcuCore.step(inputs, now_s) -> outputs``
(DESIGN.md §4; the openpilot controls shape: data sample -> events -> state transition ->
state control -> publish).

No bus, no clock, no sleep, no I/O. The inputs are the cycle's decoded, supervised receive
state (:class:`CycleInputs`, built at the edge by :mod:`ecu.io.carstate`); the outputs are plain
values (:class:`CycleOutputs`: the actuator commands, the plan report and its points, the
status and diagnostic values, the log events), put into frames at the edge by
:mod:`ecu.io.carcontroller`. The process around it (realtime and lockstep loops, the planner
worker, the transmit phase) is :mod:`ecu.runtime`.

Data flow of a step: supervision (the frames' verdicts, the controller state machine) ->
road pose and objects -> tactical layer and following MPC (eqs. 29-33) -> planning hand-off
(through the injected :class:`PlanningPort`) -> control (MPC, output monitor, actuation) ->
outputs. Planning talks through the port, so a synchronous in-process planner
(:class:`SyncPlanner`) makes the core deterministic in tests, and the runtime's worker
(:class:`ecu.runtime.planner_worker.PlannerWorker`) keeps the solves off the control task.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from dbc.enums import DiagPage
from ecu.calib.control_config import ControlConfig
from ecu.calib.ecu_config import EcuConfig
from ecu.calib.limits import Limits
from ecu.calib.planning_config import PlanningConfig
from ecu.calib.road import Road
from ecu.calib.vehicle import VehicleCalibration
from ecu.control.acc import AccMpc, AccOutput
from ecu.control.controller import Controller, ControlOutput, VehicleState
from ecu.perception.tracker import Detection, HostPose, ObjectTracker, Track
from ecu.planning.lane_change import LaneChangeProfile, plan_lane_change, plan_return
from ecu.planning.path import RoadObstacle
from ecu.planning.plan import Plan, PlanKind
from ecu.planning.plan_points import POINT_COUNT, plan_points
from ecu.planning.planner import ExternalSpeedProfile, Planner, PlanningRequest
from ecu.safety.collision_mitigation import (
    AebState,
    CmOutput,
    CollisionMitigation,
    PredictedPath,
)
from ecu.safety.monitor import CLIPPING_FLAGS, BrakeOverride, CommandSource, LimitFlag
from ecu.safety.plausibility import projection
from ecu.safety.supervision import ControllerState, FaultCode, SupervisionStatus, Supervisor
from ecu.solvers.qp import QpStatus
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
_ENGAGED = (ControllerState.ACTIVE, ControllerState.DEGRADED, ControllerState.SAFE_STOP)
MONITOR_LIMITS = (
    LimitFlag.STEER_ANGLE,
    LimitFlag.STEER_RATE,
    LimitFlag.LATERAL_ACCEL,
    LimitFlag.LATERAL_JERK,
    LimitFlag.TORQUE,
    LimitFlag.TORQUE_RATE,
)
"""The output-monitor limits counted per limit (``ADAS_Diag`` pages 4-6)."""
DIAG_PAGES: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12)
"""The ``ADAS_Diag`` pages in their rotation order, one per cycle (7: MPC and course, #16;
8: collision mitigation, #17; 12: SecOC, docs/secoc.md)."""
RADAR_SENSOR_ID = 0
"""The front radar's sensor id in the tracker (``tracking.sensors``)."""
BLIND_ID_BASE = 1000
"""Object ids of blind-zone tracks for the tactical layer (apart from the radar's 1..255)."""
STEER_REQUEST_MAX_RAD = math.radians(500.0)
"""``ADAS_SteerCmd.SteerWheelAngleReq``'s DBC range (a held angle sent in a fault cycle)."""
CYCLE_STAGES = ("rx", "tactical", "planning", "control", "tx")
"""The stages of one cycle, in data-flow order: receive/decode/supervise, tactical layer and
ACC, planning hand-off (submit a request, pick up the newest plan), MPC and monitor, transmit
(the last one measured by the runtime)."""


# ------------------------------------------------------------------------------ configuration
@dataclass(frozen=True)
class CoreConfig:
    """The final, frozen configuration of the core: the loaded calibrations with the run's
    overrides applied (built once by :func:`ecu.runtime.config.resolve_config`)."""

    ecu: EcuConfig
    control: ControlConfig
    planning: PlanningConfig
    desired_speed_mps: float
    lateral_accel_max_mps2: float
    path_planning: bool
    """False: track the lane reference directly (no path planning, no following mode)."""
    overtaking: bool
    actuation_latency_s: float
    """Measurement-to-actuation time the MPC compensates (lockstep: 0, by its protocol)."""
    compute_budget_s: float | None
    """Work that ends later sends the last safe command (None: never late, lockstep)."""


@dataclass(frozen=True)
class BusTiming:
    """What the core needs of the bus contract: the consumed messages' cycle times (input
    supervision) and the plan report's cycle time (its bus-load budget)."""

    message_cycle_times_s: Mapping[str, float]
    plan_points_period_s: float


# ------------------------------------------------------------------------------ inputs
@dataclass(frozen=True)
class RadarTrack:
    """One radar object in the host frame (DBC ``RADAR_Object``), SI units."""

    track_id: int
    range_m: float
    lateral_offset_m: float
    rel_speed_mps: float


@dataclass(frozen=True)
class Verdict:
    """The receive side's judgement of one frame of a supervised message."""

    message: str
    t_s: float
    fault: FaultCode | None
    """None: a good frame; else why it was rejected (E2E, range, implausible)."""


@dataclass(frozen=True)
class CarState:
    """The vehicle as decoded from the newest frames (:func:`ecu.io.carstate.car_state`)."""

    vehicle: VehicleState | None
    """None until every message of the state has arrived; wheel speeds as received."""
    standstill: bool
    eps_fault: bool
    radar_tracks: tuple[RadarTrack, ...] = ()
    radar_scan: int | None = None
    """``RADAR_Header.ScanIndex`` of the scan of ``radar_tracks``: the radar sends every
    50 ms, the ECU runs every 20 ms (None: unknown, every cycle counts as a new scan)."""


@dataclass(frozen=True)
class CycleInputs:
    """Everything a step consumes."""

    step: int
    """The lockstep step (``SIM_Sync.Step``, 0 without one), echoed in the frames."""
    car: CarState
    spoofed_frames: int = 0
    """Frames with the ECU's own IDs sent by another node, so far."""
    verdicts: tuple[Verdict, ...] = ()
    """The supervised frames received since the last step, in arrival order."""
    stall_s: float = 0.0
    """Realtime: how long the process itself did not run before this cycle (excused)."""
    cycle_start_s: float = 0.0
    """The injected timer's reading at the start of the cycle (the compute budget)."""


# ------------------------------------------------------------------------------ outputs
@dataclass(frozen=True)
class SteerCommand:
    enable: bool
    source: CommandSource
    angle_rad: float


@dataclass(frozen=True)
class TorqueCommand:
    enable: bool
    drive_nm: float
    brake_nm: float
    throttle: float


@dataclass(frozen=True)
class PlanReport:
    """The plan's target at the host's station (``ADAS_Plan``); None fields are not sent."""

    target_lane: int
    target_offset_m: float | None = None
    target_speed_mps: float | None = None
    plan_age_s: float | None = None
    lead_gap_m: float | None = None
    fcw: bool = False
    aeb_state: AebState = AebState.OFF


@dataclass(frozen=True)
class PlanPoint:
    """One point of a reported plan (``ADAS_PlanPoint``)."""

    index: int
    seq: int
    station_m: float
    offset_m: float
    speed_mps: float


@dataclass(frozen=True)
class StatusReport:
    controller_state: ControllerState
    fault: FaultCode
    source: CommandSource
    tactical_state: int
    plan_valid: bool


@dataclass(frozen=True)
class CoreCounters:
    """The core's own diagnostic counters (``ADAS_Diag``), as of the end of the step."""

    qp_failures: int
    fallback_cycles: int
    planner_failures: int
    planner_late: int
    monitor_interventions: int
    monitor_limits: tuple[int, ...]
    """Per :data:`MONITOR_LIMITS`."""
    cycle_exceptions: int
    rx_timeouts: int
    mpc_iterations_max: int = 0
    """Largest MPC iteration count in one cycle since the last ``ADAS_Diag`` page 7."""
    mpc_budget_exhausted: int = 0
    course_infeasible: int = 0
    aeb_activations: int = 0
    fcw_warnings: int = 0
    track_count: int = 0


@dataclass(frozen=True)
class Event:
    """A structured log line (``{"event": name, **fields}``)."""

    name: str
    fields: Mapping[str, object]


@dataclass(frozen=True)
class CycleOutputs:
    step_echo: int
    abandoned: bool
    """The step raised: commands disabled (steering held), FAULT / INTERNAL_ERROR."""
    steer: SteerCommand
    torque: TorqueCommand
    status: StatusReport
    diag_page: int
    counters: CoreCounters
    plan: PlanReport | None = None
    plan_points: tuple[PlanPoint, ...] = ()
    qp_solve_s: float = 0.0
    events: tuple[Event, ...] = ()
    stage_mark_s: float = 0.0
    """The timer's reading when the control stage ended (the runtime times the rest)."""


@dataclass
class CoreStats:
    fallback_cycles: int = 0
    qp_failures: int = 0
    planner_failures: int = 0
    planner_late: int = 0
    monitor_interventions: int = 0
    """Engaged cycles in which the output monitor clipped the command it was given."""
    monitor_limits: dict[LimitFlag, int] = field(
        default_factory=lambda: dict.fromkeys(MONITOR_LIMITS, 0)
    )
    """Per limit of :data:`MONITOR_LIMITS`: engaged cycles it clipped."""
    plans_adopted: int = 0
    plan_reports: int = 0
    """Plans sent as ``ADAS_PlanPoint`` frames (at most one per the frame's cycle time)."""
    cycle_exceptions: int = 0
    """Exceptions caught in a cycle or the receive path: each latches FAULT, INTERNAL_ERROR."""
    stage_s: dict[str, float] = field(default_factory=dict)
    """Last cycle's compute time per stage (keys :data:`CYCLE_STAGES`), seconds."""
    mpc_iterations: int = 0
    """The last engaged cycle's MPC iterations (0: no solve)."""
    mpc_iterations_window_max: int = 0
    """Largest per-cycle MPC iterations since ``ADAS_Diag`` page 7 was last sent."""
    mpc_budget_exhausted: int = 0
    """Cycles in which the MPC's iteration budget ran out (the shifted solution was used)."""
    course_infeasible: int = 0
    """Plans adopted whose course could not be followed within the limits any more."""


# ------------------------------------------------------------------------------ planning port
class PlanningPort(Protocol):
    """How the core hands requests to planning and picks up plans (never blocks unless
    ``wait``)."""

    def submit(self, request: PlanningRequest) -> int: ...

    def latest(self, *, wait: bool = False, timeout_s: float | None = None) -> Plan | None: ...


class SyncPlanner:
    """The planner in the caller's thread: a request is planned when submitted and its plan
    is the newest from then on (deterministic; the core's tests). A planner exception loses
    that plan, as in the worker."""

    def __init__(self, planner: Planner) -> None:
        self.planner = planner
        self._seq = 0
        self._latest: Plan | None = None

    def submit(self, request: PlanningRequest) -> int:
        self._seq += 1
        try:
            self._latest = self.planner.plan(request)
        except Exception:  # noqa: BLE001, S110 - as the worker: a failed plan is no plan
            pass
        return self._seq

    def latest(self, *, wait: bool = False, timeout_s: float | None = None) -> Plan | None:
        return self._latest


# ------------------------------------------------------------------------------ the core
def _no_timer() -> float:
    return 0.0


@dataclass
class _Cycle:
    """What one step knows so far."""

    now_s: float
    st: VehicleState | None
    sup: SupervisionStatus
    standstill: bool
    pose: tuple[float, float, float] | None = None
    objects: list[RoadObject] = field(default_factory=list)
    decision: TacticalDecision | None = None
    out: ControlOutput | None = None
    tracks: tuple[RadarTrack, ...] = ()
    radar_scan: int | None = None
    cm: CmOutput | None = None


class EcuCore:
    """The ECU's state and its 20 ms step (module docstring)."""

    def __init__(
        self,
        config: CoreConfig,
        vehicle: VehicleCalibration,
        road: Road,
        planner: PlanningPort,
        bus: BusTiming,
        *,
        timer: Callable[[], float] | None = None,
    ) -> None:
        self.cfg = config
        self.vehicle = vehicle
        self.road = road
        self.planner = planner
        self.timer = timer or _no_timer
        """Measures the stages' compute time (injected by the runtime; tests: always 0)."""
        self.supervisor = Supervisor(config.ecu.supervision, dict(bus.message_cycle_times_s))
        self.tactical = TacticalLayer(
            config.ecu.tactical, LaneInfo(road.lanes.count, road.lanes.width_m)
        )
        # one set of limits for planner, MPC and monitor (DESIGN.md §9, issue #16)
        self.limits = Limits.derive(
            vehicle,
            config.control,
            config.planning,
            config.lateral_accel_max_mps2 * config.ecu.driving.planner_lateral_margin,
            config.ecu.driving.planner_lateral_jerk_margin,
        )
        self.controller = Controller(config.control, vehicle, self.limits)
        self.acc = AccMpc(config.control.acc, vehicle.chassis.length_m)
        ch = vehicle.chassis
        self.host_length_m = ch.length_m
        # body box centred between the axles (equal overhangs): front bumper ahead of the CoG
        self.front_bumper_dx_m = (
            0.5 * (ch.cog_to_front_axle_m - ch.cog_to_rear_axle_m) + 0.5 * ch.length_m
        )
        self._plan_points_period_s = bus.plan_points_period_s
        self.stats = CoreStats()
        obj = config.ecu.objects
        self.tracker = ObjectTracker(config.ecu.tracking, obj.length_m, obj.width_m)
        self.cm = CollisionMitigation(config.ecu.collision_mitigation, vehicle.gravity_mps2)
        self._init_state()

    def _init_state(self) -> None:
        self.plan: Plan | None = None
        self._s_hint: float | None = None
        self._last_plan_request_s = -math.inf
        self.awaiting_plan = False
        """A request was submitted and its plan not yet waited for (lockstep)."""
        self._lane_change: LaneChangeProfile | None = None
        self._last_tactical = TacticalState.LANE_KEEP
        self._last_state = ControllerState.OFF
        self._last_fault = FaultCode.NONE
        self.last_out: ControlOutput | None = None
        self.last_cmd = (0.0, 0.0, 0.0, 0.0)  # steer, drive, brake, throttle
        self._diag_page = 0
        self._plan_report_due = False
        """A plan was adopted this cycle (its points are sent in this cycle's frames)."""
        self._plan_report_s = -math.inf
        self._step_echo = 0
        self.engaged = False
        self._decision: TacticalDecision | None = None
        self._road_pose: tuple[float, float, float] | None = None
        self._acc_out: AccOutput | None = None
        self._acc_station = 0.0
        self._events: list[Event] = []
        self.tracker.reset()
        self.cm.reset()
        self.tracks: list[Track] = []
        self._last_scan: int | None = None

    # ------------------------------------------------------------------ events
    def emit(self, event: str, **fields: object) -> None:
        self._events.append(Event(event, fields))

    def take_events(self) -> tuple[Event, ...]:
        """The events of the step so far (also those of a step that raised)."""
        events, self._events = tuple(self._events), []
        return events

    def note_exception(self) -> None:
        """An exception was caught around the core (its step, the receive path): counted,
        FAULT with INTERNAL_ERROR latched (the ECU's own state is unknown)."""
        self.stats.cycle_exceptions += 1
        self.supervisor.immediate_fault(FaultCode.INTERNAL_ERROR)

    # ------------------------------------------------------------------ the step
    def step(self, inputs: CycleInputs, now_s: float) -> CycleOutputs:
        """One control cycle at ECU time ``now_s`` (module docstring). An exception leaves
        it (the runtime contains it: :meth:`abandon`)."""
        self._step_echo = inputs.step & 0xFF
        t_start = inputs.cycle_start_s
        stage = self.stats.stage_s
        c = self._supervise(inputs, now_s)
        t_mark = self.timer()
        stage["rx"] = t_mark - t_start
        stage["tactical"] = stage["planning"] = stage["control"] = 0.0
        if c.st is not None and c.st.is_finite():
            t_mark = self._drive(c, t_mark)
        else:
            self.engaged = False
        late = self._late(t_start)
        self._adopt_command(c, late)
        self.supervisor.execution(
            qp_fallback=c.out is not None and c.out.source != CommandSource.MPC,
            deadline_miss=late,
            planner_failed=self.plan is not None and self.plan.fallback,
        )
        return self._outputs(c, t_mark)

    def _supervise(self, inputs: CycleInputs, now_s: float) -> _Cycle:
        """Data sample and events: the frames' verdicts, the vehicle state, the execution
        faults, the controller state machine."""
        sup = self.supervisor
        if inputs.stall_s:
            # the process did not run (stopped, starved): the inputs' freshness is judged from
            # now on, not across the ECU's own gap (counted as a deadline miss)
            sup.excuse_stall(inputs.stall_s)
        for v in inputs.verdicts:
            if v.fault is None:
                sup.frame_ok(v.message, v.t_s)
            else:
                sup.frame_rejected(v.message, v.t_s, v.fault)
        st = self._vehicle_state(inputs.car.vehicle)
        if inputs.car.eps_fault and self.engaged:
            sup.immediate_fault(FaultCode.ACTUATOR_FAULT)
        if inputs.spoofed_frames >= self.cfg.ecu.spoofed_frames_to_fault:
            sup.immediate_fault(FaultCode.SPOOFED_COMMAND)
        standstill = inputs.car.standstill
        status = sup.update(now_s, standstill)
        return _Cycle(
            now_s,
            st,
            status,
            standstill,
            decision=self._decision,
            tracks=inputs.car.radar_tracks,
            radar_scan=inputs.car.radar_scan,
        )

    def _vehicle_state(self, st: VehicleState | None) -> VehicleState | None:
        ws_monitor = self.supervisor.monitors.get("ESP_WheelSpeeds")
        if st is None or ws_monitor is None or ws_monitor.valid:
            return st
        # invalid wheel speeds (a safe stop is running): free rolling at the body speed, not
        # the last accepted (stale) values the MPC would fight
        w = st.speed_long_mps / self.vehicle.wheels.effective_radius_m
        return replace(st, wheel_speed_front_radps=w, wheel_speed_rear_radps=w)

    def _drive(self, c: _Cycle, t_mark: float) -> float:
        """State transition and control of a cycle with a (finite) vehicle state."""
        assert c.st is not None
        stage = self.stats.stage_s
        ctrl = c.sup.state
        c.pose = self._road_pose = self.road_pose(c.st)
        c.objects = self._track_objects(c)
        c.decision = self._tactical_step(c)
        t_now = self.timer()
        stage["tactical"], t_mark = t_now - t_mark, t_now
        self._plan_step(c.now_s, c.st, c.pose, c.decision, c.objects, ctrl)
        t_now = self.timer()
        stage["planning"], t_mark = t_now - t_mark, t_now
        self._control(c)
        t_now = self.timer()
        stage["control"] = t_now - t_mark
        return t_now

    def _tactical_step(self, c: _Cycle) -> TacticalDecision:
        assert c.st is not None and c.pose is not None
        ov = self.cfg
        self.tactical.overtaking_allowed = (
            ov.ecu.tactical.overtaking_enabled
            and c.sup.state != ControllerState.DEGRADED
            and ov.path_planning
            and ov.overtaking
        )
        host = HostState(
            c.pose[0],
            c.pose[1],
            max(c.st.speed_long_mps, 0.0),
            self.host_length_m,
            self.cfg.desired_speed_mps,
        )
        decision = self.tactical.step(c.now_s, host, c.objects)
        self._decision = decision
        if decision.event:
            self._on_tactical_event(decision, c.pose, c.st)
        self._acc_step(c.st, c.pose[0], decision)
        return decision

    def _control(self, c: _Cycle) -> None:
        """The MPC when engaged (the stop plan in SAFE_STOP), else in shadow mode."""
        assert c.st is not None and c.pose is not None
        ctrl = c.sup.state
        engaged = ctrl in _ENGAGED
        if engaged and not self.engaged:
            # the solver is warm from the shadow cycles; only the output monitor's rate limits
            # start again from what the vehicle does now
            self.controller.monitor.reset(c.st.steer_wheel_angle_rad, 0.0)
        self.engaged = engaged
        latency_s = self.cfg.actuation_latency_s
        c.cm = self._collision_mitigation(c, engaged)
        if engaged:
            plan = self._stop_plan(c.st, c.pose) if ctrl == ControllerState.SAFE_STOP else self.plan
            brake = self._brake_override(c.cm)
            out = self.controller.step(c.st, plan, latency_s=latency_s, brake=brake)
            c.out = self._standstill_hold(out, c.st, c.decision, ctrl, c.standstill)
        elif self.plan is not None and ctrl == ControllerState.OFF:
            # shadow mode (as openpilot's controls run while disengaged): the MPC follows the
            # vehicle so that engaging does not start from a cold solve (~15 ms); nothing it
            # computes is sent
            self.controller.step(c.st, self.plan, latency_s=latency_s)

    def _late(self, t_start: float) -> bool:
        budget = self.cfg.compute_budget_s
        return budget is not None and self.timer() - t_start > budget

    def _adopt_command(self, c: _Cycle, late: bool) -> None:
        """The command of a cycle done in time becomes the one sent (and held)."""
        out = c.out
        if out is not None and not late:
            self.last_out = out
            self.last_cmd = (
                out.steer_wheel_angle_rad,
                out.drive_torque_nm,
                out.brake_torque_nm,
                out.throttle,
            )
            if out.source != CommandSource.MPC:
                self.stats.fallback_cycles += 1
            if out.source != CommandSource.MPC and out.mpc is None:
                self.stats.qp_failures += 1
            self.count_monitor(out.limit_flags)
            self.count_mpc(out)
        elif out is None and c.st is not None:
            self.last_cmd = (c.st.steer_wheel_angle_rad, 0.0, 0.0, 0.0)

    def count_monitor(self, flags: LimitFlag) -> None:
        """Count an engaged cycle's output-monitor clipping (``ADAS_Diag`` pages 4-6). Only the
        clipping flags count: which source the fallback chain chose is not a clip (it is
        counted in FallbackCycles), nor is an implausible speed; a clipped fallback or HOLD
        command is. The reset on engaging is no intervention; the first engaged cycle counts
        only if the monitor clipped that cycle's command."""
        clipped = LimitFlag(flags) & CLIPPING_FLAGS
        if not clipped:
            return
        self.stats.monitor_interventions += 1
        for flag in MONITOR_LIMITS:
            if clipped & flag:
                self.stats.monitor_limits[flag] += 1

    def count_mpc(self, out: ControlOutput) -> None:
        """The MPC's iterations this cycle and whether its budget ran out (page 7)."""
        st = self.stats
        st.mpc_iterations = out.qp_iterations
        st.mpc_iterations_window_max = max(st.mpc_iterations_window_max, out.qp_iterations)
        # OSQP reports an exhausted budget as MAX_ITER_REACHED or, when its residuals are
        # within 10x the tolerance, SOLVED_INACCURATE: both mean the budget ran out
        if out.qp_status in (QpStatus.MAX_ITER_REACHED, QpStatus.SOLVED_INACCURATE):
            st.mpc_budget_exhausted += 1

    # ------------------------------------------------------------------ outputs
    def _outputs(self, c: _Cycle, t_mark: float) -> CycleOutputs:
        ctrl, d, out = c.sup.state, c.decision, c.out
        enable = ctrl in _ENGAGED
        steer, drive, brake, throttle = self.last_cmd
        source = out.source if out is not None else CommandSource.HOLD
        status = StatusReport(
            controller_state=ctrl,
            fault=c.sup.fault,
            source=CommandSource(source),
            tactical_state=int(d.state) if d else 0,
            plan_valid=self.plan is not None and self.plan.valid,
        )
        result = CycleOutputs(
            step_echo=self._step_echo,
            abandoned=False,
            steer=SteerCommand(enable, CommandSource(source), steer),
            torque=TorqueCommand(enable, drive, brake, throttle),
            status=status,
            diag_page=(page := self._next_diag_page()),
            counters=self.counters(page),
            plan=self._plan_report(c.now_s, d, c.cm),
            plan_points=self.plan_points(c.now_s),
            qp_solve_s=out.qp_solve_time_s if out is not None else 0.0,
            stage_mark_s=t_mark,
        )
        self._state_events(c)
        return replace(result, events=self.take_events())

    def _state_events(self, c: _Cycle) -> None:
        ctrl, fault, d = c.sup.state, c.sup.fault, c.decision
        if ctrl != self._last_state or fault != self._last_fault:
            self.emit(
                "controller_state",
                t=round(c.now_s, 3),
                state=ctrl.name,
                fault=fault.name,
                invalid=list(c.sup.invalid),
            )
            self._last_state, self._last_fault = ctrl, fault
        if d is not None and d.state != self._last_tactical:
            self.emit(
                "tactical_state",
                t=round(c.now_s, 3),
                state=d.state.name,
                target_lane=d.target_lane,
                headway_s=round(d.headway_s, 2),
            )
            self._last_tactical = d.state

    def _plan_report(
        self, now_s: float, d: TacticalDecision | None, cm: CmOutput | None = None
    ) -> PlanReport:
        """The plan's target at the host's station, the gap to the lead, FCW and AEB."""
        rep = PlanReport(target_lane=d.target_lane if d else 0)
        if cm is not None:
            rep = replace(rep, fcw=cm.fcw, aeb_state=cm.state)
        pose, plan = self._road_pose, self.plan
        if plan is not None and pose is not None:
            s = pose[0]
            rep = replace(
                rep,
                target_offset_m=float(np.interp(s, plan.station_m, plan.offset_m)),
                target_speed_mps=float(np.interp(s, plan.station_m, plan.speed_mps)),
                plan_age_s=max(0.0, now_s - plan.stamp_s),
            )
        if d is not None and d.lead is not None and pose is not None:
            rep = replace(rep, lead_gap_m=self._gap_m(d.lead, pose[0]))
        return rep

    def _gap_m(self, lead: RoadObject, s: float) -> float:
        """Bumper-to-bumper gap from the host at station ``s`` to ``lead``."""
        return lead.station_m - s - 0.5 * (lead.length_m + self.host_length_m)

    def plan_points(self, now_s: float) -> tuple[PlanPoint, ...]:
        """The ``ADAS_PlanPoint`` points of a plan adopted this cycle: its 8 points
        (:func:`ecu.planning.plan_points.plan_points`) from the host's station now, the
        cycle the plan takes effect. Bus load: the DBC budgets 8 frames per 100 ms, and a
        plan can follow the last reported one sooner (a tactical event's plan right after a
        periodic one, or a realtime planner's jitter): such a plan is not reported, never
        deferred (a report is always sent in the cycle its plan takes effect). PlanSeq
        counts every adopted plan, so an unreported one shows as a gap in PlanSeq."""
        due, self._plan_report_due = self._plan_report_due, False
        plan, pose = self.plan, self._road_pose
        if not due or plan is None or not plan.valid or pose is None:
            return ()
        if now_s - self._plan_report_s < self._plan_points_period_s - 1e-9:
            return ()
        try:
            pts = plan_points(plan, pose[0])
        except ValueError as exc:
            self.emit("plan_points_rejected", t=round(now_s, 3), error=str(exc))
            return ()
        self._plan_report_s = now_s
        self.stats.plan_reports += 1
        seq = (self.stats.plans_adopted - 1) % 256
        return tuple(
            PlanPoint(
                i,
                seq,
                float(pts.station_m[i]),
                float(pts.offset_m[i]),
                float(pts.speed_mps[i]),
            )
            for i in range(POINT_COUNT)
        )

    def _next_diag_page(self) -> int:
        """This cycle's ``ADAS_Diag`` page (they rotate, one per cycle)."""
        page = DIAG_PAGES[self._diag_page]
        self._diag_page = (self._diag_page + 1) % len(DIAG_PAGES)
        return page

    def counters(self, page: int | None = None) -> CoreCounters:
        """The counters as of now; ``page``: the ``ADAS_Diag`` page sent with them (page 7
        ends the window of the MPC iteration maximum)."""
        st = self.stats
        iter_max = st.mpc_iterations_window_max
        if page == DiagPage.MPC_AND_COURSE:
            st.mpc_iterations_window_max = 0
        return CoreCounters(
            qp_failures=st.qp_failures,
            fallback_cycles=st.fallback_cycles,
            planner_failures=st.planner_failures,
            planner_late=st.planner_late,
            monitor_interventions=st.monitor_interventions,
            monitor_limits=tuple(st.monitor_limits[f] for f in MONITOR_LIMITS),
            cycle_exceptions=st.cycle_exceptions,
            rx_timeouts=sum(m.timeouts for m in self.supervisor.monitors.values()),
            mpc_iterations_max=iter_max,
            mpc_budget_exhausted=st.mpc_budget_exhausted,
            course_infeasible=st.course_infeasible,
            aeb_activations=self.cm.activations,
            fcw_warnings=self.cm.warnings,
            track_count=len(self.tracks),
        )

    def abandon(self, now_s: float, step: int | None = None) -> CycleOutputs:
        """The outputs of a cycle abandoned by an exception (DESIGN.md §9: no frame, however
        valid its CRC, may crash the loop): commands disabled (steering held), the diagnostic
        page, the status FAULT / INTERNAL_ERROR with the step's echo. ``step``: the cycle's
        step if the exception came before :meth:`step` took it."""
        if step is not None:
            self._step_echo = step & 0xFF
        self.engaged = False
        self._plan_report_due = False
        steer = self.last_cmd[0]
        if not abs(steer) <= STEER_REQUEST_MAX_RAD:  # also NaN
            steer = 0.0
        self.last_cmd = (steer, 0.0, 0.0, 0.0)
        hold = CommandSource.HOLD
        fault = (ControllerState.FAULT, FaultCode.INTERNAL_ERROR)
        if (self._last_state, self._last_fault) != fault:
            self._last_state, self._last_fault = fault
            self.emit("controller_state", t=round(now_s, 3), state="FAULT",
                      fault="INTERNAL_ERROR", invalid=[])  # fmt: skip
        return CycleOutputs(
            step_echo=self._step_echo,
            abandoned=True,
            steer=SteerCommand(False, hold, steer),
            torque=TorqueCommand(False, 0.0, 0.0, 0.0),
            status=StatusReport(*fault, source=hold, tactical_state=0, plan_valid=False),
            diag_page=(page := self._next_diag_page()),
            counters=self.counters(page),
            events=self.take_events(),
        )

    # ------------------------------------------------------------------ objects, AEB
    def _track_objects(self, c: _Cycle) -> list[RoadObject]:
        """Radar objects -> tracks (coasting over dropouts and the minimum range; collision
        mitigation uses them). The tactical layer and the planner get the radar's objects
        plus the tracks coasting in the blind zone ahead (a close object never vanishes).
        (Feeding them every track made paper T4's lane change stop behind the car: not yet
        understood, see the #17 report.)"""
        assert c.st is not None and c.pose is not None
        s, L, _ = c.pose
        new_scan = c.radar_scan is None or c.radar_scan != self._last_scan
        self._last_scan = c.radar_scan
        seen = self.road_objects(c.st, s, c.tracks)
        dets = [
            Detection(RADAR_SENSOR_ID, o.track_id, o.station_m, o.offset_m, o.speed_mps)
            for o in seen
        ]
        self.tracks = self.tracker.step(c.now_s, self._host_pose(c), dets, new_scan=new_scan)
        ids = {o.track_id for o in seen}
        blind = [
            RoadObject(BLIND_ID_BASE + t.track_id % 256, t.station_m, t.offset_m, t.speed_mps,
                       t.length_m)
            for t in self.tracks
            if t.in_blind_zone
        ]  # fmt: skip
        return seen + [o for o in blind if o.track_id not in ids]

    def _host_pose(self, c: _Cycle) -> HostPose:
        assert c.st is not None and c.pose is not None
        s, L, _ = c.pose
        return HostPose(s, L, max(c.st.speed_long_mps, 0.0), self.front_bumper_dx_m,
                        self.vehicle.chassis.width_m)  # fmt: skip

    def _collision_mitigation(self, c: _Cycle, engaged: bool) -> CmOutput:
        """FCW/AEB on the tracks in the predicted path (the plan's offsets)."""
        assert c.st is not None and c.pose is not None
        s, L, _ = c.pose
        host = self._host_pose(c)
        plan = self.plan
        path = PredictedPath(plan.station_m, plan.offset_m) if plan and plan.valid else None
        before = self.cm.state
        out = self.cm.step(
            c.now_s, host, self.tracks, path, float(self.road.friction(s)), armed=engaged
        )
        if out.state != before:
            th = out.threat
            ttc = round(th.ttc_s, 2) if th and math.isfinite(th.ttc_s) else None
            a_req = round(th.required_decel_mps2, 2) if th else None
            track = th.track_id if th else None
            self.emit("aeb_state", t=round(c.now_s, 3), state=out.state.name, track=track,
                      ttc_s=ttc, required_decel_mps2=a_req)  # fmt: skip
        return out

    def _brake_override(self, cm: CmOutput | None) -> BrakeOverride | None:
        """The AEB's deceleration request as wheel torque for the monitor (m a r)."""
        if cm is None or not cm.braking:
            return None
        v = self.vehicle
        torque = -v.chassis.mass_kg * cm.decel_mps2 * v.wheels.effective_radius_m
        floor = -v.brakes.max_total_torque_nm
        rate = self.cfg.ecu.collision_mitigation.brake_rate_nmps
        return BrakeOverride(max(torque, floor), floor, rate, cm.state != AebState.OFF)

    # ------------------------------------------------------------------ road frame
    def road_pose(self, st: VehicleState) -> tuple[float, float, float]:
        """(station, offset, heading relative to the road) of the CoG. The local search from
        the previous station finds a true foot point while the host moves less than its window
        between cycles; after a longer gap (an outage of the localisation) it would stop at
        the window's edge: then the projection is searched globally."""
        s, L = self.road.to_road(st.x_m, st.y_m, s_hint=self._s_hint)
        if self._s_hint is not None:
            xw, yw = self.road.to_world(s, L)
            tol = self.cfg.ecu.plausibility.projection_tolerance_m
            if not math.hypot(float(xw) - st.x_m, float(yw) - st.y_m) <= tol:
                s, L, _ = projection(self.road, st.x_m, st.y_m, None)
        self._s_hint = s
        rel = math.remainder(st.yaw_rad - float(self.road.heading(s)), 2.0 * math.pi)
        return float(s), float(L), rel

    def road_objects(
        self, st: VehicleState, s_host: float, tracks: tuple[RadarTrack, ...]
    ) -> list[RoadObject]:
        """The radar tracks in road coordinates (centre of the assumed object footprint)."""
        out = []
        c, sn = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        length_m = self.cfg.ecu.objects.length_m
        for tr in tracks:
            xh = self.front_bumper_dx_m + tr.range_m + 0.5 * length_m
            yh = tr.lateral_offset_m
            X = st.x_m + c * xh - sn * yh
            Y = st.y_m + sn * xh + c * yh
            try:
                s, L = self.road.to_road(X, Y, s_hint=s_host + xh)
            except ValueError:
                continue
            v = max(st.speed_long_mps + tr.rel_speed_mps, 0.0)
            out.append(RoadObject(tr.track_id, float(s), float(L), v, length_m))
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
        cfg = self.cfg
        speed_cap = cfg.desired_speed_mps
        if ctrl == ControllerState.DEGRADED:
            speed_cap *= cfg.ecu.degraded.speed_factor
        kind = _TACTICAL_TO_PLAN[d.state]
        if not cfg.path_planning:
            kind = PlanKind.LANE_KEEP if kind == PlanKind.FOLLOW else kind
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
            obstacles=self._obstacles(objects),
            speed_cap_mps=speed_cap,
            external_speed=self._acc_profile() if kind == PlanKind.FOLLOW else None,
            lateral_accel_max_mps2=cfg.lateral_accel_max_mps2
            * cfg.ecu.driving.planner_lateral_margin,
            lateral_jerk_max_mps3=self.limits.planned_lateral_jerk_max_mps3,
            lead_gap_m=self._gap_m(d.lead, s) if d.lead is not None else math.nan,
            path_planning=cfg.path_planning,
        )

    def _obstacles(self, objects: list[RoadObject]) -> tuple[RoadObstacle, ...]:
        width_m = self.cfg.ecu.objects.width_m
        return tuple(
            RoadObstacle(
                station_m=o.station_m,
                offset_m=o.offset_m,
                length_m=o.length_m,
                width_m=width_m,
                speed_mps=o.speed_mps,
                object_id=o.track_id,
            )
            for o in objects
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
                set_speed_mps=self.cfg.desired_speed_mps,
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

    def _on_tactical_event(
        self, d: TacticalDecision, pose: tuple[float, float, float], st: VehicleState
    ) -> None:
        """The lane-change or return profile of a new manoeuvre (none for the others)."""
        s, L, _ = pose
        lc_cfg = self.cfg.planning.lane_change
        v = max(st.speed_long_mps, 0.0)
        if d.state == TacticalState.LANE_CHANGE:
            gap, v_obs = math.inf, 0.0
            if d.lead is not None:
                gap, v_obs = self._gap_m(d.lead, s), d.lead.speed_mps
            self._lane_change = plan_lane_change(
                self.road.lanes, host_station_m=s, host_offset_m=L, host_speed_mps=v,
                target_lane=d.target_lane, config=lc_cfg, gap_m=gap, obstacle_speed_mps=v_obs,
            )  # fmt: skip
        elif d.state == TacticalState.RETURN_BACK:
            self._lane_change = plan_return(
                self.road.lanes, host_station_m=s, host_offset_m=L, host_speed_mps=v,
                original_lane=d.target_lane, config=lc_cfg,
            )  # fmt: skip
        else:
            self._lane_change = None

    def _plan_step(
        self,
        now_s: float,
        st: VehicleState,
        pose: tuple[float, float, float],
        d: TacticalDecision,
        objects: list[RoadObject],
        ctrl: ControllerState,
    ) -> None:
        """Collect the newest plan; submit a request when due. Never blocks."""
        self.collect_plan(wait=False)
        due = now_s - self._last_plan_request_s >= self.cfg.ecu.loop.planning_period_s - 1e-9
        if d.event or due or self.plan is None:
            try:
                self.planner.submit(self._request(now_s, st, pose, d, objects, ctrl))
                self._last_plan_request_s = now_s
                self.awaiting_plan = True
            except ValueError as exc:
                self.stats.planner_failures += 1
                self.emit("planner_request_rejected", t=now_s, error=str(exc))

    def collect_plan(self, wait: bool) -> None:
        """Adopt the planner's newest plan. ``wait`` (lockstep, before a step): block until
        the plan of the last request is ready, so that the plan requested at step k is used
        from step k + 1 on whatever the machine's speed."""
        if wait:
            plan = self.planner.latest(wait=True, timeout_s=30.0)
            self.awaiting_plan = False
        else:
            plan = self.planner.latest()
        if plan is not None and plan is not self.plan:
            if plan.fallback or plan.speed_fallback:
                self.stats.planner_failures += 1
            self._count_course(plan)
            self.plan = plan
            self.stats.plans_adopted += 1
            self._plan_report_due = True

    def _count_course(self, plan: Plan) -> None:
        """A plan whose course could not be followed within the limits any more (issue #16):
        counted (``ADAS_Diag.CourseInfeasible``), and an event when it starts."""
        was = self.plan is not None and self.plan.course_infeasible
        if plan.course_infeasible:
            self.stats.course_infeasible += 1
            if not was:
                self.emit("course_infeasible", t=round(plan.stamp_s, 3),
                          station_m=round(float(plan.station_m[0]), 1),
                          speed_mps=round(float(plan.speed_mps[0]), 2))  # fmt: skip

    def _standstill_hold(
        self,
        out: ControlOutput,
        st: VehicleState,
        d: TacticalDecision | None,
        ctrl: ControllerState,
        standstill: bool,
    ) -> ControlOutput:
        """Stop-and-go: behind a stopped lead (or at the end of a safe stop) close to
        standstill, brake to a stop and hold (the MPC's torque loop has no integral action
        against the converter's creep torque, and a stopped car must not roll)."""
        p = self.cfg.ecu.standstill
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

    def _stop_plan(self, st: VehicleState, pose: tuple[float, float, float]) -> Plan | None:
        """SAFE_STOP: the current path, with a smooth stop profile at the safe-stop decel."""
        if self.plan is None:
            return None
        s0 = pose[0]
        v0 = max(st.speed_long_mps, 0.0)
        a = self.cfg.ecu.safe_stop.decel_mps2
        ds = np.maximum(self.plan.station_m - s0, 0.0)
        v = np.sqrt(np.maximum(v0 * v0 - 2.0 * a * ds, 0.0))
        return replace(self.plan, speed_mps=v, kind=PlanKind.STOP)

    # ------------------------------------------------------------------ warm-up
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
        tac = self.cfg.ecu.tactical
        self.acc.prepare((tac.follow_headway_s, tac.prepare_headway_s))
        self.acc.step(15.0, 40.0, 12.0, set_speed_mps=self.cfg.desired_speed_mps)
        self.acc.reset(accel_mps2=0.0)


def _sideslip_rad(st: VehicleState) -> float:
    """Sideslip angle of the host's velocity (0 below 1 m/s, where it is noise)."""
    if st.speed_long_mps < 1.0:
        return 0.0
    return math.atan2(st.speed_lat_mps, st.speed_long_mps)
