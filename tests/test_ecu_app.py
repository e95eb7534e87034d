"""The ECU process cycle (:class:`ecu.runtime.app.EcuApp`: rx -> core -> tx) on python-can's
virtual bus: supervision reactions to corrupted frames, status frames, the transmit phase.
The core's logic without a bus: tests/test_ecu_core.py.

A test-side vehicle node sends every frame the ECU consumes (as the plant would, for a car
cruising in lane 0 of the T4 road); the ECU's cycle is driven with an injected time. Faults are
injected frame by frame: bad CRC, counter jumps, out-of-range values, silence.
"""

from __future__ import annotations

import io
import json
import math
import time
import uuid

import can
import numpy as np
import pytest

from dbc.codec import CanDatabase, FramePacker, FrameParser, e2e_crc
from ecu.calib.ecu_config import load_ecu_config
from ecu.calib.road import load_road
from ecu.calib.vehicle import load_vehicle
from ecu.core import DIAG_PAGES
from ecu.io.carcontroller import MONITOR_LIMIT_SIGNALS
from ecu.runtime.app import EcuApp, RunMode
from ecu.runtime.config import resolve_config
from ecu.safety.supervision import ControllerState, FaultCode
from tests.conftest import REPO, FakeClock

DB = CanDatabase()
VEHICLE = load_vehicle(REPO / "ecu/calib/data/vehicles/e_class_sedan.yaml")
ROAD = load_road(REPO / "ecu/calib/data/maps/t4_straight.yaml")


