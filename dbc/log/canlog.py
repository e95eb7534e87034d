"""``canlog``: record and inspect candump logs of the bench bus.

Subcommands::

    canlog record  --bus SPEC --out FILE          log every frame in candump -l format
    canlog decode  LOG [--csv] [--id MSG] [--signals A,B]   decoded frames, SI units, enums
    canlog stats   LOG [--json]                   per-ID rate, period, jitter; bus load
    canlog e2e     LOG [--json]                   counter/CRC/length/range errors (exit 1 if any)
    canlog plot    LOG --signal MSG.SIG ... --out FILE.png   signals against time
    canlog convert LOG --out FILE.asc|.blf|.mf4   Vector ASC / BLF, ASAM MDF4 through python-can
    canlog kpi     LOG --scenario S [--json]      the HIL report of a logged run (a plugin)

Other packages add subcommands through entry points of the group ``canlog.commands``
(:class:`CanlogCommand`); the HIL bench adds ``kpi`` so (``hil_tests/canlog_kpi.py``).

``LOG`` is a ``candump -l`` file (ours or can-utils'), ``-`` for stdin, gzip/bzip2/xz
compressed or not (told by its first bytes). ``--from/--to`` select a time window in seconds
since the log's first frame (``--absolute``: the log's own time stamps). A malformed line gets
an error naming its line number on stderr; the rest of the log is still read, and the exit
status is 1 if any line was bad. Input that is no log at all -- a directory, an empty file, a
file none of whose first lines is a frame -- gets one line on stderr and exit status 2, as does
a bad option. Logs are streamed, never loaded whole; ``--progress`` (default: when stderr is a
terminal) reports progress on stderr.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import struct
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path

from dbc.bus.logger import record_main
from dbc.busload import BITRATE_BPS
from dbc.cli_util import parse_cli
from dbc.codec import CanDatabase
from dbc.log.block import FrameBlock
from dbc.log.decode import select_signals
from dbc.log.decode_fast import BlockDecoder
from dbc.log.e2e import E2EReport, E2EScanner
from dbc.log.e2e_fast import BlockE2EScanner
from dbc.log.reader import (
    LogFormatError,
    LogFrame,
    LogLineError,
    LogReader,
    time_window,
    time_window_blocks,
)
from dbc.log.series import SeriesCollector, parse_signal_ref
from dbc.log.stats import LogStats, PeriodStats, StatsReport
from dbc.secoc import SecOcKeyError, load_key

#: Bad lines printed one by one before only the total is reported.
MAX_ERRORS_SHOWN = 100
#: IDs listed in the text reports (the JSON lists them all).
MAX_IDS_SHOWN = 20
#: Largest |time| accepted by --from/--to [s] (some 30 000 years: any log's own stamps).
MAX_SECONDS = 1e12


def _some(items: list[str]) -> str:
    if not items:
        return "none"
    more = len(items) - MAX_IDS_SHOWN
    return ", ".join(items[:MAX_IDS_SHOWN]) + (f", ... ({more} more)" if more > 0 else "")


SUBCOMMANDS = {
    "record": "log every frame of a bus in candump -l format",
    "decode": "decoded frames (SI units, enum names), table or CSV",
    "stats": "per-ID count, rate, period p50/p99/max, jitter vs the DBC cycle; bus load",
    "e2e": "E2E check of every frame (counter, CRC, length, range); exit 1 on any error",
    "plot": "chosen signals against time to a PNG (needs matplotlib)",
    "convert": "convert to Vector ASC or BLF, or ASAM MDF4 (python-can writers)",
}


class _Progress:
    """Progress line on stderr, at most once per ``interval_s``."""

    def __init__(self, prog: str, enabled: bool, interval_s: float = 1.0) -> None:
        self.prog = prog
        self.enabled = enabled
        self.interval_s = interval_s
        self._last = time.monotonic()
        self._shown = False

    def __call__(self, lines: int, nbytes: int, total: int | None) -> None:
        now = time.monotonic()
        if not self.enabled or now - self._last < self.interval_s:
            return
        self._last = now
        pct = f", {100.0 * nbytes / total:5.1f} % of {total / 1e6:.0f} MB" if total else ""
        sys.stderr.write(f"\r{self.prog}: {lines / 1e6:.2f} M lines{pct}")
        sys.stderr.flush()
        self._shown = True

    def done(self) -> None:
        if self._shown:
            sys.stderr.write("\n")
            sys.stderr.flush()


class _Errors:
    """Prints bad lines on stderr as they are found (the first ``MAX_ERRORS_SHOWN``)."""

    def __init__(self, prog: str, log: str) -> None:
        self.prefix = f"{prog}: {log}"
        self.count = 0

    def __call__(self, exc: LogLineError) -> None:
        self.count += 1
        if self.count <= MAX_ERRORS_SHOWN:
            print(f"{self.prefix}: {exc}", file=sys.stderr)

    def summary(self) -> None:
        if self.count > MAX_ERRORS_SHOWN:
            print(
                f"{self.prefix}: {self.count} bad lines in total "
                f"(the first {MAX_ERRORS_SHOWN} shown)",
                file=sys.stderr,
            )


def _seconds(text: str) -> float:
    """argparse type of --from/--to: a finite number of seconds."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not math.isfinite(v) or abs(v) > MAX_SECONDS:
        raise argparse.ArgumentTypeError(
            f"{text!r}: must be a finite number of seconds, at most {MAX_SECONDS:g} in size"
        )
    return v


