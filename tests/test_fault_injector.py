"""The fault injector: the plant's transmit-path layer, the scenario schema, the injector node
and the log-only fault KPIs."""

from __future__ import annotations

import json

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc.busload import BITRATE_BPS, bus_load, worst_case_frame_bits
from dbc.codec import CanDatabase, FramePacker, FrameParser, Reject
from ecu.calib.loader import ConfigError, from_mapping
from hil_tests import kpi
from hil_tests.checks import parse_sections
from hil_tests.faults_schema import InjectorSection, bench_faults
from hil_tests.injector import Injector, flood_frame, flood_rate_fps
from hil_tests.kpi import RunLog, Series
from hil_tests.runner import frame_accounting
from plant_sim.faults import FaultsSection, FrameFault, FrameFaultLayer

DB = CanDatabase()


def fault(**kw) -> FrameFault:
    return from_mapping(FrameFault, kw, "faults.frames[0]")


def frames_of(name: str, n: int, values: dict | None = None) -> list[can.Message]:
    packer = FramePacker(DB)
    base = {"WheelSpeedFL": 50.0, "WheelSpeedFR": 50.0, "WheelSpeedRL": 50.0, "WheelSpeedRR": 50.0}
    return [packer.encode(name, values if values is not None else base) for _ in range(n)]


def run_layer(layer: FrameFaultLayer, frames: list[can.Message], dt_s: float = 0.01):
    out = []
    for k, f in enumerate(frames):
        t = k * dt_s
        out += layer.release(t)
        out += layer.transmit(f, t)
    out += layer.release(len(frames) * dt_s + 10.0)
    return out


def counters(frames: list[can.Message]) -> list[int]:
    return [f.data[1] & 0x0F for f in frames]


# ---------------------------------------------------------------------- the layer
def test_drop_every_third_frame_from_onset():
    layer = FrameFaultLayer([fault(kind="drop", messages=["ESP_WheelSpeeds"], from_s=0.05,
                                   every_nth=3)])  # fmt: skip
    out = run_layer(layer, frames_of("ESP_WheelSpeeds", 11))
    # frames 0-4 before the onset pass; from 5 on, one in three is dropped (5, 8)
    assert counters(out) == [0, 1, 2, 3, 4, 6, 7, 9, 10]
    assert layer.stats["drop"] == 2


def test_silence_window_then_recovery():
    layer = FrameFaultLayer([fault(kind="silence", messages=["ESP_WheelSpeeds"], from_s=0.02,
                                   until_s=0.05)])  # fmt: skip
    assert counters(run_layer(layer, frames_of("ESP_WheelSpeeds", 7))) == [0, 1, 5, 6]


def test_other_messages_pass_untouched():
    layer = FrameFaultLayer([fault(kind="silence", messages=["IMU_Data"])])
    frames = frames_of("ESP_WheelSpeeds", 5)
    assert run_layer(layer, frames) == frames


def test_duplicate_repeats_the_counter_and_the_parser_rejects_it():
    layer = FrameFaultLayer([fault(kind="duplicate", messages=["ESP_WheelSpeeds"])])
    out = run_layer(layer, frames_of("ESP_WheelSpeeds", 4))
    assert counters(out) == [0, 0, 1, 1, 2, 2, 3, 3]
    parser = FrameParser(DB)
    accepted = [parser.decode(f) is not None for f in out]
    assert accepted == [True, False] * 4
    assert parser.reject_totals()[Reject.COUNTER] == 4


def test_reorder_swaps_pairs():
    layer = FrameFaultLayer([fault(kind="reorder", messages=["ESP_WheelSpeeds"])])
    out = run_layer(layer, frames_of("ESP_WheelSpeeds", 6))
    assert counters(out) == [1, 0, 3, 2, 5, 4]


