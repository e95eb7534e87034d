"""Cycle-level fuzz of the ECU (DESIGN.md §9, issue #23 item 1): no frame, however valid its
CRC, may crash or stall the 20 ms loop.

Hypothesis drives the ECU's real cycle (:meth:`ecu.runtime.app.EcuApp.cycle`: receive layer,
core, transmit, on python-can's virtual bus, as ``tests/test_ecu_app.py`` does) with E2E-valid
frames of every message the ECU consumes, whose decoded values are arbitrary within the DBC
ranges: the range edges, zero, any value between, poses anywhere (on, near and far off the
map), speeds up to the DBC's limits in either direction, radar objects in every slot, and
"NaN-equivalent" raw patterns (all bits of a signal set, with a valid CRC). Frames may also be
missing. Asserted:

* no exception leaves the cycle, and none is raised inside it either: the input guards (the
  codec's range check, the plausibility checks of :mod:`ecu.safety.plausibility`) handle every input
  before the catch-all of the cycle would have to (``CycleExceptions`` stays 0);
* the loop never stalls: every cycle sends exactly one status frame, echoing its step;
* every enabled command is within the output monitor's limits (steering-wheel angle, its
  per-cycle step between enabled commands, wheel torque and its rate);
* implausible localisation faults specifically: a pose off the map, or one not reachable from
  the previous pose, gives ``LOC_IMPLAUSIBLE`` (never ACTIVE), counted in
  ``ADAS_Diag.RxImplausible``.

The mutation tests at the end show the fuzzer failing when a guard is removed.
"""

from __future__ import annotations

import contextlib
import io
import math
import uuid
from dataclasses import dataclass, field, replace

import can
import pytest
from hypothesis import Phase, find, given, settings
from hypothesis import strategies as st

from dbc.codec import CanDatabase, FramePacker, FrameParser, e2e_crc
from ecu.calib.ecu_config import load_ecu_config
from ecu.calib.road import load_road
from ecu.calib.vehicle import load_vehicle
from ecu.core import DIAG_PAGES, EcuCore
from ecu.runtime.app import EcuApp, RunMode
from ecu.runtime.config import resolve_config
from ecu.safety.monitor import OutputMonitor
from ecu.safety.plausibility import InputPlausibility
from ecu.safety.supervision import ControllerState, FaultCode
from tests.conftest import REPO
from tests.fuzz_support import fuzz_settings

pytestmark = pytest.mark.filterwarnings(
    # extreme (in-range) speeds and wheel speeds make the MPC's linearisation point diverge
    # along its horizon: 1/cosh(u/u_floor)^2 of the rolling resistance's slope overflows to
    # its limit 0 (ecu/control/model.py), a correct value; the output monitor judges the result
    "ignore:overflow encountered:RuntimeWarning"
)
DB = CanDatabase()
VEHICLE = load_vehicle(REPO / "ecu/calib/data/vehicles/e_class_sedan.yaml")
ROAD = load_road(
    REPO / "ecu/calib/data/maps/t4_straight.yaml"
)  # x along the road, y = 0 its centre
CONFIG = load_ecu_config()
FAST = replace(
    CONFIG,
    supervision=replace(CONFIG.supervision, good_frames_to_recover=1, engage_after_valid_s=0.0),
)
"""Engages (and recovers) within a cycle or two: the fuzzed sequences pass through every
controller state in a few cycles."""
CONSUMED = [s.name for s in DB.specs.values() if "ADAS_ECU" in s.receivers]
PERIOD_S = 0.02
ENGAGED = (ControllerState.ACTIVE, ControllerState.DEGRADED, ControllerState.SAFE_STOP)
STEER_RESOLUTION_RAD = math.radians(0.011)  # SteerWheelAngleReq is sent in 0.01 deg steps
P = CONFIG.plausibility
OFF_MAP_X = (-P.station_margin_m - 1.0, ROAD.length_m + P.station_margin_m + 1.0)
OFF_MAP_Y = ROAD.left_edge_offset_m + P.lateral_margin_m + 1.0
"""A pose with x outside OFF_MAP_X or |y| beyond OFF_MAP_Y is off the map (the straight T4
road lies on the x axis): the test's own oracle, not the ECU's projection."""


