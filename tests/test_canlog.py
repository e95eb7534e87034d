"""canlog and dbc.log (reader, decode, stats, e2e, series, synth): reader (can-utils variants,
fuzz), stats, E2E scan, plot, convert."""

from __future__ import annotations

import bz2
import gzip
import io
import json
import lzma
import math
import os
import sys
from collections.abc import Callable
from datetime import datetime
from importlib.metadata import EntryPoint, entry_points

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbc.bus.logger import format_candump_line
from dbc.busload import _crc15, bus_load, frame_bits_exact, worst_case_frame_bits
from dbc.codec import FramePacker, Reject, e2e_crc
from dbc.log import canlog
from dbc.log.decode import decode_frame, decode_lines
from dbc.log.e2e import UNTRACKED_LABEL, E2EScanner
from dbc.log.reader import (
    EmptyLogError,
    LogFrame,
    LogLineError,
    LogReader,
    NotALogError,
    _parse,
    _parse_slow,
    iter_log,
    open_log,
    parse_line,
    time_window,
)
from dbc.log.series import SeriesCollector, parse_signal_ref
from dbc.log.stats import LogStats
from dbc.log.synth import synthetic_log
from hil_tests.kpi import read_run_log
from tests.conftest import run, script

T0_US = 1_700_000_000_000_000


def _line(t_us: int, msg: can.Message, iface: str = "vcan0", suffix: str = "") -> str:
    ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    body = "R" if msg.is_remote_frame else bytes(msg.data).hex().upper()
    return f"({t_us // 1_000_000:010d}.{t_us % 1_000_000:06d}) {iface} {ident}#{body}{suffix}"


def _frames(lines: list[str]) -> list[LogFrame]:
    errors: list[LogLineError] = []
    out = list(iter_log(lines, errors))
    assert not errors, errors
    return out


def _main(argv: list[str], capsys) -> tuple[int, str, str]:
    code = canlog.main(argv)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


# --------------------------------------------------------------------------------------------
# reader
# --------------------------------------------------------------------------------------------


def test_can_utils_line_variants():
    f = parse_line("(1436509052.249713) vcan0 0B1#0102030405060708 T", 1)
    assert (f.frame_id, f.data, f.direction, f.is_extended) == (
        0xB1,
        bytes(range(1, 9)),
        "T",
        False,
    )
    assert f.time_us == 1436509052249713 and f.timestamp == pytest.approx(1436509052.249713)
    assert parse_line("(0.000001) can1 0B1#01 R", 2).direction == "R"
    f = parse_line("(1.000000) can1 12345678#DEADBEEF", 3)
    assert f.is_extended and f.frame_id == 0x12345678 and f.data == bytes.fromhex("DEADBEEF")
    f = parse_line("(1.000000) vcan0 123#R", 4)
    assert f.is_remote and f.dlc == 0 and f.data == b""
    f = parse_line("(1.000000) vcan0 1ABCDEF0#R5", 5)
    assert f.is_remote and f.is_extended and f.dlc == 5
    assert parse_line("(1.000000) vcan0 123#11.22.33", 6).data == bytes.fromhex("112233")
    f = parse_line("(1.000000) vcan0 123#1122334455667788_C", 7)
    assert f.dlc == 12 and len(f.data) == 8  # raw DLC 9..15 of an 8-byte classic frame
    f = parse_line("(1.000000) vcan0 20000080#0000000000000000", 8)
    assert f.is_error and f.frame_id == 0x80
    f = parse_line("(1.000000) vcan0 123##3" + "AB" * 12, 9)
    assert f.is_fd and f.fd_flags == 3 and len(f.data) == 12
    # candump -l with several interfaces right-aligns the names; CRLF line ends
    f = parse_line("(1.000000)  can0 0A0#00\r\n", 10)
    assert f.iface == "can0" and f.data == b"\x00"
    assert parse_line(b"(1.000000) vcan0 0A0#\n", 11).data == b""
    assert parse_line("   \n", 12) is None


@pytest.mark.parametrize(
    ("line", "why"),
    [
        ("(1.000000) vcan0 123#1", "whole bytes"),
        ("(1.000000) vcan0 1234#11", "3 (standard) or 8 (extended)"),
        ("(1.000000) vcan0 800#11", "standard ID above 0x7FF"),
        ("(1.000000) vcan0 123#112233445566778899", "0..8 bytes"),
        ("(1.000000) vcan0 123#11_9", "needs 8 data bytes"),
        ("(1.000000) vcan0 123##1" + "00" * 9, "not a CAN FD length"),
        ("(1.000000) vcan0 80000000#11", "above 0x3FFFFFFF"),
        ("(1.000000) vcan0 123#11 X", "not a candump -l line"),
        ("1.000000 vcan0 123#11", "not a candump -l line"),
        ("(1.000000) vcän0 123#11", "not ASCII"),
        ("(1.000000) vc\xe4n0 123#11".encode("latin-1"), "not a candump -l line"),
        ("(99999999999999999999.000000) vcan0 123#11", "time stamp after the year 9999"),
        ("(253402214400.000000) vcan0 123#11", "time stamp after the year 9999"),
    ],
)
def test_bad_lines_name_line_and_reason(line, why):
    with pytest.raises(LogLineError) as exc:
        parse_line(line, 42)
    assert exc.value.line_no == 42 and "line 42" in str(exc.value) and why in str(exc.value)


#: Written by can-utils 2020.11 on a real vcan0 (tools/uml/uml-run, mtu 72): ``candump -L -x``
#: (the `` T`` flag) and ``candump -l``; cansend/cangen frames: classic, extended, remote with
#: and without a length, empty, CAN FD with flags 5 (BRS | FDF).
CAN_UTILS_LINES = """\
(1797205737.334888) vcan0 0B1#0102030405060708 T
(1797205737.345284) vcan0 12345678#DEADBEEF T
(1797205737.353956) vcan0 123#R T
(1797205737.361096) vcan0 1ABCDEF0#R5 T
(1797205737.369653) vcan0 7FF# T
(1797205737.376957) vcan0 123#112233 T
(1797205737.391232) vcan0 155##5112233445566778899AABBCC T
(1797205737.412114) vcan0 09752E25#R8 T
(1797205737.680868) vcan0 216#0FF80711 T
(1797205737.924259) vcan0 582#A6BB5726E1
(1797205737.925723) vcan0 743#0ED17B03115E6A20
"""


def test_real_can_utils_output(tmp_path, database):
    path = tmp_path / "real.log"
    path.write_text(CAN_UTILS_LINES)
    reader = LogReader(path)
    frames = list(reader)
    assert reader.bad_lines == 0 and len(frames) == 11
    kinds = [(f.is_extended, f.is_remote, f.is_fd, f.dlc, f.direction) for f in frames[:8]]
    assert kinds == [
        (False, False, False, 8, "T"),
        (True, False, False, 4, "T"),
        (False, True, False, 0, "T"),
        (True, True, False, 5, "T"),
        (False, False, False, 0, "T"),
        (False, False, False, 3, "T"),
        (False, False, True, 12, "T"),
        (True, True, False, 8, "T"),
    ]
    assert frames[6].fd_flags == 5 and frames[6].data.hex() == "112233445566778899aabbcc"
    assert frames[-1].direction == "" and frames[-1].time_us == 1797205737925723
    fd = [m for m in can.CanutilsLogReader(str(path)) if m.is_fd]
    assert len(fd) == 1 and bytes(fd[0].data) == frames[6].data and fd[0].bitrate_switch
    (ifc,) = LogStats(database).add_all(frames).report().interfaces
    assert (
        ifc.remote_frames == 3 and ifc.fd_frames == 1 and len(ifc.unknown_ids) == 9
    )  # 0B1 is known


