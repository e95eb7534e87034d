"""Reusable pieces for candump logs: streaming reader, decoding, timing/load stats, E2E scan.

Everything here streams: a log is read chunk by chunk and only per-ID summaries (and, for
:class:`SeriesCollector`, the chosen signals) are kept, so a multi-GB log never sits in memory.

* :class:`LogReader` / :func:`parse_line` / :func:`iter_log`: can-utils ``candump -l`` lines
  (``(sec.usec) iface ID#DATA``), including extended IDs, remote frames (``ID#R``, ``ID#R5``),
  ``.``-separated data, the ``_D`` raw-DLC suffix, CAN FD (``ID##F...``), error frames
  (``CAN_ERR_FLAG`` in an 8-digit ID) and ``candump -x``'s trailing `` R``/`` T`` direction flag.
  A bad line (also non-ASCII garbage) becomes a :class:`LogLineError` naming its line number,
  and reading goes on. gzip, bzip2 and xz logs are read as such (told by their first bytes,
  :func:`open_log` too); with ``require_frames`` an empty input or one that is no candump log
  at all raises :class:`LogFormatError` instead of yielding nothing.
* :class:`FrameDecoder`: SI values and enum names of one frame, per-ID objects cached.
* :class:`LogStats`: per ID count, rate, inter-arrival p50/p99/max and jitter against the DBC's
  ``GenMsgCycleTime`` (per multiplexer slot for messages with ``FramesPerCycle`` > 1), and the
  bus load over the log and over the worst 100 ms window, both with the worst-case stuffing
  bound of :func:`dbc.busload.worst_case_frame_bits` and with the stuff bits each logged frame
  really needs (:func:`frame_bits_exact`).
* :class:`E2EScanner`: counter/CRC/length/range rejections per ID, counted by
  :class:`dbc.codec.FrameParser` itself.
* :class:`SeriesCollector`: time series of chosen signals (for plots and KPI reports).

Percentiles are nearest-rank over the exact microsecond inter-arrival times (candump time stamps
are whole microseconds, so a histogram of them is exact and bounded in size).
"""

from __future__ import annotations

import binascii
import bz2
import gzip
import lzma
import math
import os
import re
import weakref
import zlib
from array import array
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import BinaryIO, NamedTuple, TextIO

import can
import numpy as np

from dbc.busload import BITRATE_BPS
from dbc.codec import (
    COUNTER_SIGNAL,
    CRC_SIGNAL,
    CanDatabase,
    FrameParser,
    MessageSpec,
    Reject,
    e2e_crc,
)

# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------

#: A longer line is malformed (a candump line of a 64-byte CAN FD frame is < 200 bytes).
MAX_LINE_BYTES = 4096
CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
CANFD_BRS = 0x01
CANFD_ESI = 0x02
#: Latest time stamp a line may carry [s]: 9999-12-30 23:59:59 UTC, a day before the last one
#: an ASC, BLF or MDF file (and Python's datetime) can date in any time zone. can-utils writes
#: up to 20 digits of seconds; a later stamp is a bad line.
MAX_TIME_S = 253_402_214_399
_FD_LENGTHS = frozenset((0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64))

_LINE = re.compile(
    rb"\s*\((\d{1,20})\.(\d{1,9})\)\s+([!-~]{1,64})\s+([0-9A-Fa-f]{1,8})#(#?)"
    rb"([0-9A-Fa-f._Rr]*)(?:\s+([RT]))?\s*"
)
_HEX_BODY = re.compile(rb"[0-9A-Fa-f]*")
_REMOTE_BODY = re.compile(rb"[Rr]([0-8])?(?:_([9A-Fa-f]))?")
_DATA_BODY = re.compile(rb"((?:[0-9A-Fa-f]{2}\.?)*)(?:_([9A-Fa-f]))?")


class LogLineError(ValueError):
    """A line that is not a candump ``-l`` frame line; ``line_no`` is 1-based."""

    def __init__(self, line_no: int, line: str | bytes, why: str) -> None:
        text = line.decode("ascii", "backslashreplace") if isinstance(line, bytes) else line
        super().__init__(f"line {line_no}: {why}: {text.strip()[:80]!r}")
        self.line_no = line_no
        self.why = why


class LogFrame(NamedTuple):
    """One logged frame. ``frame_id`` carries no flag bits; ``time_us`` is the exact stamp."""

    line_no: int
    timestamp: float
    iface: str
    frame_id: int
    is_extended: bool
    data: bytes
    dlc: int
    """Data length code: ``len(data)``, the requested length of a remote frame, or the raw
    9..15 of an 8-byte classic frame written with the ``_D`` suffix."""
    is_remote: bool
    is_error: bool
    """An error frame (``CAN_ERR_FLAG``); ``frame_id`` then holds the error class bits."""
    is_fd: bool
    fd_flags: int
    """CAN FD flags digit (BRS 0x1, ESI 0x2)."""
    direction: str
    """``"R"``/``"T"`` from ``candump -x``, else ``""``."""
    time_us: int

    def to_message(self, channel: int | str | None = None) -> can.Message:
        """The frame as python-can's :class:`can.Message`, every flag kept (a receiver such as
        :class:`dbc.codec.FrameParser` then sees what the bus carried: a remote, error or
        CAN FD frame, the raw DLC)."""
        return can.Message(
            timestamp=self.timestamp,
            arbitration_id=self.frame_id,
            is_extended_id=self.is_extended,
            is_remote_frame=self.is_remote,
            is_error_frame=self.is_error,
            is_fd=self.is_fd,
            bitrate_switch=bool(self.fd_flags & CANFD_BRS),
            error_state_indicator=bool(self.fd_flags & CANFD_ESI),
            is_rx=self.direction != "T",
            channel=channel,
            dlc=self.dlc,
            data=self.data,
            check=False,
        )


_IFACES: dict[bytes, str] = {}
"""Interface names already validated by :func:`_parse_slow` (bounded)."""
_MAX_IFACES = 4096
_HEX_DIGITS = b"0123456789abcdefABCDEF"
_new_frame = tuple.__new__


def _parse(raw: bytes, line_no: int) -> LogFrame | None:
    """Parse one line (bytes, with or without its newline); a fast path for the common
    ``(sec.usec) iface III#DATA`` form, the full grammar of :func:`_parse_slow` otherwise
    (both give the same result for every input; the tests check that)."""
    parts = raw.split()
    n = len(parts)
    if n == 3:
        ts, iface_b, frame = parts
        direction = ""
    elif n == 4 and (parts[3] == b"R" or parts[3] == b"T"):
        ts, iface_b, frame, d = parts
        direction = "R" if d == b"R" else "T"
    else:
        return _parse_slow(raw, line_no)
    iface = _IFACES.get(iface_b)
    if iface is None or ts[:1] != b"(" or ts[-1:] != b")":
        return _parse_slow(raw, line_no)
    sec, _, frac = ts[1:-1].partition(b".")
    ident, sep, body = frame.partition(b"#")
    if (
        len(frac) != 6
        or not frac.isdigit()
        or not sec.isdigit()
        or len(sec) > 11  # see MAX_TIME_S
        or not sep
        or not ident  # '#00': int(b"", 16) would raise
        or ident.translate(None, _HEX_DIGITS)
    ):
        return _parse_slow(raw, line_no)
    try:
        data = binascii.unhexlify(body)
    except binascii.Error:
        return _parse_slow(raw, line_no)
    frame_id = int(ident, 16)
    if len(ident) == 3:
        if frame_id > 0x7FF or len(data) > 8:
            return _parse_slow(raw, line_no)
        extended = False
    elif len(ident) == 8:
        if frame_id > CAN_EFF_MASK or len(data) > 8:
            return _parse_slow(raw, line_no)
        extended = True
    else:
        return _parse_slow(raw, line_no)
    time_us = int(sec) * 1_000_000 + int(frac)
    return _new_frame(
        LogFrame,
        (line_no, time_us / 1e6, iface, frame_id, extended, data, len(data),
         False, False, False, 0, direction, time_us),
    )  # fmt: skip


