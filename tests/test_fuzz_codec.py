"""Fuzzing of the frame codec and the ECU's receive layer with garbage frames (issue #9, 5).

Extends ``tests/test_codec.py`` (SI round trip, bit flips, random payloads on known IDs) to
what it leaves out: any arbitration ID (also a 29-bit value flagged standard, as a broken
interface could deliver), DLCs that disagree with the payload, remote, error and CAN FD frames
(with BRS/ESI), up to 64 data bytes, odd time stamps; and the ECU's :class:`ecu.io.rx.RxLayer`
draining a bus full of such frames between good ones. Properties: nothing raises; every frame
is either accepted (values finite and inside their DBC range) or counted exactly once as a
rejection, a spoof or an ignored frame; the counters stay bounded under a flood; a good
stream interleaved with garbage is still accepted frame by frame.

``CAO_FUZZ_EXAMPLES`` (set by ``tools/fuzz.py``) raises the number of examples.
"""

from __future__ import annotations

import math
import uuid

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbc.codec import CanDatabase, FramePacker, FrameParser, Reject, e2e_crc
from ecu.calib.ecu_config import load_ecu_config
from ecu.io.rx import RxLayer
from ecu.safety.supervision import Supervisor
from tests.fuzz_support import fuzz_settings

DB = CanDatabase()
KNOWN_IDS = sorted(DB.by_id)
ECU_RX = [s.name for s in DB.specs.values() if "ADAS_ECU" in s.receivers]
ECU_TX = [s.name for s in DB.messages_sent_by("ADAS_ECU")]


# --------------------------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------------------------
@st.composite
def garbage_frame(draw) -> can.Message:
    """Any frame a bus (or a broken interface) could hand over."""
    extended = draw(st.booleans())
    fid = draw(
        st.sampled_from(KNOWN_IDS)
        | st.integers(0, 0x7FF)
        | st.integers(0, 0x1FFFFFFF)  # also flagged standard: check=False lets it through
    )
    fd = draw(st.booleans())
    remote = not fd and draw(st.integers(0, 9)) == 0
    error = draw(st.integers(0, 9)) == 0
    if remote:
        data = b""
    elif draw(st.booleans()) and fid in DB.by_id:
        # a plausible payload with a valid CRC, so the later checks are reached
        payload = bytearray(draw(st.binary(min_size=8, max_size=8)))
        payload[0] = e2e_crc(payload, DB.by_id[fid].data_id)
        data = bytes(payload)
    else:
        data = draw(st.binary(max_size=64 if fd else 8))
    dlc = draw(st.sampled_from([len(data), len(data), draw(st.integers(0, 15))]))
    stamp = draw(st.floats(0, 1e10) | st.sampled_from([0.0, math.nan, math.inf, -1.0]))
    return can.Message(
        arbitration_id=fid,
        is_extended_id=extended,
        is_remote_frame=remote,
        is_error_frame=error,
        is_fd=fd,
        bitrate_switch=fd and draw(st.booleans()),
        error_state_indicator=fd and draw(st.booleans()),
        data=data,
        dlc=dlc,
        timestamp=stamp,
        check=False,
    )


def _counted(parser: FrameParser) -> int:
    return sum(
        sum(c.values()) for c in (parser.rejected, parser.spoofed, parser.ignored, parser.accepted)
    )


def _in_range(name: str, values: dict[str, float]) -> None:
    spec = DB.specs[name]
    for k, v in values.items():
        s = spec.signals[k]
        tol = s.resolution * s.si_factor
        assert math.isfinite(v), (name, k, v)
        assert s.minimum * s.si_factor - tol <= v <= s.maximum * s.si_factor + tol, (name, k, v)


# --------------------------------------------------------------------------------------------
# FrameParser
# --------------------------------------------------------------------------------------------
@fuzz_settings(300)
@given(st.lists(garbage_frame(), min_size=1, max_size=20), st.booleans())
def test_any_frame_is_accepted_in_range_or_counted_once(frames, as_ecu):
    parser = FrameParser(DB, accept=ECU_RX, sent_by_self=ECU_TX) if as_ecu else FrameParser(DB)
    for i, frame in enumerate(frames, start=1):
        out = parser.decode(frame)
        assert _counted(parser) == i
        if out is None:
            continue
        assert out.name in DB.specs and frame.arbitration_id == DB.specs[out.name].frame_id
        assert not (frame.is_remote_frame or frame.is_error_frame or frame.is_extended_id)
        assert len(frame.data) == frame.dlc == 8
        _in_range(out.name, out.values)


