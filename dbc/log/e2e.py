"""E2E scan of a log: counter/CRC/length/range rejections per ID, counted by
:class:`dbc.codec.FrameParser` itself (:class:`E2EScanner`); given the run's SecOC key, also
MAC and freshness failures of the secured frames (docs/secoc.md)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass, field

from dbc.codec import CanDatabase, FrameParser, Reject
from dbc.log.reader import LogFrame
from dbc.secoc import SecOcReceiver


@dataclass
class E2ERow:
    """Rejections of one message (or unknown ID) on one interface, as FrameParser counts them."""

    label: str
    frames: int = 0
    accepted: int = 0
    counter_repeated: int = 0
    counter_skipped: int = 0
    crc: int = 0
    length: int = 0
    range: int = 0
    malformed: int = 0
    unknown_id: int = 0
    auth: int = 0
    """SecOC MAC failures (only with the key)."""
    freshness: int = 0
    """SecOC stale or reused freshness values (only with the key)."""
    first_error_line: int | None = None

    def by_reason(self) -> dict[Reject, int]:
        return {
            Reject.COUNTER: self.counter_repeated + self.counter_skipped,
            Reject.CRC: self.crc,
            Reject.LENGTH: self.length,
            Reject.RANGE: self.range,
            Reject.MALFORMED: self.malformed,
            Reject.UNKNOWN_ID: self.unknown_id,
            Reject.AUTH: self.auth,
            Reject.FRESHNESS: self.freshness,
        }

    @property
    def errors(self) -> int:
        """Rejections that count as E2E errors (:data:`dbc.codec.E2E_ERRORS`, the HIL report's
        rule): all but the frames of an unknown ID, which are listed, not counted."""
        return sum(n for reason, n in self.by_reason().items() if reason.is_e2e_error)


UNTRACKED_LABEL = "other unknown IDs"


@dataclass
class E2EInterface:
    iface: str
    rows: dict[str, E2ERow] = field(default_factory=dict)
    error_frames: int = 0
    first_error_frame_line: int | None = None
    unknown_rows: int = 0

    @property
    def errors(self) -> int:
        return sum(r.errors for r in self.rows.values()) + self.error_frames


@dataclass
class E2EReport:
    interfaces: list[E2EInterface]
    lines: int = 0
    bad_lines: int = 0
    line_errors: list[str] = field(default_factory=list)
    """The first bad lines, each ``line N: why: 'text'``."""

    @property
    def errors(self) -> int:
        return sum(i.errors for i in self.interfaces) + self.bad_lines

    @property
    def clean(self) -> bool:
        return self.errors == 0

    def to_dict(self) -> dict:
        return {
            "clean": self.clean,
            "errors": self.errors,
            "lines": self.lines,
            "bad_lines": self.bad_lines,
            "line_errors": list(self.line_errors),
            "interfaces": [
                {
                    "iface": i.iface,
                    "errors": i.errors,
                    "error_frames": i.error_frames,
                    "first_error_frame_line": i.first_error_frame_line,
                    "messages": [
                        {**asdict(r), "errors": r.errors}
                        for r in i.rows.values()
                        if r.unknown_id == 0
                    ],
                    "unknown_ids": [
                        {"id": r.label, "frames": r.frames, "first_line": r.first_error_line}
                        for r in i.rows.values()
                        if r.unknown_id
                    ],
                }
                for i in self.interfaces
            ],
        }


_REASON_FIELD = {
    Reject.CRC: "crc",
    Reject.LENGTH: "length",
    Reject.RANGE: "range",
    Reject.MALFORMED: "malformed",
    Reject.UNKNOWN_ID: "unknown_id",
    Reject.AUTH: "auth",
    Reject.FRESHNESS: "freshness",
}


class E2EScanner:
    """Runs every frame of a log through a :class:`dbc.codec.FrameParser` per interface.

    The parser decides and counts; this class only files each rejection under its message and
    tells a repeated counter (same value as the last frame that passed CRC and length) from a
    skipped one, which the parser counts together as ``Reject.COUNTER``."""

    def __init__(
        self, database: CanDatabase, max_unknown_ids: int = 10_000, key: bytes | None = None
    ) -> None:
        self.database = database
        self.key = key
        """The run's SecOC key: secured frames are verified (a frame waiting for its
        authenticator counts as accepted with it, one never authenticated as ``auth``)."""
        self.max_unknown_ids = max_unknown_ids
        """Unknown IDs given a row each per interface; the rest share :data:`UNTRACKED_LABEL`."""
        self._parsers: dict[str, FrameParser] = {}
        self._ifaces: dict[str, E2EInterface] = {}
        self._last_counter: dict[tuple[str, int], int] = {}

    def add_all(self, frames: Iterable[LogFrame]) -> E2EScanner:
        add = self.add
        for f in frames:
            add(f)
        return self

    def add(self, f: LogFrame) -> None:
        bus = self._ifaces.get(f.iface)
        if bus is None:
            bus = self._ifaces[f.iface] = E2EInterface(f.iface)
            secoc = SecOcReceiver(self.database.db, self.key) if self.key is not None else None
            self._parsers[f.iface] = FrameParser(self.database, secoc=secoc)
        if f.is_error:
            bus.error_frames += 1
            if bus.first_error_frame_line is None:
                bus.first_error_frame_line = f.line_no
            return
        parser = self._parsers[f.iface]
        decoded = parser.decode(f.to_message())
        if decoded is not None:
            row = bus.rows.get(decoded.name)
            if row is None:
                row = bus.rows[decoded.name] = E2ERow(decoded.name)
            row.frames += 1
            row.accepted += 1
            for p in decoded.authenticated:  # counted as frames when they came
                bus.rows[p.name].accepted += 1
            self._last_counter[(f.iface, f.frame_id)] = decoded.counter
            return
        if parser.last_reject is None:  # a secured PDU waiting for its authenticator
            name = self.database.by_id[f.frame_id].name
            bus.rows.setdefault(name, E2ERow(name)).frames += 1
            return
        label, reason = parser.last_reject
        if reason is Reject.UNKNOWN_ID:
            label = f"0x{f.frame_id:08X}" if f.is_extended else f"0x{f.frame_id:03X}"
            if label not in bus.rows and bus.unknown_rows >= self.max_unknown_ids:
                label = UNTRACKED_LABEL
            elif label not in bus.rows:
                bus.unknown_rows += 1
        row = bus.rows.get(label)
        if row is None:
            row = bus.rows[label] = E2ERow(label)
        row.frames += 1
        if row.first_error_line is None:
            row.first_error_line = f.line_no
        key = (f.iface, f.frame_id)
        if reason is Reject.COUNTER:
            counter = f.data[1] & 0x0F
            if self._last_counter.get(key) == counter:
                row.counter_repeated += 1
            else:
                row.counter_skipped += 1
            self._last_counter[key] = counter
            return
        name = _REASON_FIELD[reason]
        setattr(row, name, getattr(row, name) + 1)
        # a range or decode failure comes after the parser's counter check and updates it (a
        # remote or CAN FD frame is rejected before it)
        if reason is Reject.RANGE or (
            reason is Reject.MALFORMED and not f.is_remote and not f.is_fd
        ):
            self._last_counter[key] = f.data[1] & 0x0F

    def parsers(self) -> dict[str, FrameParser]:
        """The parser of each interface (its ``rejected`` counters are the reference)."""
        return dict(self._parsers)

    def report(
        self, lines: int = 0, bad_lines: int = 0, line_errors: Iterable[object] = ()
    ) -> E2EReport:
        ifaces = []
        for name, bus in self._ifaces.items():
            # a secured PDU its carrier never authenticated is a MAC failure the parser counts
            # without a frame to blame (it is given up when a later one is authenticated)
            for label, row in bus.rows.items():
                row.auth = self._parsers[name].rejected[(label, Reject.AUTH)]
            rows = dict(sorted(bus.rows.items(), key=lambda kv: (kv[1].unknown_id > 0, kv[0])))
            ifaces.append(
                E2EInterface(
                    name, rows, bus.error_frames, bus.first_error_frame_line, bus.unknown_rows
                )
            )
        return E2EReport(ifaces, lines, bad_lines, [str(e) for e in line_errors])
