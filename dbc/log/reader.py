"""Streaming reader of candump logs (can-utils ``candump -l``), plain or compressed.

:class:`LogReader` / :func:`parse_line` / :func:`iter_log`: ``(sec.usec) iface ID#DATA`` lines,
including extended IDs, remote frames (``ID#R``, ``ID#R5``), ``.``-separated data, the ``_D``
raw-DLC suffix, CAN FD (``ID##F...``), error frames (``CAN_ERR_FLAG`` in an 8-digit ID) and
``candump -x``'s trailing `` R``/`` T`` direction flag. A bad line (also non-ASCII garbage)
becomes a :class:`LogLineError` naming its line number, and reading goes on. gzip, bzip2 and xz
logs are read as such (told by their first bytes, :func:`open_log` too); with
``require_frames`` an empty input or one that is no candump log at all raises
:class:`LogFormatError` instead of yielding nothing. The log is read chunk by chunk: a
multi-GB log never sits in memory.
"""

from __future__ import annotations

import binascii
import bz2
import gzip
import lzma
import os
import re
import zlib
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO, NamedTuple, TextIO

import can
import numpy as np

if TYPE_CHECKING:
    from dbc.log.block import FrameBlock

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
        for block in self.blocks():
            yield from block.frames()

    def blocks(self) -> Iterator[FrameBlock]:
        """The frames as column blocks (:class:`dbc.log.block.FrameBlock`), one per chunk
        read, in line order (never empty). The bad lines of a chunk are reported before its
        block is given; iterate once, either this or the frames."""
        from dbc.log.block import LineParser

        read = getattr(self._fh, "read1", self._fh.read)  # whatever is there: pipes stay live
        if self.compression:  # a decompressor's read1 gives a few kB: gather whole chunks
            read = _gathering(read)
        limit = self.max_line_bytes
        shown = min(80, limit)  # bytes of an overlong line quoted in its error
        parser = LineParser(_parse, limit)
        progress = self.progress
        raw = self._raw
        where = raw.tell if self.compression and _seekable(raw) else None
        line_no, nbytes, frames = self.lines, self.bytes_read, self.frames
        pending = b""
        overlong: bytes | None = None  # start of a line longer than ``limit`` being skipped
        # require_frames: the bad lines before the first frame wait for it
        held: list[LogLineError] | None = [] if self.require_frames and not frames else None
        damage: BaseException | None = None

        def take(buf: bytes) -> Iterator[FrameBlock]:
            """Parse whole lines: the frames between bad lines, each bad line reported when
            the frames before it have been taken (so a reader stopped at a frame reports no
            line after it); bad lines before the first frame are held until it comes."""
            nonlocal line_no, frames, held
            block, errors, n = parser.parse(buf, line_no + 1)
            line_no_end = line_no + n
            pos = 0
            lines = block.line_no
            for exc in errors:
                cut = int(np.searchsorted(lines, exc.line_no))
                if cut > pos:
                    yield from piece(block, pos, cut)
                    pos = cut
                line_no = exc.line_no
                bad(exc)
            if pos < len(block):
                yield from piece(block, pos, len(block))
            line_no = line_no_end

        def piece(block: FrameBlock, lo: int, hi: int) -> Iterator[FrameBlock]:
            nonlocal line_no, frames, held
            part = block if lo == 0 and hi == len(block) else block.take(slice(lo, hi))
            if held is not None:  # the first frame: this is a log
                for e in held:
                    self._bad(e)
                held = None
            frames += hi - lo
            line_no = int(part.line_no[-1])
            self.lines, self.frames = line_no, frames
            yield part

        def bad(exc: LogLineError) -> None:
            if held is not None:
                self._hold(held, exc)
            else:
                self._bad(exc)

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
                if overlong is not None:
                    nl = chunk.find(b"\n")
                    if nl < 0:
                        continue  # still inside the overlong line
                    line_no += 1
                    bad(LogLineError(line_no, overlong, f"line longer than {limit} bytes"))
                    overlong = None
                    chunk = chunk[nl + 1 :]
                last = chunk.rfind(b"\n")
                if last < 0:
                    pending += chunk
                else:
                    buf = pending + chunk[: last + 1] if pending else chunk[: last + 1]
                    pending = chunk[last + 1 :]
                    self.bytes_read = nbytes
                    yield from take(buf)
                if len(pending) > limit:
                    overlong, pending = pending[:shown], b""
                self.lines, self.bytes_read, self.frames = line_no, nbytes, frames
                if progress is not None:
                    progress(line_no, nbytes if where is None else where(), self.total_bytes)
            self.bytes_read = nbytes
            if damage is not None:
                line_no += 1
                kind = f"{self.compression} data" if self.compression else "the file"
                bad(
                    LogLineError(
                        line_no,
                        (overlong or pending)[:shown],
                        f"{kind} damaged, reading stopped ({type(damage).__name__}: {damage})",
                    )
                )
            elif overlong is not None:
                line_no += 1
                bad(LogLineError(line_no, overlong, f"line longer than {limit} bytes"))
            elif pending:  # a last line without a newline
                yield from take(pending + b"\n")
            if held is not None:
                raise self._no_frames(held, line_no)
        finally:
            self.lines, self.bytes_read, self.frames = line_no, nbytes, frames


def _gathering(read1: Callable[[int], bytes]) -> Callable[[int], bytes]:
    """``read(n)`` of up to ``n`` bytes from several ``read1`` calls; a stream error after
    some bytes is raised by the next call, so the bytes before the damage are kept."""
    failed: list[BaseException] = []

    def read(n: int) -> bytes:
        if failed:
            raise failed.pop()
        parts: list[bytes] = []
        got = 0
        while got < n:
            try:
                b = read1(n - got)
            except _STREAM_ERRORS as exc:
                if not parts:
                    raise
                failed.append(exc)
                break
            if not b:
                break
            parts.append(b)
            got += len(b)
        return b"".join(parts)

    return read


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


def time_window_blocks(
    blocks: Iterable[FrameBlock],
    start_s: float | None = None,
    end_s: float | None = None,
    absolute: bool = False,
) -> Iterator[FrameBlock]:
    """:func:`time_window` of blocks: the frames of each with ``start_s <= t <= end_s``
    (empty blocks dropped); reading stops at the first frame after ``end_s``."""
    if start_s is None and end_s is None:
        yield from blocks
        return
    lo = None if start_s is None else round(start_s * 1e6)
    hi = None if end_s is None else round(end_s * 1e6)
    t0: int | None = 0 if absolute else None
    for b in blocks:
        if not len(b):
            continue
        if t0 is None:
            t0 = int(b.time_us[0])
        t = b.time_us - t0
        if hi is not None:
            after = np.flatnonzero(t > hi)
            if after.shape[0]:
                cut = int(after[0])
                keep = np.arange(cut)
                if lo is not None:
                    keep = keep[t[:cut] >= lo]
                if keep.shape[0]:
                    yield b.take(keep)
                return
        if lo is not None and not (t >= lo).all():
            b = b.take(t >= lo)
            if not len(b):
                continue
        yield b