def test_delay_keeps_order_and_releases_at_due_time():
    layer = FrameFaultLayer([fault(kind="delay", messages=["ESP_WheelSpeeds"], from_s=0.0,
                                   until_s=0.1, delay_s=0.03)])  # fmt: skip
    frames = frames_of("ESP_WheelSpeeds", 20)
    times: list[tuple[float, int]] = []
    for k, f in enumerate(frames):
        t = k * 0.01
        for g in layer.release(t) + layer.transmit(f, t):
            times.append((t, g.data[1] & 0x0F))
    assert [c for _, c in times] == list(range(16)) + [0, 1, 2, 3]  # order kept, none lost
    first = dict((c, t) for t, c in times[:3])
    assert first[0] == pytest.approx(0.03)  # the first frame waited its 30 ms


def test_bit_flip_breaks_the_crc():
    layer = FrameFaultLayer([fault(kind="bit_flip", messages=["ESP_WheelSpeeds"], bits=[20])])
    out = run_layer(layer, frames_of("ESP_WheelSpeeds", 3))
    parser = FrameParser(DB)
    assert all(parser.decode(f) is None for f in out)
    assert parser.reject_totals()[Reject.CRC] == 3


def test_wrong_dlc_is_a_length_rejection():
    layer = FrameFaultLayer([fault(kind="wrong_dlc", messages=["ESP_WheelSpeeds"], dlc=6)])
    out = run_layer(layer, frames_of("ESP_WheelSpeeds", 2))
    assert [len(f.data) for f in out] == [6, 6] and [f.dlc for f in out] == [6, 6]
    parser = FrameParser(DB)
    assert all(parser.decode(f) is None for f in out)
    assert parser.reject_totals()[Reject.LENGTH] == 2


@pytest.mark.parametrize(
    ("message", "signal", "spec"),
    [
        ("ESP_WheelSpeeds", "WheelSpeedFL", {"raw": "all_ones"}),  # 245.76 rad/s > max
        ("EPS_Status", "SteerWheelAngle", {"physical": 600.0}),  # +-500 deg
        ("LOC_Motion", "Heading", {"physical": 3.2}),  # +-pi
    ],
)
def test_raw_value_passes_e2e_and_fails_the_range_check(message, signal, spec):
    layer = FrameFaultLayer([fault(kind="raw_value", messages=[message], signal=signal, **spec)])
    out = run_layer(layer, frames_of(message, 3, values={}))
    parser = FrameParser(DB)
    assert all(parser.decode(f) is None for f in out)
    assert parser.reject_totals() == {Reject.RANGE: 3}  # CRC and counter are right


@settings(max_examples=60, deadline=None)
@given(value=st.integers(min_value=-(1 << 16), max_value=(1 << 16) - 1))
def test_raw_value_writes_exactly_the_signal_bits(value):
    """Any raw value lands in the signal (read back by cantools), nothing else changes."""
    layer = FrameFaultLayer([fault(kind="raw_value", messages=["EPS_Status"],
                                   signal="SteerWheelAngle", raw=value)])  # fmt: skip
    src = FramePacker(DB).encode("EPS_Status", {"SteerWheelRate": 0.3, "EpsActive": 1})
    (out,) = layer.transmit(src, 0.0)
    msg = DB.db.get_message_by_name("EPS_Status")
    a = msg.decode(bytes(src.data), scaling=False)
    b = msg.decode(bytes(out.data), scaling=False)
    assert b["SteerWheelAngle"] == value
    for k in a:
        if k not in ("SteerWheelAngle", "E2E_CRC"):
            assert a[k] == b[k], k


