"""Decoding of logged frames: SI values and enum names, per-ID objects cached."""

from __future__ import annotations

import weakref
from collections.abc import Iterable, Iterator, Mapping
from typing import NamedTuple, cast

from cantools.database.can import Message

from dbc.codec import COUNTER_SIGNAL, CRC_SIGNAL, CanDatabase, MessageSpec, e2e_crc
from dbc.log.reader import LogFrame, LogLineError, iter_log


class _MsgDecoder(NamedTuple):
    spec: MessageSpec
    message: Message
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
        try:
            entry = self._cache[frame.frame_id]
        except KeyError:
            entry = self._entry(frame.frame_id)
        return entry is not None and not frame.is_extended and bool(entry.shown)

    def decode(self, f: LogFrame) -> tuple[str, dict[str, object], str]:
        try:
            entry = self._cache[f.frame_id]
        except KeyError:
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
            # a plain message (no container): numbers and enum names
            raw = cast("dict[str, object]", entry.message.decode(data, True, True))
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