def _positive(kind: type, limit: float, what: str) -> Callable[[str], float | int]:
    """argparse type: a positive finite ``kind`` (int or float) no larger than ``limit``."""

    def parse(text: str) -> float | int:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None
        if not (0 < v <= limit):  # also false for NaN
            raise argparse.ArgumentTypeError(f"{text!r}: must be {what} in (0, {limit:g}]")
        return v

    return parse


def _common(p: argparse.ArgumentParser, dbc: bool = True, window: bool = True) -> None:
    p.add_argument("log", help="candump -l log file ('-' for stdin)")
    if dbc:
        p.add_argument("--dbc", type=Path, default=None, help="DBC file (default: the bundled one)")
    if window:
        p.add_argument("--from", dest="t_from", type=_seconds, default=None, metavar="SECONDS",
                       help="start of the time window (seconds since the first frame)")  # fmt: skip
        p.add_argument("--to", dest="t_to", type=_seconds, default=None, metavar="SECONDS",
                       help="end of the time window (reading stops after it)")  # fmt: skip
        p.add_argument("--absolute", action="store_true",
                       help="--from/--to are the log's own time stamps")  # fmt: skip
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress on stderr (default: when stderr is a terminal)")  # fmt: skip


def _load_db(prog: str, path: Path | None) -> CanDatabase | None:
    try:
        return CanDatabase(path) if path else CanDatabase()
    except Exception as exc:  # noqa: BLE001 - any load failure is reported the same way
        print(f"{prog}: cannot load DBC {path}: {exc}", file=sys.stderr)
        return None


class _Run:
    """Opens the log with error reporting and progress; ``frames`` is the windowed stream."""

    def __init__(self, prog: str, ns: argparse.Namespace) -> None:
        self.prog = prog
        self.ns = ns
        self.errors = _Errors(prog, ns.log)
        enabled = ns.progress if ns.progress is not None else sys.stderr.isatty()
        self.progress = _Progress(prog, enabled)
        self.reader: LogReader | None = None
        self.first_us: int | None = None
        self.first: LogFrame | None = None
        """The log's first frame (read by :meth:`open`)."""
        self._stream: Iterator[LogFrame] = iter(())
        self._block_stream: Iterator[FrameBlock] = iter(())
        self.first_block: FrameBlock | None = None

    def open(self) -> bool:
        """Open the log and read up to its first frame; False (the error printed) if the input
        is unreadable or no log: a directory, an empty file, a file without frames."""
        t_from, t_to = getattr(self.ns, "t_from", None), getattr(self.ns, "t_to", None)
        if t_from is not None and t_to is not None and t_to < t_from:
            print(f"{self.prog}: --to {t_to} is before --from {t_from}", file=sys.stderr)
            return False
        reader = _open_reader(self.prog, self.ns.log, self.errors, self.progress)
        if reader is None:
            return False
        self._stream = iter(reader)
        try:
            self.first = next(self._stream)
        except LogFormatError as exc:
            self.progress.done()
            reader.close()
            print(f"{self.prog}: {self.ns.log}: {exc}", file=sys.stderr)
            return False
        self.reader = reader
        return True

    def _note_first(self, frames: Iterator[LogFrame]) -> Iterator[LogFrame]:
        for f in frames:
            if self.first_us is None:
                self.first_us = f.time_us
            yield f

    def open_blocks(self) -> bool:
        """:meth:`open` for :meth:`blocks`: read up to the first block of frames."""
        t_from, t_to = getattr(self.ns, "t_from", None), getattr(self.ns, "t_to", None)
        if t_from is not None and t_to is not None and t_to < t_from:
            print(f"{self.prog}: --to {t_to} is before --from {t_from}", file=sys.stderr)
            return False
        reader = _open_reader(self.prog, self.ns.log, self.errors, self.progress)
        if reader is None:
            return False
        self._block_stream = reader.blocks()
        try:
            self.first_block = next(self._block_stream)
        except LogFormatError as exc:
            self.progress.done()
            reader.close()
            print(f"{self.prog}: {self.ns.log}: {exc}", file=sys.stderr)
            return False
        self.reader = reader
        return True

    def blocks(self) -> Iterator[FrameBlock]:
        """The frames in the window, as blocks (after :meth:`open_blocks`)."""
        assert self.reader is not None
        ns = self.ns
        assert self.first_block is not None
        stream = itertools.chain((self.first_block,), self._block_stream)
        if getattr(ns, "t_from", None) is None and getattr(ns, "t_to", None) is None:
            return stream
        return time_window_blocks(stream, ns.t_from, ns.t_to, ns.absolute)

    def frames(self, note_first: bool = False) -> Iterator[LogFrame]:
        """The frames in the window; ``note_first`` records the log's first time stamp."""
        assert self.reader is not None and self.first is not None
        ns = self.ns
        stream: Iterator[LogFrame] = itertools.chain((self.first,), self._stream)
        stream = self._note_first(stream) if note_first else stream
        if getattr(ns, "t_from", None) is None and getattr(ns, "t_to", None) is None:
            return stream
        return time_window(stream, ns.t_from, ns.t_to, ns.absolute)

    def close(self) -> int:
        """Finish; 1 if any line was bad, else 0."""
        self.progress.done()
        self.errors.summary()
        if self.reader is not None:
            self.reader.close()
        return 1 if self.errors.count else 0

    @property
    def line_errors(self) -> list[LogLineError]:
        return [] if self.reader is None else self.reader.errors


