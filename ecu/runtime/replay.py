"""Process replay (openpilot style): feed a recorded log's vehicle frames to the ECU in lockstep
and record the frames it sends.

:class:`ReplayBus` is a python-can bus whose receive side plays back every frame of a candump
log that the ECU did not send (sensors, sync, truth, ...), in the recorded order, and whose
send side writes the ECU's frames as candump lines stamped with the time of the last frame
played. The ECU runs unchanged on it (``ecu --replay LOG --out FILE``); a regression test diffs
its output against the ECU frames of the same log.
"""

from __future__ import annotations

import gzip
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, TextIO

import can

from dbc.bus.logger import format_candump_line
from dbc.log.reader import LogFrame, LogLineError, iter_log, open_log


def read_frames(path: str | Path) -> tuple[list[LogFrame], list[LogLineError]]:
    """Every frame of a log and the errors of its bad lines. A damaged ``.gz`` (truncated,
    corrupt) keeps the frames read before the damage and reports it as an error."""
    errors: list[LogLineError] = []
    frames: list[LogFrame] = []
    with open_log(path) as fh:
        try:
            frames.extend(iter_log(fh, errors))
        except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
            line_no = (frames[-1].line_no + 1) if frames else 1
            errors.append(LogLineError(line_no, "", f"compressed log damaged: {exc}"))
    return frames, errors


def to_message(f: LogFrame) -> can.Message:
    return can.Message(
        arbitration_id=f.frame_id,
        data=f.data,
        is_extended_id=f.is_extended,
        timestamp=f.timestamp,
    )


class ReplayBus(can.BusABC):
    """Plays back ``frames`` minus ``exclude_ids``; collects what is sent."""

    def __init__(
        self,
        frames: Iterable[LogFrame],
        exclude_ids: Iterable[int],
        out: TextIO | None = None,
        iface: str = "vcan0",
        **kwargs: Any,
    ) -> None:
        excluded = set(exclude_ids)
        self._frames: Iterator[LogFrame] = iter(
            [f for f in frames if f.is_extended or f.frame_id not in excluded]
        )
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
        self.sent.append(stamped)
        if self.out is not None:
            self.out.write(format_candump_line(stamped.timestamp, self.iface, stamped) + "\n")

    def shutdown(self) -> None:
        if self.out is not None:
            self.out.flush()
        super().shutdown()