def _parse_slow(raw: bytes, line_no: int) -> LogFrame | None:
    """The whole candump -l frame grammar (can-utils ``lib.c`` ``parse_canframe``)."""
    m = _LINE.fullmatch(raw)
    if m is None:
        if not raw.strip():
            return None
        raise LogLineError(line_no, raw, "not a candump -l line '(sec.usec) iface ID#DATA'")
    sec, frac, iface_b, ident, fd_mark, body, direction = m.groups()
    if int(sec) > MAX_TIME_S:
        raise LogLineError(line_no, raw, "time stamp after the year 9999")
    if len(frac) == 6:
        time_us = int(sec) * 1_000_000 + int(frac)
    else:
        time_us = int(sec) * 1_000_000 + int(frac[:6].ljust(6, b"0"))
    iface = _IFACES.get(iface_b)
    if iface is None:
        iface = iface_b.decode("ascii")
        if len(_IFACES) < _MAX_IFACES:
            _IFACES[iface_b] = iface
    frame_id = int(ident, 16)
    is_error = False
    if len(ident) == 3:
        extended = False
        if frame_id > 0x7FF:
            raise LogLineError(line_no, raw, "standard ID above 0x7FF")
    elif len(ident) == 8:
        extended = True
        if frame_id & CAN_ERR_FLAG:
            is_error = True
        if frame_id > (CAN_ERR_FLAG | CAN_EFF_MASK):
            raise LogLineError(line_no, raw, "extended ID above 0x3FFFFFFF")
        frame_id &= CAN_EFF_MASK
    else:
        raise LogLineError(line_no, raw, "ID must be 3 (standard) or 8 (extended) hex digits")
    dir_s = "" if direction is None else direction.decode()
    if fd_mark:
        if not body or not _HEX_BODY.fullmatch(body[:1]):
            raise LogLineError(line_no, raw, "CAN FD frame needs a flags digit after '##'")
        flags = int(body[:1], 16)
        data = _hex_data(body[1:], raw, line_no)
        if len(data) not in _FD_LENGTHS:
            raise LogLineError(line_no, raw, f"{len(data)} bytes is not a CAN FD length")
        return LogFrame(
            line_no, time_us / 1e6, iface, frame_id, extended, data, len(data),
            False, is_error, True, flags, dir_s, time_us,
        )  # fmt: skip
    try:  # the common case: plain hex data
        data = binascii.unhexlify(body)
    except binascii.Error:
        pass
    else:
        if len(data) > 8:
            raise LogLineError(line_no, raw, "classic CAN data must be 0..8 bytes")
        return LogFrame(
            line_no, time_us / 1e6, iface, frame_id, extended, data, len(data),
            False, is_error, False, 0, dir_s, time_us,
        )  # fmt: skip
    r = _REMOTE_BODY.fullmatch(body)
    if r is not None:
        dlc = int(r[1]) if r[1] else 0
        if r[2]:
            if dlc != 8:
                raise LogLineError(line_no, raw, "raw DLC suffix '_D' needs length 8")
            dlc = int(r[2], 16)
        return LogFrame(
            line_no, time_us / 1e6, iface, frame_id, extended, b"", dlc,
            True, is_error, False, 0, dir_s, time_us,
        )  # fmt: skip
    d = _DATA_BODY.fullmatch(body)
    if d is None or d[1].endswith(b"."):
        raise LogLineError(line_no, raw, "data must be whole bytes (2 hex digits each)")
    data = binascii.unhexlify(d[1].replace(b".", b""))
    if len(data) > 8:
        raise LogLineError(line_no, raw, "classic CAN data must be 0..8 bytes")
    dlc = len(data)
    if d[2]:
        if dlc != 8:
            raise LogLineError(line_no, raw, "raw DLC suffix '_D' needs 8 data bytes")
        dlc = int(d[2], 16)
    return LogFrame(
        line_no, time_us / 1e6, iface, frame_id, extended, data, dlc,
        False, is_error, False, 0, dir_s, time_us,
    )  # fmt: skip


def _hex_data(body: bytes, raw: bytes, line_no: int) -> bytes:
    d = _DATA_BODY.fullmatch(body)
    if d is None or d[2] or d[1].endswith(b"."):
        raise LogLineError(line_no, raw, "data must be whole bytes (2 hex digits each)")
    return binascii.unhexlify(d[1].replace(b".", b""))


def parse_line(line: str | bytes, line_no: int = 0) -> LogFrame | None:
    """Parse one candump -l line; ``None`` for a blank line, :class:`LogLineError` if bad."""
    if isinstance(line, str):
        try:
            raw = line.encode("ascii")
        except UnicodeEncodeError:
            if not line.strip():
                return None
            raise LogLineError(line_no, line, "not ASCII") from None
    else:
        raw = line
    return _parse(raw, line_no)


def iter_log(
    lines: Iterable[str | bytes],
    errors: list[LogLineError] | Callable[[LogLineError], None],
) -> Iterator[LogFrame]:
    """Frames of a log given as lines; bad lines go to ``errors`` (a list or a callback)."""
    report = errors.append if isinstance(errors, list) else errors
    for i, line in enumerate(lines, start=1):
        try:
            frame = parse_line(line, i)
        except LogLineError as exc:
            report(exc)
            continue
        if frame is not None:
            yield frame


# --- compressed and foreign inputs -----------------------------------------------------------

_COMPRESSED: tuple[tuple[bytes, str], ...] = (
    (b"\x1f\x8b", "gzip"),
    (b"BZh", "bzip2"),
    (b"\xfd7zXZ\x00", "xz"),
)
"""Magic bytes of the compressions every reader undoes, whatever the file is called."""

_FOREIGN: tuple[tuple[bytes, str], ...] = (
    (b"LOGG", "a Vector BLF file"),
    (b"MDF     ", "an ASAM MDF file"),
    (b"date ", "a Vector ASC file (can-utils asc2log converts it)"),
    (b"base hex", "a Vector ASC file (can-utils asc2log converts it)"),
    (b";$FILEVERSION", "a PEAK TRC file"),
    (b"\xd4\xc3\xb2\xa1", "a pcap capture"),
    (b"\xa1\xb2\xc3\xd4", "a pcap capture"),
    (b"\x0a\x0d\x0d\x0a", "a pcapng capture"),
    (b"\x28\xb5\x2f\xfd", "zstd-compressed (decompress it first)"),
    (b"PK\x03\x04", "a zip archive"),
)
"""First bytes of files that are not candump logs, named in the error instead of every line."""

#: Errors of a damaged or unreadable stream (a truncated or corrupt compressed log, EIO).
_STREAM_ERRORS = (EOFError, OSError, zlib.error, lzma.LZMAError)


def _compression(head: bytes) -> str | None:
    for magic, name in _COMPRESSED:
        if head.startswith(magic) and (name != "bzip2" or head[3:4].isdigit()):
            return name
    return None


def _foreign(head: bytes) -> str | None:
    text = head.lstrip(b" \t\r\n")  # a text format may start with blank lines
    for magic, what in _FOREIGN:
        if (text if magic[:1].isalpha() else head).startswith(magic):
            return what
    return None


def _peek(fh: BinaryIO, n: int) -> bytes:
    """The first ``n`` bytes of ``fh`` without consuming them (``b""`` where that cannot be
    done: a raw pipe that has no ``peek``)."""
    peek = getattr(fh, "peek", None)
    try:
        if peek is not None:
            return peek(n)[:n]
        if fh.seekable():
            pos = fh.tell()
            head = fh.read(n)
            fh.seek(pos)
            return head or b""
    except (OSError, ValueError, AttributeError):
        pass
    return b""


def _decompressed(fh: BinaryIO, kind: str | None) -> BinaryIO:
    if kind == "gzip":
        return gzip.GzipFile(fileobj=fh, mode="rb")  # type: ignore[return-value]
    if kind == "bzip2":
        return bz2.BZ2File(fh, "rb")  # type: ignore[return-value]
    if kind == "xz":
        return lzma.LZMAFile(fh, "rb")  # type: ignore[return-value]
    return fh


def open_log(path: str | Path) -> TextIO:
    """A candump log as text lines for :func:`iter_log`; gzip, bzip2 or xz compressed or not,
    told by its first bytes (not by its name).

    ``newline="\n"``: a stray CR is part of its line (as candump and :class:`LogReader` see
    it), not a line break of its own that would shift every later line number."""
    p = Path(path)
    with p.open("rb") as fh:
        kind = _compression(fh.read(6))
    if kind == "gzip":
        return gzip.open(p, "rt", encoding="ascii", errors="replace", newline="\n")
    if kind == "bzip2":
        return bz2.open(p, "rt", encoding="ascii", errors="replace", newline="\n")
    if kind == "xz":
        return lzma.open(p, "rt", encoding="ascii", errors="replace", newline="\n")
    return p.open(encoding="ascii", errors="replace", newline="\n")


class LogFormatError(ValueError):
    """The input is not a candump log at all: :class:`EmptyLogError` or :class:`NotALogError`
    (raised by a :class:`LogReader` made with ``require_frames=True``)."""


class EmptyLogError(LogFormatError):
    """Nothing but blank lines (or no bytes at all)."""


class NotALogError(LogFormatError):
    """Lines, but no candump frame among the first ones (or in the whole of a short input)."""


ProgressFn = Callable[[int, int, int | None], None]
"""``progress(lines_read, bytes_read, total_bytes_or_None)``."""

#: Bad lines before the first frame after which a ``require_frames`` reader gives up.
PROBE_LINES = 20


