"""Streaming per-ID timing and bus-load statistics of a log (:class:`LogStats`).

Per ID: count, rate, inter-arrival p50/p99/max and jitter against the DBC's ``GenMsgCycleTime``
(per multiplexer slot for messages with ``FramesPerCycle`` > 1); the bus load over the log and
over the worst 100 ms window, both with the worst-case stuffing bound of
:func:`dbc.busload.worst_case_frame_bits` and with the stuff bits each logged frame really needs
(:func:`dbc.busload.frame_bits_exact`). Only per-ID summaries are kept.

Percentiles are nearest-rank over the exact microsecond inter-arrival times (candump time stamps
are whole microseconds, so a histogram of them is exact and bounded in size).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass
from typing import cast

import numpy as np

from dbc.busload import BITRATE_BPS, frame_bits_exact, frame_bits_worst_case
from dbc.codec import CanDatabase, MessageSpec
from dbc.log.reader import LogFrame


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
            raw = cast("dict[str, int]", msg.decode(data, decode_choices=False, scaling=False))
            return int(raw[sig.name])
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
