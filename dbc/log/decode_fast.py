"""``canlog decode`` output of whole blocks of frames at a time (:class:`BlockDecoder`).

The rows are those of :func:`dbc.log.decode.format_row` (table) or of the CSV writer of
``canlog decode --csv``, byte for byte. A frame of a DBC message with the right length and a
known multiplexer value is decoded column-wise (:class:`dbc.log.columns.MessageColumns`); each
distinct raw value of a signal is turned into its text once, by the same conversion and format
as :class:`dbc.log.decode.FrameDecoder` (cached per signal, the cache bounded), and the rows
are put together as byte matrices. Every other frame (unknown ID, remote, error or CAN FD
frame, wrong length, undecodable) is decoded and formatted by :class:`FrameDecoder` itself.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping

import numpy as np

from dbc.codec import COUNTER_SIGNAL, CRC_SIGNAL, CanDatabase, MessageSpec
from dbc.log.block import FrameBlock
from dbc.log.columns import MessageColumns, SignalColumn, e2e_crc_rows, payload_words
from dbc.log.decode import FrameDecoder, format_row, format_value

#: Distinct raw values whose text a signal keeps (then the cache starts afresh).
CACHE_VALUES = 1 << 16
#: Time stamps below this [us] print from their integer digits: ``f"{t / 1e6:.6f}"`` gives
#: the same digits while a double's spacing at ``t`` is below 1 us (up to 2**32 s).
_EXACT_TIME_US = (1 << 32) * 1_000_000
_DIGITS3 = np.frombuffer(b"".join(b"%03d" % i for i in range(1000)), dtype=np.uint8).reshape(
    1000, 3
)


def _csv_cell(text: str) -> str:
    """``text`` as the csv module writes one cell of a row (quoted when it must be)."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([text, ""])
    return buf.getvalue()[:-2]


def _fixed(strings: list[bytes]) -> np.ndarray:
    """Byte strings as an (N, width) uint8 matrix, zero-padded (``b"\\0"`` never in text)."""
    arr = np.array(strings, dtype=bytes)
    width = arr.dtype.itemsize
    if width == 0:
        return np.zeros((len(strings), 0), dtype=np.uint8)
    return arr.view(np.uint8).reshape(len(strings), width)


def _const(text: bytes, m: int) -> np.ndarray:
    return np.broadcast_to(np.frombuffer(text, dtype=np.uint8), (m, len(text)))


def time_text(time_us: np.ndarray) -> np.ndarray:
    """``f"{t / 1e6:.6f}"`` of each time stamp [us], as an (N, width) zero-padded matrix: the
    whole seconds formatted once per distinct value, the microseconds from a digit table."""
    n = time_us.shape[0]
    if n == 0:
        return np.zeros((0, 0), dtype=np.uint8)
    if time_us.min() < 0 or time_us.max() >= _EXACT_TIME_US:
        return _fixed([f"{t / 1e6:.6f}".encode() for t in time_us.tolist()])
    sec, us = np.divmod(time_us, 1_000_000)
    uniq, inv = np.unique(sec, return_inverse=True)
    head = _fixed([f"{s}.".encode() for s in uniq.tolist()])[inv.ravel()]
    hi, lo = np.divmod(us, 1000)
    return np.hstack([head, _DIGITS3[hi], _DIGITS3[lo]])


class _Message:
    def __init__(self, spec: MessageSpec, columns: MessageColumns) -> None:
        self.spec = spec
        self.columns = columns
        self.name16 = f" {spec.name:<16} ".encode()