class VehicleNode:
    """Sends the vehicle-to-ECU frames of a car at 20 m/s in lane 0."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.packer = FramePacker(DB)
        self.x = 20.0
        self.skip: set[str] = set()
        self.corrupt: set[str] = set()
        self.out_of_range: set[str] = set()

    def values(self) -> dict[str, dict]:
        w = 20.0 / 0.36
        return {
            "ESP_WheelSpeeds": {f"WheelSpeed{k}": w for k in ("FL", "FR", "RL", "RR")},
            "IMU_Data": {"YawRate": 0.0, "LongAccel": 0.0, "LatAccel": 0.0},
            "EPS_Status": {"EpsActive": 1, "SteerWheelAngle": 0.0},
            "PCM_Powertrain": {"Gear": 4, "EngineSpeed": w * 4.1, "EngineTorque": 50.0},
            "ESP_Brake": {"VehicleSpeed": 20.0},
            "LOC_Pose": {"PosQuality": 2, "PosX": self.x, "PosY": -1.875},
            "LOC_Motion": {"Heading": 0.0, "VelLong": 20.0, "VelLat": 0.0},
            "RADAR_Header": {"ObjectCount": 0},
        }

    def send_cycle(self, step: int) -> None:
        """One 20 ms worth of frames (10 ms messages twice, radar every 50 ms)."""
        vals = self.values()
        for name, v in vals.items():
            spec = DB.specs[name]
            if name.startswith("RADAR") and step % 5 != 0:
                continue
            for _ in range(max(1, round(0.02 / spec.cycle_time_s))):
                self._send(name, v)
        if step % 5 == 0:
            for slot in range(8):
                self._send("RADAR_Object", {"ObjectIndex": slot, "Valid": 0})
        self.x += 0.4

    def _send(self, name: str, v: dict) -> None:
        if name in self.skip:
            return
        frame = self.packer.encode(name, v)
        if name in self.corrupt:
            data = bytearray(frame.data)
            data[5] ^= 0x10
            frame.data = data
        elif name in self.out_of_range:
            frame.data = bytearray(_beyond_maximum(bytes(frame.data), name))
        self.bus.send(frame)


OUT_OF_RANGE_SIGNAL = {"PCM_Powertrain": "ThrottlePos"}  # 10 bits: raw 1023 = 102.3 % > 100 %


def _beyond_maximum(data: bytes, name: str) -> bytes:
    """The frame with one signal's raw bits all set (inside its field, beyond its DBC max),
    and a valid CRC: only the range check can catch it."""
    sig = DB.db.get_message_by_name(name).get_signal_by_name(OUT_OF_RANGE_SIGNAL[name])
    word = int.from_bytes(data, "little") | (((1 << sig.length) - 1) << sig.start)
    out = bytearray(word.to_bytes(8, "little"))
    out[0] = e2e_crc(out, DB.specs[name].data_id)
    return bytes(out)


@pytest.fixture
def rig():
    channel = f"ecu-{uuid.uuid4().hex[:8]}"
    ecu_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    veh_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    cfg = load_ecu_config()
    log = io.StringIO()
    app = EcuApp(
        resolve_config(cfg, lockstep=False), VEHICLE, ROAD, ecu_bus, mode=RunMode.REALTIME,
        planner_mode="inline", log=log,
        timer=lambda: 0.0,  # compute time is not under test: never "late"
    )  # fmt: skip
    node = VehicleNode(veh_bus)
    state = {"step": 0}
    listener = FrameParser(
        DB, accept=["ADAS_Status", "ADAS_SteerCmd", "ADAS_Diag", "ADAS_PlanPoint"]
    )
    frames: list[tuple[int, str, dict]] = []

    def run(n: int) -> dict | None:
        status = None
        for _ in range(n):
            k = state["step"]
            node.send_cycle(k)
            app.cycle(k * 0.02, k, t_start=0.0)
            state["step"] += 1
            while (m := veh_bus.recv(0.0)) is not None:
                d = listener.decode(m)
                if d is not None:
                    frames.append((k, d.name, d.values))
                if d is not None and d.name == "ADAS_Status":
                    status = d.values
        return status

    run.frames = frames  # (step, message, values) of every decoded ECU frame

    yield app, node, run, log
    app.planner.close()
    ecu_bus.shutdown()
    veh_bus.shutdown()


def test_engages_and_drives_in_lane(rig):
    app, _, run, log = rig
    st = run(60)
    assert ControllerState(int(st["ControllerState"])) == ControllerState.ACTIVE
    assert FaultCode(int(st["FaultCode"])) == FaultCode.NONE
    assert int(st["PlanValid"]) == 1
    events = [json.loads(x) for x in log.getvalue().splitlines()]
    assert any(e["event"] == "controller_state" and e["state"] == "ACTIVE" for e in events)
    # straight road, on the lane centre: steering stays near zero
    assert abs(app.core.last_cmd[0]) < math.radians(2.0)


@pytest.mark.parametrize(
    ("fault", "message", "state", "code"),
    [
        ("corrupt", "IMU_Data", ControllerState.SAFE_STOP, FaultCode.INPUT_E2E),
        ("skip", "LOC_Pose", ControllerState.SAFE_STOP, FaultCode.LOC_LOST),
        ("skip", "RADAR_Header", ControllerState.DEGRADED, FaultCode.RADAR_LOST),
        ("skip", "EPS_Status", ControllerState.FAULT, FaultCode.INPUT_TIMEOUT),
        ("out_of_range", "PCM_Powertrain", ControllerState.SAFE_STOP, FaultCode.INPUT_RANGE),
    ],
)
def test_input_faults_give_the_specified_state_and_counter(rig, fault, message, state, code):
    app, node, run, _ = rig
    run(60)
    getattr(node, fault).add(message)
    st = run(20)
    assert ControllerState(int(st["ControllerState"])) == state
    assert FaultCode(int(st["FaultCode"])) == code
    totals = app.rx.reject_counts()
    if fault == "corrupt":
        assert totals["crc"] >= 5
    if fault == "out_of_range":
        assert totals["range"] >= 5
    if fault == "skip":
        assert app.core.supervisor.monitors[message].timeouts == 1


def test_counter_jumps_are_counted_and_tolerated_below_the_threshold(rig):
    app, node, run, _ = rig
    run(60)
    # lose every other IMU frame for a while: each arrival after a gap is a counter jump
    for _ in range(4):
        node.packer.encode("IMU_Data", {})  # a frame the ECU never sees: counter skips
        st = run(1)
    assert app.rx.reject_counts()["counter"] == 4
    assert ControllerState(int(st["ControllerState"])) == ControllerState.ACTIVE
    node.packer.encode("IMU_Data", {})
    st = run(1)
    assert ControllerState(int(st["ControllerState"])) == ControllerState.SAFE_STOP


def test_recovers_from_radar_loss_after_good_frames(rig):
    app, node, run, _ = rig
    run(60)
    node.skip.add("RADAR_Header")
    assert ControllerState(int(run(20)["ControllerState"])) == ControllerState.DEGRADED
    assert not app.core.tactical.overtaking_allowed
    node.skip.clear()
    st = run(60)  # 10 good scans = 0.5 s
    assert ControllerState(int(st["ControllerState"])) == ControllerState.ACTIVE


def test_spoofed_command_frames_fault(rig):
    app, node, run, _ = rig
    run(60)
    spoofer = FramePacker(DB)
    for _ in range(3):
        node.bus.send(
            spoofer.encode("ADAS_SteerCmd", {"SteerReqEnable": 1, "SteerWheelAngleReq": 1.0})
        )
    st = run(1)
    assert ControllerState(int(st["ControllerState"])) == ControllerState.FAULT
    assert FaultCode(int(st["FaultCode"])) == FaultCode.SPOOFED_COMMAND
    assert app.rx.spoofed_total == 3


def test_an_adopted_plan_is_sent_as_eight_points_in_the_cycle_it_takes_effect(rig):
    """ADAS_PlanPoint: 8 points (PointIndex 0..7) per plan, in one cycle, the host's station
    first, then 0.25 s apart at the planned speed; PlanSeq +1 per plan; at most one plan per
    the DBC's 100 ms (the bus-load budget)."""
    app, _, run, _ = rig
    core = app.core
    adopted = []
    collect = core.collect_plan

    def spy(wait):
        before = core.plan
        collect(wait)
        if core.plan is not before:
            adopted.append(core.stats.plans_adopted)

    core.collect_plan = spy
    run(60)
    points = [(k, v) for k, name, v in run.frames if name == "ADAS_PlanPoint"]
    by_step: dict[int, list[dict]] = {}
    for k, v in points:
        by_step.setdefault(k, []).append(v)
    steps = sorted(by_step)
    assert len(steps) >= 8 and len(points) == 8 * len(steps)
    assert min(np.diff(steps)) >= 5  # never more than 8 frames per 100 ms
    seqs = []
    for k in steps:
        burst = by_step[k]
        assert [int(v["PointIndex"]) for v in burst] == list(range(8))
        assert len({int(v["PlanSeq"]) for v in burst}) == 1
        seqs.append(int(burst[0]["PlanSeq"]))
        s = np.array([v["PointStation"] for v in burst])
        # the vehicle node's position as the ECU received it in step k
        host_s = float(ROAD.to_road(20.0 + 0.4 * k, -1.875)[0])
        assert s[0] == pytest.approx(host_s, abs=0.05)
        speed = np.array([v["PointSpeed"] for v in burst])
        assert speed[0] == pytest.approx(20.0, abs=0.3)
        # 0.25 s apart at the planned speed (constant acceleration between points)
        np.testing.assert_allclose(np.diff(s), 0.125 * (speed[1:] + speed[:-1]), atol=0.1)
        np.testing.assert_allclose([v["PointOffset"] for v in burst], -1.875, atol=0.05)
    # every adopted plan was reported here (one per 100 ms): consecutive PlanSeq
    assert np.all(np.diff(seqs) == 1) and seqs[-1] == core.stats.plans_adopted - 1
    assert len(adopted) == core.stats.plans_adopted == core.stats.plan_reports