def _open_reader(
    prog: str, log: str | Path, errors: _Errors, progress: _Progress | None = None
) -> LogReader | None:
    """A ``require_frames`` reader of ``log``; None (the error printed) if it cannot be
    opened (missing, a directory, no permission)."""
    try:
        return LogReader(log, on_error=errors, progress=progress, require_frames=True)
    except OSError as exc:
        print(f"{prog}: cannot read {log}: {exc.strerror or exc}", file=sys.stderr)
        return None


def _bad_lines_note(bad: int, errors: Sequence[object]) -> str:
    """``bad lines (N): line 4, line 8, ...`` for the end of a text report ('' if none)."""
    if not bad:
        return ""
    nums = [str(e).split(":", 1)[0] for e in errors[:MAX_IDS_SHOWN]]
    more = bad - len(nums)
    listed = ", ".join(nums) + (f", ... ({more} more)" if more > 0 else "")
    return f"bad lines ({bad}, each on stderr): {listed}"


# --------------------------------------------------------------------------------------------
# decode
# --------------------------------------------------------------------------------------------


def _wanted_ids(db: CanDatabase, names: list[str]) -> set[int] | None:
    if not names:
        return None
    out = set()
    for n in names:
        if n in db.specs:
            out.add(db.specs[n].frame_id)
            continue
        try:
            out.add(int(n, 16))
        except ValueError:
            raise ValueError(f"--id {n!r}: not a message of the DBC nor a hex ID") from None
    return out


def decode_main(args: list[str]) -> int:
    p = argparse.ArgumentParser(prog="canlog decode", description="Decode a candump log.")
    _common(p)
    p.add_argument("--csv", action="store_true", help="CSV: time_s,message,signal,value,unit,note")
    p.add_argument("--id", dest="ids", action="append", default=[],
                   help="only this message (name or hex ID); repeatable")  # fmt: skip
    p.add_argument("--signals", action="append", default=[], metavar="A,B",
                   help="only these signals (SIG or MSG.SIG, comma-separated)")  # fmt: skip
    ns = p.parse_args(args)
    db = _load_db(p.prog, ns.dbc)
    if db is None:
        return 2
    try:
        wanted = _wanted_ids(db, ns.ids)
        names = [n for arg in ns.signals for n in arg.split(",")]
        selection = select_signals(db, names) if names else None
    except ValueError as exc:
        p.error(str(exc))
    out = sys.stdout
    out.flush()
    sink = out.buffer if hasattr(out, "buffer") else None
    enc = getattr(out, "encoding", None) or "utf-8"
    decoder = BlockDecoder(db, selection, wanted, csv_rows=ns.csv, encoding=enc)
    run = _Run(p.prog, ns)
    if not run.open_blocks():
        return 2
    write = sink.write if sink is not None else (lambda b: out.write(b.decode(enc)))
    write(decoder.header())
    for block in run.blocks():
        write(decoder.write_block(block))
    if sink is not None:
        sink.flush()
    return run.close()