def nominal(k: int) -> dict[str, dict[str, float]]:
    """The frames of a car cruising at 20 m/s in lane 0 in cycle ``k`` (SI values)."""
    w = 20.0 / VEHICLE.wheels.effective_radius_m
    return {
        "SIM_Sync": {"Mode": 0, "Step": k},
        "ESP_WheelSpeeds": {f"WheelSpeed{c}": w for c in ("FL", "FR", "RL", "RR")},
        "IMU_Data": {"YawRate": 0.0, "LongAccel": 0.0, "LatAccel": 0.0},
        "EPS_Status": {"EpsActive": 1, "SteerWheelAngle": 0.0},
        "PCM_Powertrain": {"Gear": 4, "EngineSpeed": w * 4.1, "EngineTorque": 50.0},
        "ESP_Brake": {"VehicleSpeed": 20.0},
        "LOC_Pose": {"PosQuality": 2, "PosX": 20.0 + 0.4 * k, "PosY": -1.875},
        "LOC_Motion": {"Heading": 0.0, "VelLong": 20.0, "VelLat": 0.0},
        "RADAR_Header": {"ObjectCount": 0},
        "RADAR_Object": {"ObjectIndex": 0, "Valid": 0},
    }


# ------------------------------------------------------------------------------ strategies
def dbc_value(message: str, signal: str) -> st.SearchStrategy[float]:
    """Any value of a signal within its DBC range, edges and zero often (SI units)."""
    sig = DB.specs[message].signals[signal]
    lo, hi = sig.minimum, sig.maximum
    if sig.is_enum or (sig.resolution == 1.0 and hi - lo <= 255):
        raw = st.integers(int(lo), int(hi)).map(float)
    else:
        edges = [lo, hi, *([0.0] if lo <= 0.0 <= hi else [])]
        raw = st.one_of(st.sampled_from(edges), st.floats(lo, hi, allow_nan=False))
    return raw.map(lambda v: v * sig.si_factor)


@st.composite
def pose(draw, k: int) -> dict[str, float]:
    """A LOC_Pose anywhere in the DBC range, near the road, or the nominal one moved."""
    kind = draw(st.sampled_from(["any", "near", "jump"]))
    if kind == "any":
        x, y = draw(dbc_value("LOC_Pose", "PosX")), draw(dbc_value("LOC_Pose", "PosY"))
    elif kind == "near":
        x = draw(st.floats(-250.0, ROAD.length_m + 250.0))
        y = draw(st.floats(-25.0, 25.0))
    else:
        x = 20.0 + 0.4 * k + draw(st.sampled_from([-500.0, -40.0, -6.0, 6.0, 40.0, 500.0]))
        y = -1.875 + draw(st.floats(-3.0, 3.0))
    return {"PosQuality": draw(dbc_value("LOC_Pose", "PosQuality")), "PosX": x, "PosY": y}


def fuzzed(message: str, k: int) -> st.SearchStrategy[dict[str, float]]:
    """Every signal of ``message`` drawn in its DBC range (the multiplexer too)."""
    if message == "LOC_Pose":
        return pose(k)
    names = [n for n in DB.specs[message].signals if n not in ("E2E_CRC", "E2E_Counter")]
    return st.fixed_dictionaries({n: dbc_value(message, n) for n in names})


@dataclass(frozen=True)
class Frame:
    """One frame of a cycle: the values, and optionally a signal sent as all ones (a
    "NaN-equivalent" raw pattern, CRC recomputed)."""

    message: str
    values: dict[str, float]
    all_ones: str | None = None


REGIMES = ["nominal", "mixed", "mixed", "stuck"]
"""How a message behaves over a fuzzed sequence: nominal; each frame drawn anew (nominal,
fuzzed, NaN-equivalent or missing); or stuck at one fuzzed value set (a sensor frozen at an
extreme: persistent input that drives the ECU's state)."""


@st.composite
def cycle_frames(draw, k: int, regimes: dict[str, str], stuck: dict[str, dict]) -> list[Frame]:
    """One cycle's frames (the 10 ms messages twice, radar every 5th cycle with its 8
    object slots), each message by its regime."""
    out = []
    base = nominal(k)
    for name in CONSUMED:
        spec = DB.specs[name]
        if name.startswith("RADAR") and k % 5 != 0:
            continue
        copies = 8 if name == "RADAR_Object" else max(1, round(PERIOD_S / spec.cycle_time_s))
        for i in range(copies):
            regime = regimes[name]
            values = dict(base[name])
            all_ones = None
            if regime == "stuck":
                values = dict(stuck[name])
            elif regime == "mixed":
                mode = draw(st.sampled_from(["nominal"] * 3 + ["fuzz"] * 2 + ["nan", "skip"]))
                if mode == "skip":
                    continue
                if mode == "fuzz":
                    values = draw(fuzzed(name, k))
                elif mode == "nan":
                    signals = [n for n in spec.signals if n not in ("E2E_CRC", "E2E_Counter")]
                    all_ones = draw(st.sampled_from(signals))
            if name == "RADAR_Object" and regime != "mixed":
                values["ObjectIndex"] = i
            out.append(Frame(name, values, all_ones))
    return out