def test_python_can_reads_the_same_frames(tmp_path, database):
    packer = FramePacker(database)
    lines = [
        _line(T0_US, packer.encode("IMU_Data", {"YawRate": 0.1}), suffix=" R"),
        _line(T0_US + 5, packer.encode("ADAS_SteerCmd", {}), suffix=" T"),
        _line(T0_US + 9, can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, data=b"\x01")),
        "(1700000000.000020) vcan0 0B1#R3",
    ]
    path = tmp_path / "v.log"
    path.write_text("\n".join(lines) + "\n")
    ours = list(LogReader(path))
    theirs = list(can.CanutilsLogReader(str(path)))
    assert len(ours) == len(theirs) == 4
    for a, b in zip(ours, theirs, strict=True):
        assert (a.frame_id, a.is_extended, a.is_remote, a.dlc) == (
            b.arbitration_id,
            b.is_extended_id,
            b.is_remote_frame,
            b.dlc,
        )
        assert a.data == (b"" if b.is_remote_frame else bytes(b.data))
        assert (a.direction != "T") == b.is_rx
        assert a.timestamp == pytest.approx(b.timestamp, abs=1e-6)


_FRAGMENTS = st.sampled_from(
    ["(", ")", ".", "#", "##", " ", "\t", "\r", "R", "T", "_", "vcan0", "can1", "x", "0", "7",
     "9", "F", "a", "g", "123", "7FF", "800", "1ABCDEF0", "20000080", "0102030405060708",
     "1700000000", "000001", "(1.000000)", "\x00", "\xe9"]
)  # fmt: skip


@st.composite
def _candump_like(draw):
    """Valid-looking lines with random mutations (fragments from the grammar)."""
    if draw(st.booleans()):
        return "".join(draw(st.lists(_FRAGMENTS, max_size=14)))
    ts = draw(st.sampled_from(["(1700000000.123456)", "(0.000001)", "(1.5)", "(12.1234567)"]))
    iface = draw(st.sampled_from(["vcan0", "can1", "  can0", "any"]))
    ident = draw(st.sampled_from(["0A0", "7FF", "800", "12345678", "20000080", "1F", "123"]))
    body = draw(st.sampled_from(["", "R", "R8", "R9", "#1", "#2AABB"])) + "".join(
        draw(st.lists(st.sampled_from(["00", "FF", "a5", ".", "_9", "1"]), max_size=10))
    )
    tail = draw(st.sampled_from(["", " R", " T", " X", "\r", "  "]))
    return f"{ts} {iface} {ident}#{body}{tail}"


@given(_candump_like())
@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
def test_fast_path_agrees_with_the_full_grammar(text):
    raw = text.encode("ascii", "replace")

    def outcome(fn):
        try:
            return fn(raw, 7)
        except LogLineError as exc:
            return ("error", exc.why)

    slow = outcome(_parse_slow)  # also registers a good interface name
    assert outcome(_parse) == slow


@given(
    st.integers(0, 0x1FFFFFFF),
    st.booleans(),
    st.booleans(),
    st.binary(max_size=8),
    st.integers(0, 4_000_000_000_000_000),
    st.sampled_from(["", " R", " T"]),
)
def test_logger_lines_parse_back(ident, extended, remote, data, t_us, suffix):
    ident = ident if extended else ident & 0x7FF
    msg = can.Message(
        arbitration_id=ident, is_extended_id=extended, is_remote_frame=remote, data=data
    )
    text = format_candump_line(t_us / 1e6, "can0", msg) + suffix
    f = parse_line(text, 1)
    assert (f.frame_id, f.is_extended, f.is_remote, f.iface) == (ident, extended, remote, "can0")
    assert f.data == (b"" if remote else data) and f.direction == suffix.strip()
    assert abs(f.time_us - t_us) <= 1


@given(st.text(max_size=120))
def test_str_lines_never_crash(text):
    errors: list[LogLineError] = []
    frames = list(iter_log([text], errors))
    assert len(frames) + len(errors) <= 1
    assert all(e.line_no == 1 for e in errors)


@given(
    st.lists(
        st.one_of(
            st.binary(max_size=60),
            _candump_like().map(lambda s: s.encode("latin-1", "replace")),
        ),
        max_size=25,
    ),
    st.sampled_from([b"\n", b"\r\n"]),
    st.booleans(),
    st.integers(1, 64),
)
@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
def test_reader_on_random_bytes(pieces, newline, final_newline, chunk):
    blob = newline.join(pieces) + (newline if final_newline and pieces else b"")
    lines = blob.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    # the bytes as they are, even where they begin like gzip (see the compressed-log tests)
    big = LogReader(io.BytesIO(blob), max_line_bytes=40, decompress=False)
    small = LogReader(io.BytesIO(blob), chunk_bytes=chunk, max_line_bytes=40, decompress=False)
    frames_big, frames_small = list(big), list(small)
    assert frames_big == frames_small
    assert big.lines == small.lines == len(lines)
    assert [str(e) for e in big.errors] == [str(e) for e in small.errors]
    blank = sum(1 for raw in lines if not raw.strip())
    assert len(frames_big) + big.bad_lines + blank == len(lines)
    for e in big.errors:  # each error names the line it is about
        assert 1 <= e.line_no <= len(lines)
        if "longer than" in e.why:
            assert len(lines[e.line_no - 1]) > 40


def test_overlong_and_garbage_lines_are_skipped_with_their_numbers():
    blob = (
        b"(1.000000) vcan0 0A0#00\n"
        + b"x" * 10_000
        + b"\n\xff\xfe\x00garbage\n(1.000001) vcan0 0A1#01\n(1.000002) vcan0 0A2#02"
    )
    reader = LogReader(io.BytesIO(blob), chunk_bytes=1000, max_line_bytes=500)
    frames = list(reader)
    assert [f.line_no for f in frames] == [1, 4, 5]
    assert [e.line_no for e in reader.errors] == [2, 3]
    assert "longer than 500 bytes" in str(reader.errors[0])
    assert reader.lines == 5 and reader.bad_lines == 2


class _EndlessLog(io.RawIOBase):
    """A log that is generated as it is read (stands in for a multi-GB file)."""

    def __init__(self) -> None:
        self.served = 0
        self._n = 0

    def readable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        lines: list[bytes] = []
        while sum(map(len, lines)) < len(b) - 64:
            lines.append(b"(%010d.%06d) vcan0 0B1#00\n" % divmod(self._n, 1_000_000))
            self._n += 10_000
        data = b"".join(lines)
        b[: len(data)] = data
        self.served += len(data)
        return len(data)


def test_reader_streams_and_a_time_window_stops_reading():
    src = _EndlessLog()
    reader = LogReader(src, chunk_bytes=4096)
    it = iter(reader)
    first = next(it)
    assert first.line_no == 1 and src.served <= 4096  # nothing read ahead beyond one chunk
    frames = list(time_window(it, start_s=1.0, end_s=2.0, absolute=True))
    assert len(frames) == 101  # 100 Hz, both ends included; the endless source was left
    assert frames[0].time_us == 1_000_000 and frames[-1].time_us == 2_000_000
    assert src.served < 200_000


# --------------------------------------------------------------------------------------------
# frame lengths on the wire
# --------------------------------------------------------------------------------------------


def _reference_frame_bits(ident: int, ext: bool, rtr: bool, dlc: int, data: bytes) -> int:
    """Bit-by-bit ISO 11898-1 frame: CRC-15 by long division, stuffing by simulation."""
    if ext:
        head = f"0{ident >> 18:011b}11{ident & 0x3FFFF:018b}{int(rtr)}00{dlc & 15:04b}"
    else:
        head = f"0{ident:011b}{int(rtr)}00{dlc & 15:04b}"
    body = head + ("" if rtr else "".join(f"{b:08b}" for b in data))
    crc = 0
    for bit in body:
        top = int(bit) ^ (crc >> 14)
        crc = ((crc << 1) & 0x7FFF) ^ (0x4599 if top else 0)
    stream = body + f"{crc:015b}"
    stuffed, run, last = 0, 0, ""
    for bit in stream:
        run = run + 1 if bit == last else 1
        last = bit
        if run == 5:
            stuffed += 1
            last, run = ("1" if bit == "0" else "0"), 1
    return len(stream) + stuffed + 13


def test_crc15_check_value_and_all_zero_frame():
    bits = np.unpackbits(np.frombuffer(b"123456789", dtype=np.uint8))[None, :]
    assert int(_crc15(bits)[0]) == 0x059E  # CRC-15/CAN check value
    # ID 0, DLC 0: 34 dominant bits get a stuff bit after every 5 -> 6, plus 13 trailer bits
    z = np.zeros(1, dtype=np.int64)
    assert frame_bits_exact(z, z.astype(bool), z.astype(bool), z, np.zeros((1, 8)), z)[0] == 53


