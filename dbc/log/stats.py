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
from dbc.log.block import FrameBlock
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
        "slots", "remote", "fd", "bits_worst", "bits_exact", "mux_cols",
    )  # fmt: skip

    def __init__(self, frame_id: int, extended: bool, spec: MessageSpec | None, index: int):
        self.frame_id = frame_id
        self.extended = extended
        self.spec = spec
        self.index = index
        self.count = 0
        self.first = 0
        self.last = 0
        self.hist = _Hist()
        self.mux_of: Callable[[bytes], int | None] | None = None
        self.mux_cols: tuple[int, int] | None = None  # (start bit, mask) of a simple mux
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


def _mux_columns(database: CanDatabase, spec: MessageSpec) -> tuple[int, int] | None:
    """(start bit, mask) of a little-endian unsigned multiplexer (read column-wise), else
    ``None`` (read frame by frame by :func:`_mux_reader`)."""
    msg = database.db.get_message_by_frame_id(spec.frame_id)
    sig = next(s for s in msg.signals if s.is_multiplexer)
    if sig.byte_order == "little_endian" and not sig.is_signed and spec.length == 8:
        return sig.start, (1 << sig.length) - 1
    return None


def _payload_u64_le(data: np.ndarray) -> np.ndarray:
    """8-byte payloads (rows of ``data``) as little-endian unsigned 64-bit integers."""
    return np.ascontiguousarray(data[:, :8]).view("<u8").ravel()


class _Hist:
    """Histogram of integer values (value -> count), fed with arrays: the arrays wait and are
    merged (``np.unique``) once they hold :data:`MERGE_AT` values, so its size stays bounded
    by the number of distinct values, whatever the log's length."""

    MERGE_AT = 1 << 16
    __slots__ = ("vals", "counts", "parts", "waiting")

    def __init__(self) -> None:
        self.vals = np.zeros(0, dtype=np.int64)
        self.counts = np.zeros(0, dtype=np.int64)
        self.parts: list[np.ndarray] = []
        self.waiting = 0

    def add(self, d: np.ndarray) -> None:
        if d.shape[0] == 0:
            return
        self.parts.append(d)
        self.waiting += int(d.shape[0])
        if self.waiting >= self.MERGE_AT:
            self._merge()

    def _merge(self) -> None:
        if not self.parts:
            return
        new = np.concatenate(self.parts)
        vals = np.concatenate([self.vals, new])
        weights = np.concatenate([self.counts, np.ones(new.shape[0], dtype=np.int64)])
        self.vals, inv = np.unique(vals, return_inverse=True)
        self.counts = np.bincount(inv.ravel(), weights=weights).astype(np.int64)
        self.parts, self.waiting = [], 0

    def as_dict(self) -> dict[int, int]:
        self._merge()
        return dict(zip(self.vals.tolist(), self.counts.tolist(), strict=True))