def test_diag_pages_rotate_through_all_seven(rig):
    app, _, run, _ = rig
    stats = app.core.stats
    stats.monitor_interventions = 70_000  # saturates at 65535
    by_flag = dict(zip(stats.monitor_limits, range(11, 17), strict=True))
    stats.monitor_limits.update(by_flag)
    limits = {name: by_flag[flag] for name, flag in MONITOR_LIMIT_SIGNALS.items()}
    run(15)
    diag = [v for _, name, v in run.frames if name == "ADAS_Diag"]
    assert [int(v["DiagPage"]) for v in diag] == [
        DIAG_PAGES[k % len(DIAG_PAGES)] for k in range(15)
    ]
    last = {int(v["DiagPage"]): v for v in diag}
    assert last[4]["MonitorInterventions"] == 65535
    assert stats.monitor_limits == by_flag  # no clip in these cycles
    for page, names in {4: ("MonSteerAngle", "MonSteerRate"),
                        5: ("MonLatAccel", "MonLatJerk", "MonTorque"),
                        6: ("MonTorqueRate",)}.items():  # fmt: skip
        for name in names:
            assert last[page][name] == limits[name]


def test_disengage_frame_on_shutdown(rig):
    app, node, run, _ = rig
    run(60)
    app.send_disengage()
    parser = FrameParser(DB, accept=["ADAS_SteerCmd", "ADAS_TorqueCmd", "ADAS_Status"])
    seen = {}
    while (m := node.bus.recv(0.0)) is not None:
        d = parser.decode(m)
        if d is not None:
            seen[d.name] = d.values
    assert seen["ADAS_SteerCmd"]["SteerReqEnable"] == 0
    assert seen["ADAS_TorqueCmd"]["TorqueReqEnable"] == 0
    assert FaultCode(int(seen["ADAS_Status"]["FaultCode"])) == FaultCode.SHUTDOWN