class LogReader:
    """Streams the frames of a candump log file (path, ``"-"`` for stdin, or a binary stream),
    gzip, bzip2 or xz compressed or not (told by its first bytes).

    Bad lines are counted in :attr:`bad_lines`, passed to ``on_error`` if given, and the first
    ``keep_errors`` of them kept in :attr:`errors`; a line longer than ``max_line_bytes`` is bad
    and skipped without being held. A damaged compressed stream (truncated, corrupt) ends the
    log with one more bad line that says so; the frames before the damage are kept. The file
    is read in chunks of ``chunk_bytes``; ``progress`` is called after each (with the position
    in the compressed file, for a compressed one). Iterate once; use as a context manager
    (closes a file it opened).

    ``require_frames``: the input must be a candump log. One with nothing but blank lines
    raises :class:`EmptyLogError`; one with no frame among its first ``probe_lines`` non-blank
    lines (or in all of them, if fewer) raises :class:`NotALogError`, naming a known foreign
    format (BLF, MDF, ASC, ...) when it recognises one. Those first bad lines are reported
    only once a frame has shown the input is a log. ``decompress=False`` reads the bytes as
    they are (a fuzzer of the line grammar).
    """

    def __init__(
        self,
        source: str | Path | BinaryIO,
        on_error: Callable[[LogLineError], None] | None = None,
        progress: ProgressFn | None = None,
        chunk_bytes: int = 1 << 20,
        keep_errors: int = 100,
        max_line_bytes: int = MAX_LINE_BYTES,
        require_frames: bool = False,
        probe_lines: int = PROBE_LINES,
        decompress: bool = True,
    ) -> None:
        if chunk_bytes < 1 or max_line_bytes < 1 or probe_lines < 1:
            raise ValueError("chunk_bytes, max_line_bytes and probe_lines must be positive")
        self._own = False
        if isinstance(source, str | Path):
            if str(source) == "-":
                import sys

                raw: BinaryIO = sys.stdin.buffer
            else:
                raw = open(source, "rb", buffering=0)
                self._own = True
        else:
            raw = source
        self._raw = raw
        self.name = str(source) if isinstance(source, str | Path) else getattr(source, "name", "?")
        try:
            st = os.fstat(raw.fileno())
            self.total_bytes: int | None = st.st_size if st.st_size > 0 else None
        except (OSError, AttributeError, ValueError):
            self.total_bytes = None
        self.compression = _compression(_peek(raw, 6)) if decompress else None
        """``"gzip"``, ``"bzip2"``, ``"xz"`` or ``None`` (always, with ``decompress=False``:
        the bytes are read as they are, e.g. by a fuzzer of the line grammar)."""
        self._fh = _decompressed(raw, self.compression)
        self.on_error = on_error
        self.progress = progress
        self.chunk_bytes = int(chunk_bytes)
        self.max_line_bytes = int(max_line_bytes)
        self.keep_errors = keep_errors
        self.require_frames = require_frames
        self.probe_lines = int(probe_lines)
        self.errors: list[LogLineError] = []
        self.lines = 0
        self.frames = 0
        self.bad_lines = 0
        self.bytes_read = 0
        """Bytes of the log read (after decompression)."""
        self._head = b""

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._fh is not self._raw:
            self._fh.close()  # a decompressor: does not close the file under it
        if self._own:
            self._raw.close()

    def _bad(self, exc: LogLineError) -> None:
        self.bad_lines += 1
        if len(self.errors) < self.keep_errors:
            self.errors.append(exc)
        if self.on_error is not None:
            self.on_error(exc)

    def _what(self) -> str:
        what = _foreign(self._head)
        return f"not a candump -l log but {what}" if what else "not a candump -l log"

    def _hold(self, held: list[LogLineError], exc: LogLineError) -> None:
        held.append(exc)
        if len(held) >= self.probe_lines:
            first = held[0]
            raise NotALogError(
                f"{self._what()}: none of its first {len(held)} lines is a frame "
                f"(line {first.line_no}: {first.why})"
            )

    def _no_frames(self, held: list[LogLineError], lines: int) -> LogFormatError:
        if not held:
            if self.bytes_read == 0:
                return EmptyLogError("empty log (0 bytes)")
            return EmptyLogError(f"empty log ({lines} blank lines, no frame)")
        first = held[0]
        return NotALogError(
            f"{self._what()}: none of its {len(held)} lines is a frame "
            f"(line {first.line_no}: {first.why})"
        )

    def __iter__(self) -> Iterator[LogFrame]:
        read = getattr(self._fh, "read1", self._fh.read)  # whatever is there: pipes stay live
        parse = _parse
        limit = self.max_line_bytes
        shown = min(80, limit)  # bytes of an overlong line quoted in its error
        progress = self.progress
        raw = self._raw
        where = raw.tell if self.compression and _seekable(raw) else None
        line_no, nbytes, frames = self.lines, self.bytes_read, self.frames
        pending = b""
        overlong: bytes | None = None  # start of a line longer than ``limit`` being skipped
        # require_frames: the bad lines before the first frame wait for it
        held: list[LogLineError] | None = [] if self.require_frames and not frames else None
        report = self._bad if held is None else partial(self._hold, held)
        damage: BaseException | None = None
        try:
            while True:
                try:
                    chunk = read(self.chunk_bytes)
                except _STREAM_ERRORS as exc:
                    damage = exc
                    break
                if not chunk:
                    break
                if not nbytes:
                    self._head = chunk[:16]
                nbytes += len(chunk)
                lines = chunk.split(b"\n")
                if overlong is not None:
                    if len(lines) == 1:
                        continue  # still inside the overlong line
                    line_no += 1
                    report(LogLineError(line_no, overlong, f"line longer than {limit} bytes"))
                    overlong = None
                    del lines[0]
                elif pending:
                    lines[0] = pending + lines[0]
                pending = lines.pop()
                for raw_line in lines:
                    line_no += 1
                    if len(raw_line) > limit:
                        report(
                            LogLineError(
                                line_no, raw_line[:shown], f"line longer than {limit} bytes"
                            )
                        )
                        continue
                    try:
                        frame = parse(raw_line, line_no)
                    except LogLineError as exc:
                        report(exc)
                        continue
                    if frame is not None:
                        if held is not None:  # the first frame: this is a log
                            for e in held:
                                self._bad(e)
                            held = None
                            report = self._bad
                        frames += 1
                        yield frame
                if len(pending) > limit:
                    overlong, pending = pending[:shown], b""
                self.lines, self.bytes_read, self.frames = line_no, nbytes, frames
                if progress is not None:
                    progress(line_no, nbytes if where is None else where(), self.total_bytes)
            self.bytes_read = nbytes
            if damage is not None:
                line_no += 1
                kind = f"{self.compression} data" if self.compression else "the file"
                report(
                    LogLineError(
                        line_no,
                        (overlong or pending)[:shown],
                        f"{kind} damaged, reading stopped ({type(damage).__name__}: {damage})",
                    )
                )
            elif overlong is not None:
                line_no += 1
                report(LogLineError(line_no, overlong, f"line longer than {limit} bytes"))
            elif pending:  # a last line without a newline
                line_no += 1
                try:
                    frame = parse(pending, line_no)
                except LogLineError as exc:
                    report(exc)
                    frame = None
                if frame is not None:
                    if held is not None:
                        for e in held:
                            self._bad(e)
                        held = None
                    frames += 1
                    yield frame
            if held is not None:
                raise self._no_frames(held, line_no)
        finally:
            self.lines, self.bytes_read, self.frames = line_no, nbytes, frames


def _seekable(fh: BinaryIO) -> bool:
    try:
        return bool(fh.seekable())
    except (OSError, ValueError, AttributeError):
        return False


def time_window(
    frames: Iterable[LogFrame],
    start_s: float | None = None,
    end_s: float | None = None,
    absolute: bool = False,
) -> Iterator[LogFrame]:
    """Frames with ``start_s <= t <= end_s``; ``t`` is seconds since the first frame (or the
    log's own time stamps with ``absolute``). Reading stops at the first frame after ``end_s``."""
    if start_s is None and end_s is None:
        yield from frames
        return
    lo = None if start_s is None else round(start_s * 1e6)
    hi = None if end_s is None else round(end_s * 1e6)
    t0: int | None = 0 if absolute else None
    for f in frames:
        if t0 is None:
            t0 = f.time_us
        t = f.time_us - t0
        if lo is not None and t < lo:
            continue
        if hi is not None and t > hi:
            return
        yield f


# --------------------------------------------------------------------------------------------
# decoding
# --------------------------------------------------------------------------------------------


class _MsgDecoder(NamedTuple):
    spec: MessageSpec
    message: object  # cantools Message
    si_factor: dict[str, float]  # non-enum numeric signals whose DBC unit is not SI
    shown: frozenset[str] | None  # None: all but the E2E signals