# ---------------------------------------------------------------------- schema
@pytest.mark.parametrize(
    ("section", "where"),
    [
        ({"frames": [{"kind": "drop", "messages": ["NoSuchMsg"]}]}, "faults.frames[0].messages[0]"),
        ({"frames": [{"kind": "drop", "messages": ["ADAS_SteerCmd"]}]}, "messages[0]"),
        ({"frames": [{"kind": "drop", "messages": ["SIM_Sync"]}]}, "messages[0]"),
        ({"frames": [{"kind": "delay", "messages": ["IMU_Data"]}]}, "faults.frames[0].delay_s"),
        ({"frames": [{"kind": "drop", "messages": ["IMU_Data"], "dlc": 3}]}, "dlc"),
        (
            {
                "frames": [
                    {"kind": "raw_value", "messages": ["IMU_Data"], "signal": "Nope", "raw": 1}
                ]
            },
            "signal",
        ),  # fmt: skip
        (
            {
                "frames": [
                    {
                        "kind": "raw_value",
                        "messages": ["EPS_Status"],
                        "signal": "SteerWheelAngle",
                        "physical": 5000.0,
                    }
                ]
            },
            "physical",
        ),  # fmt: skip
        (
            {"frames": [{"kind": "drop", "messages": ["IMU_Data"], "from_s": 3, "until_s": 2}]},
            "until_s",
        ),  # fmt: skip
        ({"frames": [{"kind": "teleport", "messages": ["IMU_Data"]}]}, "kind"),
        ({"process": [{"kind": "stall", "at_s": 1, "duration_s": 0.1}]}, "faults.mode"),
        (
            {
                "mode": "lockstep",
                "injector": {"floods": [{"kind": "unknown_ids", "from_s": 1, "until_s": 2}]},
            },
            "faults.mode",
        ),  # fmt: skip
        ({"injector": {"spoof": [{"messages": ["IMU_Data"], "from_s": 1}]}}, "messages[0]"),
    ],
)
def test_schema_errors_name_the_field(section, where):
    with pytest.raises(ConfigError) as exc:  # the plant's part at load, then the bench's
        bench_faults(from_mapping(FaultsSection, section, "faults"))
    assert where in str(exc.value)


def test_checks_schema_rejects_unknown_states_and_counters():
    with pytest.raises(ConfigError, match="required_controller_states"):
        parse_sections({}, {"required_controller_states": ["PANIC"]})
    with pytest.raises(ConfigError, match="diag_counters"):
        parse_sections({}, {"diag_counters": {"NoCounter": {"min": 1}}})
    with pytest.raises(ConfigError, match=r"reactions\[0\].fault_code"):
        parse_sections({}, {"reactions": [{"onset_s": 1, "within_s": 1, "fault_code": "X"}]})


# ---------------------------------------------------------------------- the injector node
def test_flood_fills_the_free_capacity_with_ids_outside_the_dbc():
    load, _ = bus_load(DB)
    spec = from_mapping(InjectorSection, {"floods": [{"kind": "unknown_ids", "from_s": 0,
                                                      "until_s": 1}]}).floods[0]  # fmt: skip
    rate = flood_rate_fps(DB, spec)
    total = load + rate * worst_case_frame_bits(8) / BITRATE_BPS
    assert total == pytest.approx(1.0)
    for kind in ("unknown_ids", "high_priority"):
        ids = {flood_frame(kind, i).arbitration_id for i in range(600)}
        assert not ids & set(DB.by_id)
    assert max(flood_frame("high_priority", i).arbitration_id for i in range(40)) < min(DB.by_id)


def _sync(step: int) -> can.Message:
    return FramePacker(DB).encode("SIM_Sync", {"Mode": 1, "Step": step})


def test_spoof_is_paced_on_simulated_time_and_counted():
    sec = from_mapping(InjectorSection, {"spoof": [{"messages": ["ADAS_SteerCmd"], "from_s": 0.1,
                                                    "period_s": 0.04}]})  # fmt: skip
    with can.Bus(interface="virtual", channel="inj_test", receive_own_messages=False) as inj_bus, \
            can.Bus(interface="virtual", channel="inj_test") as other:  # fmt: skip
        inj = Injector(sec, inj_bus, DB)
        packer = FramePacker(DB)
        for step in range(20):  # 0 .. 0.38 s of simulated time
            other.send(packer.encode("SIM_Sync", {"Mode": 1, "Step": step}))
            inj._listen()
            inj._spoofs(inj.sim_time_s)
        got = []
        while (m := other.recv(timeout=0.0)) is not None:
            got.append(m)
    ecu_parser = FrameParser(DB, accept=[], sent_by_self=["ADAS_SteerCmd"])
    for m in got:
        ecu_parser.decode(m)
    # from 0.10 s every 40 ms up to 0.38 s: 0.10, 0.14, ..., 0.38 -> 8 frames
    assert inj.report()["frames_sent"] == 8 == sum(ecu_parser.spoofed.values())
    assert json.loads(json.dumps(inj.report()))["by_kind"] == {"spoof_ADAS_SteerCmd": 8}