def test_frames_wait_for_the_transmit_phase_of_the_cycle(rig):
    """Realtime: a cycle done early holds its frames until loop.tx_phase_s after its start
    (a steady command period); a late one sends at once."""
    app, _, run, _ = rig
    run(5)
    clock = FakeClock(10.003)
    app._clock = clock
    app._tx_at_s = 10.010
    run(1)
    assert clock.sleeps == [10.010]
    app._tx_at_s = 10.005  # already past: no wait
    run(1)
    assert clock.sleeps == [10.010]


def test_latency_compensation_starts_the_mpc_from_the_predicted_state():
    """The MPC solves from the state predicted ``latency_s`` ahead with the previous command
    held: on a straight at 20 m/s the prediction is 20 m/s x latency further along."""
    from ecu.calib.control_config import load_control_config
    from ecu.control.controller import Controller, VehicleState
    from ecu.control.model import S, steady_state
    from ecu.planning.plan import Plan, PlanKind

    ctrl = Controller(load_control_config(REPO / "ecu/calib/data/ecu/control.yaml"), VEHICLE)
    x, _ = steady_state(20.0, ctrl.params)
    st = VehicleState(
        x_m=0.0, y_m=0.0, yaw_rad=0.0, speed_long_mps=20.0, speed_lat_mps=0.0,
        yaw_rate_radps=0.0, wheel_speed_front_radps=float(x[S.OMEGA_F]),
        wheel_speed_rear_radps=float(x[S.OMEGA_R]), steer_wheel_angle_rad=0.0, gear=4,
        engine_speed_rpm=2000.0,
    )  # fmt: skip
    s = np.arange(0.0, 300.0, 1.0)
    plan = Plan(0.0, PlanKind.LANE_KEEP, s, np.zeros_like(s), s, np.full_like(s, 0.5),
                np.zeros_like(s), np.zeros_like(s), np.full_like(s, 20.0))  # fmt: skip
    starts = []
    mpc_step = ctrl.mpc.step

    def spy(state, *args, **kwargs):
        starts.append(np.array(state))
        return mpc_step(state, *args, **kwargs)

    ctrl.mpc.step = spy
    out = ctrl.step(st, plan, latency_s=0.1)
    assert out.mpc is not None and out.mpc.ok
    assert starts[-1][S.X] == pytest.approx(2.0, abs=0.05)
    assert starts[-1][S.U] == pytest.approx(20.0, abs=0.1)
    ctrl.reset(st)
    out0 = ctrl.step(st, plan)
    assert starts[-1][S.X] == 0.0
    # the same lateral offset (0.5 m to the left) is corrected in both cases: steer left
    assert out.steer_wheel_angle_rad > 0 and out0.steer_wheel_angle_rad > 0


def test_a_realtime_overrun_is_logged_with_where_the_time_went(capfd):
    """A cycle that burns 40 ms of CPU: a deadline miss classified as the ECU's compute, with
    the thread's CPU time and the steal time in its log line, and (loop.stall_trace_s) the
    Python stacks dumped while it was still running."""
    from dataclasses import replace

    channel = f"ecu-{uuid.uuid4().hex[:8]}"
    ecu_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    base = load_ecu_config()
    cfg = replace(base, loop=replace(base.loop, stall_trace_s=0.025))
    log = io.StringIO()
    app = EcuApp(
        resolve_config(cfg, lockstep=False), VEHICLE, ROAD, ecu_bus, mode=RunMode.REALTIME,
        planner_mode="inline", log=log,
    )  # fmt: skip
    real_cycle, calls = app.cycle, {"n": 0}

    def cycle(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 5:
            end = time.thread_time() + 0.04
            while time.thread_time() < end:
                pass
        return real_cycle(*args, **kwargs)

    app.cycle = cycle
    try:
        app.run_realtime(duration_s=0.2)
    finally:
        app.planner.close()
        ecu_bus.shutdown()
    misses = [json.loads(x) for x in log.getvalue().splitlines() if '"deadline_miss"' in x]
    own = [m for m in misses if m["cause"] == "compute"]
    assert own, misses
    m = own[0]
    assert m["cpu_ms"] >= 35.0 and m["cycle_ms"] > 20.0
    assert m["thread"]["user_ms"] + m["thread"]["sys_ms"] >= 30.0
    assert m["thread"]["minflt"] >= 0 and isinstance(m["steal_ms"], list)
    assert app.stats.own_overruns >= 1
    err = capfd.readouterr().err
    assert "Timeout" in err and "run_realtime" in err and "in cycle" in err