def signal_names(database: CanDatabase) -> dict[str, list[str]]:
    """Signal name -> message names that carry it (E2E signals excluded)."""
    out: dict[str, list[str]] = {}
    for spec in database.specs.values():
        for s in spec.signals:
            if s not in (CRC_SIGNAL, COUNTER_SIGNAL):
                out.setdefault(s, []).append(spec.name)
    return out


def select_signals(database: CanDatabase, names: Iterable[str]) -> dict[str, frozenset[str]]:
    """``SIG`` or ``MSG.SIG`` names -> the signals to show per message name (with the
    multiplexer of a multiplexed message). Raises ``ValueError`` naming every unknown name."""
    by_signal = signal_names(database)
    chosen: dict[str, set[str]] = {}
    unknown = []
    for name in (n.strip() for n in names):
        if not name:
            continue
        msg, dot, sig = name.rpartition(".")
        if dot:
            spec = database.specs.get(msg)
            if spec is None or sig not in spec.signals:
                unknown.append(name)
                continue
            chosen.setdefault(msg, set()).add(sig)
        elif name in by_signal:
            for m in by_signal[name]:
                chosen.setdefault(m, set()).add(name)
        else:
            unknown.append(name)
    if unknown:
        raise ValueError(f"not a signal in {database.path.name}: {', '.join(unknown)}")
    for m, sigs in chosen.items():  # a multiplexed value is shown with its multiplexer
        mux = database.specs[m].multiplexer
        if mux is not None:
            sigs.add(mux)
    return {m: frozenset(s) for m, s in chosen.items()}


_UNSEEN = object()


class FrameDecoder:
    """(message name, SI values with enum names, note) of logged frames.

    ``signals`` (message name -> signal names, see :func:`select_signals`) limits the values
    returned, and :meth:`wants` tells which frames carry any of them. The note is ``""`` for a
    good frame, else ``unknown id``, ``length N``, ``remote frame``, ``error frame``,
    ``CAN FD frame``, ``BAD CRC`` or ``undecodable (...)``. No counter check (see
    :class:`E2EScanner`)."""

    def __init__(
        self, database: CanDatabase, signals: Mapping[str, frozenset[str]] | None = None
    ) -> None:
        self.database = database
        self.signals = None if signals is None else dict(signals)
        self._cache: dict[int, _MsgDecoder | None] = {}

    def _entry(self, frame_id: int) -> _MsgDecoder | None:
        spec = self.database.by_id.get(frame_id)
        entry = None
        if spec is not None:
            msg = self.database.db.get_message_by_frame_id(frame_id)
            factors = {
                n: s.si_factor
                for n, s in spec.signals.items()
                if not s.is_enum and s.si_factor != 1
            }
            if self.signals is None:
                shown = None
            else:
                shown = self.signals.get(spec.name, frozenset())
            entry = _MsgDecoder(spec, msg, factors, shown)
        self._cache[frame_id] = entry
        return entry

    def wants(self, frame: LogFrame) -> bool:
        """False when a signal selection excludes every signal of this frame's message."""
        if self.signals is None:
            return True
        entry = self._cache.get(frame.frame_id, _UNSEEN)
        if entry is _UNSEEN:
            entry = self._entry(frame.frame_id)
        return entry is not None and not frame.is_extended and bool(entry.shown)

    def decode(self, f: LogFrame) -> tuple[str, dict[str, object], str]:
        entry = self._cache.get(f.frame_id, _UNSEEN)
        if entry is _UNSEEN:
            entry = self._entry(f.frame_id)
        if entry is None or f.is_extended or f.is_error:
            note = "error frame" if f.is_error else "unknown id"
            return f"0x{f.frame_id:X}", {}, note
        spec = entry.spec
        if f.is_remote:
            return spec.name, {}, "remote frame"
        if f.is_fd:
            return spec.name, {}, "CAN FD frame"
        data = f.data
        if len(data) != spec.length:
            return spec.name, {}, f"length {len(data)}"
        try:
            raw = entry.message.decode(data, decode_choices=True, scaling=True)  # type: ignore[attr-defined]
        except Exception as exc:  # noqa: BLE001 - cantools raises several types on bad mux
            return spec.name, {}, f"undecodable ({exc})"
        factors = entry.si_factor
        shown = entry.shown
        values: dict[str, object] = {}
        for k, v in raw.items():
            if k == CRC_SIGNAL or k == COUNTER_SIGNAL or (shown is not None and k not in shown):
                continue
            fac = factors.get(k)
            values[k] = v * fac if fac is not None and isinstance(v, int | float) else v
        note = "" if data[0] == e2e_crc(data, spec.data_id) else "BAD CRC"
        return spec.name, values, note


_DECODERS: weakref.WeakKeyDictionary[CanDatabase, FrameDecoder] = weakref.WeakKeyDictionary()


def decode_frame(db: CanDatabase, f: LogFrame) -> tuple[str, dict[str, object], str]:
    """(message name, SI values with enum names, note) of one logged frame."""
    dec = _DECODERS.get(db)
    if dec is None:
        dec = _DECODERS[db] = FrameDecoder(db)
    return dec.decode(f)


def format_value(v: object) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def format_row(f: LogFrame, name: str, values: Mapping[str, object], note: str) -> str:
    """The table row ``canlog decode`` prints for one frame."""
    body = " ".join([f"{k}={v:.6g}" if type(v) is float else f"{k}={v}" for k, v in values.items()])
    return f"{f.timestamp:.6f} {name:<16} {body}" + (f"  [{note}]" if note else "")


def decode_lines(db: CanDatabase, lines: Iterable[str | bytes]) -> Iterator[str]:
    """Human-readable decoded rows, then one ``ERROR ...`` row per bad line (used by the demo)."""
    errors: list[LogLineError] = []
    dec = FrameDecoder(db)
    for f in iter_log(lines, errors):
        name, values, note = dec.decode(f)
        yield format_row(f, name, values, note)
    for e in errors:
        yield f"ERROR {e}"


# --------------------------------------------------------------------------------------------
# frame lengths on the wire
# --------------------------------------------------------------------------------------------

_CRC15_POLY = 0x4599  # CAN CRC-15: x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1, init 0
#: Bits after the CRC sequence that are never stuffed: CRC delimiter, ACK slot and delimiter,
#: end of frame (7) and interframe space (3).
TRAILER_BITS = 13


def _make_crc15_table() -> np.ndarray:
    table = np.zeros(256, dtype=np.uint16)
    for i in range(256):
        crc = i << 7
        for _ in range(8):
            crc = ((crc << 1) ^ _CRC15_POLY) if crc & 0x4000 else crc << 1
            crc &= 0x7FFF
        table[i] = crc
    return table


def _make_stuff_tables() -> tuple[np.ndarray, np.ndarray]:
    """Bit-stuffing state machine over whole bytes. State ``4 * last_bit + (run - 1)`` with
    run 1..4 (a run reaching 5 inserts the complementary stuff bit, which starts a new run of
    1 and counts towards it); per (state, byte): next state and stuff bits inserted."""
    nxt = np.zeros(8 * 256, dtype=np.int64)
    cnt = np.zeros(8 * 256, dtype=np.int64)
    for state in range(8):
        for byte in range(256):
            last, run, stuffed = state >> 2, (state & 3) + 1, 0
            for k in range(7, -1, -1):
                b = (byte >> k) & 1
                if b == last:
                    run += 1
                else:
                    last, run = b, 1
                if run == 5:
                    stuffed += 1
                    last, run = 1 - b, 1
            nxt[state * 256 + byte] = 4 * last + run - 1
            cnt[state * 256 + byte] = stuffed
    return nxt, cnt


_CRC15_TABLE = _make_crc15_table()
_STUFF_NEXT, _STUFF_COUNT = _make_stuff_tables()


def _crc15(bits: np.ndarray) -> np.ndarray:
    """CAN CRC-15 of each row of a 0/1 bit matrix (first column sent first)."""
    m, n = bits.shape
    pad = np.zeros((m, (-n) % 8), dtype=np.uint8)  # leading zeros: no effect, init is 0
    packed = np.packbits(np.concatenate([pad, bits], axis=1), axis=1).astype(np.uint16)
    crc = np.zeros(m, dtype=np.uint16)
    for j in range(packed.shape[1]):
        crc = ((crc << 8) & 0x7FFF) ^ _CRC15_TABLE[((crc >> 7) ^ packed[:, j]) & 0xFF]
    return crc


