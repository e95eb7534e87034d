"""Time series of chosen signals of a log (:class:`SeriesCollector`, for plots)."""

from __future__ import annotations

import re
from array import array
from collections.abc import Iterable
from dataclasses import dataclass

from dbc.codec import COUNTER_SIGNAL, CRC_SIGNAL, CanDatabase
from dbc.log.reader import LogFrame


@dataclass(frozen=True)
class SignalRef:
    """``MSG.SIG`` or, for a multiplexed signal, ``MSG.SIG[N]`` (one multiplexer value)."""

    message: str
    signal: str
    mux: int | None = None

    def __str__(self) -> str:
        return f"{self.message}.{self.signal}" + ("" if self.mux is None else f"[{self.mux}]")


_REF = re.compile(r"(?P<msg>\w+)\.(?P<sig>\w+)(?:\[(?P<mux>\d+)\])?")


def parse_signal_ref(text: str, database: CanDatabase) -> SignalRef:
    """Parse ``MSG.SIG`` / ``MSG.SIG[N]``; ``ValueError`` with a hint if it is not in the DBC."""
    m = _REF.fullmatch(text.strip())
    if m is None:
        raise ValueError(f"{text!r}: expected MESSAGE.SIGNAL (or MESSAGE.SIGNAL[N])")
    spec = database.specs.get(m["msg"])
    if spec is None:
        raise ValueError(f"{text!r}: no message {m['msg']!r} in {database.path.name}")
    if m["sig"] not in spec.signals:
        has = ", ".join(s for s in spec.signals if s not in (CRC_SIGNAL, COUNTER_SIGNAL))
        raise ValueError(f"{text!r}: {spec.name} has no signal {m['sig']!r} (it has {has})")
    mux = None if m["mux"] is None else int(m["mux"])
    if mux is not None and spec.multiplexer is None:
        raise ValueError(f"{text!r}: {spec.name} is not multiplexed")
    return SignalRef(spec.name, m["sig"], mux)


class SeriesCollector:
    """Time series [s, SI] of chosen signals. Every decodable frame of the right length counts
    (CRC and counter are not judged: this is for looking at a log). A multiplexed signal
    without ``[N]`` gives one series per multiplexer value seen."""

    def __init__(self, database: CanDatabase, refs: Iterable[SignalRef]) -> None:
        self.database = database
        self.refs = list(refs)
        self._by_id: dict[int, list[SignalRef]] = {}
        for r in self.refs:
            self._by_id.setdefault(database.specs[r.message].frame_id, []).append(r)
        self.series: dict[str, tuple[array, array]] = {}
        self.units: dict[str, str] = {}
        self.enum: dict[str, bool] = {}
        self.skipped = 0
        self.t0_us: int | None = None

    def add(self, f: LogFrame) -> None:
        if self.t0_us is None:
            self.t0_us = f.time_us
        refs = self._by_id.get(f.frame_id)
        if refs is None or f.is_extended or f.is_remote or f.is_error or f.is_fd:
            return
        spec = self.database.by_id[f.frame_id]
        if len(f.data) != spec.length:
            self.skipped += 1
            return
        try:
            _, values = self.database.decode_si(f.frame_id, f.data, choices=False)
        except Exception:  # noqa: BLE001 - undecodable payload: skipped and counted
            self.skipped += 1
            return
        mux_val = values.get(spec.multiplexer) if spec.multiplexer else None
        for r in refs:
            v = values.get(r.signal)
            if v is None or (r.mux is not None and mux_val != r.mux):
                continue
            label = str(r)
            if r.mux is None and spec.multiplexer and r.signal != spec.multiplexer:
                label = f"{r}[{int(mux_val)}]"  # type: ignore[arg-type]
            s = self.series.get(label)
            if s is None:
                s = self.series[label] = (array("d"), array("d"))
                sig = spec.signals[r.signal]
                self.units[label] = sig.si_unit
                self.enum[label] = sig.is_enum
            s[0].append(f.timestamp)
            s[1].append(float(v))

    def add_all(self, frames: Iterable[LogFrame]) -> SeriesCollector:
        for f in frames:
            self.add(f)
        return self
