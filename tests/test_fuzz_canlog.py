"""Fuzzing of the candump log readers (issue #9, item 5): a bad line is reported with its
line number, and every good line around it is kept.

A log is drawn as a list of lines, each a valid ``candump -l`` line of a known frame (standard,
extended, remote ``R``/``R5``, CAN FD ``##F``, error frames, ``candump -x`` direction flags,
``.``-separated bytes, the ``_D`` raw-DLC suffix, CRLF ends), a known-bad line (bad time stamp,
missing parts, bad hex, odd-length or over-long data, bad IDs, NUL and non-UTF-8 bytes), or a
blank line. Every reader of the project (``dbc.log.reader.LogReader`` in chunks of any size,
``iter_log`` over text lines, ``ecu.runtime.replay.read_frames`` and ``hil_tests.kpi.read_run_log``
over a file) must give exactly the good lines' frames, in order, and one error per bad line
naming that line. The tests complement ``tests/test_canlog.py`` (fast path = full grammar,
random bytes, chunking), which they do not repeat.

``CAO_FUZZ_EXAMPLES`` (set by ``tools/fuzz.py``) raises the number of examples.
"""

from __future__ import annotations

import bz2
import gzip
import io
import lzma
from typing import NamedTuple

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbc.log.reader import (
    EmptyLogError,
    LogLineError,
    LogReader,
    NotALogError,
    iter_log,
    parse_line,
)
from ecu.runtime.replay import read_frames
from hil_tests.kpi import read_run_log
from tests.fuzz_support import fuzz_settings, scratch_dir

_SCRATCH = scratch_dir("cao_fuzz_canlog_")

CAN_ERR_FLAG = 0x20000000
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


class Expected(NamedTuple):
    """What a valid line must parse to (the fields of LogFrame that the line fixes)."""

    time_us: int
    iface: str
    frame_id: int
    is_extended: bool
    data: bytes
    dlc: int
    is_remote: bool
    is_error: bool
    is_fd: bool
    fd_flags: int
    direction: str


def _got(f) -> Expected:
    return Expected(
        f.time_us, f.iface, f.frame_id, f.is_extended, f.data, f.dlc, f.is_remote,
        f.is_error, f.is_fd, f.fd_flags, f.direction,
    )  # fmt: skip


# --------------------------------------------------------------------------------------------
# valid lines
# --------------------------------------------------------------------------------------------
def _hex(data: bytes, dots: bool, lower: bool) -> str:
    h = data.hex() if lower else data.hex().upper()
    if dots:
        return ".".join(h[i : i + 2] for i in range(0, len(h), 2))
    return h


@st.composite
def valid_line(draw) -> tuple[bytes, Expected]:
    t_us = draw(st.integers(0, 10**13 - 1))
    iface = draw(st.sampled_from(["vcan0", "can0", "can1", "any", "slcan12"]))
    pad = draw(st.sampled_from(["", " "]))  # candump right-aligns several interface names
    kind = draw(st.sampled_from(["std", "ext", "remote", "fd", "error", "raw_dlc"]))
    extended = kind in ("ext", "error") or (kind != "std" and draw(st.booleans()))
    frame_id = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
    data, dlc, remote, error, fd, flags = b"", 0, False, False, False, 0
    lower, dots = draw(st.booleans()), draw(st.booleans())
    if kind == "remote":
        remote = True
        dlc = draw(st.integers(0, 8))
        body = "R" + (str(dlc) if dlc or draw(st.booleans()) else "")
        if body == "R0":
            body = "R"  # candump writes a zero length as plain R
    elif kind == "fd":
        fd = True
        data = draw(st.binary(min_size=0, max_size=64).filter(lambda b: len(b) in FD_LENGTHS))
        flags = draw(st.integers(0, 15))
        body = f"#{flags:X}{_hex(data, False, lower)}"
        dlc = len(data)
    elif kind == "raw_dlc":
        data = draw(st.binary(min_size=8, max_size=8))
        dlc = draw(st.integers(9, 15))
        body = f"{_hex(data, dots, lower)}_{dlc:X}"
    else:
        error = kind == "error"
        data = draw(st.binary(max_size=8))
        body = _hex(data, dots and len(data) > 1, lower)
        dlc = len(data)
    raw_id = frame_id | (CAN_ERR_FLAG if error else 0)
    ident = f"{raw_id:08X}" if extended else f"{raw_id:03X}"
    direction = draw(st.sampled_from(["", "", "R", "T"]))
    tail = f" {direction}" if direction else ""
    end = draw(st.sampled_from(["", "", "\r", " ", "\t"]))  # CRLF ends, trailing blanks
    sec, usec = divmod(t_us, 1_000_000)
    line = f"({sec:010d}.{usec:06d}) {pad}{iface} {ident}#{body}{tail}{end}"
    exp = Expected(t_us, iface, frame_id, extended, data, dlc, remote, error, fd, flags, direction)
    return line.encode("ascii"), exp