# --------------------------------------------------------------------------------------------
# stats
# --------------------------------------------------------------------------------------------


def _ms(v: float | None, width: int = 8, digits: int = 3) -> str:
    return f"{'-':>{width}}" if v is None else f"{1e3 * v:{width}.{digits}f}"


def _hz(v: float | None) -> str:
    return f"{'-':>9}" if v is None else f"{v:9.3f}"


def _period_cols(p: PeriodStats | None) -> str:
    if p is None:
        return " ".join([_ms(None)] * 5) + f" {'-':>5}"
    gaps = "-" if p.gaps is None else str(p.gaps)
    return (
        " ".join(
            [_ms(p.p50_s), _ms(p.p99_s), _ms(p.max_s), _ms(p.jitter_p99_s), _ms(p.jitter_max_s)]
        )
        + f" {gaps:>5}"
    )


def format_stats(report: StatsReport) -> str:
    """The text table of ``canlog stats``."""
    lines = []
    kbit = report.bitrate_bps / 1000
    win_ms = report.window_s * 1e3
    for ifc in report.interfaces:
        lines.append(
            f"{ifc.iface}: {ifc.frames} frames in {ifc.duration_s:.3f} s "
            f"(first at {ifc.first_time_s:.6f})"
        )
        for label, load in (("worst-case", ifc.load_worst_case), ("actual", ifc.load_exact)):
            mean = "-" if load.mean is None else f"{100 * load.mean:.2f} %"
            at = "" if load.max_window_start_s is None else f" at {load.max_window_start_s:.3f} s"
            lines.append(
                f"  bus load, {label} stuffing, {kbit:g} kbit/s: {mean} over the log, "
                f"{100 * load.max_window:.2f} % max over {win_ms:g} ms{at}"
            )
        lines.append(
            f"  {'id':<11} {'message':<18} {'count':>8} {'rate/Hz':>9} {'expect/Hz':>9} "
            f"{'p50/ms':>8} {'p99/ms':>8} {'max/ms':>8} {'jit99/ms':>8} {'jitmax/ms':>8} "
            f"{'gaps':>5} {'load/%':>7}"
        )
        for m in ifc.messages:
            name = m.name or "(unknown)"
            lines.append(
                f"  {m.label:<11} {name:<18} {m.count:>8} {_hz(m.rate_hz)} "
                f"{_hz(m.expected_rate_hz)} {_period_cols(m.period)} {100 * m.load_worst_case:7.2f}"
            )
            for s in m.slots:
                exp = None if m.cycle_s is None else 1.0 / m.cycle_s
                slot = f"{m.multiplexer}={s.mux}"
                lines.append(
                    f"  {'':<11}   {slot:<16} {s.count:>8} {_hz(s.rate_hz)} {_hz(exp)} "
                    f"{_period_cols(s.period)}"
                )
            if m.slots and len(m.slots) < m.slots_declared:
                lines.append(
                    f"  {'':<11}   {len(m.slots)} of {m.slots_declared} slots in use "
                    "(expect/Hz counts those)"
                )
        extras = [
            f"error frames {ifc.error_frames}",
            f"remote frames {ifc.remote_frames}",
            f"CAN FD frames {ifc.fd_frames} (not in the load)",
        ]
        lines.append("  " + ", ".join(extras))
        lines.append(f"  unknown IDs ({len(ifc.unknown_ids)}): {_some(list(ifc.unknown_ids))}")
        if ifc.untracked_frames:
            lines.append(f"  {ifc.untracked_frames} more frames of unknown IDs past the limit")
        absent = _some(list(ifc.absent))
        lines.append(f"  absent (periodic in the DBC, not in the log): {absent}")
    if not report.interfaces:
        lines.append("no frames in the window")
    note = _bad_lines_note(report.bad_lines, report.line_errors)
    if note:
        lines.append(note)
    lines.append(
        "period = inter-arrival time; jitter = |period - GenMsgCycleTime|; "
        "gaps = periods > 1.5 cycles; load/% uses worst-case stuffing"
    )
    return "\n".join(lines)


def _dbc_bitrate(db: CanDatabase) -> int:
    attrs = db.db.dbc.attributes if db.db.dbc else {}
    a = attrs.get("Baudrate")
    return int(a.value) if a is not None else BITRATE_BPS