@fuzz_settings(80)
@given(
    st.sampled_from([s for s in DB.specs if s in ECU_RX]),
    st.lists(garbage_frame(), max_size=6),
    st.integers(3, 12),
)
def test_a_good_stream_survives_interleaved_garbage(name, garbage, n_good):
    """Garbage of other IDs between the good frames of one message never costs a good frame
    (garbage on the message's own ID may rightly break its counter sequence)."""
    fid = DB.specs[name].frame_id
    garbage = [g for g in garbage if g.arbitration_id != fid]
    packer = FramePacker(DB)
    parser = FrameParser(DB, accept=ECU_RX, sent_by_self=ECU_TX)
    accepted = 0
    for _ in range(n_good):
        for g in garbage:
            parser.decode(g)
        values = {"ObjectIndex": 0} if DB.specs[name].multiplexer else {}
        accepted += parser.decode(packer.encode(name, values)) is not None
    assert accepted == n_good
    assert parser.accepted[name] == n_good


def test_a_flood_of_ids_keeps_the_counters_bounded():
    """29-bit values flagged standard (a broken interface) and random extended IDs: the
    rejection table must not grow with every new ID."""
    parser = FrameParser(DB, accept=ECU_RX, sent_by_self=ECU_TX)
    for i in range(20_000):
        fid = (i * 2654435761) % 0x20000000
        parser.decode(can.Message(arbitration_id=fid, is_extended_id=bool(i & 1), data=b"",
                                  check=False))  # fmt: skip
    assert sum(parser.rejected.values()) + sum(parser.ignored.values()) == 20_000
    assert len(parser.rejected) <= 2048 + 1 + len(DB.specs) * len(Reject), len(parser.rejected)


@pytest.mark.parametrize(
    ("kw", "reason"),
    [
        ({"is_remote_frame": True, "data": b"", "dlc": 8}, Reject.MALFORMED),
        ({"is_error_frame": True}, Reject.MALFORMED),
        ({"dlc": 15}, Reject.LENGTH),
        ({"data": bytes(12), "dlc": 12, "is_fd": True}, Reject.LENGTH),
        ({"data": bytes(7), "dlc": 8}, Reject.LENGTH),
    ],
)
def test_odd_frames_of_a_known_id_are_rejected_with_their_reason(kw, reason):
    good = FramePacker(DB).encode("IMU_Data", {})
    args = {"arbitration_id": good.arbitration_id, "data": good.data, "is_extended_id": False}
    parser = FrameParser(DB)
    assert parser.decode(can.Message(**{**args, **kw}, check=False)) is None
    assert parser.last_reject == ("IMU_Data", reason)


# --------------------------------------------------------------------------------------------
# RxLayer (the ECU's receive task)
# --------------------------------------------------------------------------------------------
class _Rig:
    def __init__(self) -> None:
        channel = f"fuzz-rx-{uuid.uuid4().hex[:8]}"
        self.ecu_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.node_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        cfg = load_ecu_config()
        consumed = {n: DB.specs[n].cycle_time_s for n in ECU_RX}
        self.rx = RxLayer(self.ecu_bus, DB, Supervisor(cfg.supervision, consumed))
        self.packer = FramePacker(DB)

    def close(self) -> None:
        self.ecu_bus.shutdown()
        self.node_bus.shutdown()


@pytest.fixture(scope="module")
def rig():
    r = _Rig()
    yield r
    r.close()


def _fresh_rx(rig: _Rig) -> RxLayer:
    cfg = load_ecu_config()
    consumed = {n: DB.specs[n].cycle_time_s for n in ECU_RX}
    rig.rx = RxLayer(rig.ecu_bus, DB, Supervisor(cfg.supervision, consumed))
    return rig.rx


@fuzz_settings(50)
@given(
    st.lists(
        garbage_frame()
        | st.sampled_from(["IMU_Data", "RADAR_Header", "RADAR_Object", "LOC_Pose", "SIM_Sync"]),
        max_size=40,
    ),
    st.integers(1, 50),
)
def test_rx_drain_never_raises_and_keeps_only_checked_values(rig, items, max_frames):
    rx = _fresh_rx(rig)
    sent = 0
    for it in items:
        if isinstance(it, str):
            values = {"ObjectIndex": sent % 8, "Valid": 1, "TrackId": 7, "Range": 30.0}
            it = rig.packer.encode(it, values if it == "RADAR_Object" else {})
        rig.node_bus.send(it)
        sent += 1
    t = 0.0
    drained = 0
    while drained < sent:  # several cycles, as the 20 ms task would
        n = rx.drain(now_s=t, max_frames=max_frames)
        assert 0 < n <= max_frames
        drained += n
        t += 0.02
        rx.supervisor.update(t, standstill=False)
    assert rx.drain(now_s=t) == 0
    assert rx.frames == sent == _counted(rx.parser)
    for name, values in rx.latest.items():
        _in_range(name, values)
    for tr in rx.radar_tracks:
        assert all(math.isfinite(v) for v in (tr.range_m, tr.lateral_offset_m, tr.rel_speed_mps))
        assert 0 <= tr.track_id <= 255
    assert rx.sync_step is None or isinstance(rx.sync_step, int)