# --------------------------------------------------------------------------------------------
# bad lines: each is malformed whatever the draw (checked against the parser's reason)
# --------------------------------------------------------------------------------------------
_GOOD = "(1700000000.123456) vcan0 123#0011"

_BAD_LINES: list[tuple[bytes, str]] = [
    (b"(abc.123456) vcan0 123#00", "not a candump -l line"),
    (b"(1700000000) vcan0 123#00", "not a candump -l line"),  # no fraction
    (b"(1700000000.) vcan0 123#00", "not a candump -l line"),
    (b"(-1.000000) vcan0 123#00", "not a candump -l line"),
    (b"1700000000.123456 vcan0 123#00", "not a candump -l line"),  # no parentheses
    (b"(1.0000001234) vcan0 123#00", "not a candump -l line"),  # 10 fraction digits
    (b"(1.000000 vcan0 123#00", "not a candump -l line"),
    (b"(1.000000) 123#00", "not a candump -l line"),  # no interface
    (b"(1.000000) vcan0", "not a candump -l line"),  # no frame
    (b"(1.000000)", "not a candump -l line"),
    (b"vcan0 123#00", "not a candump -l line"),
    (b"(1.000000) vcan0 123", "not a candump -l line"),  # no '#'
    (b"(1.000000) vcan0 #00", "not a candump -l line"),  # no ID
    (b"(1.000000) vcan0 12G#00", "not a candump -l line"),
    (b"(1.000000) vcan0 123#0G", "not a candump -l line"),  # not a data character
    (b"(1.000000) vcan0 123#0", "whole bytes"),  # odd length
    (b"(1.000000) vcan0 123#00112", "whole bytes"),
    (b"(1.000000) vcan0 123#00.", "whole bytes"),
    (b"(1.000000) vcan0 123#001122334455667788", "0..8 bytes"),  # 9 bytes classic
    (b"(1.000000) vcan0 123##1" + b"00" * 65, "not a CAN FD length"),
    (b"(1.000000) vcan0 123##1" + b"00" * 9, "not a CAN FD length"),
    (b"(1.000000) vcan0 123##", "flags digit"),
    (b"(1.000000) vcan0 123##G00", "not a candump -l line"),
    (b"(1.000000) vcan0 123#R9", "whole bytes"),  # remote length above 8
    (b"(1.000000) vcan0 123#0011_9", "needs 8 data bytes"),
    (b"(1.000000) vcan0 12#00", "3 (standard) or 8 (extended)"),
    (b"(1.000000) vcan0 1234#00", "3 (standard) or 8 (extended)"),
    (b"(1.000000) vcan0 800#00", "standard ID above 0x7FF"),
    (b"(1.000000) vcan0 40000000#00", "above 0x3FFFFFFF"),
    (b"(253402214400.000000) vcan0 123#00", "time stamp after the year 9999"),
    (b"(99999999999999999999.999999) vcan0 123#00", "time stamp after the year 9999"),
    (b"(1.000000) vcan0 123#00 X", "not a candump -l line"),  # bad direction flag
    (b"(1.000000) vcan0 123#00 R T", "not a candump -l line"),
    (_GOOD.encode() + b"\x00", "not a candump -l line"),  # NUL bytes
    (b"\x00" + _GOOD.encode(), "not a candump -l line"),
    # non-ASCII: "not a candump -l line" from bytes, "not ASCII" from decoded text
    (_GOOD.replace("vcan0", "vc\xe4n0").encode("latin-1"), ""),
    (_GOOD.encode() + b"\xff\xfe", ""),  # non-UTF-8
    ("(1.000000) vcän0 123#00".encode(), ""),  # UTF-8, not ASCII
    (b"\xef\xbb\xbf" + _GOOD.encode(), ""),  # a byte-order mark
]


@st.composite
def bad_line(draw) -> tuple[bytes, str]:
    if draw(st.booleans()):
        return draw(st.sampled_from(_BAD_LINES))
    # a valid line with one field mutated into something the grammar never accepts
    good, _ = draw(valid_line())
    good = good.rstrip()
    cut = draw(st.sampled_from(["ts", "id", "body"]))
    ts, rest = good.split(b")", 1)
    if cut == "ts":
        return b"(" + draw(st.sampled_from([b"x", b"", b"1", b"1.x", b"1.1.1"])) + b")" + rest, ""
    if cut == "id":
        head, _, tail = good.partition(b" " if b"  " not in good else b"  ")
        iface_frame = tail.split(b"#", 1)
        bad_id = draw(st.sampled_from([b"", b"1", b"12", b"1234", b"123456789", b"XYZ"]))
        front = iface_frame[0].rsplit(b" ", 1)[0]
        return head + b" " + front + b" " + bad_id + b"#" + iface_frame[1], ""
    return good.split(b"#", 1)[0] + b"#" + draw(st.sampled_from([b"0", b"ZZ", b"00.", b"0_0"])), ""