class BlockDecoder:
    """The text (table or CSV rows) of ``canlog decode`` for blocks of frames.

    ``signals``: the selection of :func:`dbc.log.decode.select_signals` (``None``: all);
    ``ids``: only frames with these IDs (``None``: all); ``encoding``: of the output."""

    def __init__(
        self,
        database: CanDatabase,
        signals: Mapping[str, frozenset[str]] | None = None,
        ids: set[int] | None = None,
        csv_rows: bool = False,
        encoding: str = "utf-8",
    ) -> None:
        self.database = database
        self.decoder = FrameDecoder(database, signals)
        self.signals = None if signals is None else dict(signals)
        self.csv = csv_rows
        self.encoding = encoding
        self._ids = None if ids is None else np.array(sorted(ids), dtype=np.int64)
        self._messages: dict[int, _Message] = {}
        for spec in database.specs.values():
            cols = MessageColumns.of(database, spec)
            if cols is not None:
                self._messages[spec.frame_id] = _Message(spec, cols)
        self._columnar = np.array(sorted(self._messages), dtype=np.int64)
        self._shown_ids = None
        if self.signals is not None:
            self._shown_ids = np.array(
                sorted(s.frame_id for s in database.specs.values() if self.signals.get(s.name)),
                dtype=np.int64,
            )
        self._text: dict[tuple[int, str], dict[int, bytes]] = {}
        self._layout: dict[tuple[int, int | None], list[SignalColumn]] = {}

    def header(self) -> bytes:
        return b"time_s,message,signal,value,unit,note\n" if self.csv else b""

    # ---------------------------------------------------------------------------------------

    def _shown(self, msg: _Message, value: int | None) -> list[SignalColumn] | None:
        key = (msg.spec.frame_id, value)
        got = self._layout.get(key)
        if got is None:
            sigs = msg.columns.signals(value)
            if sigs is None:
                return None
            shown = None if self.signals is None else self.signals.get(msg.spec.name, frozenset())
            got = [
                c
                for c in sigs
                if c.signal.name not in (CRC_SIGNAL, COUNTER_SIGNAL)
                and (shown is None or c.signal.name in shown)
            ]
            self._layout[key] = got
        return got

    def _texts(self, msg: _Message, col: SignalColumn, raw: np.ndarray) -> np.ndarray:
        """The text of each raw value: ``name=value`` (table) or the CSV value cell."""
        name = col.signal.name
        cache = self._text.get((msg.spec.frame_id, name))
        if cache is None or len(cache) > CACHE_VALUES:
            cache = self._text[(msg.spec.frame_id, name)] = {}
        uniq, inv = np.unique(raw, return_inverse=True)
        sig = col.signal
        s = msg.spec.signals[name]
        fac = s.si_factor if not s.is_enum and s.si_factor != 1 else None
        enc = self.encoding
        out = []
        for r in uniq.tolist():
            t = cache.get(r)
            if t is None:
                v = sig.conversion.raw_to_scaled(r, True)  # as cantools decodes (choices)
                if fac is not None and isinstance(v, int | float):
                    v = v * fac
                if self.csv:
                    t = _csv_cell(format_value(v)).encode(enc)
                else:
                    t = (f"{name}={v:.6g}" if type(v) is float else f"{name}={v}").encode(enc)
                cache[r] = t
            out.append(t)
        return _fixed(out)[inv.ravel()]

    def _group(
        self,
        msg: _Message,
        signals: list[SignalColumn],
        ts: np.ndarray,
        le: np.ndarray,
        be: np.ndarray,
        bad_crc: np.ndarray,
    ) -> np.ndarray:
        """The rows of frames of one message and one multiplexer value, as a matrix."""
        m = ts.shape[0]
        parts: list[np.ndarray]
        if not self.csv:
            parts = [ts, _const(msg.name16, m)]
            for k, col in enumerate(signals):
                if k:
                    parts.append(_const(b" ", m))
                parts.append(self._texts(msg, col, col.raw(le, be)))
            note = np.where(bad_crc[:, None], _fixed([b"  [BAD CRC]"]), 0).astype(np.uint8)
            parts += [note, _const(b"\n", m)]
            return np.hstack(parts)
        name = _csv_cell(msg.spec.name).encode(self.encoding)
        note = np.where(bad_crc[:, None], _fixed([b"BAD CRC"]), 0).astype(np.uint8)
        if not signals:
            return np.hstack([ts, _const(b"," + name + b",,,,", m), note, _const(b"\n", m)])
        parts = []
        for col in signals:
            s = msg.spec.signals[col.signal.name]
            unit = "" if s.is_enum else s.si_unit
            sig = _csv_cell(col.signal.name).encode(self.encoding)
            parts += [
                ts,
                _const(b"," + name + b"," + sig + b",", m),
                self._texts(msg, col, col.raw(le, be)),
                _const(b"," + _csv_cell(unit).encode(self.encoding) + b",", m),
                note,
                _const(b"\n", m),
            ]
        return np.hstack(parts)

    def write_block(self, b: FrameBlock) -> bytes:
        """The output text of the frames of ``b``."""
        keep = np.ones(len(b), dtype=bool)
        if self._ids is not None:
            keep &= np.isin(b.frame_id, self._ids)
        if self._shown_ids is not None:
            keep &= ~b.extended & np.isin(b.frame_id, self._shown_ids)
        if not keep.all():
            b = b.take(keep)
        n = len(b)
        if n == 0:
            return b""
        columnar = ~b.extended & ~b.error & ~b.remote & ~b.fd & (b.nbytes == 8)
        columnar &= np.isin(b.frame_id, self._columnar)
        le, be = payload_words(b.data)
        ts = time_text(b.time_us)
        rows_of: list[np.ndarray] = []
        mats: list[np.ndarray] = []
        slow = [np.flatnonzero(~columnar)]
        for fid in np.unique(b.frame_id[columnar]).tolist():
            msg = self._messages[fid]
            g = np.flatnonzero(columnar & (b.frame_id == fid))
            mux = msg.columns.mux_values(le[g], be[g])
            groups: list[tuple[int | None, np.ndarray]]
            if mux is None:
                groups = [(None, g)]
            else:
                groups = [(int(v), g[mux == v]) for v in np.unique(mux).tolist()]
            for value, rows in groups:
                signals = self._shown(msg, value)
                if signals is None:  # a multiplexer value the DBC lacks: undecodable
                    slow.append(rows)
                    continue
                bad_crc = b.data[rows, 0] != e2e_crc_rows(b.data[rows], msg.spec.data_id)
                if self.signals is not None and not signals:
                    rows = rows[bad_crc]  # no chosen signal on this page: only its notes
                    bad_crc = bad_crc[bad_crc]
                    if rows.shape[0] == 0:
                        continue
                mats.append(self._group(msg, signals, ts[rows], le[rows], be[rows], bad_crc))
                rows_of.append(rows)
        slow_rows = np.sort(np.concatenate(slow))
        if slow_rows.shape[0]:
            texts = [self._one(f) for f in b.take(slow_rows).frames()]
            mats.append(_fixed(texts))
            rows_of.append(slow_rows)
        return _interleave(n, rows_of, mats)

    def _one(self, f) -> bytes:  # noqa: ANN001 - a LogFrame
        """One frame through :class:`FrameDecoder` and the old formatting (its exact text)."""
        name, values, note = self.decoder.decode(f)
        if self.signals is not None and not values and not note:
            return b""
        if not self.csv:
            return (format_row(f, name, values, note) + "\n").encode(self.encoding)
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        ts = f"{f.timestamp:.6f}"
        if not values:
            writer.writerow([ts, name, "", "", "", note])
        else:
            spec = self.database.specs[name]
            for k, v in values.items():
                s = spec.signals[k]
                unit = "" if s.is_enum else s.si_unit
                writer.writerow([ts, name, k, format_value(v), unit, note])
        return buf.getvalue().encode(self.encoding)


def _interleave(n: int, rows_of: list[np.ndarray], mats: list[np.ndarray]) -> bytes:
    """The rows of several matrices (``rows_of[i]``: their row numbers in ``0..n``) as one
    text in row order, each row without its zero padding."""
    if not mats:
        return b""
    width = max(m.shape[1] for m in mats)
    out = np.zeros((n, width), dtype=np.uint8)
    for rows, m in zip(rows_of, mats, strict=True):
        out[rows, : m.shape[1]] = m
    flat = out.ravel()
    return flat[flat != 0].tobytes()
