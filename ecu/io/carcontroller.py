"""State -> frames (the openpilot CarController shape): the core's :class:`ecu.core.CycleOutputs`
as the signal values of the ECU's messages, in their order on the bus.

Every signal name of a message the ECU transmits is here. A cycle sends the torque and
steering commands (in that order: the steering frame carries the SecOC authenticator of both,
docs/secoc.md), the plan and its points, the diagnostic page and, last, the status; a cycle
abandoned by an exception sends the commands disabled, the diagnostic page and the status
FAULT; shutdown sends the disengage frames.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Protocol

from dbc.codec import Reject
from dbc.enums import DiagPage
from ecu.core import MONITOR_LIMITS, CoreCounters, CycleOutputs, PlanPoint, PlanReport
from ecu.safety.monitor import CommandSource, LimitFlag
from ecu.safety.supervision import ControllerState, FaultCode

Frame = tuple[str, dict[str, float]]
"""(message, signal values) to encode and send."""
MONITOR_LIMIT_SIGNALS = {
    "MonSteerAngle": LimitFlag.STEER_ANGLE,
    "MonSteerRate": LimitFlag.STEER_RATE,
    "MonLatAccel": LimitFlag.LATERAL_ACCEL,
    "MonLatJerk": LimitFlag.LATERAL_JERK,
    "MonTorque": LimitFlag.TORQUE,
    "MonTorqueRate": LimitFlag.TORQUE_RATE,
}
"""``ADAS_Diag`` pages 4-6: the cycles in which each output-monitor limit clipped (page 7: the
MPC's iterations and the course feasibility)."""
_COUNTER_MAX = 65535


class RxCounts(Protocol):
    """The receive side's counters (:class:`ecu.io.rx.RxLayer`)."""

    @property
    def spoofed_total(self) -> int: ...

    @property
    def implausible_total(self) -> int: ...

    def reject_counts(self) -> Counter[Reject]: ...


@dataclass(frozen=True)
class LoopTiming:
    """The runtime's figures in the status and diagnostic frames: the previous cycle's compute
    and QP solve time (0 in lockstep: wall-clock figures would make its logs differ run to
    run) and the deadline misses so far."""

    compute_s: float = 0.0
    qp_solve_s: float = 0.0
    deadline_misses: int = 0


def monitor_limit_values(counts: tuple[int, ...]) -> dict[str, int]:
    """Per-limit counts (:data:`ecu.core.MONITOR_LIMITS` order) by ``ADAS_Diag`` signal."""
    by_flag = dict(zip(MONITOR_LIMITS, counts, strict=True))
    return {name: by_flag[flag] for name, flag in MONITOR_LIMIT_SIGNALS.items()}


def cycle_frames(out: CycleOutputs, rx: RxCounts, timing: LoopTiming) -> list[Frame]:
    """The frames of one cycle, the status frame last."""
    if out.abandoned:
        return _fault_frames(out, rx, timing)
    echo = out.step_echo
    steer, torque = out.steer, out.torque
    frames: list[Frame] = [
        ("ADAS_TorqueCmd", {"TorqueReqEnable": int(torque.enable),
                            "DriveTorqueReq": torque.drive_nm, "BrakeTorqueReq": torque.brake_nm,
                            "ThrottleReq": torque.throttle, "StepEcho": echo}),
        ("ADAS_SteerCmd", {"SteerReqEnable": int(steer.enable), "CmdSource": int(steer.source),
                           "SteerWheelAngleReq": steer.angle_rad, "StepEcho": echo}),
    ]  # fmt: skip
    if out.plan is not None:
        frames.append(("ADAS_Plan", plan_values(out.plan)))
    frames += [("ADAS_PlanPoint", plan_point_values(p)) for p in out.plan_points]
    frames.append(("ADAS_Diag", diag_values(out.diag_page, out.counters, rx, timing)))
    st = out.status
    status = {
        "TacticalState": st.tactical_state,
        "ControllerState": int(st.controller_state),
        "FaultCode": int(st.fault),
        "CycleComputeTime": timing.compute_s,
        "QpSolveTime": timing.qp_solve_s,
        "DeadlineMissCount": min(timing.deadline_misses, 255),
        "StepEcho": echo,
        "CmdSource": int(st.source),
        "PlanValid": int(st.plan_valid),
    }
    frames.append(("ADAS_Status", status))
    return frames


def _fault_frames(out: CycleOutputs, rx: RxCounts, timing: LoopTiming) -> list[Frame]:
    echo, hold = out.step_echo, int(CommandSource.HOLD)
    return [
        ("ADAS_TorqueCmd", {"TorqueReqEnable": 0, "StepEcho": echo}),
        ("ADAS_SteerCmd", {"SteerReqEnable": 0, "CmdSource": hold,
                           "SteerWheelAngleReq": out.steer.angle_rad, "StepEcho": echo}),
        ("ADAS_Diag", diag_values(out.diag_page, out.counters, rx, timing)),
        ("ADAS_Status", {"ControllerState": int(out.status.controller_state),
                         "FaultCode": int(out.status.fault),
                         "DeadlineMissCount": min(timing.deadline_misses, 255),
                         "StepEcho": echo, "CmdSource": hold}),
    ]  # fmt: skip


def plan_values(rep: PlanReport) -> dict[str, float]:
    """``ADAS_Plan``: the target lane, FCW and the AEB stage; the plan's target and age, and
    the lead gap, if any."""
    vals: dict[str, float] = {
        "TargetLane": rep.target_lane,
        "FcwActive": int(rep.fcw),
        "AebState": int(rep.aeb_state),
    }
    if rep.target_offset_m is not None:
        vals["TargetOffset"] = rep.target_offset_m
    if rep.target_speed_mps is not None:
        vals["TargetSpeed"] = rep.target_speed_mps
    if rep.plan_age_s is not None:
        vals["PlanAge"] = rep.plan_age_s
    if rep.lead_gap_m is not None:
        vals["LeadValid"] = 1
        vals["LeadGap"] = rep.lead_gap_m
    return vals


def plan_point_values(p: PlanPoint) -> dict[str, float]:
    return {
        "PointIndex": p.index,
        "PlanSeq": p.seq,
        "PointStation": p.station_m,
        "PointOffset": p.offset_m,
        "PointSpeed": p.speed_mps,
    }


def diag_values(
    page: int, counters: CoreCounters, rx: RxCounts, timing: LoopTiming
) -> dict[str, float]:
    """One ``ADAS_Diag`` page (they rotate, one per cycle): only its counters are gathered,
    each saturating at 65535."""
    vals: dict[str, float] = {
        k: min(v, _COUNTER_MAX) for k, v in _page_counters(page, counters, rx, timing).items()
    }
    vals["DiagPage"] = page
    return vals


def _page_counters(page: int, c: CoreCounters, rx: RxCounts, timing: LoopTiming) -> dict[str, int]:
    rej = rx.reject_counts()
    if page in (0, 1):
        if page == 0:
            return {
                "RxCrcErrors": rej[Reject.CRC],
                "RxCounterErrors": rej[Reject.COUNTER],
                "RxLengthErrors": rej[Reject.LENGTH] + rej[Reject.MALFORMED],
            }
        return {
            "RxRangeErrors": rej[Reject.RANGE],
            "RxTimeouts": c.rx_timeouts,
            "RxUnknownIds": rej[Reject.UNKNOWN_ID],
        }
    if page == 2:
        return {
            "SpoofedFrames": rx.spoofed_total,
            "QpFailures": c.qp_failures,
            "DeadlineMisses": timing.deadline_misses,
        }
    if page == DiagPage.SECOC:
        return {"RxAuthErrors": rej[Reject.AUTH], "RxFreshnessErrors": rej[Reject.FRESHNESS]}
    if page == 3:
        return {
            "FallbackCycles": c.fallback_cycles,
            "PlannerFailures": c.planner_failures,
            "PlannerLate": c.planner_late,
        }
    mon = monitor_limit_values(c.monitor_limits)
    if page == 4:
        return {
            "MonitorInterventions": c.monitor_interventions,
            "MonSteerAngle": mon["MonSteerAngle"],
            "MonSteerRate": mon["MonSteerRate"],
        }
    if page == 5:
        return {
            "MonLatAccel": mon["MonLatAccel"],
            "MonLatJerk": mon["MonLatJerk"],
            "MonTorque": mon["MonTorque"],
        }
    if page == 7:
        return {
            "MpcIterMax": c.mpc_iterations_max,
            "MpcBudgetExhausted": c.mpc_budget_exhausted,
            "CourseInfeasible": c.course_infeasible,
        }
    if page == 8:
        return {
            "AebActivations": c.aeb_activations,
            "FcwWarnings": c.fcw_warnings,
            "TrackCount": min(c.track_count, 255),
        }
    return {
        "MonTorqueRate": mon["MonTorqueRate"],
        "CycleExceptions": c.cycle_exceptions,
        "RxImplausible": rx.implausible_total,
    }


def disengage_frames(
    steer_rad: float, step_echo: int = 0, fault: FaultCode = FaultCode.SHUTDOWN
) -> list[Frame]:
    """Final frames on shutdown: commands disabled (steering held), status says why;
    ``step_echo``: the low byte of the last step answered (the commands' freshness)."""
    return [
        ("ADAS_TorqueCmd", {"TorqueReqEnable": 0, "StepEcho": step_echo}),
        ("ADAS_SteerCmd", {"SteerReqEnable": 0, "SteerWheelAngleReq": steer_rad,
                           "CmdSource": int(CommandSource.HOLD), "StepEcho": step_echo}),
        ("ADAS_Status", {"ControllerState": int(ControllerState.OFF), "FaultCode": int(fault)}),
    ]  # fmt: skip