def _add_hist(hist: _Hist, d: np.ndarray) -> None:
    hist.add(d)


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
        # frames waiting for the vectorised load computation (columns, in order)
        self.buf: list[tuple[np.ndarray, ...]] = []
        self.buf_n = 0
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
        """Add :class:`LogFrame` s (in blocks of ``batch_frames``)."""
        batch: list[LogFrame] = []
        ifaces: list[str] = []
        for f in frames:
            batch.append(f)
            if len(batch) >= self._batch:
                self.add_block(FrameBlock.from_frames(batch, ifaces))
                batch = []
        if batch:
            self.add_block(FrameBlock.from_frames(batch, ifaces))
        return self

    def add_blocks(self, blocks: Iterable[FrameBlock]) -> LogStats:
        for b in blocks:
            self.add_block(b)
        return self

    def add(self, f: LogFrame) -> None:
        """Add one frame (slow: prefer :meth:`add_block`)."""
        self.add_block(FrameBlock.from_frames([f], [f.iface]))

    def _new_id(self, bus: _IfaceAcc, frame_id: int, extended: bool) -> _IdAcc:
        spec = None if extended else self.database.by_id.get(frame_id)
        if spec is None:
            if bus.unknown >= self.max_unknown_ids:
                if bus.untracked is None:
                    bus.untracked = _IdAcc(-1, False, None, len(bus.order))
                    bus.order.append(bus.untracked)
                return bus.untracked
            bus.unknown += 1
        acc = _IdAcc(frame_id, extended, spec, len(bus.order))
        if spec is not None and spec.multiplexer and spec.frames_per_cycle > 1:
            acc.mux_of = _mux_reader(self.database, spec)
            acc.mux_cols = _mux_columns(self.database, spec)
        (bus.ids_ext if extended else bus.ids)[frame_id] = acc
        bus.order.append(acc)
        return acc

    def add_block(self, block: FrameBlock) -> None:
        """Add the frames of a block (in its order)."""
        if not len(block):
            return
        codes, first = np.unique(block.iface, return_index=True)
        for code in codes[np.argsort(first)].tolist():
            name = block.ifaces[code]
            bus = self._ifaces.get(name)
            if bus is None:
                bus = self._ifaces[name] = _IfaceAcc(name)
            sub = block if codes.shape[0] == 1 else block.take(block.iface == code)
            self._add_iface(bus, sub)

    def _add_iface(self, bus: _IfaceAcc, b: FrameBlock) -> None:
        t = b.time_us
        err = b.error
        if err.any():
            te = t[err]
            bus.error_frames += int(te.shape[0])
            bus.error_first = min(bus.error_first, int(te.min()))
            bus.error_last = max(bus.error_last, int(te.max()))
            b = b.take(~err)
            t = b.time_us
            if not len(b):
                return
        # the accumulator of each frame, new IDs in order of first appearance
        key = (b.frame_id << 1) | b.extended
        uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
        inv = inv.ravel()
        accs: list[_IdAcc] = [None] * uniq.shape[0]  # type: ignore[list-item]
        for j in np.argsort(first).tolist():
            k = int(uniq[j])
            fid, ext = k >> 1, bool(k & 1)
            acc = (bus.ids_ext if ext else bus.ids).get(fid)
            if acc is None:
                acc = self._new_id(bus, fid, ext)
            accs[j] = acc
        index = np.array([a.index for a in accs], dtype=np.int64)[inv]
        # frames per accumulator (several IDs may share the untracked one), in order
        order = np.argsort(index, kind="stable")
        idx_sorted = index[order]
        bounds = np.flatnonzero(np.diff(idx_sorted)) + 1
        groups = np.split(order, bounds)
        fd = b.fd
        remote = b.remote
        by_index = {a.index: a for a in accs}
        for g in groups:
            acc = by_index[int(index[g[0]])]
            tg = t[g]
            if acc.count:
                d = np.diff(tg, prepend=acc.last)
            else:
                acc.first = int(tg[0])
                d = np.diff(tg)
            _add_hist(acc.hist, d)
            acc.last = int(tg[-1])
            acc.count += int(g.shape[0])
            fdg = fd[g]
            acc.fd += int(fdg.sum())
            acc.remote += int((remote[g] & ~fdg).sum())
            if acc.mux_of is not None:
                self._add_slots(acc, b, g[~fdg & ~remote[g]])
        classic = ~fd
        if not classic.all():
            b = b.take(classic)
            index = index[classic]
        if len(b):
            bus.buf.append(
                (b.frame_id, b.extended, b.dlc, b.remote, b.nbytes, b.data[:, :8], b.time_us, index)
            )
            bus.buf_n += len(b)
            while bus.buf_n >= self._batch:
                self._flush(bus, final=False)

    def _add_slots(self, acc: _IdAcc, b: FrameBlock, g: np.ndarray) -> None:
        """Per multiplexer slot: count, first, last and the inter-arrival histogram."""
        if g.shape[0] == 0:
            return
        spec = acc.spec
        assert spec is not None
        if acc.mux_cols is not None:
            start, mask = acc.mux_cols
            good = b.nbytes[g] == spec.length
            g = g[good]
            u = _payload_u64_le(b.data[g])
            mux = ((u >> np.uint64(start)) & np.uint64(mask)).astype(np.int64)
        else:
            assert acc.mux_of is not None
            vals = [acc.mux_of(bytes(b.data[i, : b.nbytes[i]])) for i in g.tolist()]
            good = np.array([v is not None for v in vals], dtype=bool)
            g = g[good]
            mux = np.array([v for v in vals if v is not None], dtype=np.int64)
        if g.shape[0] == 0:
            return
        t = b.time_us[g]
        order = np.argsort(mux, kind="stable")
        ms, ts = mux[order], t[order]
        bounds = np.flatnonzero(np.diff(ms)) + 1
        for lo, hi in zip([0, *bounds.tolist()], [*bounds.tolist(), ms.shape[0]], strict=True):
            m = int(ms[lo])
            tt = ts[lo:hi]
            slot = acc.slots.get(m)
            if slot is None:
                slot = acc.slots[m] = [1, int(tt[0]), int(tt[0]), _Hist()]
                tt_rest = tt[1:]
                d = np.diff(tt)
            else:
                tt_rest = tt
                d = np.diff(tt, prepend=slot[2])
            _add_hist(slot[3], d)
            slot[0] += int(tt_rest.shape[0])
            slot[2] = int(tt[-1])

    def _take_buffer(self, bus: _IfaceAcc, n: int) -> tuple[np.ndarray, ...]:
        """The first ``n`` buffered frames' columns (removed from the buffer)."""
        cols = [np.concatenate(c) for c in zip(*bus.buf, strict=True)]
        head = tuple(c[:n] for c in cols)
        rest = tuple(c[n:] for c in cols)
        bus.buf = [rest] if rest[0].shape[0] else []
        bus.buf_n -= head[0].shape[0]
        return head

    def _flush(self, bus: _IfaceAcc, final: bool) -> None:
        n = min(bus.buf_n, self._batch) if not final else bus.buf_n
        if n:
            fid, ext, dlc, rtr, nbytes, pay, t, idx = self._take_buffer(bus, n)
            fid = fid.astype(np.uint64)
            worst = frame_bits_worst_case(ext, np.where(rtr, 0, nbytes))
            exact = frame_bits_exact(fid, ext, rtr, dlc, np.ascontiguousarray(pay), nbytes)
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
                slots.append(
                    SlotStats(mux, c, rate, PeriodStats.from_histogram(hist.as_dict(), cycle_us))
                )
            hist = acc.hist.as_dict()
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
                    period=None if per_slot else PeriodStats.from_histogram(hist, cycle_us),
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