# --------------------------------------------------------------------------------------------
# whole logs
# --------------------------------------------------------------------------------------------
class Log(NamedTuple):
    blob: bytes
    expected: list[tuple[int, Expected]]
    """(line number, frame) of every good line."""
    bad: list[tuple[int, str]]
    """(line number, expected reason or '') of every bad line."""
    lines: int


@st.composite
def candump_log(draw, max_lines: int = 30) -> Log:
    kinds = draw(st.lists(st.sampled_from("gggbbe"), max_size=max_lines))
    newline = draw(st.sampled_from([b"\n", b"\r\n"]))
    parts, expected, bad = [], [], []
    for no, k in enumerate(kinds, start=1):
        if k == "g":
            line, exp = draw(valid_line())
            expected.append((no, exp))
        elif k == "b":
            line, why = draw(bad_line())
            bad.append((no, why))
        else:
            line = draw(st.sampled_from([b"", b" ", b"\t", b"\r"]))
        parts.append(line)
    blob = newline.join(parts)
    if parts and draw(st.booleans()):
        blob += newline
    lines = blob.split(b"\n")
    if lines[-1] == b"":
        lines.pop()  # a last line without a newline is a line, an empty one is not
    return Log(blob, expected, bad, len(lines))


def _check(log: Log, frames, errors: list, reader: str) -> None:
    got = [(f.line_no, _got(f)) for f in frames]
    assert got == log.expected, reader
    assert [e.line_no for e in errors] == [n for n, _ in log.bad], (reader, errors)
    for e, (n, why) in zip(errors, log.bad, strict=True):
        assert str(e).startswith(f"line {n}: "), str(e)
        if why:
            assert why in e.why, (reader, e.why, why)


@fuzz_settings(300)
@given(candump_log(), st.integers(1, 200))
def test_log_reader_keeps_every_good_line_and_names_every_bad_one(log, chunk):
    reader = LogReader(io.BytesIO(log.blob), chunk_bytes=chunk)
    frames = list(reader)
    _check(log, frames, reader.errors, "LogReader")
    assert reader.frames == len(log.expected) and reader.bad_lines == len(log.bad)
    assert reader.lines == log.lines


@fuzz_settings(200)
@given(candump_log(), st.integers(1, 6), st.integers(1, 200))
def test_a_log_must_have_a_frame_before_its_probe_runs_out(log, probe, chunk):
    """``require_frames``: the same frames and errors as without, or, for no log at all,
    EmptyLogError (nothing but blank lines) / NotALogError (``probe`` bad lines before any
    frame)."""
    good = [n for n, _ in log.expected]
    bad_before = [n for n, _ in log.bad if not good or n < good[0]]
    reader = LogReader(io.BytesIO(log.blob), chunk_bytes=chunk, require_frames=True,
                       probe_lines=probe)  # fmt: skip
    if not good and not log.bad:
        with pytest.raises(EmptyLogError):
            list(reader)
    elif len(bad_before) >= probe or not good:
        with pytest.raises(NotALogError) as info:
            list(reader)
        assert f"(line {log.bad[0][0]}: " in str(info.value)
    else:
        frames = list(reader)
        _check(log, frames, reader.errors, "LogReader(require_frames=True)")


@fuzz_settings(100)
@given(candump_log(), st.sampled_from([gzip.compress, bz2.compress, lzma.compress]))
def test_compressed_logs_read_as_the_plain_ones(log, compress):
    reader = LogReader(io.BytesIO(compress(log.blob)), chunk_bytes=64)
    frames = list(reader)
    _check(log, frames, reader.errors, f"LogReader({compress.__module__})")
    assert reader.lines == log.lines and reader.bytes_read == len(log.blob)


@fuzz_settings(200)
@given(candump_log())
def test_iter_log_over_text_lines(log):
    """``iter_log`` over ``str`` lines (split on ``\\n`` only, as a file of ``candump``)."""
    text = log.blob.decode("ascii", "replace")
    errors: list[LogLineError] = []
    frames = list(iter_log(text.split("\n")[: log.lines], errors))
    _check(log, frames, errors, "iter_log")