# ---------------------------------------------------------------------- log-only fault KPIs
def _run(**series: Series) -> RunLog:
    from collections import Counter

    return RunLog(dict(series), {}, Counter(), {}, [], 0)


def test_steer_kpis_see_a_jump_at_engagement_and_between_cycles():
    t = np.arange(8) * 0.02
    cmd = Series(t, {"SteerWheelAngleReq": np.array([0, 0, 0.5, 0.5, 0.52, 0.80, 0.81, 0.81]),
                     "SteerReqEnable": np.array([1, 1, 0, 0, 1, 1, 1, 1])})  # fmt: skip
    eps = Series(t, {"SteerWheelAngle": np.full(8, 0.5)})
    k = kpi.steer_command_kpis(_run(ADAS_SteerCmd=cmd, EPS_Status=eps))
    assert k["engage_steer_jump_rad"] == pytest.approx(0.5)  # first frame (enabled at 0 vs 0.5)
    assert k["max_steer_cmd_step_rad"] == pytest.approx(0.28)
    assert k["max_abs_steer_cmd_rad"] == pytest.approx(0.81)


def test_status_burst_and_silence_onset():
    t = np.concatenate((np.arange(10) * 0.02, 0.5 + np.array([0, 0.004, 0.008, 0.02])))
    status = Series(t, {"ControllerState": np.ones(t.size), "FaultCode": np.zeros(t.size)})
    run = _run(ADAS_Status=status)
    assert kpi.max_status_frames_per_cycle(run, 0.02) == 3
    assert kpi.ecu_silence_onset(run, 0.05) == pytest.approx(0.18)
    assert np.isnan(kpi.ecu_silence_onset(run, 0.45))
    assert kpi.first_status_time(run, 0.0, states=[1], fault_code=0) == 0.0
    assert np.isnan(kpi.first_status_time(run, 0.0, fault_code=9))


def test_the_plant_timeout_runs_from_the_ecus_last_commands():
    """Stopped between its commands and its status frame of one cycle, the ECU's last commands
    come a cycle after its last status: the plant's command timeout runs from them (a run
    of fault_ecu_stall measured 158 ms from the status frame, 138 ms from the commands)."""
    cycles = np.arange(9) * 0.02
    late = 0.5 + np.array([0.0, 0.02])  # the ECU running again
    status_t = np.concatenate((cycles[:8], late))  # no status frame in the 9th cycle
    steer_t = np.concatenate((cycles + 0.001, late))
    torque_t = np.concatenate((cycles + 0.002, late))
    run = _run(
        ADAS_Status=Series(status_t, {"ControllerState": np.ones(status_t.size)}),
        ADAS_SteerCmd=Series(steer_t, {"SteerReqEnable": np.ones(steer_t.size)}),
        ADAS_TorqueCmd=Series(torque_t, {"TorqueReqEnable": np.ones(torque_t.size)}),
    )
    assert kpi.ecu_silence_onset(run, 0.0) == pytest.approx(0.14)  # the last status frame
    assert kpi.ecu_command_silence_onset(run, 0.0) == pytest.approx(0.161)  # the last steering


def test_frame_accounting_compares_senders_with_the_log(tmp_path):
    (tmp_path / "logger-stats.json").write_text(
        json.dumps({"frames": 30, "kernel_drops": 0, "undecodable": 0})
    )
    (tmp_path / "plant.out").write_text('noise\n{"plant": "done", "frames_sent": 20}\n')
    (tmp_path / "ecu.out").write_text('{"event": "stop"}\n{"event": "frames_sent", "count": 10}\n')
    acc = frame_accounting(tmp_path, {"plant": None, "ecu": None}, None)
    assert acc is not None and acc["complete"] and acc["sent"] == 30
    (tmp_path / "logger-stats.json").write_text(
        json.dumps({"frames": 30, "kernel_drops": 2, "undecodable": 0})
    )
    acc = frame_accounting(tmp_path, {"plant": None, "ecu": None}, None)
    assert acc is not None and not acc["complete"]  # a drop the logger reported fails it