@given(
    st.lists(
        st.tuples(
            st.integers(0, 0x1FFFFFFF),
            st.booleans(),
            st.booleans(),
            st.one_of(st.binary(max_size=8), st.sampled_from([b"\x00" * 8, b"\xff" * 8])),
        ),
        min_size=1,
        max_size=30,
    )
)
def test_exact_frame_bits_match_a_bit_level_reference(frames):
    ids = np.array([i if e else i & 0x7FF for i, e, _, _ in frames], dtype=np.uint64)
    ext = np.array([e for _, e, _, _ in frames])
    rtr = np.array([r for _, _, r, _ in frames])
    nb = np.array([len(d) for *_, d in frames])
    pay = np.array([list(d.ljust(8, b"\0")) for *_, d in frames], dtype=np.uint8)
    got = frame_bits_exact(ids, ext, rtr, nb, pay, nb)
    for k, (_, e, r, d) in enumerate(frames):
        ref = _reference_frame_bits(int(ids[k]), e, r, len(d), d)
        assert got[k] == ref
        n = 0 if r else len(d)
        assert (54 if e else 34) + 8 * n + 13 <= got[k] <= worst_case_frame_bits(n, e)


# --------------------------------------------------------------------------------------------
# stats
# --------------------------------------------------------------------------------------------


def _nearest_rank(values: list[int], p: float) -> int:
    return sorted(values)[math.ceil(p * len(values)) - 1]