@st.composite
def sequences(draw) -> tuple[int, list[list[Frame]]]:
    """Nominal warm-up cycles (0: the ECU starts in the fuzzed input; 5: engaged), then up to
    12 fuzzed cycles, each message in its regime."""
    warm = draw(st.sampled_from([0, 5]))
    n = draw(st.sampled_from([1, 3, 6, 9, 12]))
    regimes = {name: draw(st.sampled_from(REGIMES)) for name in CONSUMED}
    stuck = {name: draw(fuzzed(name, warm)) for name in CONSUMED if regimes[name] == "stuck"}
    return warm, [draw(cycle_frames(warm + i, regimes, stuck)) for i in range(n)]


# ------------------------------------------------------------------------------ the rig
def _all_ones(frame: can.Message, message: str, signal: str) -> None:
    sig = DB.db.get_message_by_name(message).get_signal_by_name(signal)
    word = int.from_bytes(frame.data, "little") | (((1 << sig.length) - 1) << sig.start)
    data = bytearray(word.to_bytes(8, "little"))
    data[0] = e2e_crc(data, DB.specs[message].data_id)
    frame.data = data


@dataclass
class Outcome:
    """What the ECU did over a run: its frames per cycle and its own counters."""

    statuses: list[list[dict]] = field(default_factory=list)
    steer: list[list[dict]] = field(default_factory=list)
    wheel_torque: list[float | None] = field(default_factory=list)
    """The monitored wheel torque of each cycle whose commands were enabled."""
    diag: list[dict] = field(default_factory=list)
    exceptions: int = 0
    implausible: int = 0
    err: str = ""
    off_map_run: int = 0
    """The LOC_Pose frames at the end that were all off the map."""
    off_map_frames: int = 0
    """Every LOC_Pose frame sent off the map (each must be rejected)."""
    escaped: BaseException | None = None
    monitor: OutputMonitor | None = None


@contextlib.contextmanager
def ecu(config=FAST):
    channel = f"fuzz-{uuid.uuid4().hex[:8]}"
    ecu_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    veh_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    err = io.StringIO()
    app = EcuApp(
        resolve_config(config, lockstep=False), VEHICLE, ROAD, ecu_bus, mode=RunMode.REALTIME,
        planner_mode="inline", log=io.StringIO(), timer=lambda: 0.0, err=err,
    )  # fmt: skip
    try:
        yield app, veh_bus, err
    finally:
        app.planner.close()
        ecu_bus.shutdown()
        veh_bus.shutdown()


def _off_map(values: dict[str, float]) -> bool:
    x, y = values["PosX"], values["PosY"]
    return not OFF_MAP_X[0] <= x <= OFF_MAP_X[1] or abs(y) > OFF_MAP_Y


def drive(warm: int, cycles: list[list[Frame]], config=FAST) -> Outcome:
    """Run the ECU: ``warm`` nominal cycles, then the fuzzed ones; catch nothing but what
    escapes the cycle (recorded in ``escaped``)."""
    out = Outcome()
    listener = FrameParser(DB, accept=["ADAS_Status", "ADAS_SteerCmd", "ADAS_Diag"])
    with ecu(config) as (app, bus, err):
        packer = FramePacker(DB)
        plan = [[Frame(n, v) for n, v in nominal(k).items()] for k in range(warm)] + cycles
        for k, frames in enumerate(plan):
            for f in frames:
                msg = packer.encode(f.message, f.values)
                if f.all_ones is not None:
                    _all_ones(msg, f.message, f.all_ones)
                bus.send(msg)
            for f in frames:
                if f.message == "LOC_Pose":
                    off = f.all_ones is None and _off_map(f.values)
                    out.off_map_run = out.off_map_run + 1 if off else 0
                    out.off_map_frames += off
            try:
                app.cycle(k * PERIOD_S, k, t_start=0.0)
            except Exception as exc:  # noqa: BLE001 - the property under test
                out.escaped = exc
                break
            statuses, steer = [], []
            while (m := bus.recv(0.0)) is not None:
                d = listener.decode(m)
                if d is None:
                    continue
                if d.name == "ADAS_Status":
                    statuses.append(d.values)
                elif d.name == "ADAS_SteerCmd":
                    steer.append(d.values)
                else:
                    out.diag.append(d.values)
            out.statuses.append(statuses)
            out.steer.append(steer)
            enabled = bool(steer) and int(steer[-1]["SteerReqEnable"]) == 1
            last = app.core.last_out
            out.wheel_torque.append(last.wheel_torque_nm if enabled and last else None)
        out.exceptions = app.core.stats.cycle_exceptions
        out.implausible = app.rx.implausible_total
        out.err = err.getvalue()
        out.monitor = app.core.controller.monitor
    return out


