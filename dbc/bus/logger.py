"""Bus logger: every frame in can-utils ``candump -l`` format, through python-can.

A line per frame, exactly as ``candump -l`` writes it::

    (1700000000.123456) vcan0 0A0#1F03E8030000FF00

python-can's :class:`can.CanutilsLogReader` and ``cantools decode`` read it back, and so does
``canplayer``. Two clocks:

* ``wall``: the kernel's receive time stamp (realtime runs; bench timing comes from these);
* ``lockstep``: each frame's simulated send time (:mod:`dbc.benchclock`: the plant's
  ``SIM_Clock`` before every batch, plus 1 µs per frame within the batch) from the fixed epoch
  :data:`dbc.benchclock.LOCKSTEP_EPOCH_S`, so that a lockstep run gives a byte-identical log
  whose frames stand at the instants they were sent.

The logger counts what it wrote and, on the embedded bus, reads the kernel's drop counter of its
own socket (``/proc/net/udp``) and the datagrams it could not decode, so that a loss it could
not avoid is reported, never silent (``--stats-file``: the figures as JSON, for the HIL runner's
frame accounting; exit status 3 when anything was lost).
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, TextIO

import can

from dbc.benchclock import LOCKSTEP_EPOCH_S, BenchClock


def format_candump_line(timestamp: float, iface: str, msg: can.Message) -> str:
    """One ``candump -l`` line (without a trailing newline)."""
    sec = int(timestamp)
    usec = int(round((timestamp - sec) * 1e6))
    if usec >= 1_000_000:
        sec, usec = sec + 1, usec - 1_000_000
    ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    if msg.is_remote_frame:
        body = "R"
    else:
        body = bytes(msg.data).hex().upper()
    return f"({sec:010d}.{usec:06d}) {iface} {ident}#{body}"


def udp_drops(inode: int | None) -> int | None:
    """Kernel drop count of the UDP socket with ``inode`` in this namespace (None if unknown)."""
    if inode is None:
        return None
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            if len(cols) >= 13 and cols[9] == str(inode):
                return int(cols[12])
    return None


@dataclass
class LogStats:
    frames: int = 0
    kernel_drops: int | None = None
    undecodable: int = 0
    """Datagrams on the bus that were not a frame (lost frames, never silent)."""
    started_s: float = 0.0
    stopped_s: float = 0.0

    def as_dict(self) -> dict[str, object]:
        return {
            "frames": self.frames,
            "kernel_drops": self.kernel_drops,
            "undecodable": self.undecodable,
            "duration_s": round(self.stopped_s - self.started_s, 3),
        }


class CandumpLogger:
    """Writes every frame received on ``bus`` to ``out`` until stopped."""

    def __init__(
        self,
        bus: can.BusABC,
        out: TextIO,
        iface: str = "vcan0",
        clock: Literal["wall", "lockstep"] = "wall",
        key: bytes | None = None,
    ) -> None:
        self.bus = bus
        self.out = out
        self.iface = iface
        self.clock = clock
        self.stats = LogStats()
        self._stop = threading.Event()
        # with the bench's SecOC key an unauthenticated SIM_Sync never moves the clock
        self._clock = BenchClock(key=key) if clock == "lockstep" else None
        self._drops_at_start = udp_drops(self._inode())

    def _inode(self) -> int | None:
        getter = getattr(self.bus, "socket_inode", None)
        return getter() if callable(getter) else None

    def stop(self) -> None:
        self._stop.set()

    def _timestamp(self, msg: can.Message) -> float:
        if self._clock is None:
            return msg.timestamp
        return LOCKSTEP_EPOCH_S + self._clock.stamp_s(msg)

    def write(self, msg: can.Message) -> None:
        self.out.write(format_candump_line(self._timestamp(msg), self.iface, msg) + "\n")
        self.stats.frames += 1

    def run(self, duration_s: float | None = None, max_frames: int | None = None) -> LogStats:
        """Log until :meth:`stop`, ``duration_s`` or ``max_frames``; then drain and flush."""
        self.stats.started_s = time.monotonic()
        end = None if duration_s is None else self.stats.started_s + duration_s
        last_flush = self.stats.started_s
        while not self._stop.is_set():
            if max_frames is not None and self.stats.frames >= max_frames:
                break
            now = time.monotonic()
            if end is not None and now >= end:
                break
            msg = self.bus.recv(timeout=0.05)
            if msg is not None:
                self.write(msg)
            if now - last_flush > 0.5:
                self.out.flush()
                last_flush = now
        # drain what is already queued so a stop never cuts frames that arrived before it
        while max_frames is None or self.stats.frames < max_frames:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                break
            self.write(msg)
        self.out.flush()
        self.stats.stopped_s = time.monotonic()
        drops = udp_drops(self._inode())
        if drops is not None and self._drops_at_start is not None:
            self.stats.kernel_drops = drops - self._drops_at_start
        self.stats.undecodable = int(getattr(self.bus, "undecodable", 0) or 0)
        return self.stats


def record_main(args: list[str] | None = None) -> int:
    """``canlog record``: log a bus to a candump file."""
    import argparse

    from dbc.bus.spec import DEFAULT_BUS_SPEC, BusSpecError, open_bus
    from dbc.secoc import KEY_ENV, SecOcKeyError, resolve_key

    p = argparse.ArgumentParser(prog="canlog record", description=__doc__.splitlines()[0])
    p.add_argument("--bus", default=DEFAULT_BUS_SPEC, help="bus spec (default: %(default)s)")
    p.add_argument("--out", required=True, type=Path, help="candump log file to write")
    p.add_argument("--iface", default="vcan0", help="interface name written in each line")
    p.add_argument("--clock", choices=("wall", "lockstep"), default="wall")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--count", type=int, default=None, help="stop after this many frames")
    p.add_argument("--ready-file", type=Path, default=None, help="touch when listening")
    p.add_argument(
        "--secoc-key", type=Path, default=None,
        help=f"SecOC key file (default: ${KEY_ENV} if set): verify SIM_Sync before using it",
    )  # fmt: skip
    p.add_argument(
        "--stats-file", type=Path, default=None,
        help="write frames, kernel drops and undecodable datagrams as JSON here at the end",
    )  # fmt: skip
    ns = p.parse_args(args)
    try:
        key = resolve_key(ns.secoc_key)
        bus = open_bus(ns.bus)
    except (BusSpecError, SecOcKeyError) as exc:
        print(f"canlog record: {exc}", file=sys.stderr)
        return 2
    with ns.out.open("w", encoding="ascii") as out:
        logger = CandumpLogger(bus, out, iface=ns.iface, clock=ns.clock, key=key)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: logger.stop())
        if ns.ready_file:
            ns.ready_file.touch()
        stats = logger.run(duration_s=ns.duration, max_frames=ns.count)
    bus.shutdown()
    drops = "unknown" if stats.kernel_drops is None else str(stats.kernel_drops)
    print(
        f"canlog record: {stats.frames} frames to {ns.out}, kernel drops {drops}, "
        f"undecodable {stats.undecodable}",
        flush=True,
    )
    if ns.stats_file is not None:
        ns.stats_file.write_text(json.dumps(stats.as_dict()) + "\n")
    return 0 if not (stats.kernel_drops or stats.undecodable) else 3


def read_candump(path: str | Path) -> list[can.Message]:
    """Read a candump log through python-can (raises on a malformed line)."""
    return list(can.CanutilsLogReader(str(path)))


__all__ = [
    "CandumpLogger",
    "format_candump_line",
    "read_candump",
    "record_main",
    "udp_drops",
]