def _stuff_bits(bits: np.ndarray) -> np.ndarray:
    """Stuff bits a CAN transmitter inserts into each row of a 0/1 bit matrix."""
    m, n = bits.shape
    p = (-n) % 8
    # an alternating prefix ending in 1 aligns the rows to whole bytes and inserts nothing;
    # the start state makes its first bit (or the SOF) begin a fresh run
    prefix = np.array([(p - 1 - k) % 2 == 0 for k in range(p)], dtype=np.uint8)
    packed = np.packbits(np.concatenate([np.tile(prefix, (m, 1)), bits], axis=1), axis=1)
    if p:
        state = np.full(m, 4 * (1 - int(prefix[0])), dtype=np.int64)
    elif n:
        state = 4 * (1 - bits[:, 0].astype(np.int64))
    else:
        return np.zeros(m, dtype=np.int64)
    stuff = np.zeros(m, dtype=np.int64)
    for j in range(packed.shape[1]):
        idx = state * 256 + packed[:, j]
        stuff += _STUFF_COUNT[idx]
        state = _STUFF_NEXT[idx]
    return stuff


def frame_bits_exact(
    frame_ids: np.ndarray,
    extended: np.ndarray,
    remote: np.ndarray,
    dlc: np.ndarray,
    payload: np.ndarray,
    n_bytes: np.ndarray,
) -> np.ndarray:
    """Bit times of classic CAN frames with the stuff bits their actual content needs.

    ``payload`` is an (N, 8) uint8 matrix (bytes past ``n_bytes`` ignored). Frame layout
    (ISO 11898-1): SOF, identifier (11, or 11 + SRR + IDE + 18), RTR, IDE/r1, r0, DLC (4),
    data, CRC-15 -- all stuffed -- then :data:`TRAILER_BITS` unstuffed bits. The result lies
    between the unstuffed length and :func:`dbc.busload.worst_case_frame_bits`."""
    ids = np.asarray(frame_ids, dtype=np.uint64)
    ext = np.asarray(extended, dtype=bool)
    rtr = np.asarray(remote, dtype=bool)
    dlc_a = np.asarray(dlc, dtype=np.uint64) & 0xF
    nb = np.where(rtr, 0, np.asarray(n_bytes, dtype=np.int64))
    pay = np.asarray(payload, dtype=np.uint8).reshape(len(ids), 8)
    out = np.zeros(len(ids), dtype=np.int64)
    for is_ext in (False, True):
        for n in np.unique(nb[ext == is_ext]):
            sel = np.flatnonzero((ext == is_ext) & (nb == n))
            i, r, d = ids[sel], rtr[sel].astype(np.uint64), dlc_a[sel]
            if is_ext:
                head = (
                    ((i >> np.uint64(18)) << np.uint64(27))
                    | np.uint64(0b11 << 25)
                    | ((i & np.uint64(0x3FFFF)) << np.uint64(7))
                    | (r << np.uint64(6))
                    | d
                )
                h_bits = 39
            else:
                head = ((i & np.uint64(0x7FF)) << np.uint64(7)) | (r << np.uint64(6)) | d
                h_bits = 19
            shifts = np.arange(h_bits - 1, -1, -1, dtype=np.uint64)
            header = ((head[:, None] >> shifts) & np.uint64(1)).astype(np.uint8)
            data_bits = np.unpackbits(pay[sel, : int(n)], axis=1)
            body = np.concatenate([header, data_bits], axis=1)
            crc = _crc15(body)
            crc_bits = ((crc[:, None] >> np.arange(14, -1, -1, dtype=np.uint16)) & 1).astype(
                np.uint8
            )
            stuffed = np.concatenate([body, crc_bits], axis=1)
            out[sel] = stuffed.shape[1] + _stuff_bits(stuffed) + TRAILER_BITS
    return out


def frame_bits_worst_case(extended: np.ndarray, n_bytes: np.ndarray) -> np.ndarray:
    """Vectorised :func:`dbc.busload.worst_case_frame_bits`."""
    g = np.where(np.asarray(extended, dtype=bool), 54, 34)
    s = g + 8 * np.asarray(n_bytes, dtype=np.int64)
    return s + TRAILER_BITS + (s - 1) // 4


# --------------------------------------------------------------------------------------------
# timing and bus-load statistics
# --------------------------------------------------------------------------------------------


def _nearest_rank(sorted_items: list[tuple[int, int]], total: int, p: float) -> int:
    rank = max(1, math.ceil(p * total))
    cum = 0
    for v, c in sorted_items:
        cum += c
        if cum >= rank:
            return v
    return sorted_items[-1][0]


@dataclass(frozen=True)
class PeriodStats:
    """Inter-arrival times [s] and, with a cycle time, the jitter ``|dt - cycle|`` [s]."""

    intervals: int
    min_s: float
    p50_s: float
    p99_s: float
    max_s: float
    jitter_p99_s: float | None
    jitter_max_s: float | None
    gaps: int | None
    """Intervals longer than 1.5 cycles (a frame lost or very late)."""

    @staticmethod
    def from_histogram(hist: Mapping[int, int], cycle_us: int) -> PeriodStats | None:
        """From a histogram of inter-arrival times in microseconds."""
        total = sum(hist.values())
        if total == 0:
            return None
        items = sorted(hist.items())
        jit_p99 = jit_max = gaps = None
        if cycle_us > 0:
            dev: dict[int, int] = {}
            for v, c in items:
                d = abs(v - cycle_us)
                dev[d] = dev.get(d, 0) + c
            dev_items = sorted(dev.items())
            jit_p99 = _nearest_rank(dev_items, total, 0.99) / 1e6
            jit_max = dev_items[-1][0] / 1e6
            gaps = sum(c for v, c in items if 2 * v > 3 * cycle_us)
        return PeriodStats(
            intervals=total,
            min_s=items[0][0] / 1e6,
            p50_s=_nearest_rank(items, total, 0.50) / 1e6,
            p99_s=_nearest_rank(items, total, 0.99) / 1e6,
            max_s=items[-1][0] / 1e6,
            jitter_p99_s=jit_p99,
            jitter_max_s=jit_max,
            gaps=gaps,
        )


@dataclass(frozen=True)
class SlotStats:
    mux: int
    count: int
    rate_hz: float | None
    period: PeriodStats | None


@dataclass(frozen=True)
class MessageStats:
    """One CAN ID on one interface. ``name`` is ``None`` for an ID the DBC lacks."""

    frame_id: int
    extended: bool
    name: str | None
    count: int
    first_s: float
    last_s: float
    rate_hz: float | None
    """(count - 1) / (last - first); the sum of the slot rates for per-slot messages."""
    cycle_s: float | None
    expected_rate_hz: float | None
    period: PeriodStats | None
    """Inter-arrival times; ``None`` where it is measured per slot instead."""
    multiplexer: str | None
    slots: tuple[SlotStats, ...]
    load_worst_case: float
    load_exact: float
    remote_frames: int
    fd_frames: int
    slots_declared: int = 1
    """``FramesPerCycle`` of the DBC for a message measured per slot; ``expected_rate_hz``
    counts the slots in use (in ``slots``) instead: a radar that tracks 1 of its 8 object
    slots, a truth frame for each of the scenario's vehicles."""

    @property
    def label(self) -> str:
        return f"0x{self.frame_id:08X}" if self.extended else f"0x{self.frame_id:03X}"


@dataclass(frozen=True)
class BusLoad:
    """Bus load as a fraction of the bit rate."""

    mean: float | None
    """Over the log (first to last frame)."""
    max_window: float
    """Over the worst window (``window_s``) that starts at a frame."""
    max_window_start_s: float | None
    """Start of that window, seconds since the interface's first frame."""


@dataclass(frozen=True)
class InterfaceStats:
    iface: str
    frames: int
    first_time_s: float
    duration_s: float
    load_worst_case: BusLoad
    load_exact: BusLoad
    messages: tuple[MessageStats, ...]
    unknown_ids: tuple[str, ...]
    absent: tuple[str, ...]
    """Periodic DBC messages never seen on this interface."""
    error_frames: int
    fd_frames: int
    remote_frames: int
    untracked_frames: int = 0
    """Frames of unknown IDs beyond ``max_unknown_ids`` (in the load, not in ``messages``)."""


@dataclass(frozen=True)
class StatsReport:
    bitrate_bps: int
    window_s: float
    interfaces: tuple[InterfaceStats, ...]
    lines: int = 0
    bad_lines: int = 0
    line_errors: tuple[str, ...] = ()
    """The first bad lines, each ``line N: why: 'text'``."""

    def to_dict(self) -> dict:
        d = asdict(self)
        for i, ifc in enumerate(self.interfaces):
            for j, m in enumerate(ifc.messages):
                d["interfaces"][i]["messages"][j]["id"] = m.label
        return d


class _IdAcc:
    __slots__ = (
        "frame_id", "extended", "spec", "index", "count", "first", "last", "hist", "mux_of",
        "slots", "remote", "fd", "bits_worst", "bits_exact",
    )  # fmt: skip

    def __init__(self, frame_id: int, extended: bool, spec: MessageSpec | None, index: int):
        self.frame_id = frame_id
        self.extended = extended
        self.spec = spec
        self.index = index
        self.count = 0
        self.first = 0
        self.last = 0
        self.hist: dict[int, int] = {}
        self.mux_of: Callable[[bytes], int | None] | None = None
        self.slots: dict[int, list] = {}  # mux -> [count, first, last, hist]
        self.remote = 0
        self.fd = 0
        self.bits_worst = 0
        self.bits_exact = 0


