"""The pure ECU core (:class:`ecu.core.EcuCore`) without a bus, a clock or a process: synthetic
cycle inputs (a car cruising at 20 m/s in lane 0 of the T4 road, every supervised message
judged good each cycle) in, plain outputs out. The frames around it: tests/test_ecu_app.py.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import pytest

from dbc.codec import CanDatabase
from dbc.enums import TacticalState
from ecu.calib.ecu_config import load_ecu_config
from ecu.calib.road import load_road
from ecu.calib.vehicle import load_vehicle
from ecu.control.controller import VehicleState
from ecu.core import (
    CarState,
    CoreConfig,
    CycleInputs,
    CycleOutputs,
    EcuCore,
    RadarTrack,
    SyncPlanner,
    Verdict,
)
from ecu.planning.planner import PlannerSetup
from ecu.runtime.config import bus_timing, resolve_config
from ecu.safety.monitor import CommandSource, LimitFlag
from ecu.safety.supervision import ControllerState, FaultCode
from tests.conftest import REPO

VEHICLE = load_vehicle(REPO / "ecu/calib/data/vehicles/e_class_sedan.yaml")
ROAD = load_road(REPO / "ecu/calib/data/maps/t4_straight.yaml")
ECU_CONFIG = load_ecu_config()
CONFIG = resolve_config(ECU_CONFIG, lockstep=True)
TIMING = bus_timing(CanDatabase())
SUPERVISED = tuple(ECU_CONFIG.supervision.messages)
PERIOD_S = 0.02
LANE_0_Y_M = -1.875


def make_core(config: CoreConfig = CONFIG) -> EcuCore:
    planner = SyncPlanner(PlannerSetup(ROAD.spec, config.planning, VEHICLE).build())
    return EcuCore(config, VEHICLE, ROAD, planner, TIMING)


def cruising(k: int, speed_mps: float = 20.0) -> VehicleState:
    """The host in cycle ``k``: on the centre of lane 0, ``speed_mps`` along the road."""
    w = speed_mps / VEHICLE.wheels.effective_radius_m
    return VehicleState(
        x_m=20.0 + speed_mps * PERIOD_S * k, y_m=LANE_0_Y_M, yaw_rad=0.0,
        speed_long_mps=speed_mps, speed_lat_mps=0.0, yaw_rate_radps=0.0,
        wheel_speed_front_radps=w, wheel_speed_rear_radps=w, steer_wheel_angle_rad=0.0,
        gear=4, engine_speed_rpm=2000.0,
    )  # fmt: skip


def inputs(
    k: int,
    *,
    rejected: dict[str, FaultCode] | None = None,
    missing: tuple[str, ...] = (),
    eps_fault: bool = False,
    tracks: tuple[RadarTrack, ...] = (),
) -> CycleInputs:
    """Cycle ``k``'s inputs: every supervised message good once, unless ``rejected`` (its
    frame refused with that fault) or ``missing`` (none arrived)."""
    t = k * PERIOD_S
    rejected = rejected or {}
    verdicts = tuple(
        Verdict(name, t, rejected.get(name)) for name in SUPERVISED if name not in missing
    )
    car = CarState(cruising(k), standstill=False, eps_fault=eps_fault, radar_tracks=tracks)
    return CycleInputs(step=k, car=car, verdicts=verdicts)


def drive(core: EcuCore, first: int, n: int, **kw) -> list[CycleOutputs]:
    return [core.step(inputs(k, **kw), k * PERIOD_S) for k in range(first, first + n)]


def test_engages_and_drives_in_lane():
    core = make_core()
    outs = drive(core, 0, 60)
    last = outs[-1]
    assert last.status.controller_state == ControllerState.ACTIVE
    assert last.status.fault == FaultCode.NONE
    assert last.status.plan_valid and last.steer.enable and last.torque.enable
    assert last.steer.source == CommandSource.MPC
    assert last.step_echo == 59 and not last.abandoned
    # straight road, on the lane centre: steering near zero, the plan on the lane centre
    assert abs(last.steer.angle_rad) < math.radians(2.0)
    assert last.plan is not None and last.plan.target_lane == 0
    assert last.plan.target_offset_m == pytest.approx(LANE_0_Y_M, abs=0.05)
    events = [e for o in outs for e in o.events]
    assert any(e.name == "controller_state" and e.fields["state"] == "ACTIVE" for e in events)
    reports = [o.plan_points for o in outs if o.plan_points]
    assert reports and all(len(p) == 8 for p in reports)
    assert [o.diag_page for o in outs[:11]] == [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 0]


@pytest.mark.parametrize(
    ("fault", "state", "code"),
    [
        ({"rejected": {"IMU_Data": FaultCode.INPUT_E2E}}, ControllerState.SAFE_STOP,
         FaultCode.INPUT_E2E),
        ({"missing": ("LOC_Pose",)}, ControllerState.SAFE_STOP, FaultCode.LOC_LOST),
        ({"missing": ("RADAR_Header", "RADAR_Object")}, ControllerState.DEGRADED,
         FaultCode.RADAR_LOST),
        ({"missing": ("EPS_Status",)}, ControllerState.FAULT, FaultCode.INPUT_TIMEOUT),
        ({"eps_fault": True}, ControllerState.FAULT, FaultCode.ACTUATOR_FAULT),
        ({"rejected": {"LOC_Pose": FaultCode.LOC_IMPLAUSIBLE}}, ControllerState.SAFE_STOP,
         FaultCode.LOC_IMPLAUSIBLE),
    ],
)  # fmt: skip
def test_a_fault_input_gives_the_specified_state(fault, state, code):
    core = make_core()
    drive(core, 0, 60)
    last = drive(core, 60, 20, **fault)[-1]
    assert (last.status.controller_state, last.status.fault) == (state, code)
    assert last.steer.enable == (state != ControllerState.FAULT)


def test_spoofed_command_frames_fault():
    core = make_core()
    drive(core, 0, 60)
    spoofed = replace(inputs(60), spoofed_frames=ECU_CONFIG.spoofed_frames_to_fault)
    out = core.step(spoofed, 60 * PERIOD_S)
    assert out.status.controller_state == ControllerState.FAULT
    assert out.status.fault == FaultCode.SPOOFED_COMMAND


def test_same_inputs_give_identical_outputs():
    """Determinism: two cores fed the same sequence (engaging, a lead car appearing, a
    fault) give equal outputs, cycle by cycle."""

    def sequence(core: EcuCore) -> list[CycleOutputs]:
        lead = (RadarTrack(track_id=7, range_m=40.0, lateral_offset_m=0.0, rel_speed_mps=-4.0),)
        return (
            drive(core, 0, 40)
            + drive(core, 40, 40, tracks=lead)
            + drive(core, 80, 10, rejected={"IMU_Data": FaultCode.INPUT_RANGE})
        )

    def logic(outs: list[CycleOutputs]) -> list[CycleOutputs]:
        # OSQP's own measured solve time is the only wall-clock figure (sent in realtime only)
        return [replace(o, qp_solve_s=0.0) for o in outs]

    a, b = logic(sequence(make_core())), logic(sequence(make_core()))
    assert a == b
    assert any(o.plan is not None and o.plan.lead_gap_m is not None for o in a)


def test_the_core_never_touches_the_clock(monkeypatch):
    core = make_core()

    def clock(*args, **kwargs):
        raise AssertionError("the core read the clock or slept")

    for name in ("monotonic", "sleep", "perf_counter", "time", "thread_time"):
        monkeypatch.setattr(time, name, clock)
    outs = drive(core, 0, 60)
    assert outs[-1].status.controller_state == ControllerState.ACTIVE


def test_an_abandoned_cycle_disables_the_commands_and_faults():
    core = make_core()
    engaged = drive(core, 0, 60)[-1]
    core.note_exception()
    out = core.abandon(60 * PERIOD_S, 60)
    assert out.abandoned and not out.steer.enable and not out.torque.enable
    assert out.steer.angle_rad == engaged.steer.angle_rad  # held
    assert out.status.controller_state == ControllerState.FAULT
    assert out.status.fault == FaultCode.INTERNAL_ERROR
    assert out.counters.cycle_exceptions == 1 and out.step_echo == 60
    nxt = core.step(inputs(61), 61 * PERIOD_S)  # latched
    assert (nxt.status.controller_state, nxt.status.fault) == (
        ControllerState.FAULT,
        FaultCode.INTERNAL_ERROR,
    )


def test_monitor_interventions_count_clips_of_engaged_cycles_only():
    """A clip in shadow mode (disengaged) or the fallback chain's choice of source is no
    intervention; each engaged cycle the monitor clipped counts once, and once per limit."""
    core = make_core()
    calls = {"engaged": 0, "shadow": 0}
    step = core.controller.step

    def clipping_step(*args, **kwargs):
        out = step(*args, **kwargs)
        calls["engaged" if core.engaged else "shadow"] += 1
        return replace(out, limit_flags=LimitFlag.LATERAL_JERK | LimitFlag.STEER_RATE)

    core.controller.step = clipping_step  # type: ignore[method-assign]
    drive(core, 0, 60)
    assert calls["engaged"] > 0
    assert core.stats.monitor_interventions == calls["engaged"]
    lim = core.stats.monitor_limits
    assert lim[LimitFlag.LATERAL_JERK] == lim[LimitFlag.STEER_RATE] == calls["engaged"]
    assert lim[LimitFlag.TORQUE] == lim[LimitFlag.STEER_ANGLE] == 0
    n = core.stats.monitor_interventions
    core.count_monitor(LimitFlag.SPEED_IMPLAUSIBLE)
    core.count_monitor(LimitFlag.NONE)
    assert core.stats.monitor_interventions == n
    core.count_monitor(LimitFlag.TORQUE_RATE | LimitFlag.SPEED_IMPLAUSIBLE)
    assert core.stats.monitor_interventions == n + 1 and lim[LimitFlag.TORQUE_RATE] == 1


def test_a_late_cycle_keeps_the_last_command():
    """Realtime: a cycle whose work exceeds the compute budget (the injected timer) sends the
    last command in time, not the late one."""
    ticks = iter(range(10_000))
    budget = CONFIG.ecu.loop.compute_budget_s
    config = replace(CONFIG, compute_budget_s=budget)
    core = make_core(config)
    drive(core, 0, 60)
    held = core.last_cmd
    core.timer = lambda: float(next(ticks))  # every reading 1 s later: always late
    out = core.step(inputs(60), 60 * PERIOD_S)
    assert core.last_cmd == held and out.steer.angle_rad == held[0]


def test_a_plan_adopted_within_100ms_of_the_last_report_is_not_sent():
    """Bus-load budget: a second plan within the PlanPoint cycle time is skipped (never
    deferred to a later cycle); PlanSeq counts it, so the next report shows the gap."""
    core = make_core()
    drive(core, 0, 60)
    now = 60 * PERIOD_S
    core._plan_report_s = now - 0.06
    core._plan_report_due = True
    assert core.plan_points(now) == ()
    assert not core._plan_report_due  # not deferred
    core.stats.plans_adopted += 1  # the skipped plan
    core._plan_report_due = True
    pts = core.plan_points(now + 0.04)
    assert [p.index for p in pts] == list(range(8))
    assert {p.seq for p in pts} == {(core.stats.plans_adopted - 1) % 256}
    assert core.plan_points(now + 0.2) == ()  # no new plan adopted: nothing to send
    core.stats.plans_adopted = 257
    core._plan_report_due = True
    assert core.plan_points(now + 0.3)[0].seq == 0  # wraps 255 -> 0


def test_a_lead_below_the_radar_minimum_range_is_still_followed():
    """Issue #17: the lead closes in at 0.5 m/s to 0.505 m and then drops below the radar's
    0.5 m minimum range (the radar reports nothing): its track coasts in the blind zone, so
    the tactical layer stays in FOLLOW with a lead and its gap, and the ACC is not reset."""
    core = make_core()
    outs = []
    for k in range(40):
        rng = 0.505 + 0.5 * PERIOD_S * (39 - k)
        seen = (RadarTrack(track_id=7, range_m=rng, lateral_offset_m=0.0, rel_speed_mps=-0.5),)
        outs += drive(core, k, 1, tracks=seen)
    outs += drive(core, 40, 150)
    assert outs[39].status.tactical_state == int(TacticalState.FOLLOW)
    for o in outs[40:]:
        assert o.status.tactical_state == int(TacticalState.FOLLOW)
        assert o.plan is not None and o.plan.lead_gap_m is not None
        assert o.plan.lead_gap_m < 1.0
    assert core._acc_out is not None
    assert outs[-1].counters.track_count == 1