def stats_main(args: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="canlog stats",
        description="Per-ID rate, period and jitter against the DBC cycle times, and bus load.",
    )
    _common(p)
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.add_argument("--bitrate", type=_positive(int, 1e9, "a bit rate in bit/s"), default=None,
                   help="bit/s (default: the DBC's)")  # fmt: skip
    p.add_argument("--window", type=_positive(float, 3600.0, "a window in seconds"), default=0.1,
                   help="load window [s] (default 0.1)")  # fmt: skip
    ns = p.parse_args(args)
    db = _load_db(p.prog, ns.dbc)
    if db is None:
        return 2
    bitrate = ns.bitrate or _dbc_bitrate(db)
    try:
        stats = LogStats(db, bitrate_bps=bitrate, window_s=ns.window)
    except ValueError as exc:
        p.error(str(exc))
    run = _Run(p.prog, ns)
    if not run.open_blocks():
        return 2
    stats.add_blocks(run.blocks())
    status = run.close()
    assert run.reader is not None
    report = stats.report(run.reader.lines, run.reader.bad_lines, run.line_errors)
    if ns.json:
        print(json.dumps({"log": ns.log, **report.to_dict()}, indent=2))
    else:
        print(format_stats(report))
    return status


# --------------------------------------------------------------------------------------------
# e2e
# --------------------------------------------------------------------------------------------


def format_e2e(report: E2EReport) -> str:
    lines = []
    cols = ("repeated", "skipped", "crc", "length", "range", "malformed", "auth", "fresh")
    for ifc in report.interfaces:
        lines.append(f"{ifc.iface}: {ifc.errors} errors")
        lines.append(
            f"  {'message':<18} {'frames':>8} {'accepted':>8} "
            + " ".join(f"{c:>9}" for c in cols)
            + "  first error"
        )
        for r in ifc.rows.values():
            if r.unknown_id:
                continue
            vals = (r.counter_repeated, r.counter_skipped, r.crc, r.length, r.range, r.malformed,
                    r.auth, r.freshness)  # fmt: skip
            first = "" if r.first_error_line is None else f"  line {r.first_error_line}"
            lines.append(
                f"  {r.label:<18} {r.frames:>8} {r.accepted:>8} "
                + " ".join(f"{v:>9}" for v in vals)
                + first
            )
        unknown = [r for r in ifc.rows.values() if r.unknown_id]
        listed = [f"{r.label} ({r.frames}, first line {r.first_error_line})" for r in unknown]
        lines.append(
            f"  unknown IDs ({len(unknown)}; listed, not E2E errors, as in the HIL report): "
            f"{_some(listed)}"
        )
        first = (
            ""
            if ifc.first_error_frame_line is None
            else f" (first line {ifc.first_error_frame_line})"
        )
        lines.append(f"  error frames: {ifc.error_frames}{first}")
    if not report.interfaces:
        lines.append("no frames in the window")
    note = _bad_lines_note(report.bad_lines, report.line_errors)
    if note:
        lines.append(note)
    verdict = "clean" if report.clean else f"{report.errors} errors"
    lines.append(f"e2e: {verdict} ({report.lines} lines, {report.bad_lines} bad)")
    return "\n".join(lines)


def e2e_main(args: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="canlog e2e",
        description="Check every frame as a receiver does (dbc.codec.FrameParser): alive counter "
        "repeated/skipped, CRC, length, range, malformed (remote, CAN FD or undecodable) and "
        "error frames; frames of IDs the DBC lacks are listed, not counted (dbc.codec.E2E_ERRORS, "
        "the HIL report's rule). As in the ECU's receiver, a frame rejected for CRC or length "
        "leaves a gap, so the next frame of that ID also counts as a skipped counter. Exit "
        "status 0 when clean, 1 on any error or bad line, 2 on bad input or a usage error.",
    )
    _common(p)
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.add_argument(
        "--secoc-key", type=Path, default=None,
        help="the run's SecOC key file (hil run: secoc.key beside the log): also verify the "
        "MAC and freshness of SIM_Sync and the ECU's commands (docs/secoc.md)",
    )  # fmt: skip
    ns = p.parse_args(args)
    db = _load_db(p.prog, ns.dbc)
    if db is None:
        return 2
    try:
        key = load_key(ns.secoc_key) if ns.secoc_key is not None else None
    except SecOcKeyError as exc:
        print(f"{p.prog}: {exc}", file=sys.stderr)
        return 2
    # the column-wise scanner where it applies; the per-frame one verifies SecOC MACs
    fast = BlockE2EScanner.of(db) if key is None else None
    scanner: E2EScanner | BlockE2EScanner = E2EScanner(db, key=key) if fast is None else fast
    run = _Run(p.prog, ns)
    if isinstance(scanner, BlockE2EScanner):
        if not run.open_blocks():
            return 2
        scanner.add_blocks(run.blocks())
    else:
        if not run.open():
            return 2
        scanner.add_all(run.frames())
    run.close()
    assert run.reader is not None
    report = scanner.report(run.reader.lines, run.reader.bad_lines, run.line_errors)
    if ns.json:
        print(json.dumps({"log": ns.log, **report.to_dict()}, indent=2))
    else:
        print(format_e2e(report))
    return 0 if report.clean else 1