def _mux_reader(database: CanDatabase, spec: MessageSpec) -> Callable[[bytes], int | None]:
    """Multiplexer value of a payload of ``spec`` (``None`` if it cannot be read)."""
    msg = database.db.get_message_by_frame_id(spec.frame_id)
    sig = next(s for s in msg.signals if s.is_multiplexer)
    if sig.byte_order == "little_endian" and not sig.is_signed:
        start, mask, length = sig.start, (1 << sig.length) - 1, spec.length

        def read(data: bytes) -> int | None:
            if len(data) != length:
                return None
            return (int.from_bytes(data, "little") >> start) & mask

        return read

    def read_slow(data: bytes) -> int | None:
        try:
            return int(msg.decode(data, decode_choices=False, scaling=False)[sig.name])
        except Exception:  # noqa: BLE001 - any payload cantools rejects has no slot
            return None

    return read_slow


class _IfaceAcc:
    def __init__(self, name: str) -> None:
        self.name = name
        self.ids: dict[int, _IdAcc] = {}
        self.ids_ext: dict[int, _IdAcc] = {}
        self.order: list[_IdAcc] = []
        self.unknown = 0
        self.untracked: _IdAcc | None = None  # all unknown IDs past the limit, lumped
        self.error_frames = 0
        self.error_first = 1 << 62
        self.error_last = -(1 << 62)
        self.bits_worst = 0
        self.bits_exact = 0
        # frames waiting for the vectorised load computation
        self.buf: list[LogFrame] = []
        self.buf_idx: list[int] = []
        # sliding-window carry: frames that may still start or belong to an open window
        self.c_t = np.zeros(0, dtype=np.int64)
        self.c_worst = np.zeros(0, dtype=np.int64)
        self.c_exact = np.zeros(0, dtype=np.int64)
        self.max_worst: tuple[int, int | None] = (0, None)  # (bits, window start [us])
        self.max_exact: tuple[int, int | None] = (0, None)

    def span_us(self) -> tuple[int, int]:
        """(first, last) frame time [us] over all frames, error frames included."""
        first = min([a.first for a in self.order] + [self.error_first])
        last = max([a.last for a in self.order] + [self.error_last])
        return first, last


class LogStats:
    """Streaming per-ID timing and bus-load statistics; feed frames with :meth:`add`."""

    def __init__(
        self,
        database: CanDatabase,
        bitrate_bps: int = BITRATE_BPS,
        window_s: float = 0.1,
        batch_frames: int = 1 << 16,
        max_unknown_ids: int = 10_000,
    ) -> None:
        if bitrate_bps <= 0 or window_s <= 0:
            raise ValueError("bit rate and window must be positive")
        self.database = database
        self.max_unknown_ids = max_unknown_ids
        """Unknown IDs tracked one by one per interface (bounds memory on an ID flood)."""
        self.bitrate_bps = bitrate_bps
        self.window_s = window_s
        self._window_us = round(window_s * 1e6)
        self._batch = batch_frames
        self._ifaces: dict[str, _IfaceAcc] = {}

    def add_all(self, frames: Iterable[LogFrame]) -> LogStats:
        add = self.add
        for f in frames:
            add(f)
        return self

    def _new_id(self, bus: _IfaceAcc, f: LogFrame) -> _IdAcc:
        spec = None if f.is_extended else self.database.by_id.get(f.frame_id)
        if spec is None:
            if bus.unknown >= self.max_unknown_ids:
                if bus.untracked is None:
                    bus.untracked = _IdAcc(-1, False, None, len(bus.order))
                    bus.order.append(bus.untracked)
                return bus.untracked
            bus.unknown += 1
        acc = _IdAcc(f.frame_id, f.is_extended, spec, len(bus.order))
        if spec is not None and spec.multiplexer and spec.frames_per_cycle > 1:
            acc.mux_of = _mux_reader(self.database, spec)
        (bus.ids_ext if f.is_extended else bus.ids)[f.frame_id] = acc
        bus.order.append(acc)
        return acc

    def add(self, f: LogFrame) -> None:
        bus = self._ifaces.get(f.iface)
        if bus is None:
            bus = self._ifaces[f.iface] = _IfaceAcc(f.iface)
        t = f.time_us
        if f.is_error:
            bus.error_frames += 1
            bus.error_first = min(bus.error_first, t)
            bus.error_last = max(bus.error_last, t)
            return
        acc = (bus.ids_ext if f.is_extended else bus.ids).get(f.frame_id)
        if acc is None:
            acc = self._new_id(bus, f)
        if acc.count:
            d = t - acc.last
            h = acc.hist
            h[d] = h.get(d, 0) + 1
        else:
            acc.first = t
        acc.last = t
        acc.count += 1
        if f.is_fd:  # not classic CAN: counted, not in the load figures
            acc.fd += 1
            return
        if f.is_remote:
            acc.remote += 1
        elif acc.mux_of is not None:
            mux = acc.mux_of(f.data)
            if mux is not None:
                slot = acc.slots.get(mux)
                if slot is None:
                    acc.slots[mux] = [1, t, t, {}]
                else:
                    d = t - slot[2]
                    h = slot[3]
                    h[d] = h.get(d, 0) + 1
                    slot[0] += 1
                    slot[2] = t
        buf = bus.buf
        buf.append(f)
        bus.buf_idx.append(acc.index)
        if len(buf) >= self._batch:
            self._flush(bus, final=False)

    def _flush(self, bus: _IfaceAcc, final: bool) -> None:
        n = len(bus.buf)
        if n:
            buf = bus.buf
            fid = np.fromiter([f.frame_id for f in buf], dtype=np.uint64, count=n)
            ext = np.fromiter([f.is_extended for f in buf], dtype=bool, count=n)
            data = [f.data for f in buf]
            dlc = np.fromiter([f.dlc for f in buf], dtype=np.int64, count=n)
            rtr = np.fromiter([f.is_remote for f in buf], dtype=bool, count=n)
            t = np.fromiter([f.time_us for f in buf], dtype=np.int64, count=n)
            idx = np.array(bus.buf_idx, dtype=np.int64)
            nbytes = np.fromiter(map(len, data), dtype=np.int64, count=n)
            pay = np.frombuffer(b"".join(d.ljust(8, b"\0") for d in data), dtype=np.uint8)
            bus.buf.clear()
            bus.buf_idx.clear()
            worst = frame_bits_worst_case(ext, np.where(rtr, 0, nbytes))
            exact = frame_bits_exact(fid, ext, rtr, dlc, pay.reshape(n, 8), nbytes)
            per_w = np.bincount(idx, weights=worst, minlength=len(bus.order))
            per_e = np.bincount(idx, weights=exact, minlength=len(bus.order))
            for acc in bus.order:
                acc.bits_worst += int(per_w[acc.index])
                acc.bits_exact += int(per_e[acc.index])
            bus.bits_worst += int(worst.sum())
            bus.bits_exact += int(exact.sum())
            t_all = np.concatenate([bus.c_t, t])
            w_all = np.concatenate([bus.c_worst, worst])
            e_all = np.concatenate([bus.c_exact, exact])
        else:
            t_all, w_all, e_all = bus.c_t, bus.c_worst, bus.c_exact
        if len(t_all) == 0:
            return
        order = np.argsort(t_all, kind="stable")
        t_all, w_all, e_all = t_all[order], w_all[order], e_all[order]
        end = np.searchsorted(t_all, t_all + self._window_us, side="left")
        complete = np.ones(len(t_all), dtype=bool) if final else end < len(t_all)
        if complete.any():
            starts = np.flatnonzero(complete)
            for key, bits in (("max_worst", w_all), ("max_exact", e_all)):
                cum = np.concatenate([[0], np.cumsum(bits)])
                sums = cum[end[starts]] - cum[starts]
                k = int(np.argmax(sums))
                if sums[k] > getattr(bus, key)[0]:
                    setattr(bus, key, (int(sums[k]), int(t_all[starts[k]])))
        keep = ~complete
        bus.c_t, bus.c_worst, bus.c_exact = t_all[keep], w_all[keep], e_all[keep]

    def report(
        self, lines: int = 0, bad_lines: int = 0, line_errors: Iterable[object] = ()
    ) -> StatsReport:
        """The statistics so far (call once, at the end of the log)."""
        out = []
        for bus in self._ifaces.values():
            self._flush(bus, final=True)
            out.append(self._iface_report(bus))
        errs = tuple(str(e) for e in line_errors)
        return StatsReport(self.bitrate_bps, self.window_s, tuple(out), lines, bad_lines, errs)

    def _load(self, bits: int, max_win: tuple[int, int | None], span_us: int, t0: int) -> BusLoad:
        mean = bits * 1e6 / (span_us * self.bitrate_bps) if span_us > 0 else None
        start = None if max_win[1] is None else (max_win[1] - t0) / 1e6
        return BusLoad(mean, max_win[0] / (self.window_s * self.bitrate_bps), start)

    def _iface_report(self, bus: _IfaceAcc) -> InterfaceStats:
        first, last = bus.span_us()
        span = last - first
        rows = []
        for acc in sorted(bus.order, key=lambda a: (a.extended, a.frame_id)):
            if acc is bus.untracked:
                continue
            spec = acc.spec
            cycle_us = round(spec.cycle_time_s * 1e6) if spec is not None else 0
            per_slot = acc.mux_of is not None
            slots = []
            for mux in sorted(acc.slots):
                c, s_first, s_last, hist = acc.slots[mux]
                s_span = s_last - s_first
                rate = (c - 1) * 1e6 / s_span if c > 1 and s_span > 0 else None
                slots.append(SlotStats(mux, c, rate, PeriodStats.from_histogram(hist, cycle_us)))
            a_span = acc.last - acc.first
            rate = (acc.count - 1) * 1e6 / a_span if acc.count > 1 and a_span > 0 else None
            if per_slot and slots and all(s.rate_hz is not None for s in slots):
                rate = sum(s.rate_hz for s in slots)  # type: ignore[misc] # bursts: per slot
            expected = None
            if spec is not None and cycle_us:
                in_use = len(slots) if per_slot and slots else spec.frames_per_cycle
                expected = in_use / spec.cycle_time_s
            rows.append(
                MessageStats(
                    frame_id=acc.frame_id,
                    extended=acc.extended,
                    name=spec.name if spec is not None else None,
                    count=acc.count,
                    first_s=(acc.first - first) / 1e6,
                    last_s=(acc.last - first) / 1e6,
                    rate_hz=rate,
                    cycle_s=spec.cycle_time_s if spec is not None and cycle_us else None,
                    expected_rate_hz=expected,
                    period=None if per_slot else PeriodStats.from_histogram(acc.hist, cycle_us),
                    multiplexer=spec.multiplexer if per_slot and spec is not None else None,
                    slots=tuple(slots),
                    load_worst_case=acc.bits_worst * 1e6 / (span * self.bitrate_bps) if span else 0,
                    load_exact=acc.bits_exact * 1e6 / (span * self.bitrate_bps) if span else 0,
                    remote_frames=acc.remote,
                    fd_frames=acc.fd,
                    slots_declared=spec.frames_per_cycle if per_slot and spec is not None else 1,
                )
            )
        seen = {m.name for m in rows}
        absent = tuple(
            s.name
            for s in sorted(self.database.specs.values(), key=lambda s: s.frame_id)
            if s.cycle_time_s > 0 and s.name not in seen
        )
        return InterfaceStats(
            iface=bus.name,
            frames=sum(a.count for a in bus.order) + bus.error_frames,
            first_time_s=first / 1e6,
            duration_s=span / 1e6,
            load_worst_case=self._load(bus.bits_worst, bus.max_worst, span, first),
            load_exact=self._load(bus.bits_exact, bus.max_exact, span, first),
            messages=tuple(rows),
            unknown_ids=tuple(m.label for m in rows if m.name is None),
            absent=absent,
            error_frames=bus.error_frames,
            fd_frames=sum(a.fd for a in bus.order),
            remote_frames=sum(a.remote for a in bus.order),
            untracked_frames=0 if bus.untracked is None else bus.untracked.count,
        )