@pytest.fixture(scope="module")
def stats_log(database):
    """Known timing: IMU_Data alternating +-0.3 ms with one frame missing, ESP_WheelSpeeds
    alternating 10.3/9.7 ms, RADAR_Object slot 3 late by 1 ms every other scan, unknown IDs,
    an error frame, a remote frame and a CAN FD frame."""
    packer = FramePacker(database)
    rows: list[tuple[int, str]] = []
    imu_t = [T0_US + k * 10_000 + (300 if k % 4 == 1 else 0) for k in range(101) if k != 52]
    for t in imu_t:
        rows.append((t, _line(t, packer.encode("IMU_Data", {}))))
    wheel_t = [T0_US + k * 10_000 + 300 * (k % 2) + 5 for k in range(100)]
    for t in wheel_t:
        rows.append((t, _line(t, packer.encode("ESP_WheelSpeeds", {}))))
    slot_t: dict[int, list[int]] = {j: [] for j in range(8)}
    for c in range(20):
        for j in range(8):
            t = T0_US + c * 50_000 + 100 * j + 20 + (1000 if j == 3 and c % 2 else 0)
            slot_t[j].append(t)
            rows.append((t, _line(t, packer.encode("RADAR_Object", {"ObjectIndex": j}))))
    for k in range(3):
        t = T0_US + 7 + k * 200_000
        rows.append(
            (t, _line(t, can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x01\x02")))
        )
    ext = can.Message(arbitration_id=0x12345678, is_extended_id=True, data=b"")
    rows.append((T0_US + 11, _line(T0_US + 11, ext)))
    rows.append((T0_US + 13, "(1700000000.000013) vcan0 20000004#0000000000000000"))
    rows.append((T0_US + 17, "(1700000000.000017) vcan0 0B1#R8"))
    rows.append((T0_US + 19, "(1700000000.000019) vcan0 155##1" + "00" * 16))
    rows.sort()
    return {"lines": [r for _, r in rows], "imu": imu_t, "wheel": wheel_t, "slots": slot_t}


def _by_name(ifc, name):
    return next(m for m in ifc.messages if m.name == name)


def test_periods_and_jitter_per_id(database, stats_log):
    report = LogStats(database).add_all(_frames(stats_log["lines"])).report()
    (ifc,) = report.interfaces
    wheel = _by_name(ifc, "ESP_WheelSpeeds")
    d = np.diff(stats_log["wheel"]).tolist()
    assert wheel.count == 100 and wheel.period.intervals == 99
    assert wheel.period.p50_s == pytest.approx(_nearest_rank(d, 0.5) / 1e6, abs=1e-9)
    assert (wheel.period.min_s, wheel.period.max_s) == pytest.approx((0.0097, 0.0103), abs=1e-9)
    assert wheel.period.jitter_max_s == pytest.approx(0.0003, abs=1e-9)
    assert wheel.period.jitter_p99_s == pytest.approx(0.0003, abs=1e-9)
    assert wheel.period.gaps == 0
    assert wheel.rate_hz == pytest.approx(
        99 / ((wheel_t := stats_log["wheel"])[-1] - wheel_t[0]) * 1e6
    )
    assert wheel.cycle_s == 0.01 and wheel.expected_rate_hz == pytest.approx(100.0)

    imu = _by_name(ifc, "IMU_Data")
    d = np.diff(stats_log["imu"]).tolist()
    assert imu.count == 101  # 100 data frames + the remote frame
    assert imu.remote_frames == 1
    assert imu.period.max_s == pytest.approx(max(d[1:] + [20_300]) / 1e6)
    assert imu.period.gaps == 1  # the missing frame: one 20.3 ms interval
    assert imu.period.jitter_max_s == pytest.approx(0.0103, abs=1e-9)


def test_multiplexed_message_is_measured_per_slot(database, stats_log):
    (ifc,) = LogStats(database).add_all(_frames(stats_log["lines"])).report().interfaces
    radar = _by_name(ifc, "RADAR_Object")
    assert radar.count == 160 and radar.period is None and radar.multiplexer == "ObjectIndex"
    assert [s.mux for s in radar.slots] == list(range(8))
    for s in radar.slots:
        t = stats_log["slots"][s.mux]
        assert s.count == 20
        assert s.rate_hz == pytest.approx(19e6 / (t[-1] - t[0]))
        want = 0.001 if s.mux == 3 else 0.0
        assert s.period.jitter_max_s == pytest.approx(want, abs=1e-9)
        assert s.period.p50_s == pytest.approx(_nearest_rank(np.diff(t).tolist(), 0.5) / 1e6)
    assert radar.rate_hz == pytest.approx(sum(s.rate_hz for s in radar.slots))
    assert radar.expected_rate_hz == pytest.approx(160.0)


def test_multiplexed_message_is_judged_by_the_slots_in_use(database):
    """SIM_TrafficTruth declares 4 slots (FramesPerCycle) at 50 ms; a scenario with one other
    vehicle sends one: 20 Hz is what to expect, not 80."""
    lines = list(synthetic_log(database, 1.0, names=["SIM_TrafficTruth", "RADAR_Object"]))
    lines = [ln for ln in lines if not ln.endswith(lines[1].rsplit(" ", 1)[1])]  # one slot off
    packer = FramePacker(database)
    one = [
        _line(T0_US + 50_000 * k + 7, packer.encode("SIM_TrafficTruth", {"VehicleIndex": 0}))
        for k in range(20)
    ]
    (ifc,) = LogStats(database).add_all(_frames(one)).report().interfaces
    truth = _by_name(ifc, "SIM_TrafficTruth")
    assert truth.slots_declared == 4 and [s.mux for s in truth.slots] == [0]
    assert truth.expected_rate_hz == pytest.approx(20.0)
    assert truth.rate_hz == pytest.approx(20.0)
    text = canlog.format_stats(LogStats(database).add_all(_frames(one)).report())
    assert "1 of 4 slots in use" in text
    (ifc,) = LogStats(database).add_all(_frames(lines)).report().interfaces
    radar = _by_name(ifc, "RADAR_Object")
    assert len(radar.slots) == 8 and radar.expected_rate_hz == pytest.approx(160.0)


def test_unknown_absent_and_special_frames(database, stats_log):
    (ifc,) = LogStats(database).add_all(_frames(stats_log["lines"])).report().interfaces
    assert ifc.unknown_ids == ("0x155", "0x7FF", "0x12345678")
    assert ifc.error_frames == 1 and ifc.remote_frames == 1 and ifc.fd_frames == 1
    assert "SIM_Sync" in ifc.absent and "IMU_Data" not in ifc.absent
    assert ifc.frames == len(stats_log["lines"])


def test_bus_load_over_the_log(database, stats_log):
    frames = _frames(stats_log["lines"])
    (ifc,) = LogStats(database, bitrate_bps=500_000).add_all(frames).report().interfaces
    classic = [f for f in frames if not (f.is_error or f.is_fd)]
    worst = sum(
        worst_case_frame_bits(0 if f.is_remote else len(f.data), f.is_extended) for f in classic
    )
    exact = sum(
        _reference_frame_bits(f.frame_id, f.is_extended, f.is_remote, f.dlc, f.data)
        for f in classic
    )
    span_s = (max(f.time_us for f in frames) - min(f.time_us for f in frames)) / 1e6
    assert ifc.load_worst_case.mean == pytest.approx(worst / span_s / 500_000)
    assert ifc.load_exact.mean == pytest.approx(exact / span_s / 500_000)
    assert sum(m.load_worst_case for m in ifc.messages) == pytest.approx(ifc.load_worst_case.mean)


def test_worst_window_and_batching(database):
    packer = FramePacker(database)
    lines = [_line(T0_US + k * 10_000, packer.encode("IMU_Data", {})) for k in range(100)]
    lines += [_line(T0_US + 500_000 + 100 * k, packer.encode("ADAS_Diag", {})) for k in range(50)]
    lines.sort()
    frames = _frames(lines)
    # windows are [t, t + 100 ms) from each frame: the first to hold all 50 burst frames and
    # 10 IMU frames starts at the IMU frame at 410 ms
    for batch in (1 << 16, 7, 1):
        (ifc,) = LogStats(database, batch_frames=batch).add_all(frames).report().interfaces
        assert ifc.load_worst_case.max_window == pytest.approx(60 * 135 / (0.1 * 500_000))
        assert ifc.load_worst_case.max_window_start_s == pytest.approx(0.41)
        assert ifc.load_exact.max_window <= ifc.load_worst_case.max_window


def test_synthetic_log_load_equals_the_dbc_worst_case(database):
    frames = _frames(list(synthetic_log(database, 1.0)))
    (ifc,) = LogStats(database).add_all(frames).report().interfaces
    total, _ = bus_load(database)
    assert ifc.load_worst_case.max_window == pytest.approx(total, rel=1e-12)
    assert ifc.absent == () and ifc.unknown_ids == ()
    for m in ifc.messages:
        per = [s.period for s in m.slots] if m.slots else [m.period]
        assert all(p.jitter_max_s == 0 and p.p50_s == pytest.approx(m.cycle_s) for p in per)


def test_interfaces_are_kept_apart(database):
    packer = FramePacker(database)
    a = [_line(T0_US + k * 20_000, packer.encode("ADAS_Status", {}), "can0") for k in range(10)]
    b = [_line(T0_US + 5 + k * 10_000, packer.encode("ADAS_Status", {}), "can1") for k in range(10)]
    report = LogStats(database).add_all(_frames(sorted(a + b))).report()
    assert [i.iface for i in report.interfaces] == ["can0", "can1"]
    p0 = _by_name(report.interfaces[0], "ADAS_Status").period
    p1 = _by_name(report.interfaces[1], "ADAS_Status").period
    assert (p0.p50_s, p1.p50_s) == pytest.approx((0.020, 0.010))


def test_a_flood_of_random_ids_is_bounded(database):
    rng = np.random.default_rng(3)
    ids = rng.choice(1 << 29, size=400, replace=False)
    lines = [
        _line(T0_US + 10 * k, can.Message(arbitration_id=int(i), is_extended_id=True, data=b"1"))
        for k, i in enumerate(ids)
    ]
    frames = _frames(lines)
    full = LogStats(database).add_all(frames).report().interfaces[0]
    capped = LogStats(database, max_unknown_ids=50).add_all(frames).report().interfaces[0]
    assert len(full.unknown_ids) == 400 and full.untracked_frames == 0
    assert len(capped.unknown_ids) == 50 and capped.untracked_frames == 350
    assert capped.frames == 400 and capped.load_exact.mean == pytest.approx(full.load_exact.mean)
    scanner = E2EScanner(database, max_unknown_ids=50).add_all(frames)
    (ifc,) = scanner.report().interfaces
    assert len(ifc.rows) == 51 and ifc.rows[UNTRACKED_LABEL].frames == 350
    assert sum(r.unknown_id for r in ifc.rows.values()) == 400
    assert ifc.errors == 0  # listed, not E2E errors (dbc.codec.E2E_ERRORS)


def test_stats_cli_json_and_text(tmp_path, stats_log, capsys):
    path = tmp_path / "s.log"
    path.write_text("\n".join(stats_log["lines"]) + "\nnot a frame\n")
    code, out, err = _main(["stats", str(path), "--json"], capsys)
    assert code == 1 and f"line {len(stats_log['lines']) + 1}" in err  # a bad line
    doc = json.loads(out)
    (ifc,) = doc["interfaces"]
    wheel = next(m for m in ifc["messages"] if m["name"] == "ESP_WheelSpeeds")
    assert wheel["id"] == "0x0B0" and wheel["period"]["jitter_max_s"] == pytest.approx(0.0003)
    assert doc["bad_lines"] == 1 and doc["bitrate_bps"] == 500_000
    n = len(stats_log["lines"]) + 1
    assert doc["line_errors"] == [f"line {n}: not a candump -l line '(sec.usec) iface ID#DATA': "
                                  "'not a frame'"]  # fmt: skip
    code, out, err = _main(["stats", str(path)], capsys)
    assert code == 1 and f"bad lines (1, each on stderr): line {n}" in out
    path.write_text("\n".join(stats_log["lines"]) + "\n")
    code, out, err = _main(["stats", str(path)], capsys)
    assert code == 0 and err == ""
    assert "ObjectIndex=3" in out and "unknown IDs (3): 0x155, 0x7FF, 0x12345678" in out


# --------------------------------------------------------------------------------------------
# e2e
# --------------------------------------------------------------------------------------------


def _out_of_range(msg: can.Message) -> can.Message:
    data = bytearray(msg.data)
    data[1] = (data[1] & 0x0F) | (9 << 4)  # ADAS_Status.TacticalState (bits 12..15) = 9 > 4
    data[0] = e2e_crc(data, 162)
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, data=bytes(data))


@pytest.fixture()
def corrupted_log(database):
    """IMU_Data: frame 5 repeated, frame 10 lost, a remote frame; ADAS_Status: a flipped bit
    in frame 3, frame 8 one byte short, frame 12 out of range; unknown IDs; an error frame."""
    packer = FramePacker(database)
    imu = [packer.encode("IMU_Data", {"YawRate": 0.001 * k}) for k in range(20)]
    status = [packer.encode("ADAS_Status", {}) for k in range(20)]
    rows = []
    for k in range(20):
        t = T0_US + k * 20_000
        if k != 10:
            rows.append(_line(t, imu[k]))
        if k == 5:
            rows.append(_line(t + 1, imu[k]))
        if k == 15:
            rows.append(f"({t // 10**6:010d}.{t % 10**6 + 2:06d}) vcan0 0B1#R8")
        s = status[k]
        if k == 3:
            d = bytearray(s.data)
            d[4] ^= 0x10
            s = can.Message(arbitration_id=s.arbitration_id, is_extended_id=False, data=bytes(d))
        elif k == 8:
            s = can.Message(
                arbitration_id=s.arbitration_id, is_extended_id=False, data=bytes(s.data[:7])
            )
        elif k == 12:
            s = _out_of_range(s)
        rows.append(_line(t + 3, s))
    rows.insert(
        7,
        _line(
            T0_US + 60_004,
            can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x00" * 8),
        ),
    )
    rows.insert(9, _line(T0_US + 60_005, can.Message(arbitration_id=0xA2, is_extended_id=True)))
    rows.append(f"({(T0_US + 400_000) // 10**6:010d}.400000) vcan0 20000080#0000000000000000")
    return rows


def test_e2e_counts_each_kind_like_the_frame_parser(database, corrupted_log):
    scanner = E2EScanner(database)
    scanner.add_all(_frames(corrupted_log))
    report = scanner.report()
    (ifc,) = report.interfaces
    imu, status = ifc.rows["IMU_Data"], ifc.rows["ADAS_Status"]
    assert (imu.frames, imu.accepted) == (21, 18)
    assert (imu.counter_repeated, imu.counter_skipped, imu.malformed) == (1, 1, 1)
    # a frame rejected for CRC or length breaks the sequence: the next one is a skip too
    assert (status.crc, status.length, status.range, status.counter_skipped) == (1, 1, 1, 2)
    assert status.accepted == 20 - 5 and status.counter_repeated == 0
    assert ifc.rows["0x7FF"].unknown_id == 1 and ifc.rows["0x000000A2"].unknown_id == 1
    assert ifc.rows["0x7FF"].errors == 0  # an unknown ID is listed, not an E2E error
    assert ifc.error_frames == 1
    assert not report.clean and report.errors == 3 + 5 + 1
    (parser,) = scanner.parsers().values()
    totals = parser.reject_totals()
    assert totals[Reject.COUNTER] == 4 and totals[Reject.CRC] == 1 and totals[Reject.RANGE] == 1
    line_of_first_imu_error = next(
        i for i, r in enumerate(corrupted_log, 1) if "(1700000000.100001)" in r
    )
    assert imu.first_error_line == line_of_first_imu_error


def test_e2e_cli_exit_status(tmp_path, corrupted_log, database, capsys):
    bad = tmp_path / "bad.log"
    bad.write_text("\n".join(corrupted_log) + "\n")
    code, out, _ = _main(["e2e", str(bad), "--json"], capsys)
    assert code == 1
    doc = json.loads(out)
    assert doc["clean"] is False and doc["errors"] == 9  # the 2 unknown IDs are not counted
    (ifc,) = doc["interfaces"]
    status = next(m for m in ifc["messages"] if m["label"] == "ADAS_Status")
    assert status["crc"] == 1 and status["counter_skipped"] == 2
    assert {u["id"] for u in ifc["unknown_ids"]} == {"0x7FF", "0x000000A2"}
    good = tmp_path / "good.log"
    good.write_text("\n".join(synthetic_log(database, 0.5, jitter_s=0.002)) + "\n")
    code, out, err = _main(["e2e", str(good)], capsys)
    assert code == 0 and "e2e: clean" in out and err == ""
    good.write_text(good.read_text() + "garbage\n")
    code, out, err = _main(["e2e", str(good)], capsys)
    assert code == 1 and "garbage" in err


def _e2e_log(database, tmp_path, extra: list[str]) -> tuple[int, list[str], object]:
    """Exit status of ``canlog e2e --json`` on a clean 0.5 s log plus ``extra`` (in time
    order), its lines, and the HIL report's reading of it."""
    lines = sorted(list(synthetic_log(database, 0.5, t0_s=T0_US / 1e6)) + extra)
    path = tmp_path / "e.log"
    path.write_text("\n".join(lines) + "\n")
    return canlog.main(["e2e", str(path), "--json"]), lines, read_run_log(path)


def test_e2e_counts_unknown_ids_as_the_hil_report_does(database, tmp_path, capsys):
    """One rule (dbc.codec.E2E_ERRORS): an unknown ID is listed, not counted, by both."""
    unknown = [
        _line(
            T0_US + 1_000 * k + 3,
            can.Message(arbitration_id=0x7AB, is_extended_id=False, data=bytes(8)),
        )  # fmt: skip
        for k in range(5)
    ]
    code, lines, run_log = _e2e_log(database, tmp_path, unknown)
    doc = json.loads(capsys.readouterr().out)
    first = lines.index(unknown[0]) + 1
    assert code == 0 and doc["errors"] == 0 and doc["clean"]
    listed = doc["interfaces"][0]["unknown_ids"]
    assert listed == [{"id": "0x7AB", "frames": 5, "first_line": first}]
    assert sum(run_log.e2e.values()) == doc["errors"] == 0
    # a CRC error counts in both
    good = FramePacker(database).encode("IMU_Data", {})
    flipped = can.Message(arbitration_id=0xB1, is_extended_id=False,
                          data=bytes([good.data[0] ^ 1]) + bytes(good.data[1:]))  # fmt: skip
    code, _, run_log = _e2e_log(database, tmp_path, [*unknown, _line(T0_US + 250_003, flipped)])
    doc = json.loads(capsys.readouterr().out)
    assert code == 1 and doc["errors"] == 1
    assert dict(run_log.e2e) == {"crc": 1}


def test_e2e_counts_a_can_fd_frame_as_the_hil_report_does(database, tmp_path, capsys):
    """A copy of an IMU_Data frame sent as CAN FD 1 us later: malformed, for both."""
    imu = next(
        f for f in _frames(synthetic_log(database, 0.5, t0_s=T0_US / 1e6))
        if f.frame_id == 0xB1 and f.time_us > T0_US + 250_000
    )  # fmt: skip
    fd = f"({(imu.time_us + 1) // 10**6}.{(imu.time_us + 1) % 10**6:06d}) vcan0 0B1##0"
    code, _, run_log = _e2e_log(database, tmp_path, [fd + imu.data.hex().upper()])
    doc = json.loads(capsys.readouterr().out)
    msgs = {m["label"]: m for m in doc["interfaces"][0]["messages"]}
    assert code == 1 and msgs["IMU_Data"]["malformed"] == 1 and doc["errors"] == 1
    assert dict(run_log.e2e) == {"malformed": 1}


# --------------------------------------------------------------------------------------------
# decode
# --------------------------------------------------------------------------------------------


def test_decode_signals_window_csv_and_enum_names(tmp_path, database, capsys):
    packer = FramePacker(database)
    lines = []
    for k in range(10):
        t = T0_US + k * 20_000
        lines.append(_line(t, packer.encode("ADAS_Status", {"TacticalState": k % 3})))
        lines.append(_line(t + 1, packer.encode("IMU_Data", {"YawRate": 0.01 * k})))
        lines.append(
            _line(t + 2, packer.encode("RADAR_Object", {"ObjectIndex": k % 8, "Range": k}))
        )
    path = tmp_path / "d.log"
    path.write_bytes(("\n".join(lines) + "\n").encode() + b"\xff\xfe\x80 binary junk\n")
    args = ["decode", str(path), "--csv", "--signals", "TacticalState,IMU_Data.YawRate"]
    code, out, err = _main(args + ["--from", "0.04", "--to", "0.1"], capsys)
    rows = [r.split(",") for r in out.splitlines()]
    assert code == 0 and err == ""  # reading stopped after the window, before the junk
    assert rows[0] == ["time_s", "message", "signal", "value", "unit", "note"]
    assert {r[2] for r in rows[1:]} == {"TacticalState", "YawRate"}
    states = [r[3] for r in rows[1:] if r[2] == "TacticalState"]  # k = 2..5, state k % 3
    assert states == ["LANE_CHANGE", "LANE_KEEP", "FOLLOW", "LANE_CHANGE"]
    yaw = [r for r in rows[1:] if r[2] == "YawRate"]
    assert [float(r[3]) for r in yaw] == pytest.approx([0.02, 0.03, 0.04], abs=1e-4)  # 0.1 s+1us
    assert yaw[0][4] == "rad/s"
    code, out, err = _main(["decode", str(path), "--signals", "RADAR_Object.Range"], capsys)
    assert code == 1 and f"line {len(lines) + 1}" in err  # the junk line, by number
    radar = out.splitlines()
    assert len(radar) == 10 and "ObjectIndex=7 Range=7" in radar[7]
    with pytest.raises(SystemExit) as exc:
        canlog.main(["decode", str(path), "--signals", "NoSuchSignal,IMU_Data.Nope"])
    assert exc.value.code == 2
    assert "NoSuchSignal, IMU_Data.Nope" in capsys.readouterr().err


def test_decode_keeps_its_table_and_reports_corruption(tmp_path, database, capsys):
    packer = FramePacker(database)
    good = packer.encode("ESP_WheelSpeeds", {"WheelSpeedFL": 55.56})
    flipped = bytearray(good.data)
    flipped[3] ^= 1
    lines = [
        _line(T0_US, good),
        _line(
            T0_US + 1, can.Message(arbitration_id=0xB0, is_extended_id=False, data=bytes(flipped))
        ),
        _line(T0_US + 2, can.Message(arbitration_id=0xB0, is_extended_id=False, data=b"\x00")),
        _line(T0_US + 3, can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"")),
        "(1700000000.000004) vcan0 0B0#R",
    ]
    rows = list(decode_lines(database, lines + ["junk"]))
    assert rows[0].startswith("1700000000.000000 ESP_WheelSpeeds  WheelSpeedFL=55.56 ")
    assert rows[1].endswith("[BAD CRC]") and rows[2].endswith("[length 1]")
    assert rows[3].endswith("[unknown id]") and rows[4].endswith("[remote frame]")
    assert rows[5].startswith("ERROR line 6")
    assert decode_frame(database, parse_line(lines[0]))[0] == "ESP_WheelSpeeds"


