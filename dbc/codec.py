"""The bus codec: DBC frames <-> SI values, with AUTOSAR E2E profile 2 on every frame.

Three small pieces, in the manner of opendbc's DBC reader / packer / parser:

* :class:`CanDatabase` loads the DBC once (cantools, ``strict=True``) and knows, per message,
  its data ID, cycle time, signal ranges and the factor from DBC units to SI units.
* :class:`FramePacker` encodes SI values into frames, saturating every signal to its DBC range
  (and counting the saturation), stamping the alive counter and the CRC.
* :class:`FrameParser` decodes received frames into SI values and rejects, never raising on
  bus input, any frame with an unknown ID, a wrong length, a bad CRC, a repeated or skipped
  counter, or a signal outside its DBC range. Rejections are counted per message and reason;
  :data:`E2E_ERRORS` says which of them every report counts as an E2E error.

Given a SecOC key (:mod:`dbc.secoc`, docs/secoc.md) the packer adds the authenticators and the
parser verifies them: a secured frame is rejected when its MAC fails or its freshness value is
stale or used (the E2E alive-counter check of a secured message is replaced by that freshness
check, which only an authentic frame can move), and a frame with one of the node's own secured
IDs counts as spoofed only when it fails authentication.

SI units inside: the DBC's ``deg``, ``deg/s``, ``%``, ``ms`` and ``rpm`` become rad, rad/s,
fraction (0..1), s and rad/s at this edge. Enumerations are plain ints (see the DBC's VAL_).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from importlib.resources import files
from pathlib import Path
from typing import cast

import can
import cantools
from cantools.autosar.end_to_end import compute_profile2_crc

from dbc.secoc import PARTNERS, SECURED, AuthReject, SecOcReceiver, SecOcSender

DEFAULT_DBC = Path(str(files("dbc").joinpath("adas_bus.dbc")))  # package data (wheel)

#: Factor from a DBC unit to its SI unit; units not listed are SI already.
_SI_FACTOR: dict[str, float] = {
    "deg": math.pi / 180.0,
    "deg/s": math.pi / 180.0,
    "%": 0.01,
    "ms": 1e-3,
    "rpm": 2.0 * math.pi / 60.0,
}
_SI_UNIT: dict[str, str] = {"deg": "rad", "deg/s": "rad/s", "%": "1", "ms": "s", "rpm": "rad/s"}

CRC_SIGNAL = "E2E_CRC"
COUNTER_SIGNAL = "E2E_Counter"
COUNTER_MODULO = 16


class Reject(StrEnum):
    """Why a received frame was rejected."""

    UNKNOWN_ID = "unknown_id"
    LENGTH = "length"
    CRC = "crc"
    COUNTER = "counter"
    RANGE = "range"
    MALFORMED = "malformed"
    """A remote or error frame, a CAN FD frame on this classic-CAN ID, or a multiplexer value
    the DBC lacks."""
    AUTH = "auth"
    """A secured frame whose SecOC MAC does not verify (only with a key, :mod:`dbc.secoc`)."""
    FRESHNESS = "freshness"
    """A secured frame with a valid MAC and a stale or already used freshness value."""

    @property
    def is_e2e_error(self) -> bool:
        """Whether every report counts this rejection as an E2E error (:data:`E2E_ERRORS`)."""
        return self in E2E_ERRORS


E2E_ERRORS: frozenset[Reject] = frozenset(
    (
        Reject.CRC,
        Reject.COUNTER,
        Reject.LENGTH,
        Reject.RANGE,
        Reject.MALFORMED,
        Reject.AUTH,
        Reject.FRESHNESS,
    )
)
"""The one rule of what counts as an E2E error, for ``canlog e2e`` and the HIL report alike:
every rejection of a frame of a DBC message. A frame of an ID the DBC lacks
(:attr:`Reject.UNKNOWN_ID`) is listed by both, never counted: it carries no E2E protection to
break, and it is not traffic of the bus contract."""


@dataclass(frozen=True)
class SignalSpec:
    name: str
    minimum: float
    maximum: float
    resolution: float
    si_factor: float
    dbc_unit: str
    si_unit: str
    is_enum: bool


@dataclass(frozen=True)
class MessageSpec:
    name: str
    frame_id: int
    length: int
    cycle_time_s: float
    data_id: int
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    frames_per_cycle: int
    multiplexer: str | None
    signals: dict[str, SignalSpec] = field(repr=False)


class CanDatabase:
    """The bus contract loaded from the DBC file."""

    def __init__(self, path: str | Path = DEFAULT_DBC) -> None:
        self.path = Path(path)
        db = cantools.database.load_file(str(self.path), strict=True)
        if not isinstance(db, cantools.database.can.Database):
            raise ValueError(f"{self.path}: not a CAN database")
        self.db: cantools.database.can.Database = db
        self.specs: dict[str, MessageSpec] = {}
        self.by_id: dict[int, MessageSpec] = {}
        for msg in self.db.messages:
            attrs = msg.dbc.attributes if msg.dbc else {}

            def attr(key: str, default: int, attrs: Mapping = attrs) -> int:
                a = attrs.get(key)
                return int(a.value) if a is not None else default

            if attr("E2EProfile", 0) != 1:
                raise ValueError(f"{self.path}: message {msg.name} lacks E2E profile 2")
            if msg.length != 8:
                raise ValueError(f"{self.path}: message {msg.name} is not an 8-byte frame")
            signals = {}
            mux = None
            for sig in msg.signals:
                if sig.is_multiplexer:
                    mux = sig.name
                unit = sig.unit or ""
                if sig.minimum is None or sig.maximum is None:
                    raise ValueError(f"{self.path}: signal {msg.name}.{sig.name} has no range")
                signals[sig.name] = SignalSpec(
                    name=sig.name,
                    minimum=float(sig.minimum),
                    maximum=float(sig.maximum),
                    resolution=float(sig.scale),
                    si_factor=_SI_FACTOR.get(unit, 1.0),
                    dbc_unit=unit,
                    si_unit=_SI_UNIT.get(unit, unit),
                    is_enum=bool(sig.choices),
                )
            for required in (CRC_SIGNAL, COUNTER_SIGNAL):
                if required not in signals:
                    raise ValueError(f"{self.path}: message {msg.name} lacks {required}")
            spec = MessageSpec(
                name=msg.name,
                frame_id=msg.frame_id,
                length=msg.length,
                cycle_time_s=(msg.cycle_time or 0) / 1000.0,
                data_id=attr("E2EDataID", -1),
                senders=tuple(msg.senders),
                receivers=tuple(sorted({r for s in msg.signals for r in s.receivers})),
                frames_per_cycle=attr("FramesPerCycle", 1),
                multiplexer=mux,
                signals=signals,
            )
            if not 0 <= spec.data_id <= 255:
                raise ValueError(f"{self.path}: message {msg.name} has no E2EDataID")
            self.specs[msg.name] = spec
            self.by_id[msg.frame_id] = spec
        ids = [s.data_id for s in self.specs.values()]
        if len(set(ids)) != len(ids):
            raise ValueError(f"{self.path}: E2E data IDs are not unique per message")

    def message(self, name: str) -> MessageSpec:
        return self.specs[name]

    def decode_si(
        self, frame_id: int, data: bytes, choices: bool = False
    ) -> tuple[str, dict[str, float | str]]:
        """Decode a payload to SI values without any E2E or range check (log inspection).

        Raises ``KeyError`` for an unknown ID and cantools' errors for a bad payload.
        """
        spec = self.by_id[frame_id]
        msg = self.db.get_message_by_frame_id(frame_id)
        # a plain message (no container): numbers, or enum names with ``choices``
        raw = cast("dict[str, float | str]", msg.decode(bytes(data), choices, True))
        out: dict[str, float | str] = {}
        for k, v in raw.items():
            s = spec.signals[k]
            out[k] = v if (s.is_enum or not isinstance(v, int | float)) else v * s.si_factor
        return spec.name, out

    def messages_sent_by(self, node: str) -> list[MessageSpec]:
        return [s for s in self.specs.values() if node in s.senders]


def e2e_crc(payload: bytes | bytearray, data_id: int) -> int:
    """AUTOSAR E2E profile 2 CRC-8 over bytes 1..7 of ``payload`` and the message's data ID."""
    crc = compute_profile2_crc(bytes(payload), data_id)
    assert crc is not None
    return crc