# --------------------------------------------------------------------------------------------
# E2E scan
# --------------------------------------------------------------------------------------------


@dataclass
class E2ERow:
    """Rejections of one message (or unknown ID) on one interface, as FrameParser counts them."""

    label: str
    frames: int = 0
    accepted: int = 0
    counter_repeated: int = 0
    counter_skipped: int = 0
    crc: int = 0
    length: int = 0
    range: int = 0
    malformed: int = 0
    unknown_id: int = 0
    first_error_line: int | None = None

    def by_reason(self) -> dict[Reject, int]:
        return {
            Reject.COUNTER: self.counter_repeated + self.counter_skipped,
            Reject.CRC: self.crc,
            Reject.LENGTH: self.length,
            Reject.RANGE: self.range,
            Reject.MALFORMED: self.malformed,
            Reject.UNKNOWN_ID: self.unknown_id,
        }

    @property
    def errors(self) -> int:
        """Rejections that count as E2E errors (:data:`dbc.codec.E2E_ERRORS`, the HIL report's
        rule): all but the frames of an unknown ID, which are listed, not counted."""
        return sum(n for reason, n in self.by_reason().items() if reason.is_e2e_error)


UNTRACKED_LABEL = "other unknown IDs"


@dataclass
class E2EInterface:
    iface: str
    rows: dict[str, E2ERow] = field(default_factory=dict)
    error_frames: int = 0
    first_error_frame_line: int | None = None
    unknown_rows: int = 0

    @property
    def errors(self) -> int:
        return sum(r.errors for r in self.rows.values()) + self.error_frames


@dataclass
class E2EReport:
    interfaces: list[E2EInterface]
    lines: int = 0
    bad_lines: int = 0
    line_errors: list[str] = field(default_factory=list)
    """The first bad lines, each ``line N: why: 'text'``."""

    @property
    def errors(self) -> int:
        return sum(i.errors for i in self.interfaces) + self.bad_lines

    @property
    def clean(self) -> bool:
        return self.errors == 0

    def to_dict(self) -> dict:
        return {
            "clean": self.clean,
            "errors": self.errors,
            "lines": self.lines,
            "bad_lines": self.bad_lines,
            "line_errors": list(self.line_errors),
            "interfaces": [
                {
                    "iface": i.iface,
                    "errors": i.errors,
                    "error_frames": i.error_frames,
                    "first_error_frame_line": i.first_error_frame_line,
                    "messages": [
                        {**asdict(r), "errors": r.errors}
                        for r in i.rows.values()
                        if r.unknown_id == 0
                    ],
                    "unknown_ids": [
                        {"id": r.label, "frames": r.frames, "first_line": r.first_error_line}
                        for r in i.rows.values()
                        if r.unknown_id
                    ],
                }
                for i in self.interfaces
            ],
        }


_REASON_FIELD = {
    Reject.CRC: "crc",
    Reject.LENGTH: "length",
    Reject.RANGE: "range",
    Reject.MALFORMED: "malformed",
    Reject.UNKNOWN_ID: "unknown_id",
}


class E2EScanner:
    """Runs every frame of a log through a :class:`dbc.codec.FrameParser` per interface.

    The parser decides and counts; this class only files each rejection under its message and
    tells a repeated counter (same value as the last frame that passed CRC and length) from a
    skipped one, which the parser counts together as ``Reject.COUNTER``."""

    def __init__(self, database: CanDatabase, max_unknown_ids: int = 10_000) -> None:
        self.database = database
        self.max_unknown_ids = max_unknown_ids
        """Unknown IDs given a row each per interface; the rest share :data:`UNTRACKED_LABEL`."""
        self._parsers: dict[str, FrameParser] = {}
        self._ifaces: dict[str, E2EInterface] = {}
        self._last_counter: dict[tuple[str, int], int] = {}

    def add_all(self, frames: Iterable[LogFrame]) -> E2EScanner:
        add = self.add
        for f in frames:
            add(f)
        return self

    def add(self, f: LogFrame) -> None:
        bus = self._ifaces.get(f.iface)
        if bus is None:
            bus = self._ifaces[f.iface] = E2EInterface(f.iface)
            self._parsers[f.iface] = FrameParser(self.database)
        if f.is_error:
            bus.error_frames += 1
            if bus.first_error_frame_line is None:
                bus.first_error_frame_line = f.line_no
            return
        decoded = self._parsers[f.iface].decode(f.to_message())
        if decoded is not None:
            row = bus.rows.get(decoded.name)
            if row is None:
                row = bus.rows[decoded.name] = E2ERow(decoded.name)
            row.frames += 1
            row.accepted += 1
            self._last_counter[(f.iface, f.frame_id)] = decoded.counter
            return
        label, reason = self._parsers[f.iface].last_reject  # type: ignore[misc]
        if reason is Reject.UNKNOWN_ID:
            label = f"0x{f.frame_id:08X}" if f.is_extended else f"0x{f.frame_id:03X}"
            if label not in bus.rows and bus.unknown_rows >= self.max_unknown_ids:
                label = UNTRACKED_LABEL
            elif label not in bus.rows:
                bus.unknown_rows += 1
        row = bus.rows.get(label)
        if row is None:
            row = bus.rows[label] = E2ERow(label)
        row.frames += 1
        if row.first_error_line is None:
            row.first_error_line = f.line_no
        key = (f.iface, f.frame_id)
        if reason is Reject.COUNTER:
            counter = f.data[1] & 0x0F
            if self._last_counter.get(key) == counter:
                row.counter_repeated += 1
            else:
                row.counter_skipped += 1
            self._last_counter[key] = counter
            return
        name = _REASON_FIELD[reason]
        setattr(row, name, getattr(row, name) + 1)
        # a range or decode failure comes after the parser's counter check and updates it (a
        # remote or CAN FD frame is rejected before it)
        if reason is Reject.RANGE or (
            reason is Reject.MALFORMED and not f.is_remote and not f.is_fd
        ):
            self._last_counter[key] = f.data[1] & 0x0F

    def parsers(self) -> dict[str, FrameParser]:
        """The parser of each interface (its ``rejected`` counters are the reference)."""
        return dict(self._parsers)

    def report(
        self, lines: int = 0, bad_lines: int = 0, line_errors: Iterable[object] = ()
    ) -> E2EReport:
        ifaces = []
        for name, bus in self._ifaces.items():
            rows = dict(sorted(bus.rows.items(), key=lambda kv: (kv[1].unknown_id > 0, kv[0])))
            ifaces.append(
                E2EInterface(
                    name, rows, bus.error_frames, bus.first_error_frame_line, bus.unknown_rows
                )
            )
        return E2EReport(ifaces, lines, bad_lines, [str(e) for e in line_errors])