def violations(out: Outcome) -> list[str]:
    """Every broken property of a run (empty: the ECU held)."""
    bad = []
    if out.escaped is not None:
        bad.append(f"exception escaped the cycle: {out.escaped!r}")
    if out.exceptions:
        bad.append(f"{out.exceptions} exception(s) caught inside the cycle:\n{out.err}")
    bad += _command_violations(out)
    if out.off_map_run >= CONFIG.supervision.errors_to_invalid and out.statuses:
        st_ = out.statuses[-1][0]
        state, code = ControllerState(int(st_["ControllerState"])), FaultCode(int(st_["FaultCode"]))
        if code == FaultCode.NONE or state in (ControllerState.ACTIVE, ControllerState.DEGRADED):
            bad.append(f"{out.off_map_run} poses off the map, yet {state.name}/{code.name}")
    if out.implausible < out.off_map_frames:
        bad.append(f"{out.off_map_frames} poses off the map, {out.implausible} rejected")
    return bad


def _command_violations(out: Outcome) -> list[str]:
    """One status frame per cycle echoing its step; enabled commands within the monitor's
    limits (angle and its step, wheel torque and its step)."""
    bad = []
    mon = out.monitor
    assert mon is not None
    prev_steer = prev_torque = None
    for k, (statuses, steer) in enumerate(zip(out.statuses, out.steer, strict=True)):
        if len(statuses) != 1 or int(statuses[0]["StepEcho"]) != k & 0xFF:
            bad.append(f"cycle {k}: status frames {statuses} (one, echoing the step, expected)")
        if len(steer) != 1:
            bad.append(f"cycle {k}: {len(steer)} steering frames")
            continue
        if int(steer[0]["SteerReqEnable"]) != 1:
            prev_steer = prev_torque = None
            continue
        a = steer[0]["SteerWheelAngleReq"]
        t = out.wheel_torque[k]
        bad += _limit_violations(k, mon, a, prev_steer, t, prev_torque)
        prev_steer, prev_torque = a, t
    return bad


def _limit_violations(
    k: int,
    mon: OutputMonitor,
    a: float,
    prev_steer: float | None,
    t: float | None,
    prev_torque: float | None,
) -> list[str]:
    bad = []
    if abs(a) > mon.steer_max + STEER_RESOLUTION_RAD:
        bad.append(f"cycle {k}: steering request {math.degrees(a):.2f} deg beyond the limit")
    if prev_steer is not None and abs(a - prev_steer) > mon.steer_step + STEER_RESOLUTION_RAD:
        bad.append(f"cycle {k}: steering step {math.degrees(a - prev_steer):.2f} deg")
    if t is None or not mon.lim.wheel_torque_min_nm <= t <= mon.lim.wheel_torque_max_nm:
        bad.append(f"cycle {k}: wheel torque {t} outside the monitor's range")
    elif prev_torque is not None and not (
        -mon.torque_down - 1e-6 <= t - prev_torque <= mon.torque_up + 1e-6
    ):
        bad.append(f"cycle {k}: wheel torque step {t - prev_torque:.1f} N m")
    return bad


# ------------------------------------------------------------------------------ properties
@fuzz_settings(60)
@given(sequences())
def test_no_frame_crashes_or_stalls_the_cycle(seq):
    warm, cycles = seq
    bad = violations(drive(warm, cycles))
    assert not bad, "\n".join(bad)