# --------------------------------------------------------------------------------------------
# plot
# --------------------------------------------------------------------------------------------


def _unit_label(unit: str, enum: bool) -> str:
    if enum:
        return "enum value"
    return f"[{unit or '-'}]"


def make_figure(collector: SeriesCollector, t0_s: float, title: str, absolute: bool = False):
    """A matplotlib figure of the collected series: one subplot per SI unit (enumerations
    share one, drawn as steps), time in seconds since ``t0_s``. Needs matplotlib."""
    import matplotlib.pyplot as plt
    import numpy as np

    groups: dict[str, list[str]] = {}
    for label in collector.series:
        key = _unit_label(collector.units[label], collector.enum[label])
        groups.setdefault(key, []).append(label)
    fig, axes = plt.subplots(
        len(groups), 1, sharex=True, squeeze=False, figsize=(10, 2.6 * len(groups) + 0.8)
    )
    for ax, (unit, labels) in zip(axes[:, 0], groups.items(), strict=True):
        for label in labels:
            t, v = collector.series[label]
            x = np.frombuffer(t, dtype=np.float64) - t0_s
            y = np.frombuffer(v, dtype=np.float64)
            ax.plot(x, y, label=label, drawstyle="steps-post" if collector.enum[label] else None)
        ax.set_ylabel(unit)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    xlabel = "log time [s]" if absolute else f"time since the first frame [s] (t0 = {t0_s:.6f})"
    axes[-1, 0].set_xlabel(xlabel)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_main(args: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="canlog plot",
        description="Plot signals against time (one subplot per SI unit) into an image file.",
    )
    _common(p)
    p.add_argument("--signal", action="append", default=[], required=True, metavar="MSG.SIG",
                   help="MSG.SIG or MSG.SIG[N] for one multiplexer value; repeatable")  # fmt: skip
    p.add_argument("--out", type=Path, required=True, help="image file to write (.png)")
    p.add_argument("--title", default=None)
    ns = p.parse_args(args)
    try:
        import matplotlib

        matplotlib.use("Agg")
    except ImportError:
        print(
            "canlog plot: needs matplotlib, the optional dependency 'plots' "
            "(pip install 'cao-ecu[plots]')",
            file=sys.stderr,
        )
        return 2
    db = _load_db(p.prog, ns.dbc)
    if db is None:
        return 2
    try:
        refs = [parse_signal_ref(s, db) for arg in ns.signal for s in arg.split(",") if s.strip()]
    except ValueError as exc:
        p.error(str(exc))
    collector = SeriesCollector(db, refs)
    run = _Run(p.prog, ns)
    if not run.open():
        return 2
    collector.add_all(run.frames(note_first=True))
    status = run.close()
    if not collector.series:
        print(f"canlog plot: no frames of {', '.join(map(str, refs))} in {ns.log}", file=sys.stderr)
        return 1
    t0 = 0.0 if ns.absolute or run.first_us is None else run.first_us / 1e6
    fig = make_figure(collector, t0, ns.title or Path(ns.log).name, absolute=ns.absolute)
    try:
        fig.savefig(ns.out)
    except (OSError, ValueError) as exc:
        print(f"canlog plot: cannot write {ns.out}: {exc}", file=sys.stderr)
        return 2
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    n = sum(len(t) for t, _ in collector.series.values())
    print(f"canlog plot: {len(collector.series)} series, {n} points to {ns.out}")
    if collector.skipped:
        print(f"canlog plot: {collector.skipped} frames of a wrong length or undecodable skipped")
    return status


# --------------------------------------------------------------------------------------------
# convert
# --------------------------------------------------------------------------------------------


