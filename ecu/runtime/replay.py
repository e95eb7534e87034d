"""Process replay (openpilot style): feed a recorded log's vehicle frames to the ECU in lockstep
and record the frames it sends.

:class:`ReplayBus` is a python-can bus whose receive side plays back every frame of a candump
log that the ECU did not send (sensors, sync, truth, ...), in the recorded order, and whose
send side writes the ECU's frames as candump lines stamped with the time of the last frame
played. The ECU runs unchanged on it (``ecu --replay LOG --out FILE``); a regression test diffs
its output against the ECU frames of the same log.
"""

from __future__ import annotations

import lzma
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import can

from dbc.bus.logger import format_candump_line
from dbc.log.reader import LogFrame, LogLineError, iter_log, open_log

#: Errors of a damaged or unreadable compressed stream (``gzip.BadGzipFile`` is an OSError).
_DAMAGE = (EOFError, OSError, zlib.error, lzma.LZMAError)


def _frames(path: str | Path, report: Callable[[LogLineError], None]) -> Iterator[LogFrame]:
    """The frames of a log as they are read (constant memory); bad lines to ``report``. A
    damaged compressed log (truncated, corrupt) ends after the frames before the damage,
    which is reported as one more error."""
    last = 0
    with open_log(path) as fh:
        try:
            for f in iter_log(fh, report):
                last = f.line_no
                yield f
        except _DAMAGE as exc:
            report(LogLineError(last + 1, "", f"compressed log damaged: {exc}"))


def read_frames(path: str | Path) -> tuple[list[LogFrame], list[LogLineError]]:
    """Every frame of a log and the errors of its bad lines (in memory: for comparisons of
    short logs; :func:`scan_log` and :func:`stream_frames` read a log of any size)."""
    errors: list[LogLineError] = []
    frames = list(_frames(path, errors.append))
    return frames, errors


@dataclass
class LogScan:
    """One pass over a log (:func:`scan_log`): its frames and bad lines, counted."""

    frames: int = 0
    other_frames: int = 0
    """Frames whose ID is not among ``own_ids`` (or is extended)."""
    bad_lines: int = 0
    errors: list[LogLineError] = field(default_factory=list)
    """The first bad lines."""


def scan_log(path: str | Path, own_ids: Iterable[int] = (), keep_errors: int = 10) -> LogScan:
    """Read a log once, keeping only counts (constant memory): can it be replayed?"""
    own = set(own_ids)
    scan = LogScan()

    def bad(exc: LogLineError) -> None:
        scan.bad_lines += 1
        if len(scan.errors) < keep_errors:
            scan.errors.append(exc)

    for f in _frames(path, bad):
        scan.frames += 1
        if f.is_extended or f.frame_id not in own:
            scan.other_frames += 1
    return scan


def stream_frames(path: str | Path) -> Iterator[LogFrame]:
    """The frames of a log read as they are needed (bad lines skipped: :func:`scan_log`
    reports them first)."""
    return _frames(path, lambda exc: None)


def to_message(f: LogFrame) -> can.Message:
    return can.Message(
        arbitration_id=f.frame_id,
        data=f.data,
        is_extended_id=f.is_extended,
        timestamp=f.timestamp,
    )


class ReplayBus(can.BusABC):
    """Plays back ``frames`` (any iterable, taken lazily) minus ``exclude_ids``; collects what
    is sent (``keep_sent``)."""

    def __init__(
        self,
        frames: Iterable[LogFrame],
        exclude_ids: Iterable[int],
        out: TextIO | None = None,
        iface: str = "vcan0",
        keep_sent: bool = True,
        **kwargs: Any,
    ) -> None:
        excluded = set(exclude_ids)
        # taken one by one as the ECU reads them: a log streamed from its file stays there
        self._frames: Iterator[LogFrame] = (
            f for f in frames if f.is_extended or f.frame_id not in excluded
        )
        self.keep_sent = keep_sent
        """Keep every frame sent in :attr:`sent` (a comparison of short logs); ``ecu
        --replay`` does not (a log of any size)."""
        self.out = out
        self.iface = iface
        self.now_s = 0.0
        self._sent_in_step = 0
        self.exhausted = False
        self.sent: list[can.Message] = []
        self.channel_info = "replay"
        super().__init__(channel="replay", **kwargs)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        f = next(self._frames, None)
        if f is None:
            self.exhausted = True
            return None, False
        if f.timestamp != self.now_s:
            self._sent_in_step = 0
        self.now_s = f.timestamp
        return to_message(f), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._sent_in_step += 1
        stamped = can.Message(
            arbitration_id=msg.arbitration_id,
            data=bytes(msg.data),
            is_extended_id=msg.is_extended_id,
            timestamp=self.now_s + 1e-6 * self._sent_in_step,
        )
        if self.keep_sent:
            self.sent.append(stamped)
        if self.out is not None:
            self.out.write(format_candump_line(stamped.timestamp, self.iface, stamped) + "\n")

    def shutdown(self) -> None:
        if self.out is not None:
            self.out.flush()
        super().shutdown()