class FramePacker:
    """Encodes SI values into E2E-protected frames; one instance per transmitting node."""

    def __init__(self, database: CanDatabase, key: bytes | None = None) -> None:
        self.database = database
        self.secoc = SecOcSender(database.db, key) if key is not None else None
        """Adds the SecOC authenticators (:mod:`dbc.secoc`) when the node has a key."""
        self._counters: dict[int, int] = {}
        self.saturated: Counter[str] = Counter()
        """Per ``message.signal``: how often a value had to be clipped to the DBC range."""

    def encode(
        self,
        name: str,
        values: Mapping[str, float],
        timestamp: float = 0.0,
        step: int | None = None,
    ) -> can.Message:
        """Encode ``values`` (SI units) of message ``name`` into a frame.

        Missing signals are sent as 0 (clipped into range). NaN is sent as the range value
        nearest zero and counted as a saturation. ``step``: the full ``SIM_Sync`` step a
        secured command answers (its freshness value, :mod:`dbc.secoc`).
        """
        spec = self.database.specs[name]
        msg = self.database.db.get_message_by_frame_id(spec.frame_id)
        phys: dict[str, float] = {}
        mux_value = values.get(spec.multiplexer, 0) if spec.multiplexer else None
        for sig in msg.signals:
            s = spec.signals[sig.name]
            if sig.name in (CRC_SIGNAL, COUNTER_SIGNAL):
                phys[sig.name] = 0
                continue
            if spec.multiplexer and sig.multiplexer_ids and mux_value not in sig.multiplexer_ids:
                continue
            v = values.get(sig.name, 0.0)
            v_dbc = float(v) / s.si_factor
            clipped = min(max(v_dbc, s.minimum), s.maximum) if not math.isnan(v_dbc) else None
            if clipped is None:
                clipped = min(max(0.0, s.minimum), s.maximum)
            # a value at the range edge in SI may land an ulp outside it after the unit
            # conversion: that is rounding, not saturation
            if math.isnan(v_dbc) or abs(clipped - v_dbc) > 1e-9 * max(1.0, abs(v_dbc)):
                self.saturated[f"{name}.{sig.name}"] += 1
            phys[sig.name] = round(clipped) if s.is_enum else clipped
        counter = self._counters.get(spec.frame_id, -1)
        counter = (counter + 1) % COUNTER_MODULO
        self._counters[spec.frame_id] = counter
        phys[COUNTER_SIGNAL] = counter
        data = bytearray(msg.encode(phys, scaling=True, padding=False, strict=False))
        if self.secoc is not None:
            self.secoc.protect(name, data, step)
        data[0] = e2e_crc(data, spec.data_id)
        return can.Message(
            arbitration_id=spec.frame_id,
            data=bytes(data),
            is_extended_id=False,
            timestamp=timestamp,
        )