def _header_time(ms: int) -> datetime:
    """Local time (as Vector tools, python-can's ASCReader and asc2log take it) of ``ms``
    milliseconds since the epoch."""
    return datetime.fromtimestamp(ms // 1000).replace(microsecond=ms % 1000 * 1000)


def _asc_writer(path: Path, start_s: float):
    """python-can's ASC writer, dated at the log's first frame rather than at the time of the
    conversion: ``date`` and ``Begin Triggerblock`` carry that start, to the millisecond (with
    its leading zeros, which python-can drops), and every frame's offset is taken from it, so
    that date + offset is the frame's own time stamp to the microsecond for python-can's
    ASCReader and for can-utils' asc2log alike. The date is written as a 24-hour time: the
    form asc2log reads in every release (it needs a ``de_DE`` locale for it; with none it says
    so and uses the current time)."""
    import can

    start_ms = math.floor(round(start_s * 1e6) / 1000)
    t = _header_time(start_ms)
    date = t.strftime(f"%a %b %d %H:%M:%S.{t.microsecond // 1000:03d} %Y")

    class AscWriter(can.ASCWriter):
        def _format_header_datetime(self, dt: datetime) -> str:
            return date

    writer = AscWriter(str(path))
    # the trigger block python-can would open at the first frame, opened here at the start
    writer.file.write(f"Begin Triggerblock {date}\n")
    writer.header_written = True
    writer.started = writer.last_timestamp = start_ms / 1000
    writer.log_event("Start of measurement", start_ms / 1000)
    return writer


def _mf4_writer(path: Path, start_s: float):
    """python-can's MF4 writer (needs asammdf), its measurement dated at the log's first frame
    rather than at the time of the conversion (python-can takes the clock's now; the time
    stamps are stored relative to that start, so they come back unchanged either way)."""
    import can

    writer = can.MF4Writer(str(path))
    if hasattr(writer, "_mdf") and hasattr(writer, "_start_time"):
        writer._mdf.header.start_time = datetime.fromtimestamp(start_s, UTC)
        writer._start_time = writer.last_timestamp = start_s
    return writer


#: An MDF file dates its start in nanoseconds since 1970 in 64 bits (to 2554-07-21): the
#: latest log start it can take [us], a day before.
MF4_MAX_START_US = ((1 << 64) // 10**9 - 86_400) * 10**6

#: --out suffix -> the python-can writer.
_WRITERS = {".asc": "ASC", ".blf": "BLF", ".mf4": "MF4"}


def convert_main(args: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="canlog convert",
        description="Convert a candump log to Vector ASC or BLF, or ASAM MDF4 (.mf4, needs the "
        "optional dependency 'mdf': pip install 'cao-ecu[mdf]') with python-can's writers. "
        "Interfaces become channels 1, 2, ... in the order they first appear; the file is "
        "dated at the log's first frame.",
    )
    _common(p, dbc=False)
    p.add_argument("--out", type=Path, required=True, help="FILE.asc, FILE.blf or FILE.mf4")
    ns = p.parse_args(args)
    import can

    kind = _WRITERS.get(ns.out.suffix.lower())
    if kind is None:
        p.error(f"--out {ns.out}: the suffix must be .asc, .blf or .mf4")
    if kind == "MF4" and can.io.mf4.asammdf is None:
        print(
            "canlog convert: .mf4 needs asammdf, the optional dependency 'mdf' "
            "(pip install 'cao-ecu[mdf]')",
            file=sys.stderr,
        )
        return 2
    run = _Run(p.prog, ns)
    if not run.open():
        return 2
    assert run.first is not None
    if kind == "MF4" and run.first.time_us > MF4_MAX_START_US:
        run.close()
        us = run.first.time_us
        print(
            f"canlog convert: an MDF file cannot be dated at the log's start "
            f"({us // 10**6}.{us % 10**6:06d} s, in 2554 or later)",
            file=sys.stderr,
        )
        return 2
    channels: dict[str, int] = {}
    count = 0
    try:
        if kind == "ASC":
            writer = _asc_writer(ns.out, run.first.timestamp)
        elif kind == "MF4":
            writer = _mf4_writer(ns.out, run.first.timestamp)
        else:
            writer = can.BLFWriter(str(ns.out))
    except OSError as exc:
        run.close()
        print(f"canlog convert: cannot write {ns.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    # the ASC and BLF writers number channels from 1 themselves, the MF4 writer stores them as
    # given: the file holds channel 1 for the first interface in every format
    base = 1 if kind == "MF4" else 0
    try:
        try:
            for f in run.frames():
                ch = channels.get(f.iface)
                if ch is None:
                    ch = channels[f.iface] = len(channels)
                writer.on_message_received(f.to_message(channel=ch + base))
                count += 1
        finally:
            writer.stop()
    except (OSError, ValueError, OverflowError, struct.error) as exc:  # the disk, the format
        run.close()
        print(f"canlog convert: cannot write {ns.out}: {exc}", file=sys.stderr)
        return 2
    status = run.close()
    mapping = ", ".join(f"{name} -> channel {i + 1}" for name, i in channels.items())
    print(f"canlog convert: {count} frames to {ns.out}" + (f" ({mapping})" if mapping else ""))
    return status


# --------------------------------------------------------------------------------------------


_MAINS: dict[str, Callable[[list[str]], int]] = {
    "record": record_main,
    "decode": decode_main,
    "stats": stats_main,
    "e2e": e2e_main,
    "plot": plot_main,
    "convert": convert_main,
}


# --------------------------------------------------------------------------------------------
# subcommands of other packages (entry points of the group canlog.commands)
# --------------------------------------------------------------------------------------------

#: The entry-point group through which another package adds a subcommand: the entry point's
#: name is the subcommand, its object a :class:`CanlogCommand` (or a callable returning one).
PLUGIN_GROUP = "canlog.commands"


@dataclass(frozen=True)
class CanlogCommand:
    """A subcommand added by another package. ``main`` gets the arguments after the
    subcommand's name, parses them with its own ``argparse`` parser (``prog="canlog NAME"``,
    as every subcommand here does) and returns the exit status; ``help`` is its line in
    ``canlog --help``."""

    help: str
    main: Callable[[list[str]], int]


class PluginError(Exception):
    """A plugin that cannot be loaded or is no :class:`CanlogCommand` (one line)."""


def _plugins() -> dict[str, EntryPoint]:
    """The installed plugins by subcommand name, sorted; a built-in name always wins."""
    found = {ep.name: ep for ep in entry_points(group=PLUGIN_GROUP) if ep.name not in _MAINS}
    return dict(sorted(found.items()))


def _load_plugin(name: str, ep: EntryPoint) -> CanlogCommand:
    """The plugin's command; :class:`PluginError` (never a traceback) if it is broken."""
    where = f"plugin {name!r} ({ep.value})"
    try:
        obj = ep.load()
        if not _is_command(obj) and callable(obj):
            obj = obj()
    except Exception as exc:  # noqa: BLE001 - whatever breaks in someone else's package
        raise PluginError(f"{where} cannot be loaded: {type(exc).__name__}: {exc}") from None
    if not _is_command(obj):
        raise PluginError(f"{where} is no canlog command (help and main) but {obj!r:.60}")
    return obj


def _is_command(obj: object) -> bool:
    """Duck-typed: ``python -m dbc.log.canlog`` and a plugin may see two CanlogCommand classes."""
    return isinstance(getattr(obj, "help", None), str) and callable(getattr(obj, "main", None))


def _plugin_help(name: str, ep: EntryPoint) -> str:
    try:
        return _load_plugin(name, ep).help
    except PluginError as exc:
        return f"(broken: {exc})"


def read_whole_log(prog: str, log: str | Path) -> bool:
    """Read all of ``log`` as every subcommand does (for a plugin that reads it itself): bad
    lines on stderr with their numbers, then their total; False (one line on stderr) if it
    cannot be read or is no log at all (a directory, an empty file, garbage)."""
    errors = _Errors(prog, str(log))
    reader = _open_reader(prog, log, errors)
    if reader is None:
        return False
    try:
        with reader:
            for _ in reader:
                pass
    except LogFormatError as exc:
        print(f"{prog}: {log}: {exc}", file=sys.stderr)
        return False
    errors.summary()
    return True


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    plugins = _plugins()
    listing = dict(SUBCOMMANDS)
    if not argv or argv[0] in ("-h", "--help"):  # only the listing loads every plugin
        listing.update({name: _plugin_help(name, ep) for name, ep in plugins.items()})
    width = max(len(k) for k in listing)
    p = argparse.ArgumentParser(
        prog="canlog",
        description="Record and inspect candump logs of the bench bus.",
        epilog="subcommands:\n"
        + "\n".join(f"  {k:<{width}}  {v}" for k, v in listing.items())
        + "\n\nRun 'canlog SUBCOMMAND --help' for the options of each.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("subcommand", choices=(*SUBCOMMANDS, *plugins))
    if not argv or argv[0] in ("-h", "--help"):
        p.print_help()
        return 0 if argv else 2
    ns = parse_cli(p, argv[:1])
    try:
        if ns.subcommand in _MAINS:
            return _MAINS[ns.subcommand](argv[1:])
        try:
            command = _load_plugin(ns.subcommand, plugins[ns.subcommand])
        except PluginError as exc:
            print(f"canlog {ns.subcommand}: {exc}", file=sys.stderr)
            return 2
        return command.main(argv[1:])
    except BrokenPipeError:  # e.g. 'canlog decode big.log | head'
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except KeyboardInterrupt:
        return 130


__all__ = [
    "PLUGIN_GROUP",
    "CanlogCommand",
    "PluginError",
    "format_e2e",
    "format_stats",
    "main",
    "read_whole_log",
]

if __name__ == "__main__":
    sys.exit(main())
