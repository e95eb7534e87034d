"""Column-wise E2E scan of a log (:class:`BlockE2EScanner`): the report of
:class:`dbc.log.e2e.E2EScanner` for whole blocks of frames at a time.

Each frame is judged as :class:`dbc.codec.FrameParser` judges it, in the same order of checks
(unknown ID, remote/error frame, length and DLC, CAN FD, CRC, alive counter, multiplexer,
range): the CRC with :func:`dbc.log.columns.e2e_crc_rows` per byte column, the counter against
the last frame of the ID that passed the CRC (the parser's state, carried from block to
block), the signals with :class:`dbc.log.columns.MessageColumns`. A DBC with a message those
columns cannot decode is scanned by :class:`dbc.log.e2e.E2EScanner` instead (:meth:`of`).
The tests compare both on recorded and generated logs.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from dbc.codec import COUNTER_MODULO, CanDatabase
from dbc.log.block import FrameBlock
from dbc.log.columns import MessageColumns, e2e_crc_rows, payload_words
from dbc.log.e2e import UNTRACKED_LABEL, E2EInterface, E2EReport, E2ERow

# reasons, as small ints per frame
_OK, _REPEATED, _SKIPPED, _CRC, _LENGTH, _RANGE, _MALFORMED = range(7)
_FIELDS = ("accepted", "counter_repeated", "counter_skipped", "crc", "length", "range", "malformed")


class _Message:
    __slots__ = ("name", "columns", "data_id", "limits")

    def __init__(self, name: str, columns: MessageColumns, data_id: int) -> None:
        self.name = name
        self.columns = columns
        self.data_id = data_id
        specs = columns.spec.signals
        self.limits = {}
        for c in [*columns.top, *(c for p in columns.pages.values() for c in p)]:
            s = specs[c.signal.name]
            tol = 0.5 * s.resolution
            self.limits[c.signal.name] = (s.minimum - tol, s.maximum + tol)


class _Bus:
    def __init__(self, iface: str) -> None:
        self.report = E2EInterface(iface)
        self.last_counter: dict[int, int] = {}


class BlockE2EScanner:
    """The counts of :class:`dbc.log.e2e.E2EScanner`, fed with :class:`FrameBlock` s."""

    def __init__(
        self, database: CanDatabase, messages: dict[int, _Message], max_unknown_ids: int
    ) -> None:
        self.database = database
        self.max_unknown_ids = max_unknown_ids
        self._messages = messages
        self._known = np.array(sorted(messages), dtype=np.int64)
        self._buses: dict[str, _Bus] = {}

    @staticmethod
    def of(database: CanDatabase, max_unknown_ids: int = 10_000) -> BlockE2EScanner | None:
        """The scanner for ``database``; ``None`` if a message needs the frame-by-frame one."""
        messages = {}
        for spec in database.specs.values():
            cols = MessageColumns.of(database, spec)
            if cols is None:
                return None
            messages[spec.frame_id] = _Message(spec.name, cols, spec.data_id)
        return BlockE2EScanner(database, messages, max_unknown_ids)

    def add_blocks(self, blocks: Iterable[FrameBlock]) -> BlockE2EScanner:
        for b in blocks:
            self.add_block(b)
        return self

    def add_block(self, block: FrameBlock) -> None:
        if not len(block):
            return
        codes, first = np.unique(block.iface, return_index=True)
        for code in codes[np.argsort(first)].tolist():
            name = block.ifaces[code]
            bus = self._buses.get(name)
            if bus is None:
                bus = self._buses[name] = _Bus(name)
            sub = block if codes.shape[0] == 1 else block.take(block.iface == code)
            self._add(bus, sub)

    def _add(self, bus: _Bus, b: FrameBlock) -> None:
        rep = bus.report
        err = b.error
        if err.any():
            rep.error_frames += int(err.sum())
            if rep.first_error_frame_line is None:
                rep.first_error_frame_line = int(b.line_no[np.argmax(err)])
            b = b.take(~err)
            if not len(b):
                return
        known = ~b.extended & np.isin(b.frame_id, self._known)
        if not known.all():
            self._unknown(rep, b.take(~known))
            b = b.take(known)
        if not len(b):
            return
        reason = np.full(len(b), _OK, dtype=np.int8)
        bad_len = (b.nbytes != 8) | (b.dlc != 8)
        reason[b.fd] = _MALFORMED
        reason[bad_len] = _LENGTH
        reason[b.remote] = _MALFORMED
        le, be = payload_words(b.data)
        fids, first = np.unique(b.frame_id, return_index=True)
        for fid in fids[np.argsort(first)].tolist():
            msg = self._messages[fid]
            g = np.flatnonzero(b.frame_id == fid)
            r = reason[g]
            cand = np.flatnonzero(r == _OK)
            if cand.shape[0]:
                gi = g[cand]
                crc_ok = b.data[gi, 0] == e2e_crc_rows(b.data[gi], msg.data_id)
                r[cand[~crc_ok]] = _CRC
                passed = cand[crc_ok]
                if passed.shape[0]:
                    self._counters(bus, fid, msg, b, g[passed], r, passed, le, be)
            reason[g] = r
            self._count(rep, msg.name, r, b.line_no[g])

    def _counters(
        self,
        bus: _Bus,
        fid: int,
        msg: _Message,
        b: FrameBlock,
        rows: np.ndarray,
        r: np.ndarray,
        at: np.ndarray,
        le: np.ndarray,
        be: np.ndarray,
    ) -> None:
        """Counter, multiplexer and range checks of the frames that passed the CRC."""
        c = (b.data[rows, 1] & 0x0F).astype(np.int64)
        prev = np.empty_like(c)
        prev[1:] = c[:-1]
        last = bus.last_counter.get(fid)
        prev[0] = c[0] - 1 if last is None else last
        bus.last_counter[fid] = int(c[-1])
        step_ok = (c - prev) % COUNTER_MODULO == 1
        r[at[~step_ok & (c == prev)]] = _REPEATED
        r[at[~step_ok & (c != prev)]] = _SKIPPED
        ok = np.flatnonzero(step_ok)
        if ok.shape[0] == 0:
            return
        rows, at = rows[ok], at[ok]
        wl, wb = le[rows], be[rows]
        cols = msg.columns
        mux = cols.mux_values(wl, wb)
        groups: list[tuple[int | None, np.ndarray]]
        if mux is None:
            groups = [(None, np.arange(rows.shape[0]))]
        else:
            groups = [(int(v), np.flatnonzero(mux == v)) for v in np.unique(mux).tolist()]
        for value, sel in groups:
            signals = cols.signals(value)
            if signals is None:
                r[at[sel]] = _MALFORMED
                continue
            bad = np.zeros(sel.shape[0], dtype=bool)
            for sc in signals:
                v = sc.scaled(sc.raw(wl[sel], wb[sel]))
                lo, hi = msg.limits[sc.signal.name]
                bad |= ~((v >= lo) & (v <= hi))
            r[at[sel[bad]]] = _RANGE

    def _row(self, rep: E2EInterface, label: str) -> E2ERow:
        row = rep.rows.get(label)
        if row is None:
            row = rep.rows[label] = E2ERow(label)
        return row

    def _count(self, rep: E2EInterface, name: str, r: np.ndarray, lines: np.ndarray) -> None:
        row = self._row(rep, name)
        counts = np.bincount(r, minlength=len(_FIELDS))
        row.frames += int(r.shape[0])
        for field, n in zip(_FIELDS, counts.tolist(), strict=True):
            if n:
                setattr(row, field, getattr(row, field) + n)
        if row.first_error_line is None:
            bad = np.flatnonzero(r != _OK)
            if bad.shape[0]:
                row.first_error_line = int(lines[bad[0]])

    def _unknown(self, rep: E2EInterface, b: FrameBlock) -> None:
        key = (b.frame_id << 1) | b.extended
        uniq, first, counts = np.unique(key, return_index=True, return_counts=True)
        for j in np.argsort(first).tolist():
            k = int(uniq[j])
            fid, ext = k >> 1, k & 1
            label = f"0x{fid:08X}" if ext else f"0x{fid:03X}"
            if label not in rep.rows and rep.unknown_rows >= self.max_unknown_ids:
                label = UNTRACKED_LABEL
            elif label not in rep.rows:
                rep.unknown_rows += 1
            row = self._row(rep, label)
            row.frames += int(counts[j])
            row.unknown_id += int(counts[j])
            if row.first_error_line is None:
                row.first_error_line = int(b.line_no[first[j]])

    def report(
        self, lines: int = 0, bad_lines: int = 0, line_errors: Iterable[object] = ()
    ) -> E2EReport:
        ifaces = []
        for bus in self._buses.values():
            i = bus.report
            rows = dict(sorted(i.rows.items(), key=lambda kv: (kv[1].unknown_id > 0, kv[0])))
            ifaces.append(
                E2EInterface(
                    i.iface, rows, i.error_frames, i.first_error_frame_line, i.unknown_rows
                )
            )
        return E2EReport(ifaces, lines, bad_lines, [str(e) for e in line_errors])