@dataclass(frozen=True)
class Decoded:
    """An accepted frame: its message name, SI values and reception time [s]."""

    name: str
    values: dict[str, float]
    timestamp: float
    counter: int
    authenticated: tuple[Decoded, ...] = ()
    """The authentic PDUs this secured carrier authenticated (e.g. the cycle's
    ``ADAS_TorqueCmd`` with its ``ADAS_SteerCmd``), accepted with it."""


class FrameParser:
    """Decodes and checks received frames; one instance per receiving node.

    ``accept`` limits the messages this node consumes; other messages of the DBC are counted as
    ignored, IDs that are not in the DBC as unknown (a rejection).
    ``sent_by_self`` names messages this node transmits: a frame with one of those IDs that
    arrives from the bus was sent by another node (spoofing) and is counted, never decoded;
    with ``secoc``, a frame of an own secured message is counted only when it fails
    authentication (an authentic one is the node's own frame heard back, ignored).
    ``secoc``: the node's SecOC verifier (:mod:`dbc.secoc`); without it secured messages are
    checked as plain E2E messages (log tools without the key).
    """

    def __init__(
        self,
        database: CanDatabase,
        accept: Iterable[str] | None = None,
        sent_by_self: Iterable[str] = (),
        secoc: SecOcReceiver | None = None,
    ) -> None:
        self.database = database
        self.secoc = secoc
        names = set(database.specs) if accept is None else set(accept)
        unknown = names - set(database.specs)
        if unknown:
            raise ValueError(f"not in the DBC: {', '.join(sorted(unknown))}")
        self._accept = {database.specs[n].frame_id: database.specs[n] for n in names}
        self._own = {database.specs[n].frame_id for n in sent_by_self}
        self._last_counter: dict[int, int] = {}
        self.rejected: Counter[tuple[str, Reject]] = Counter()
        """Rejections per (message name or hex ID, reason)."""
        self.accepted: Counter[str] = Counter()
        self.spoofed: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()
        """Frames of DBC messages that this node does not consume (normal bus traffic)."""
        self.last_reject: tuple[str, Reject] | None = None
        """(message name or hex ID, reason) of the frame just rejected by :meth:`decode`."""

    def reject_totals(self) -> Counter[Reject]:
        totals: Counter[Reject] = Counter()
        for (_, reason), n in self.rejected.items():
            totals[reason] += n
        return totals

    def resync(self, name: str) -> None:
        """Forget the counter history of ``name`` (after a timeout the next frame is initial)."""
        self._last_counter.pop(self.database.specs[name].frame_id, None)

    def _reject(self, label: str, reason: Reject) -> None:
        self.rejected[(label, reason)] += 1
        self.last_reject = (label, reason)

    def decode(self, frame: can.Message) -> Decoded | None:
        """Check and decode one frame. Returns ``None`` for a rejected frame (counted)."""
        self.last_reject = None
        fid = frame.arbitration_id
        if fid in self._own and not frame.is_extended_id:
            name = self.database.by_id[fid].name
            if self.secoc is None or name not in SECURED:
                self.spoofed[name] += 1
            else:
                self._own_secured(frame, name)
            return None
        spec = self._accept.get(fid)
        if spec is None or frame.is_extended_id:
            known = self.database.by_id.get(fid) if not frame.is_extended_id else None
            if known is not None:
                # a message of the bus contract this node does not consume: not an error
                self.ignored[known.name] += 1
                return None
            # standard IDs by value (at most 2048 labels); extended ones pooled, and so are
            # "standard" IDs above 0x7FF (a udp_multicast peer can send them), so a flood of
            # random IDs cannot grow the counters without bound
            if frame.is_extended_id:
                label = "extended"
            elif fid > 0x7FF:
                label = "invalid_standard"
            else:
                label = f"0x{fid:X}"
            self._reject(label, Reject.UNKNOWN_ID)
            return None
        if frame.is_remote_frame or frame.is_error_frame:
            self._reject(spec.name, Reject.MALFORMED)
            return None
        data = bytes(frame.data)
        if len(data) != spec.length or frame.dlc != spec.length:
            self._reject(spec.name, Reject.LENGTH)
            return None
        if frame.is_fd:
            # every message of the DBC is classic CAN: an FD frame of the right length on its
            # ID is not one of its frames (``canlog decode`` flags it "CAN FD frame")
            self._reject(spec.name, Reject.MALFORMED)
            return None
        if data[0] != e2e_crc(data, spec.data_id):
            self._reject(spec.name, Reject.CRC)
            return None
        counter = data[1] & 0x0F
        if self.secoc is not None and spec.name in SECURED:
            return self._secured(spec, data, float(frame.timestamp))
        last = self._last_counter.get(fid)
        if last is not None and (counter - last) % COUNTER_MODULO != 1:
            if counter != last:
                # skipped: reject this one, resynchronise on it so the next in-sequence passes
                self._last_counter[fid] = counter
            self._reject(spec.name, Reject.COUNTER)
            return None
        self._last_counter[fid] = counter
        values = self._values(spec, data)
        if isinstance(values, Reject):
            self._reject(spec.name, values)
            return None
        self.accepted[spec.name] += 1
        return Decoded(spec.name, values, float(frame.timestamp), counter)

    def _values(self, spec: MessageSpec, data: bytes) -> dict[str, float] | Reject:
        """SI values of an E2E-valid payload, or why it is rejected (malformed, range)."""
        msg = self.database.db.get_message_by_frame_id(spec.frame_id)
        try:
            # no choices, no container: numbers only
            raw = cast("dict[str, float]", msg.decode(data, decode_choices=False, scaling=True))
        except Exception:  # noqa: BLE001 - cantools raises several types on bad multiplexers
            return Reject.MALFORMED
        values: dict[str, float] = {}
        for sig_name, v in raw.items():
            s = spec.signals[sig_name]
            tol = 0.5 * s.resolution
            if not (s.minimum - tol <= v <= s.maximum + tol):
                return Reject.RANGE
            values[sig_name] = v if s.is_enum else v * s.si_factor
        return values

    def _secured(self, spec: MessageSpec, data: bytes, timestamp: float) -> Decoded | None:
        """A secured message (E2E CRC and length checked): its values, then SecOC. An
        authentic PDU waits for its carrier; a carrier is accepted with the PDUs it
        authenticates. The freshness value replaces the alive-counter check."""
        assert self.secoc is not None
        values = self._values(spec, data)
        if isinstance(values, Reject):
            self._reject(spec.name, values)
            return None
        if spec.name in PARTNERS:
            for fid, _ in self.secoc.offer_partner(spec.frame_id, data).dropped:
                self._reject(self.database.by_id[fid].name, Reject.AUTH)
            self.last_reject = None  # this frame itself is pending, not rejected
            return None
        v = self.secoc.verify(spec.name, data)
        for fid, _ in v.dropped:
            self.rejected[(self.database.by_id[fid].name, Reject.AUTH)] += 1
        if v.reject is not None:
            reason = Reject.AUTH if v.reject is AuthReject.MAC else Reject.FRESHNESS
            self._reject(spec.name, reason)
            return None
        partners = []
        for fid, pdata in v.partners:
            pspec = self.database.by_id[fid]
            pvalues = self._values(pspec, pdata)
            assert not isinstance(pvalues, Reject)  # checked when it was offered
            self.accepted[pspec.name] += 1
            partners.append(Decoded(pspec.name, pvalues, timestamp, pdata[1] & 0x0F))
        self.accepted[spec.name] += 1
        return Decoded(spec.name, values, timestamp, data[1] & 0x0F, tuple(partners))

    def _own_secured(self, frame: can.Message, name: str) -> None:
        """A frame with one of this node's own secured IDs from the bus: spoofed unless it
        authenticates (counted also as an AUTH or FRESHNESS rejection)."""
        assert self.secoc is not None
        spec = self.database.specs[name]
        data = bytes(frame.data)
        if (
            frame.is_remote_frame
            or frame.is_error_frame
            or frame.is_fd
            or len(data) != spec.length
            or frame.dlc != spec.length
            or data[0] != e2e_crc(data, spec.data_id)
        ):
            self.spoofed[name] += 1
            return
        if name in PARTNERS:
            for fid, _ in self.secoc.offer_partner(spec.frame_id, data).dropped:
                self.spoofed[self.database.by_id[fid].name] += 1
            return
        v = self.secoc.verify(name, data)
        # at the sender itself nothing waits for a carrier of its own: what this one did not
        # authenticate was sent by another node
        for fid, _ in (*v.dropped, *self.secoc.discard_pending()):
            self.spoofed[self.database.by_id[fid].name] += 1
        if v.reject is not None:
            self.spoofed[name] += 1
            reason = Reject.AUTH if v.reject is AuthReject.MAC else Reject.FRESHNESS
            self.rejected[(name, reason)] += 1
            return
        self.ignored[name] += 1  # the node's own authentic frame, heard back