def _no_bare_cr(log: Log) -> bool:
    """Logs in which no line holds a CR other than at its end (the text-mode readers split
    lines on a bare CR: see test_text_readers_count_lines_as_the_file_does)."""
    return b"\r" not in log.blob.replace(b"\r\n", b"\n").rstrip(b"\r")


@fuzz_settings(60)
@given(candump_log().filter(_no_bare_cr), st.booleans())
def test_replay_reader(log, compressed):
    path = _SCRATCH / ("replay.log.gz" if compressed else "replay.log")
    path.write_bytes(gzip.compress(log.blob) if compressed else log.blob)
    frames, errors = read_frames(path)
    _check(log, frames, errors, "ecu.runtime.replay.read_frames")


@fuzz_settings(40)
@given(candump_log().filter(_no_bare_cr))
def test_kpi_reader_counts_every_frame_and_bad_line(log):
    path = _SCRATCH / "kpi.log"
    path.write_bytes(log.blob)
    run = read_run_log(path)
    assert run.frames == len(log.expected)
    assert [int(e.split(":")[0].removeprefix("line ")) for e in run.line_errors] == [
        n for n, _ in log.bad
    ]


# --------------------------------------------------------------------------------------------
# single lines, and examples
# --------------------------------------------------------------------------------------------
@fuzz_settings(500)
@given(valid_line())
def test_every_valid_line_parses_to_its_frame(item):
    line, exp = item
    assert _got(parse_line(line, 3)) == exp
    assert _got(parse_line(line.decode("ascii"), 3)) == exp


@fuzz_settings(300)
@given(bad_line(), st.integers(1, 10**9))
def test_every_bad_line_is_a_line_error(item, line_no):
    line, why = item
    with pytest.raises(LogLineError) as info:
        parse_line(line, line_no)
    assert info.value.line_no == line_no and str(info.value).startswith(f"line {line_no}: ")
    assert why in info.value.why
    assert len(str(info.value)) < 200  # the line is quoted shortened


@fuzz_settings(300)
@given(st.binary(max_size=120), st.integers(1, 10**6))
def test_any_bytes_parse_or_are_a_line_error(line, line_no):
    try:
        f = parse_line(line, line_no)
    except LogLineError as exc:
        assert exc.line_no == line_no
        return
    if f is not None:  # whatever parses is a well-formed frame
        assert 0 <= f.frame_id <= (0x1FFFFFFF if f.is_extended else 0x7FF)
        assert len(f.data) <= (64 if f.is_fd else 8) and f.time_us >= 0
        assert f.direction in ("", "R", "T") and not (f.is_remote and f.data)


def test_text_readers_count_lines_as_the_file_does():
    blob = b"(1.000000) vcan0 123#00\n(1.000001) vcan0\r124#01\n(1.000002) vcan0 125#0\n"
    reader = LogReader(io.BytesIO(blob))
    assert [f.line_no for f in reader] == [1, 2] and [e.line_no for e in reader.errors] == [3]
    path = _SCRATCH / "cr.log"
    path.write_bytes(blob)
    frames, errors = read_frames(path)
    assert [f.line_no for f in frames] == [1, 2] and [e.line_no for e in errors] == [3]


def test_truncated_gzip_log_keeps_the_frames_before_the_damage():
    blob = b"".join(b"(1.%06d) vcan0 123#00\n" % i for i in range(2000))
    packed = gzip.compress(blob)
    path = _SCRATCH / "cut.log.gz"
    path.write_bytes(packed[: len(packed) // 2])
    frames, errors = read_frames(path)
    assert frames and errors  # the damage reported as an error, the frames before it kept


def test_unreadable_logs_give_a_clear_os_error():
    with pytest.raises(FileNotFoundError, match="no_such.log"):
        LogReader(_SCRATCH / "no_such.log")
    with pytest.raises(IsADirectoryError):
        LogReader(_SCRATCH)
    with pytest.raises(FileNotFoundError, match="no_such.log"):
        read_frames(_SCRATCH / "no_such.log")


def test_overlong_line_mid_log_keeps_its_neighbours():
    lines = [b"(1.000000) vcan0 123#00", b"(1.000001) vcan0 123#" + b"00" * 3000, b""]
    lines += [b"(1.000002) vcan0 124#01\r", b"\xff" * 50, b"(1.000003) vcan0 1ABCDEF0#R5"]
    reader = LogReader(io.BytesIO(b"\n".join(lines)), chunk_bytes=7, max_line_bytes=1000)
    frames = list(reader)
    assert [f.line_no for f in frames] == [1, 4, 6]
    assert [(e.line_no, e.why) for e in reader.errors] == [
        (2, "line longer than 1000 bytes"),
        (5, "not a candump -l line '(sec.usec) iface ID#DATA'"),
    ]
