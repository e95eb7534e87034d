"""The DBC's value tables (``VAL_``) as Python enums: the names and values of the bus contract.

The DBC file is the contract: every enumerated signal of ``adas_bus.dbc`` has its enum here,
listed in :data:`VALUE_TABLES` with the signals that carry it, and tests/test_dbc_enums.py
checks both ways that each enum equals the value table of each of its signals and that no
value table lacks an enum. Whoever judges or produces frames (the HIL bench, the plant) names
values with these, and so does the ECU: its controller and tactical states, fault codes and
command sources are these enums (a pure module: the only part of ``dbc`` that the ECU's
numerical layers may import).
"""

from __future__ import annotations

from enum import IntEnum


class SyncMode(IntEnum):
    """``SIM_Sync.Mode``: how the plant steps the bench."""

    REALTIME = 0
    LOCKSTEP = 1


class Enable(IntEnum):
    """``ADAS_SteerCmd.SteerReqEnable``, ``ADAS_TorqueCmd.TorqueReqEnable``."""

    DISABLED = 0
    ENABLED = 1


class CmdSource(IntEnum):
    """Which path produced the ECU's command (``ADAS_SteerCmd``/``ADAS_Status.CmdSource``)."""

    MPC = 0
    SHIFTED_SOLUTION = 1
    FALLBACK_CONTROLLER = 2
    HOLD = 3


class TacticalState(IntEnum):
    """``ADAS_Status.TacticalState``: the tactical layer's manoeuvre state."""

    LANE_KEEP = 0
    FOLLOW = 1
    LANE_CHANGE = 2
    LANE_KEEP_PASS = 3
    RETURN_BACK = 4


class ControllerState(IntEnum):
    """``ADAS_Status.ControllerState``: the ECU's engagement and degradation state."""

    OFF = 0
    ACTIVE = 1
    DEGRADED = 2
    SAFE_STOP = 3
    FAULT = 4


class FaultCode(IntEnum):
    """``ADAS_Status.FaultCode``: the fault that set the controller state."""

    NONE = 0
    INPUT_TIMEOUT = 1
    INPUT_E2E = 2
    INPUT_RANGE = 3
    RADAR_LOST = 4
    LOC_LOST = 5
    QP_FAILED = 6
    DEADLINE_OVERRUN = 7
    PLANNER_FAILED = 8
    SPOOFED_COMMAND = 9
    ACTUATOR_FAULT = 10
    PLANNER_LATE = 11
    SYNC_LOST = 12
    SHUTDOWN = 13
    INTERNAL_ERROR = 14
    """An exception inside a control cycle (a software error, whatever its trigger): the cycle
    is abandoned and the ECU latches FAULT (commands disabled), counted in
    ``ADAS_Diag.CycleExceptions``."""
    LOC_IMPLAUSIBLE = 15
    """Localisation frames with a valid E2E protection and in-range signals that cannot be true
    (off the map, not reachable from the previous pose): rejected like a corrupted frame,
    counted in ``ADAS_Diag.RxImplausible``."""


class DiagPage(IntEnum):
    """``ADAS_Diag.DiagPage``: the multiplexer of the diagnostic pages."""

    RX_E2E = 0
    RX_VALIDITY = 1
    EXECUTION = 2
    DEGRADATION = 3
    MONITOR_STEER = 4
    MONITOR_LATERAL = 5
    MONITOR_TORQUE_GUARDS = 6
    MPC_AND_COURSE = 7
    COLLISION_MITIGATION = 8
    SECOC = 12
    """SecOC verification failures (issue #23b, docs/secoc.md)."""


class AebState(IntEnum):
    """``ADAS_Plan.AebState``: the collision-mitigation braking stage (issue #17)."""

    OFF = 0
    PARTIAL = 1
    FULL = 2
    HOLD = 3


class Gear(IntEnum):
    """``PCM_Powertrain.Gear``."""

    NEUTRAL = 0
    GEAR_1 = 1
    GEAR_2 = 2
    GEAR_3 = 3
    GEAR_4 = 4
    GEAR_5 = 5
    INVALID = 15


class PosQuality(IntEnum):
    """``LOC_Pose.PosQuality``: the localisation's own quality flag."""

    INVALID = 0
    DEGRADED = 1
    GOOD = 2


class RadarStatus(IntEnum):
    """``RADAR_Header.RadarStatus``."""

    OK = 0
    DEGRADED = 1
    BLOCKED = 2
    FAULT = 3


class MeasState(IntEnum):
    """``RADAR_Object.MeasState``: the track state of one object slot."""

    EMPTY = 0
    NEW = 1
    TRACKED = 2
    COASTED = 3


#: Each enum and the (message, signal) pairs whose value table it is.
VALUE_TABLES: dict[type[IntEnum], tuple[tuple[str, str], ...]] = {
    SyncMode: (("SIM_Sync", "Mode"),),
    Enable: (("ADAS_SteerCmd", "SteerReqEnable"), ("ADAS_TorqueCmd", "TorqueReqEnable")),
    CmdSource: (("ADAS_SteerCmd", "CmdSource"), ("ADAS_Status", "CmdSource")),
    TacticalState: (("ADAS_Status", "TacticalState"),),
    ControllerState: (("ADAS_Status", "ControllerState"),),
    FaultCode: (("ADAS_Status", "FaultCode"),),
    DiagPage: (("ADAS_Diag", "DiagPage"),),
    Gear: (("PCM_Powertrain", "Gear"),),
    AebState: (("ADAS_Plan", "AebState"),),
    PosQuality: (("LOC_Pose", "PosQuality"),),
    RadarStatus: (("RADAR_Header", "RadarStatus"),),
    MeasState: (("RADAR_Object", "MeasState"),),
}

__all__ = [
    "VALUE_TABLES",
    "AebState",
    "CmdSource",
    "ControllerState",
    "DiagPage",
    "Enable",
    "FaultCode",
    "Gear",
    "MeasState",
    "PosQuality",
    "RadarStatus",
    "SyncMode",
    "TacticalState",
]
