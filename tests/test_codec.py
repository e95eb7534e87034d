"""Codec: SI round trips, E2E protection, and rejection of every kind of bad frame."""

from __future__ import annotations

import math

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbc.codec import E2E_ERRORS, CanDatabase, FramePacker, FrameParser, Reject, e2e_crc

DB = CanDatabase()
NAMES = sorted(DB.specs)


def _signal_values(draw, name: str) -> dict[str, float]:
    spec = DB.specs[name]
    msg = DB.db.get_message_by_name(name)
    values: dict[str, float] = {}
    mux_val = None
    if spec.multiplexer:
        mux_sig = msg.get_signal_by_name(spec.multiplexer)
        choices = sorted({i for s in msg.signals for i in (s.multiplexer_ids or [])})
        mux_val = draw(st.sampled_from(choices))
        values[mux_sig.name] = mux_val
    for sig in msg.signals:
        if sig.name.startswith("E2E_") or sig.name == spec.multiplexer:
            continue
        if sig.multiplexer_ids and mux_val not in sig.multiplexer_ids:
            continue
        s = spec.signals[sig.name]
        if s.is_enum:
            values[sig.name] = draw(st.sampled_from(sorted(sig.choices or {})))
            continue
        lo, hi = s.minimum * s.si_factor, s.maximum * s.si_factor
        values[sig.name] = draw(st.floats(lo, hi, allow_nan=False))
    return values


@st.composite
def message_values(draw):
    name = draw(st.sampled_from(NAMES))
    return name, _signal_values(draw, name)


@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(message_values())
def test_encode_decode_round_trip_within_resolution(nv):
    name, values = nv
    packer = FramePacker(DB)
    parser = FrameParser(DB)
    frame = packer.encode(name, values)
    assert len(frame.data) == 8 and frame.arbitration_id == DB.specs[name].frame_id
    decoded = parser.decode(frame)
    assert decoded is not None, parser.rejected
    assert decoded.name == name
    for k, v in values.items():
        s = DB.specs[name].signals[k]
        tol = 0.5 * s.resolution * s.si_factor * (1 + 1e-9) + 1e-12
        assert math.isclose(decoded.values[k], v, abs_tol=tol), (k, v, decoded.values[k])
    assert not packer.saturated