@st.composite
def implausible_pose(draw, k: int, jump: bool) -> dict[str, float]:
    """Off the map (beyond either end, or beside the road), or (``jump``, after good poses)
    a jump along the road that no car can make in the time since the last good pose."""
    kind = draw(st.sampled_from(["ahead", "behind", "beside", *(["jump"] if jump else [])]))
    x = 20.0 + 0.4 * k
    y = -1.875
    if kind == "ahead":
        x = draw(st.floats(OFF_MAP_X[1], 8388.6))
    elif kind == "behind":
        x = draw(st.floats(-8388.6, OFF_MAP_X[0]))
    elif kind == "beside":
        y = draw(st.floats(OFF_MAP_Y, 8388.6)) * draw(st.sampled_from([-1.0, 1.0]))
        x = draw(st.floats(-8388.6, 8388.6))
    else:
        x += draw(st.floats(30.0, 400.0)) * draw(st.sampled_from([-1.0, 1.0]))
    return {"PosQuality": 2, "PosX": x, "PosY": y}


WARM_ENGAGED = 40
"""Nominal cycles after which the production calibration has engaged (ACTIVE)."""


START_CYCLES = 15
"""Cycles from start-up after which every other input is valid (10 good frames each)."""


@st.composite
def implausible_runs(draw) -> tuple[bool, list[list[Frame]]]:
    """(engaged, cycles): every input nominal but LOC_Pose, which cannot be true in every
    cycle, either once the ECU is engaged (5 to 9 cycles) or from start-up."""
    engaged = draw(st.booleans())
    warm = WARM_ENGAGED if engaged else 0
    # at least up to the first ADAS_Diag page 6 (RxImplausible) of the run
    page6 = next(i for i in range(len(DIAG_PAGES)) if DIAG_PAGES[(warm + i) % len(DIAG_PAGES)] == 6)
    n = draw(st.integers(max(5, page6 + 1), 9)) if engaged else START_CYCLES
    cycles = []
    for k in range(warm, warm + n):
        frames = [Frame(name, v) for name, v in nominal(k).items() if name != "LOC_Pose"]
        frames.append(Frame("LOC_Pose", draw(implausible_pose(k, jump=engaged))))
        cycles.append(frames)
    return engaged, cycles


def loc_violations(engaged: bool, cycles: list[list[Frame]]) -> list[str]:
    """What is wrong with the ECU's reaction to a run of :func:`implausible_runs`."""
    out = drive(WARM_ENGAGED if engaged else 0, cycles, CONFIG)
    if out.escaped is not None or out.exceptions:
        return [f"exception: {out.escaped!r} / {out.exceptions} caught\n{out.err}"]
    bad = []
    last = out.statuses[-1][0]
    code, state = FaultCode(int(last["FaultCode"])), ControllerState(int(last["ControllerState"]))
    want = ControllerState.SAFE_STOP if engaged else ControllerState.OFF
    if (code, state) != (FaultCode.LOC_IMPLAUSIBLE, want):
        bad.append(f"{state.name}/{code.name} after implausible poses, not {want.name}/"
                   "LOC_IMPLAUSIBLE")  # fmt: skip
    if out.implausible != len(cycles):
        bad.append(f"{out.implausible} implausible frames counted of {len(cycles)}")
    page6 = [d for d in out.diag if int(d["DiagPage"]) == 6]  # once per page rotation
    if not page6 or not 0 < page6[-1]["RxImplausible"] <= out.implausible:
        bad.append(f"ADAS_Diag page 6 does not show the count: {page6[-1:]}")
    return bad


@fuzz_settings(15)
@given(implausible_runs())
def test_an_implausible_pose_faults_with_loc_implausible(run_):
    """E2E-valid, in-range LOC_Pose frames (one per 20 ms cycle) that cannot be true, with
    every other input nominal (production calibration): LOC_IMPLAUSIBLE after the
    supervisor's 5 rejections, SAFE_STOP from ACTIVE; from start-up (never a valid pose) the
    ECU never engages and says why once its other inputs are valid. Each frame counted
    (ADAS_Diag.RxImplausible); never an exception."""
    bad = loc_violations(*run_)
    assert not bad, "\n".join(bad)


def test_an_off_map_pose_at_start_is_rejected_with_its_reason():
    """The frame of issue #23: PosX far beyond the map end, valid CRC and counter, as the
    first pose the ECU ever sees (no previous station to search from)."""
    frames = [Frame(n, v) for n, v in nominal(0).items() if n != "LOC_Pose"]
    frames.append(Frame("LOC_Pose", {"PosQuality": 2, "PosX": 8000.0, "PosY": -1.875}))
    out = drive(0, [frames] * START_CYCLES, CONFIG)
    assert out.escaped is None and out.exceptions == 0
    last = out.statuses[-1][0]
    assert FaultCode(int(last["FaultCode"])) == FaultCode.LOC_IMPLAUSIBLE
    assert ControllerState(int(last["ControllerState"])) == ControllerState.OFF
    assert out.implausible == START_CYCLES


