"""Receive layer: drain the bus without blocking, decode and check, feed supervision.

The newest accepted values of every consumed message are kept with their reception time;
radar objects are kept per slot of the newest scan. Frames with the ECU's own command IDs that
the ECU did not send are counted as spoofing. A frame the codec accepts passes the
plausibility hook (:mod:`ecu.safety.plausibility`) before its values are kept: an implausible one is
rejected like a corrupted frame (the supervisor counts it against its message) and counted.
Nothing here raises on bus input.

Supervision feed: each frame of a supervised message is judged good or rejected, to a
:class:`SupervisionFeed`: a :class:`ecu.safety.supervision.Supervisor` directly, or (the ECU
process) a :class:`VerdictLog` whose verdicts the core applies at its next step.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Callable, Container, Iterable
from typing import Protocol

import can

from dbc.codec import CanDatabase, FrameParser, Reject
from dbc.secoc import SecOcReceiver
from ecu.core import RadarTrack, Verdict
from ecu.io.carstate import radar_tracks
from ecu.safety.supervision import FaultCode

_REJECT_FAULT = {
    Reject.CRC: FaultCode.INPUT_E2E,
    Reject.COUNTER: FaultCode.INPUT_E2E,
    Reject.LENGTH: FaultCode.INPUT_E2E,
    Reject.MALFORMED: FaultCode.INPUT_E2E,
    Reject.RANGE: FaultCode.INPUT_RANGE,
    Reject.AUTH: FaultCode.INPUT_E2E,
    Reject.FRESHNESS: FaultCode.INPUT_E2E,
}


class SupervisionFeed(Protocol):
    """Where the receive layer reports each frame of a supervised message."""

    @property
    def monitors(self) -> Container[str]: ...

    def frame_ok(self, name: str, now_s: float) -> None: ...

    def frame_rejected(self, name: str, now_s: float, code: FaultCode) -> None: ...


class VerdictLog:
    """A :class:`SupervisionFeed` that keeps the verdicts until :meth:`take` (at most
    ``maxlen``, the oldest dropped: a run without steps for that long)."""

    def __init__(self, supervised: Iterable[str], maxlen: int = 65536) -> None:
        self.monitors = frozenset(supervised)
        self._pending: deque[Verdict] = deque(maxlen=maxlen)

    def frame_ok(self, name: str, now_s: float) -> None:
        if name in self.monitors:
            self._pending.append(Verdict(name, now_s, None))

    def frame_rejected(self, name: str, now_s: float, code: FaultCode) -> None:
        if name in self.monitors:
            self._pending.append(Verdict(name, now_s, code))

    def take(self) -> tuple[Verdict, ...]:
        """The verdicts since the last call, in arrival order."""
        out = tuple(self._pending)
        self._pending.clear()
        return out


class RxLayer:
    def __init__(
        self,
        bus: can.BusABC,
        database: CanDatabase,
        supervisor: SupervisionFeed,
        node: str = "ADAS_ECU",
        plausibility: Callable[[str, dict[str, float], float], FaultCode | None] | None = None,
        secoc: SecOcReceiver | None = None,
    ) -> None:
        self.bus = bus
        self.plausibility = plausibility
        """``(message, values, now_s) -> fault code`` of an implausible frame, else None."""
        self.implausible: Counter[str] = Counter()
        """Frames rejected as implausible, per message."""
        self.db = database
        self.supervisor = supervisor
        consumed = [s.name for s in database.specs.values() if node in s.receivers]
        own = [s.name for s in database.messages_sent_by(node)]
        # SecOC (docs/secoc.md): SIM_Sync verified; own command IDs spoofed only when they
        # fail authentication
        self.parser = FrameParser(database, accept=consumed, sent_by_self=own, secoc=secoc)
        self.consumed = consumed
        self.latest: dict[str, dict[str, float]] = {}
        self.received_at: dict[str, float] = {}
        self._radar_slots: dict[int, dict[str, float]] = {}
        self._radar_scan_at = -math.inf
        self.radar_tracks: list[RadarTrack] = []
        self.frames = 0
        self.sync_step: int | None = None

    def drain(self, now_s: float, max_frames: int = 2000) -> int:
        """Take every frame already queued (never waits). Returns how many were read."""
        n = 0
        while n < max_frames:
            frame = self.bus.recv(timeout=0.0)
            if frame is None:
                break
            self.handle(frame, now_s)
            n += 1
        return n

    def handle(self, frame: can.Message, now_s: float) -> None:
        self.frames += 1
        d = self.parser.decode(frame)
        if d is None:
            rej = self.parser.last_reject
            if rej is not None and rej[0] in self.supervisor.monitors:
                self.supervisor.frame_rejected(rej[0], now_s, _REJECT_FAULT[rej[1]])
            return
        if self.plausibility is not None:
            fault = self.plausibility(d.name, d.values, now_s)
            if fault is not None:
                self.implausible[d.name] += 1
                self.supervisor.frame_rejected(d.name, now_s, fault)
                return
        self.supervisor.frame_ok(d.name, now_s)
        self.received_at[d.name] = now_s
        if d.name == "RADAR_Object":
            self._radar_slots[int(d.values["ObjectIndex"])] = d.values
            self.radar_tracks = radar_tracks(self._radar_slots)
            return
        if d.name == "RADAR_Header":
            self._radar_slots.clear()
            self._radar_scan_at = now_s
        if d.name == "SIM_Sync":
            self.sync_step = int(d.values["Step"])
        self.latest[d.name] = d.values

    @property
    def spoofed_total(self) -> int:
        """Frames with the ECU's own IDs that arrived from another node."""
        return sum(self.parser.spoofed.values())

    @property
    def implausible_total(self) -> int:
        """Frames the codec accepted and the plausibility hook rejected."""
        return sum(self.implausible.values())

    def reject_counts(self) -> Counter[Reject]:
        return self.parser.reject_totals()


class SentFrameCounter:
    """Counts the frames sent on ``bus`` (wraps the instance's ``send``), so that a process can
    report at exit how many frames it put on the bus (the HIL runner's frame accounting)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.count = 0
        send = bus.send

        def counted(msg: can.Message, timeout: float | None = None) -> None:
            send(msg, timeout)
            self.count += 1

        bus.send = counted  # type: ignore[method-assign]