@st.composite
def protected_frame_and_bit(draw):
    name, values = draw(message_values())
    return name, values, draw(st.integers(0, 63))


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(protected_frame_and_bit())
def test_every_single_bit_flip_is_detected(nfb):
    name, values, bit = nfb
    frame = FramePacker(DB).encode(name, values)
    data = bytearray(frame.data)
    data[bit // 8] ^= 1 << (bit % 8)
    corrupt = can.Message(
        arbitration_id=frame.arbitration_id, data=bytes(data), is_extended_id=False
    )
    parser = FrameParser(DB)
    assert parser.decode(corrupt) is None
    assert sum(parser.rejected.values()) == 1
    assert parser.reject_totals()[Reject.CRC] == 1


def test_every_single_bit_flip_exhaustive_for_each_message():
    packer = FramePacker(DB)
    for name in NAMES:
        frame = packer.encode(name, {})
        for bit in range(64):
            data = bytearray(frame.data)
            data[bit // 8] ^= 1 << (bit % 8)
            assert data[0] != e2e_crc(data, DB.specs[name].data_id), (name, bit)


@settings(max_examples=2000)
@given(
    st.integers(0, 0x7FF) | st.sampled_from(sorted(DB.by_id)),
    st.binary(min_size=0, max_size=8),
    st.booleans(),
)
def test_random_bytes_never_raise(frame_id, data, extended):
    parser = FrameParser(DB)
    frame = can.Message(arbitration_id=frame_id, data=data, is_extended_id=extended)
    out = parser.decode(frame)
    if out is None:
        counted = (parser.rejected, parser.spoofed, parser.ignored)
        assert sum(sum(c.values()) for c in counted) == 1


@settings(max_examples=300)
@given(st.sampled_from(sorted(DB.by_id)), st.binary(min_size=7, max_size=7))
def test_random_payload_with_valid_crc_never_raises(frame_id, body):
    """Even a frame that passes the CRC (a buggy sender) is range-checked, never raises."""
    spec = DB.by_id[frame_id]
    data = bytearray(b"\0" + body)
    data[0] = e2e_crc(data, spec.data_id)
    parser = FrameParser(DB)
    out = parser.decode(
        can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=False)
    )
    if out is not None:
        for k, v in out.values.items():
            s = spec.signals[k]
            lo = s.minimum * s.si_factor
            hi = s.maximum * s.si_factor
            assert lo - s.resolution * s.si_factor <= v <= hi + s.resolution * s.si_factor


def _stream(name: str, n: int, **values):
    packer = FramePacker(DB)
    return [packer.encode(name, values) for _ in range(n)]


def test_counter_increments_and_wraps():
    frames = _stream("IMU_Data", 40)
    counters = [f.data[1] & 0x0F for f in frames]
    assert counters == [i % 16 for i in range(40)]
    parser = FrameParser(DB)
    assert all(parser.decode(f) is not None for f in frames)
    assert parser.accepted["IMU_Data"] == 40 and not parser.rejected


def test_repeated_counter_rejected():
    f = _stream("IMU_Data", 2)
    parser = FrameParser(DB)
    assert parser.decode(f[0]) is not None
    assert parser.decode(f[0]) is None
    assert parser.rejected[("IMU_Data", Reject.COUNTER)] == 1
    assert parser.decode(f[1]) is not None  # the stream goes on


def test_skipped_counter_rejected_then_resynchronised():
    f = _stream("IMU_Data", 5)
    parser = FrameParser(DB)
    assert parser.decode(f[0]) is not None
    assert parser.decode(f[2]) is None  # f[1] lost: skip detected
    assert parser.rejected[("IMU_Data", Reject.COUNTER)] == 1
    assert parser.decode(f[3]) is not None
    assert parser.decode(f[4]) is not None


def test_resync_after_timeout_accepts_next_frame():
    f = _stream("IMU_Data", 10)
    parser = FrameParser(DB)
    parser.decode(f[0])
    parser.resync("IMU_Data")
    assert parser.decode(f[7]) is not None


def test_wrong_length_rejected():
    frame = _stream("IMU_Data", 1)[0]
    short = can.Message(
        arbitration_id=frame.arbitration_id, data=frame.data[:7], is_extended_id=False
    )
    parser = FrameParser(DB)
    assert parser.decode(short) is None
    assert parser.rejected[("IMU_Data", Reject.LENGTH)] == 1


def test_can_fd_frame_on_a_classic_id_rejected_as_malformed():
    """Every DBC message is classic CAN: an FD frame of the right length, right CRC and next
    counter on its ID is no frame of that message (``canlog decode`` flags it "CAN FD frame")."""
    f = _stream("IMU_Data", 3)
    parser = FrameParser(DB)
    assert parser.decode(f[0]) is not None
    fd = can.Message(
        arbitration_id=f[1].arbitration_id, data=f[1].data, is_extended_id=False, is_fd=True
    )
    assert parser.decode(fd) is None
    assert parser.last_reject == ("IMU_Data", Reject.MALFORMED)
    assert parser.rejected[("IMU_Data", Reject.MALFORMED)] == 1
    # rejected before the counter check: the classic frame with that counter still passes
    assert parser.decode(f[1]) is not None and parser.decode(f[2]) is not None


def test_one_rule_of_what_is_an_e2e_error():
    """canlog e2e and the HIL report count the same rejections: every one but an unknown ID."""
    assert E2E_ERRORS == set(Reject) - {Reject.UNKNOWN_ID}
    assert [r for r in Reject if r.is_e2e_error] == [r for r in Reject if r in E2E_ERRORS]
    assert not Reject.UNKNOWN_ID.is_e2e_error and Reject.MALFORMED.is_e2e_error


def test_unknown_ids_rejected_and_unconsumed_ids_ignored():
    parser = FrameParser(DB, accept=["IMU_Data"])
    assert (
        parser.decode(can.Message(arbitration_id=0x7AB, data=bytes(8), is_extended_id=False))
        is None
    )
    assert parser.decode(_stream("LOC_Pose", 1)[0]) is None
    assert parser.reject_totals()[Reject.UNKNOWN_ID] == 1
    assert parser.ignored["LOC_Pose"] == 1


def test_out_of_range_value_rejected():
    """A raw value inside the bit field but outside the DBC min/max (a 'NaN-equivalent')."""
    spec = DB.specs["EPS_Status"]
    msg = DB.db.get_message_by_name("EPS_Status")
    data = bytearray(msg.encode({"E2E_CRC": 0, "E2E_Counter": 0, "EpsActive": 1, "EpsFault": 0,
                                 "SteerWheelAngle": 0, "SteerWheelRate": 0}))  # fmt: skip
    sig = msg.get_signal_by_name("SteerWheelAngle")
    raw = 2 ** (sig.length - 1) - 1  # 655.35 deg: inside 17 bits, beyond the 500 deg maximum
    word = int.from_bytes(data, "little")
    word &= ~(((1 << sig.length) - 1) << sig.start)
    word |= raw << sig.start
    data = bytearray(word.to_bytes(8, "little"))
    data[0] = e2e_crc(data, spec.data_id)
    parser = FrameParser(DB)
    frame = can.Message(arbitration_id=spec.frame_id, data=bytes(data), is_extended_id=False)
    assert parser.decode(frame) is None
    assert parser.rejected[("EPS_Status", Reject.RANGE)] == 1


def test_bad_multiplexer_value_rejected():
    spec = DB.specs["RADAR_Object"]
    data = bytearray(8)
    data[1] = 0x0F << 4 | 0  # ObjectIndex 15: no such slot
    data[0] = e2e_crc(data, spec.data_id)
    parser = FrameParser(DB)
    frame = can.Message(arbitration_id=spec.frame_id, data=bytes(data), is_extended_id=False)
    assert parser.decode(frame) is None
    assert sum(parser.rejected.values()) == 1


def test_si_conversion_at_the_edge():
    packer = FramePacker(DB)
    frame = packer.encode("ADAS_SteerCmd", {"SteerWheelAngleReq": math.radians(90.0)})
    name, raw = DB.decode_si(frame.arbitration_id, frame.data)
    phys = DB.db.get_message_by_name("ADAS_SteerCmd").decode(frame.data)
    assert phys["SteerWheelAngleReq"] == pytest.approx(90.0)  # DBC unit: deg
    assert raw["SteerWheelAngleReq"] == pytest.approx(math.pi / 2, abs=1e-4)  # SI: rad
    f2 = packer.encode(
        "PCM_Powertrain", {"EngineSpeed": 2000 * 2 * math.pi / 60, "ThrottlePos": 0.5}
    )
    d = FrameParser(DB).decode(f2)
    assert d.values["EngineSpeed"] == pytest.approx(2000 * 2 * math.pi / 60, rel=1e-3)
    assert d.values["ThrottlePos"] == pytest.approx(0.5)


def test_encode_saturates_and_counts():
    packer = FramePacker(DB)
    frame = packer.encode("ADAS_SteerCmd", {"SteerWheelAngleReq": 100.0})  # 5730 deg
    d = FrameParser(DB).decode(frame)
    assert d.values["SteerWheelAngleReq"] == pytest.approx(math.radians(500.0))
    frame = packer.encode("ADAS_SteerCmd", {"SteerWheelAngleReq": float("nan")})
    assert FrameParser(DB).decode(frame).values["SteerWheelAngleReq"] == 0.0
    assert packer.saturated["ADAS_SteerCmd.SteerWheelAngleReq"] == 2


def test_spoofed_own_id_counted_not_decoded():
    ecu_tx = [s.name for s in DB.messages_sent_by("ADAS_ECU")]
    parser = FrameParser(DB, accept=["IMU_Data"], sent_by_self=ecu_tx)
    spoof = FramePacker(DB).encode("ADAS_SteerCmd", {"SteerWheelAngleReq": 0.5})
    assert parser.decode(spoof) is None
    assert parser.spoofed["ADAS_SteerCmd"] == 1