# --------------------------------------------------------------------------------------------
# signal time series
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SignalRef:
    """``MSG.SIG`` or, for a multiplexed signal, ``MSG.SIG[N]`` (one multiplexer value)."""

    message: str
    signal: str
    mux: int | None = None

    def __str__(self) -> str:
        return f"{self.message}.{self.signal}" + ("" if self.mux is None else f"[{self.mux}]")


_REF = re.compile(r"(?P<msg>\w+)\.(?P<sig>\w+)(?:\[(?P<mux>\d+)\])?")


def parse_signal_ref(text: str, database: CanDatabase) -> SignalRef:
    """Parse ``MSG.SIG`` / ``MSG.SIG[N]``; ``ValueError`` with a hint if it is not in the DBC."""
    m = _REF.fullmatch(text.strip())
    if m is None:
        raise ValueError(f"{text!r}: expected MESSAGE.SIGNAL (or MESSAGE.SIGNAL[N])")
    spec = database.specs.get(m["msg"])
    if spec is None:
        raise ValueError(f"{text!r}: no message {m['msg']!r} in {database.path.name}")
    if m["sig"] not in spec.signals:
        has = ", ".join(s for s in spec.signals if s not in (CRC_SIGNAL, COUNTER_SIGNAL))
        raise ValueError(f"{text!r}: {spec.name} has no signal {m['sig']!r} (it has {has})")
    mux = None if m["mux"] is None else int(m["mux"])
    if mux is not None and spec.multiplexer is None:
        raise ValueError(f"{text!r}: {spec.name} is not multiplexed")
    return SignalRef(spec.name, m["sig"], mux)


class SeriesCollector:
    """Time series [s, SI] of chosen signals. Every decodable frame of the right length counts
    (CRC and counter are not judged: this is for looking at a log). A multiplexed signal
    without ``[N]`` gives one series per multiplexer value seen."""

    def __init__(self, database: CanDatabase, refs: Iterable[SignalRef]) -> None:
        self.database = database
        self.refs = list(refs)
        self._by_id: dict[int, list[SignalRef]] = {}
        for r in self.refs:
            self._by_id.setdefault(database.specs[r.message].frame_id, []).append(r)
        self.series: dict[str, tuple[array, array]] = {}
        self.units: dict[str, str] = {}
        self.enum: dict[str, bool] = {}
        self.skipped = 0
        self.t0_us: int | None = None

    def add(self, f: LogFrame) -> None:
        if self.t0_us is None:
            self.t0_us = f.time_us
        refs = self._by_id.get(f.frame_id)
        if refs is None or f.is_extended or f.is_remote or f.is_error or f.is_fd:
            return
        spec = self.database.by_id[f.frame_id]
        if len(f.data) != spec.length:
            self.skipped += 1
            return
        try:
            _, values = self.database.decode_si(f.frame_id, f.data, choices=False)
        except Exception:  # noqa: BLE001 - undecodable payload: skipped and counted
            self.skipped += 1
            return
        mux_val = values.get(spec.multiplexer) if spec.multiplexer else None
        for r in refs:
            v = values.get(r.signal)
            if v is None or (r.mux is not None and mux_val != r.mux):
                continue
            label = str(r)
            if r.mux is None and spec.multiplexer and r.signal != spec.multiplexer:
                label = f"{r}[{int(mux_val)}]"  # type: ignore[arg-type]
            s = self.series.get(label)
            if s is None:
                s = self.series[label] = (array("d"), array("d"))
                sig = spec.signals[r.signal]
                self.units[label] = sig.si_unit
                self.enum[label] = sig.is_enum
            s[0].append(f.timestamp)
            s[1].append(float(v))

    def add_all(self, frames: Iterable[LogFrame]) -> SeriesCollector:
        for f in frames:
            self.add(f)
        return self


# --------------------------------------------------------------------------------------------
# synthetic logs (tests, benchmarks)
# --------------------------------------------------------------------------------------------


def synthetic_log(
    database: CanDatabase,
    duration_s: float,
    *,
    iface: str = "vcan0",
    t0_s: float = 1_700_000_000.0,
    jitter_s: float = 0.0,
    seed: int = 0,
    names: Iterable[str] | None = None,
) -> Iterator[str]:
    """candump -l lines of every periodic DBC message (or ``names``) at its cycle time.

    Frames are valid (CRC and counters in sequence; multiplexed messages send their
    ``FramesPerCycle`` slots 1 us apart each cycle). Each cycle's frames get an independent
    uniform delay in ``[0, jitter_s]`` (below every cycle time); lines are in time order.
    The payloads of a message repeat every 16 frames (one per counter value): fast to make."""
    from dbc.bus.logger import format_candump_line
    from dbc.codec import FramePacker

    packer = FramePacker(database)
    rng = np.random.default_rng(seed)
    specs = [database.specs[n] for n in names] if names is not None else database.specs.values()
    times: list[np.ndarray] = []
    which: list[np.ndarray] = []
    pools: list[list[str]] = []
    for spec in specs:
        if spec.cycle_time_s <= 0:
            continue
        k = spec.frames_per_cycle
        msgs = []
        for i in range(16):
            values = {spec.multiplexer: i % k} if spec.multiplexer else {}
            msgs.append(packer.encode(spec.name, values))
        pools.append([format_candump_line(0.0, iface, m).split(" ", 1)[1] for m in msgs])
        cycle_us = round(spec.cycle_time_s * 1e6)
        n_cycles = int(duration_s * 1e6 // cycle_us)
        t = (np.arange(n_cycles, dtype=np.int64)[:, None] * cycle_us + np.arange(k)).ravel()
        if jitter_s > 0:
            jitter_us = round(jitter_s * 1e6)
            if jitter_us + k >= cycle_us:
                raise ValueError(f"jitter {jitter_s} s is not below the cycle of {spec.name}")
            t = t + np.repeat(rng.integers(0, jitter_us + 1, size=n_cycles), k)  # per burst
        times.append(t)
        which.append(np.full(t.size, len(pools) - 1, dtype=np.int64))
    if not times:
        return
    t_all = np.concatenate(times)
    w_all = np.concatenate(which)
    seq = np.concatenate([np.arange(t.size) for t in times])
    order = np.lexsort((seq, w_all, t_all))
    base_us = round(t0_s * 1e6)
    for t, w, i in zip(
        t_all[order].tolist(), w_all[order].tolist(), seq[order].tolist(), strict=True
    ):
        us = base_us + t
        yield f"({us // 1_000_000:010d}.{us % 1_000_000:06d}) {pools[w][i % 16]}"


__all__ = [
    "PROBE_LINES",
    "BusLoad",
    "E2EInterface",
    "E2EReport",
    "E2ERow",
    "E2EScanner",
    "EmptyLogError",
    "FrameDecoder",
    "InterfaceStats",
    "LogFormatError",
    "LogFrame",
    "LogLineError",
    "LogReader",
    "LogStats",
    "MessageStats",
    "NotALogError",
    "PeriodStats",
    "SeriesCollector",
    "SignalRef",
    "SlotStats",
    "StatsReport",
    "UNTRACKED_LABEL",
    "decode_frame",
    "decode_lines",
    "format_row",
    "frame_bits_exact",
    "frame_bits_worst_case",
    "iter_log",
    "open_log",
    "parse_line",
    "parse_signal_ref",
    "select_signals",
    "signal_names",
    "synthetic_log",
    "time_window",
]