# ------------------------------------------------------------------------------ mutations
MUTANT_SEARCH = settings(
    max_examples=200, phases=[Phase.generate], deadline=None, database=None, derandomize=True
)


def test_the_fuzzer_fails_without_the_plausibility_guard(monkeypatch):
    """Mutation check: with the plausibility check removed (every frame accepted), the
    fuzzer finds runs the ECU gets wrong: it uses off-map or teleported poses as if true
    (stays ACTIVE, no fault code)."""
    monkeypatch.setattr(InputPlausibility, "check", lambda self, name, values, now_s: None)
    found = find(implausible_runs(), lambda r: bool(loc_violations(*r)), settings=MUTANT_SEARCH)
    assert any("not SAFE_STOP/LOC_IMPLAUSIBLE" in v or "not OFF/LOC_IMPLAUSIBLE" in v
               for v in loc_violations(*found))  # fmt: skip


def test_the_fuzzer_fails_without_the_cycle_guard(monkeypatch):
    """Mutation check: an exception inside the cycle (planted in the road projection of
    off-map points, as issue #23's crash, with the plausibility check removed so that such a
    point gets there) is caught and counted (INTERNAL_ERROR) with the cycle's catch-all in
    place (the fuzzer fails: CycleExceptions > 0) and escapes once the catch-all is removed."""
    real = EcuCore.road_pose

    def planted(self, st_):
        if not -100.0 <= st_.x_m <= ROAD.length_m + 100.0 or abs(st_.y_m) > 13.75:
            raise ValueError("heading of a non-finite station")  # what issue #23 saw
        return real(self, st_)

    monkeypatch.setattr(EcuCore, "road_pose", planted)
    monkeypatch.setattr(InputPlausibility, "check", lambda self, name, values, now_s: None)

    def caught(run_):
        out = drive(WARM_ENGAGED if run_[0] else 0, run_[1], CONFIG)
        return out.exceptions > 0 and out.escaped is None and "INTERNAL_ERROR" in out.err

    engaged, cycles = find(implausible_runs(), caught, settings=MUTANT_SEARCH)
    assert any("exception" in v for v in loc_violations(engaged, cycles))
    monkeypatch.setattr(EcuApp, "cycle", EcuApp._cycle)
    assert drive(WARM_ENGAGED if engaged else 0, cycles, CONFIG).escaped is not None


@pytest.mark.parametrize("guarded", [True, False])
def test_a_raising_stage_is_contained_counted_and_reported(guarded, monkeypatch):
    """Unit test of the catch-all: a stage that raises every cycle gives one traceback on
    stderr (not one per cycle), a count per cycle, FAULT / INTERNAL_ERROR in every status
    frame from then on, commands disabled, and the loop runs on (every cycle sends its
    frames). Without the catch-all the exception ends the loop."""

    def boom(self, *args, **kwargs):
        raise ZeroDivisionError("planted")

    monkeypatch.setattr(EcuCore, "_acc_step", boom)
    if not guarded:
        monkeypatch.setattr(EcuApp, "cycle", EcuApp._cycle)
    out = drive(10, [[Frame(n, v) for n, v in nominal(10 + i).items()] for i in range(5)], FAST)
    if not guarded:
        assert isinstance(out.escaped, ZeroDivisionError)
        return
    assert out.escaped is None
    assert out.exceptions == 15
    assert out.err.count("Traceback") == 1 and "ZeroDivisionError: planted" in out.err
    assert len(out.statuses) == 15
    for statuses, steer in zip(out.statuses, out.steer, strict=True):
        assert ControllerState(int(statuses[0]["ControllerState"])) == ControllerState.FAULT
        assert FaultCode(int(statuses[0]["FaultCode"])) == FaultCode.INTERNAL_ERROR
        assert int(steer[0]["SteerReqEnable"]) == 0
    page6 = [d for d in out.diag if int(d["DiagPage"]) == 6]
    # page 6 is sent once per rotation (cycles 6 and 14 of 8 pages): the count of that cycle
    sent = [k + 1 for k in range(15) if DIAG_PAGES[k % len(DIAG_PAGES)] == 6]
    assert [d["CycleExceptions"] for d in page6] == sent