# --------------------------------------------------------------------------------------------
# plot
# --------------------------------------------------------------------------------------------


def test_signal_refs(database):
    assert str(parse_signal_ref("RADAR_Object.Range[3]", database)) == "RADAR_Object.Range[3]"
    for bad, why in [
        ("IMU_Data", "MESSAGE.SIGNAL"),
        ("Nope.YawRate", "no message"),
        ("IMU_Data.Nope", "it has YawRate"),
        ("IMU_Data.YawRate[1]", "not multiplexed"),
    ]:
        with pytest.raises(ValueError, match=why):
            parse_signal_ref(bad, database)


def test_plot_one_subplot_per_unit(tmp_path, database, capsys):
    pytest.importorskip("matplotlib")
    packer = FramePacker(database)
    lines = []
    for k in range(50):
        t = T0_US + k * 20_000
        lines.append(_line(t, packer.encode("IMU_Data", {"YawRate": 0.01 * k, "LatAccel": 0.1})))
        lines.append(_line(t + 1, packer.encode("ADAS_Status", {"TacticalState": k // 20})))
        lines.append(
            _line(t + 2, packer.encode("RADAR_Object", {"ObjectIndex": k % 2, "Range": k}))
        )
    path = tmp_path / "p.log"
    path.write_text("\n".join(lines) + "\n")
    refs = [
        parse_signal_ref(s, database)
        for s in ("IMU_Data.YawRate", "IMU_Data.LatAccel", "ADAS_Status.TacticalState",
                  "RADAR_Object.Range")
    ]  # fmt: skip
    collector = SeriesCollector(database, refs).add_all(LogReader(path))
    assert set(collector.series) == {
        "IMU_Data.YawRate",
        "IMU_Data.LatAccel",
        "ADAS_Status.TacticalState",
        "RADAR_Object.Range[0]",
        "RADAR_Object.Range[1]",
    }
    t, v = collector.series["IMU_Data.YawRate"]
    assert len(t) == 50 and v[10] == pytest.approx(0.1, abs=1e-4)
    fig = canlog.make_figure(collector, T0_US / 1e6, "t")
    labels = sorted(ax.get_ylabel() for ax in fig.axes)
    assert labels == ["[m/s2]", "[m]", "[rad/s]", "enum value"]
    out = tmp_path / "p.png"
    code, stdout, err = _main(
        ["plot", str(path), "--signal", "IMU_Data.YawRate,RADAR_Object.Range[1]",
         "--signal", "ADAS_Status.TacticalState", "--out", str(out), "--to", "0.5"],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000
    assert "3 series" in stdout


def test_plot_without_matplotlib_says_so(tmp_path, monkeypatch, capsys):
    path = tmp_path / "p.log"
    path.write_text("(1.000000) vcan0 0B1#0000000000000000\n")
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    code, _, err = _main(
        ["plot", str(path), "--signal", "IMU_Data.YawRate", "--out", str(tmp_path / "x.png")],
        capsys,
    )
    assert code == 2 and "needs matplotlib" in err and "cao-ecu[plots]" in err


# --------------------------------------------------------------------------------------------
# convert
# --------------------------------------------------------------------------------------------


@pytest.fixture()
def mixed_log(tmp_path, database):
    packer = FramePacker(database)
    lines = []
    for k in range(20):
        t = T0_US + k * 10_000
        lines.append(_line(t, packer.encode("IMU_Data", {"YawRate": 0.01 * k}), "can0"))
        lines.append(_line(t + 3, packer.encode("ADAS_SteerCmd", {}), "can1", " T"))
    lines.append(
        _line(
            T0_US + 300_000,
            can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, data=b"\x01\x02"),
            "can0",
        )
    )
    lines.append("(1700000000.300005) can0 0B1#R8")
    path = tmp_path / "m.log"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(
    ("suffix", "reader", "first_channel", "absolute_to"),
    [
        (".asc", lambda p: can.ASCReader(p, relative_timestamp=False), 0, 1e-6),
        (".blf", can.BLFReader, 0, 1e-3),  # BLF dates its start to the millisecond
        (".mf4", can.MF4Reader, 1, 1e-6),  # python-can's MF4Reader numbers channels as stored
    ],
)
def test_convert_round_trip(mixed_log, tmp_path, capsys, suffix, reader, first_channel,
                            absolute_to):  # fmt: skip
    out = tmp_path / f"m{suffix}"
    if suffix == ".mf4":
        _need_asammdf()
    code, stdout, err = _main(["convert", str(mixed_log), "--out", str(out)], capsys)
    assert code == 0, err
    assert "42 frames" in stdout and "can0 -> channel 1, can1 -> channel 2" in stdout
    ours = list(LogReader(mixed_log))
    back = list(reader(str(out)))
    assert len(back) == len(ours)
    t0 = ours[0].timestamp
    b0 = back[0].timestamp
    assert b0 == pytest.approx(t0, abs=absolute_to)  # dated at the log's start, not at now
    for a, b in zip(ours, back, strict=True):
        assert (b.arbitration_id, b.is_extended_id, b.is_remote_frame, b.dlc) == (
            a.frame_id,
            a.is_extended,
            a.is_remote,
            a.dlc,
        )
        assert bytes(b.data) == (b"" if a.is_remote else a.data)
        assert b.channel == first_channel + (0 if a.iface == "can0" else 1)
        assert b.is_rx == (a.direction != "T")
        assert b.timestamp - b0 == pytest.approx(a.timestamp - t0, abs=2e-6)
        assert b.timestamp == pytest.approx(a.timestamp, abs=absolute_to + 1e-6)


def test_convert_asc_header_is_the_log_start(tmp_path, capsys):
    """python-can dates an ASC file at the time of the conversion and drops the leading zeros
    of the milliseconds (.5 for .005, read back as .500); canlog dates it at the first frame."""
    log = tmp_path / "f.log"
    log.write_text("(1700000000.005123) vcan0 0B1#00\n(1700000000.105124) vcan0 0B1#01\n")
    out = tmp_path / "f.asc"
    assert _main(["convert", str(log), "--out", str(out)], capsys)[0] == 0
    head = out.read_text().splitlines()
    date = datetime.fromtimestamp(1700000000).strftime("%a %b %d %H:%M:%S.005 %Y")
    assert head[0] == f"date {date}" and head[3] == f"Begin Triggerblock {date}"
    back = [m.timestamp for m in can.ASCReader(str(out), relative_timestamp=False)]
    assert back == pytest.approx([1700000000.005123, 1700000000.105124], abs=1e-6)


def _need_asammdf() -> None:
    """The MF4 tests need the optional extra; CI's mdf tier (tools/run test-mdf) sets
    CAO_REQUIRE_MDF=1, so there a missing asammdf fails instead of skipping."""
    if os.environ.get("CAO_REQUIRE_MDF") == "1":
        import asammdf  # noqa: F401
    else:
        pytest.importorskip("asammdf", reason="asammdf not installed (pip install 'cao-ecu[mdf]')")


def test_convert_mf4_of_a_log_it_cannot_date(tmp_path, capsys):
    _need_asammdf()
    log = tmp_path / "late.log"
    log.write_text("(18446744073.000000) vcan0 0B1#00\n")  # 2^64 ns after 1970, less 0.7 s
    code, out, err = _main(["convert", str(log), "--out", str(tmp_path / "m.mf4")], capsys)
    assert code == 2 and out == "" and "an MDF file cannot be dated" in err
    log.write_text("(253402214399.999999) vcan0 0B1#00\n")  # the latest stamp of a line
    for suffix in (".asc", ".blf"):
        code, out, err = _main(["convert", str(log), "--out", str(tmp_path / f"m{suffix}")], capsys)
        assert code == 0, err


def test_convert_mf4_without_asammdf_says_so(mixed_log, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(can.io.mf4, "asammdf", None)
    code, out, err = _main(["convert", str(mixed_log), "--out", str(tmp_path / "m.mf4")], capsys)
    assert code == 2 and "pip install 'cao-ecu[mdf]'" in err and out == ""
    assert not (tmp_path / "m.mf4").exists()


def test_convert_rejects_other_suffixes(mixed_log, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        canlog.main(["convert", str(mixed_log), "--out", str(tmp_path / "x.trc")])
    assert exc.value.code == 2 and ".asc, .blf or .mf4" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# CLI plumbing
# --------------------------------------------------------------------------------------------


def test_progress_line(capsys):
    p = canlog._Progress("canlog stats", enabled=True, interval_s=0.0)
    p(200_000, 50_000_000, 100_000_000)
    p.done()
    err = capsys.readouterr().err
    assert "0.20 M lines" in err and "50.0 % of 100 MB" in err and err.endswith("\n")
    quiet = canlog._Progress("canlog stats", enabled=False, interval_s=0.0)
    quiet(1, 1, None)
    quiet.done()
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("sub", ["decode", "stats", "e2e", "plot", "convert"])
def test_subcommand_help(sub, capsys):
    with pytest.raises(SystemExit) as exc:
        canlog.main([sub, "--help"])
    assert exc.value.code == 0 and "--from" in capsys.readouterr().out


def test_console_script_lists_subcommands_and_reads_stdin(tmp_path, database):
    res = run([script("canlog"), "--help"])
    assert res.returncode == 0
    for sub in ("record", "decode", "stats", "e2e", "plot", "convert"):
        assert f"  {sub} " in res.stdout
    text = "\n".join(synthetic_log(database, 0.1)) + "\n"
    res = run([script("canlog"), "e2e", "-", "--progress"], input=text)
    assert res.returncode == 0 and "e2e: clean" in res.stdout
    res = run([script("canlog"), "stats", str(tmp_path / "missing.log")])
    assert res.returncode == 2 and "cannot read" in res.stderr


# --------------------------------------------------------------------------------------------
# subcommands of other packages: entry points of the group canlog.commands
# --------------------------------------------------------------------------------------------


def _with_plugins(monkeypatch, **targets: str) -> None:
    eps = [EntryPoint(name, value, canlog.PLUGIN_GROUP) for name, value in targets.items()]
    monkeypatch.setattr(
        canlog, "entry_points", lambda group: eps if group == canlog.PLUGIN_GROUP else []
    )


def test_the_bench_adds_kpi_through_its_entry_point():
    (ep,) = [e for e in entry_points(group=canlog.PLUGIN_GROUP) if e.name == "kpi"]
    assert ep.value == "hil_tests.canlog_kpi:command"
    assert "kpi" not in canlog.SUBCOMMANDS  # dbc itself knows nothing of the HIL judge


def test_a_plugin_is_listed_and_run(monkeypatch, capsys):
    _with_plugins(monkeypatch, zz=f"{__name__}:PLUGIN")
    assert canlog.main(["--help"]) == 0
    assert "  zz       a test plugin\n" in capsys.readouterr().out
    assert canlog.main(["zz", "a", "b"]) == 7
    assert capsys.readouterr().out == "['a', 'b']\n"


@pytest.mark.parametrize(
    ("target", "says"),
    [
        ("no_such_module_xyz:command", "ModuleNotFoundError: No module named 'no_such_module_xyz'"),
        (f"{__name__}:NOT_A_COMMAND", "is no canlog command"),
        (f"{__name__}:broken_factory", "RuntimeError: boom"),
    ],
)
def test_a_broken_plugin_is_one_line_never_a_traceback(monkeypatch, capsys, target, says):
    _with_plugins(monkeypatch, bad=target)
    assert canlog.main(["bad", "x"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and len(cap.err.splitlines()) == 1, cap.err
    assert cap.err.startswith("canlog bad: plugin 'bad' (") and says in cap.err
    assert canlog.main(["--help"]) == 0  # the listing still works, and says what is wrong
    assert f"  bad      (broken: plugin 'bad' ({target})" in capsys.readouterr().out


def test_a_plugin_cannot_replace_a_builtin(monkeypatch, capsys):
    _with_plugins(monkeypatch, stats=f"{__name__}:PLUGIN")
    with pytest.raises(SystemExit):  # the built-in's own parser
        canlog.main(["stats", "--help"])
    assert "--from" in capsys.readouterr().out


def _plugin_main(args: list[str]) -> int:
    print(args)
    return 7


def broken_factory() -> canlog.CanlogCommand:
    raise RuntimeError("boom")


PLUGIN = canlog.CanlogCommand(help="a test plugin", main=_plugin_main)
NOT_A_COMMAND = 42


# --------------------------------------------------------------------------------------------
# input that is no log, compressed logs, bad options: one line on stderr and exit status 2
# --------------------------------------------------------------------------------------------

_OUT_ARGS = {
    "convert": lambda tmp: ["--out", str(tmp / "o.asc")],
    "plot": lambda tmp: ["--signal", "IMU_Data.YawRate", "--out", str(tmp / "p.png")],
    "kpi": lambda tmp: ["--scenario", "t4_overtake_straight"],
}
_SUBS = ["decode", "stats", "e2e", "convert", "plot", "kpi"]

#: what -> (file content, or None for a directory; what the error says)
_NOT_LOGS = {
    "a directory": (None, "Is a directory"),
    "an empty file": (b"", "empty log (0 bytes)"),
    "blank lines": (b"\n \n\t\r\n", "empty log (3 blank lines, no frame)"),
    "an empty .gz": (gzip.compress(b""), "empty log (0 bytes)"),
    "binary garbage": (bytes(range(256)) * 12, "none of its 13 lines is a frame (line 1: "),
    "long garbage": (b"no frame here\n" * 1000, "none of its first 20 lines is a frame"),
    "a BLF file": (b"LOGG" + bytes(140), "not a candump -l log but a Vector BLF file"),
    "an ASC file": (
        b"date Thu Jan 01 00:00:00.000 2026\nbase hex  timestamps absolute\n",
        "not a candump -l log but a Vector ASC file",
    ),  # fmt: skip
    "a truncated .gz": (gzip.compress(b"(1.000000) vcan0 0B1#00\n" * 100)[:20], "gzip data"),
}


def _code(argv: list[str]) -> int:
    try:
        return canlog.main(argv)
    except SystemExit as exc:  # argparse
        assert isinstance(exc.code, int)
        return exc.code


@pytest.mark.parametrize("sub", _SUBS)
@pytest.mark.parametrize("what", list(_NOT_LOGS))
def test_input_that_is_no_log_is_one_line_and_exit_2(sub, what, tmp_path, capsys):
    content, says = _NOT_LOGS[what]
    log = tmp_path
    if content is not None:
        log = tmp_path / "x.log"
        log.write_bytes(content)
    extra = _OUT_ARGS[sub](tmp_path) if sub in _OUT_ARGS else []
    code = _code([sub, str(log), *extra])
    cap = capsys.readouterr()
    assert code == 2, (cap.out, cap.err)
    assert cap.out == "" and len(cap.err.splitlines()) == 1 and says in cap.err, cap.err
    assert cap.err.startswith(f"canlog {sub}: ")
    assert not (tmp_path / "o.asc").exists() and not (tmp_path / "p.png").exists()


def test_an_empty_stdin_is_no_log(tmp_path):
    res = run([script("canlog"), "e2e", "-"], input="")
    assert res.returncode == 2 and res.stderr == "canlog e2e: -: empty log (0 bytes)\n"
    res = run([script("canlog"), "stats", "-"], input="\n\n")
    assert res.returncode == 2 and "empty log (2 blank lines, no frame)" in res.stderr


def _compressed(kind: str, blob: bytes) -> bytes:
    pack: dict[str, Callable[[bytes], bytes]] = {
        "gz": gzip.compress, "bz2": bz2.compress, "xz": lzma.compress, "": bytes
    }  # fmt: skip
    return pack[kind](blob)


@pytest.mark.parametrize("sub", ["decode", "stats", "e2e", "convert"])
def test_every_subcommand_reads_compressed_logs(sub, tmp_path, capsys, corrupted_log):
    """gzip, bzip2 and xz, told by their first bytes: a .gz named .log and a plain log named
    .gz read as what they are."""
    blob = ("\n".join(corrupted_log) + "\n").encode()
    outputs = []
    for i, (kind, name) in enumerate(
        [
            ("", "p.log"),
            ("gz", "c.log.gz"),
            ("bz2", "c.log.bz2"),
            ("xz", "c.log.xz"),
            ("gz", "misnamed.log"),
            ("", "plain.log.gz"),
        ]
    ):
        log = tmp_path / name
        log.write_bytes(_compressed(kind, blob))
        out = tmp_path / f"o{i}.asc"
        code = _code([sub, str(log)] + (["--out", str(out)] if sub == "convert" else []))
        cap = capsys.readouterr()
        assert "not a candump" not in cap.err and "line 1:" not in cap.err, cap.err
        outputs.append((code, out.read_bytes() if sub == "convert" else cap.out))
    assert outputs[0][0] == (1 if sub == "e2e" else 0)  # the E2E errors of the log
    assert all(o == outputs[0] for o in outputs)


def test_kpi_reads_compressed_logs_and_lists_their_bad_lines(tmp_path, capsys, database):
    lines = list(synthetic_log(database, 0.3, t0_s=T0_US / 1e6))
    lines[4:4] = ["not a frame"]
    log = tmp_path / "run.log"  # gzip, whatever its name
    log.write_bytes(gzip.compress(("\n".join(lines) + "\n").encode()))
    code = _code(["kpi", str(log), "--scenario", "t4_overtake_straight", "--json"])
    cap = capsys.readouterr()
    assert code == 1  # a 0.3 s synthetic log does not pass the scenario's checks
    assert cap.err.splitlines() == [
        f"canlog kpi: {log}: line 5: not a candump -l line '(sec.usec) iface ID#DATA': "
        "'not a frame'"
    ]
    assert json.loads(cap.out)["log_line_errors"] == 1


def test_bad_lines_are_listed_with_their_numbers(tmp_path, capsys, database):
    lines = list(synthetic_log(database, 0.1, t0_s=T0_US / 1e6))
    lines[3:3] = ["hello"]
    lines[7:7] = ["(1.0) vcan0 1234#00"]
    log = tmp_path / "b.log"
    log.write_text("\n".join(lines) + "\n")
    code, out, err = _main(["e2e", str(log)], capsys)
    assert code == 1
    assert err.splitlines() == [
        f"canlog e2e: {log}: line 4: not a candump -l line '(sec.usec) iface ID#DATA': 'hello'",
        f"canlog e2e: {log}: line 8: ID must be 3 (standard) or 8 (extended) hex digits: "
        "'(1.0) vcan0 1234#00'",
    ]
    assert "bad lines (2, each on stderr): line 4, line 8" in out
    code, out, err = _main(["e2e", str(log), "--json"], capsys)
    assert [e.split(":")[0] for e in json.loads(out)["line_errors"]] == ["line 4", "line 8"]


@pytest.mark.parametrize(
    "argv",
    [
        ["decode", "--from", "nan"],
        ["decode", "--from", "inf"],
        ["decode", "--from", "1e308"],
        ["decode", "--to", "-1e308"],
        ["decode", "--to", "soon"],
        ["stats", "--from", "nan"],
        ["stats", "--window", "nan"],
        ["stats", "--window", "inf"],
        ["stats", "--window", "0"],
        ["stats", "--bitrate", "0"],
        ["stats", "--bitrate", "-500000"],
        ["e2e", "--to", "inf"],
        ["e2e", "--from", "2", "--to", "1"],
        ["convert", "--to", "nan", "--out", "x.asc"],
        ["plot", "--from", "inf", "--signal", "IMU_Data.YawRate", "--out", "x.png"],
    ],
)
def test_bad_options_are_one_error_and_exit_2(argv, tmp_path, capsys, database):
    log = tmp_path / "g.log"
    log.write_text("\n".join(synthetic_log(database, 0.1)) + "\n")
    argv = [a if not a.startswith("x.") else str(tmp_path / a) for a in argv]
    code = _code([argv[0], str(log), *argv[1:]])
    cap = capsys.readouterr()
    assert code == 2 and cap.out == ""
    last = cap.err.splitlines()[-1]
    assert last.startswith(f"canlog {argv[0]}: ") and "Traceback" not in cap.err
    assert ("error: argument" in last) or ("--to" in last)


# --------------------------------------------------------------------------------------------
# the reader: compressed input, and input that must be a log
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["gz", "bz2", "xz"])
def test_reader_decompresses_by_content(kind, tmp_path, database):
    blob = ("\n".join(synthetic_log(database, 0.2)) + "\nbad\n").encode()
    plain = LogReader(io.BytesIO(blob))
    want = (list(plain), [str(e) for e in plain.errors])
    path = tmp_path / "log.txt"
    path.write_bytes(_compressed(kind, blob))
    with LogReader(path) as r:
        assert (list(r), [str(e) for e in r.errors]) == want
        assert r.compression == {"gz": "gzip", "bz2": "bzip2", "xz": "xz"}[kind]
    assert open_log(path).read() == blob.decode()  # the text reader of the HIL report


def test_damaged_compressed_log_keeps_the_frames_before_the_damage(database):
    blob = ("\n".join(synthetic_log(database, 2.0)) + "\n").encode()
    packed = gzip.compress(blob)
    for cut in (packed[: len(packed) // 2], packed[:-4]):  # truncated
        r = LogReader(io.BytesIO(cut), require_frames=True)
        frames = list(r)
        assert frames and r.bad_lines == 1
        (e,) = r.errors
        assert e.line_no == len(frames) + 1 and e.why.startswith("gzip data damaged")
        assert [f.line_no for f in frames] == list(range(1, len(frames) + 1))
    # corrupt: deflate passes garbage on until the CRC at the end says so
    r = LogReader(io.BytesIO(packed[:-30] + b"\x00" * 30), require_frames=True)
    frames = list(r)
    assert len(frames) > 2500 and r.errors[-1].why.startswith("gzip data damaged")
    assert r.errors[-1].line_no == r.lines


def test_require_frames_tells_an_empty_input_and_no_log_from_a_log():
    good = b"(1.000000) vcan0 0B1#00\n"
    with pytest.raises(EmptyLogError, match=r"empty log \(0 bytes\)"):
        list(LogReader(io.BytesIO(b""), require_frames=True))
    with pytest.raises(EmptyLogError, match=r"empty log \(2 blank lines"):
        list(LogReader(io.BytesIO(b"\n \n"), require_frames=True))
    with pytest.raises(NotALogError, match="none of its 2 lines is a frame"):
        list(LogReader(io.BytesIO(b"a\n\nb\n"), require_frames=True))
    with pytest.raises(NotALogError, match="none of its first 20 lines"):
        list(LogReader(io.BytesIO(b"x\n" * 20 + good), require_frames=True))
    with pytest.raises(NotALogError, match="but an ASAM MDF file"):
        list(LogReader(io.BytesIO(b"MDF     4.10" + bytes(50)), require_frames=True))
    # 19 bad lines, then a frame: a log; its bad lines are reported, in order, once it is one
    seen: list[int] = []
    r = LogReader(
        io.BytesIO(b"x\n" * 19 + good + b"y\n"),
        on_error=lambda e: seen.append(e.line_no),
        require_frames=True,
    )
    it = iter(r)
    assert next(it).line_no == 20 and seen == list(range(1, 20))
    assert list(it) == [] and seen == [*range(1, 20), 21] and r.bad_lines == 20
    # without require_frames nothing changes: an empty input has no frames
    assert list(LogReader(io.BytesIO(b""))) == [] and list(LogReader(io.BytesIO(b"x\n"))) == []


def test_gzip_magic_on_garbage_is_damage_not_a_crash():
    blob = b"\x1f\x8b not gzip at all\n(1.000000) vcan0 0B1#00\n"
    r = LogReader(io.BytesIO(blob))
    assert list(r) == [] and r.compression == "gzip"
    (e,) = r.errors
    assert e.line_no == 1 and e.why.startswith("gzip data damaged")
    with pytest.raises(NotALogError, match="gzip data damaged"):
        list(LogReader(io.BytesIO(blob), require_frames=True))
    raw = LogReader(io.BytesIO(blob), decompress=False)  # the bytes as lines, for fuzzing
    assert [f.line_no for f in raw] == [2] and raw.bad_lines == 1
