"""Frame faults of a HIL scenario: the ``faults:`` section as the plant reads it, and the
plant's transmit layer that applies them.

The section has three groups; the plant validates ``mode`` and ``frames`` at load (errors name
the dotted field) and keeps the bench's two, validated by :mod:`hil_tests.faults_schema`::

    faults:
      mode: lockstep                  # the run mode the faults need (process faults: realtime)
      frames:                         # in the plant's transmit path (FrameFaultLayer)
        - {kind: drop, messages: [IMU_Data], from_s: 6.0, until_s: 8.0, every_nth: 3}
        - {kind: delay, messages: [LOC_Pose, LOC_Motion], from_s: 6.0, delay_s: 0.15}
        - {kind: duplicate, messages: [ESP_WheelSpeeds], from_s: 6.0}
        - {kind: reorder, messages: [IMU_Data], from_s: 6.0}
        - {kind: bit_flip, messages: [PCM_Powertrain], from_s: 6.0, bits: [20]}
        - {kind: wrong_dlc, messages: [ESP_Brake], from_s: 6.0, dlc: 6}
        - {kind: silence, messages: [RADAR_Header, RADAR_Object], from_s: 6.0}
        - {kind: raw_value, messages: [ESP_WheelSpeeds], signal: WheelSpeedFL, raw: all_ones}
        - {kind: raw_value, messages: [EPS_Status], signal: SteerWheelAngle, physical: 600}
      injector: {...}                 # the bench's injector node (hil_tests/faults_schema.py)
      process: [...]                  # the runner's faults on the ECU process (same module)

Times are simulated time of the plant (``SIM_Sync`` steps). Frame faults act on the frames of
the chosen messages from ``from_s`` until ``until_s`` (open: to the end), on one frame in
``every_nth`` of them. ``raw_value`` writes a signal's raw bits (``raw``: an integer or
``all_ones``, the CAN "signal not available" pattern; ``physical``: a value in the DBC's unit,
without the packer's clipping) and recomputes the E2E CRC, so that only the receiver's range
check can catch it. Pure logic: the node passes the simulated time.
"""

from __future__ import annotations

import functools
import math
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import can

from ecu.calib.loader import ConfigError, rng

FrameFaultKind = Literal[
    "drop", "delay", "duplicate", "reorder", "bit_flip", "wrong_dlc", "silence", "raw_value"
]
PLANT_NODES = ("EPS", "ESP", "PCM", "IMU", "LOC", "RADAR", "SIM")
# the lockstep protocol is bench infrastructure, not a vehicle signal
NOT_INJECTABLE = ("SIM_Sync",)

__all__ = [
    "FaultsSection",
    "FrameFault",
    "FrameFaultLayer",
    "check_messages",
    "set_raw_signal",
]


@functools.lru_cache(maxsize=1)
def _database():
    from dbc.codec import CanDatabase

    return CanDatabase()


def check_messages(names: Sequence[str], senders: Sequence[str], what: str) -> None:
    """Every one of ``names`` is a DBC message sent by one of ``senders`` (``what`` names them
    in the error) and may be faulted (not the lockstep protocol)."""
    db = _database()
    if not names:
        raise ConfigError("give at least one message", field_path="messages")
    for i, n in enumerate(names):
        spec = db.specs.get(n)
        if spec is None:
            raise ConfigError(f"{n!r} is not a message of the DBC", field_path=f"messages[{i}]")
        if not set(spec.senders) & set(senders) or n in NOT_INJECTABLE:
            raise ConfigError(f"{n!r} is not {what}", field_path=f"messages[{i}]")


@dataclass(frozen=True)
class FrameFault:
    """One fault in the plant's transmit path (see the module docstring)."""

    kind: FrameFaultKind
    messages: list[str]
    from_s: float = field(default=0.0, metadata=rng(ge=0))
    until_s: float | None = field(default=None, metadata=rng(ge=0))
    every_nth: int = field(default=1, metadata=rng(ge=1))
    """Act on one frame in this many frames of each chosen message (1: every frame)."""
    delay_s: float | None = field(default=None, metadata=rng(gt=0, le=5.0))
    bits: list[int] = field(default_factory=lambda: [20], metadata=rng(ge=0, le=63))
    """bit_flip: payload bit indices (byte = bit // 8, LSB first) to invert."""
    dlc: int | None = field(default=None, metadata=rng(ge=0, le=7))
    """wrong_dlc: the length the frame is cut to."""
    signal: str | None = None
    raw: int | Literal["all_ones"] | None = None
    physical: float | None = None

    def validate(self) -> None:
        check_messages(self.messages, PLANT_NODES, "sent by the plant")
        if self.until_s is not None and self.until_s <= self.from_s:
            raise ConfigError("must be after from_s", field_path="until_s")
        need = {"delay": "delay_s", "wrong_dlc": "dlc"}
        if self.kind in need and getattr(self, need[self.kind]) is None:
            raise ConfigError(f"{self.kind} needs {need[self.kind]}", field_path=need[self.kind])
        for kind, attr in need.items():
            if getattr(self, attr) is not None and self.kind != kind:
                raise ConfigError(f"only for kind {kind}", field_path=attr)
        if self.kind == "raw_value":
            if self.signal is None:
                raise ConfigError("raw_value needs signal", field_path="signal")
            if (self.raw is None) == (self.physical is None):
                raise ConfigError("give exactly one of raw, physical", field_path="raw")
            db = _database()
            for n in self.messages:
                msg = db.db.get_message_by_name(n)
                try:
                    sig = msg.get_signal_by_name(self.signal)
                except KeyError:
                    raise ConfigError(
                        f"message {n} has no signal {self.signal!r}", field_path="signal"
                    ) from None
                if sig.byte_order != "little_endian":
                    raise ConfigError("only Intel (little-endian) signals", field_path="signal")
                try:
                    _raw_bits(sig, self.raw, self.physical)
                except ValueError as exc:
                    where = "physical" if self.raw is None else "raw"
                    raise ConfigError(str(exc), field_path=where) from None
        elif self.signal is not None or self.raw is not None or self.physical is not None:
            raise ConfigError("signal, raw, physical: only for kind raw_value", field_path="signal")

    def active(self, t_s: float) -> bool:
        return t_s >= self.from_s - 1e-9 and (self.until_s is None or t_s < self.until_s - 1e-9)


@dataclass(frozen=True)
class FaultsSection:
    """The scenario's ``faults:`` section as the plant reads it: the run mode and the frame
    faults it applies itself. The bench's parts (``injector``, ``process``) are kept as parsed
    here and validated by the bench (:mod:`hil_tests.faults_schema`)."""

    mode: Literal["lockstep", "realtime"] | None = None
    """The run mode these faults need; None: either."""
    frames: list[FrameFault] = field(default_factory=list)
    injector: dict[str, Any] = field(default_factory=dict)
    """The injector node's floods and spoofed commands (:mod:`hil_tests.faults_schema`)."""
    process: list[dict[str, Any]] = field(default_factory=list)
    """Faults the runner does to the ECU process (:mod:`hil_tests.faults_schema`)."""

    @property
    def any(self) -> bool:
        return bool(self.frames or any(self.injector.values()) or self.process)


# ---------------------------------------------------------------------- payload manipulation
def _raw_bits(sig, raw: int | str | None, physical: float | None) -> int:
    """The unsigned bit pattern of ``sig`` for a raw integer, ``all_ones`` or a DBC value."""
    n = sig.length
    if raw == "all_ones":
        return (1 << n) - 1
    if raw is not None:
        value = int(raw)
    else:
        assert physical is not None
        scaled = (physical - sig.offset) / sig.scale
        if not math.isfinite(scaled):
            raise ValueError(f"{physical!r} is not a finite raw value of the signal {sig.name}")
        value = round(scaled)
    lo, hi = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if sig.is_signed else (0, (1 << n) - 1)
    if not lo <= value <= hi:
        raise ValueError(f"raw value {value} does not fit the {n}-bit signal {sig.name}")
    return value & ((1 << n) - 1)


def set_raw_signal(
    data: bytes, start_bit: int, length: int, bits: int, data_id: int | None
) -> bytes:
    """``data`` with an Intel signal's bits replaced by ``bits``; the E2E profile 2 CRC (byte
    0) recomputed when ``data_id`` is given."""
    from dbc.codec import e2e_crc

    word = int.from_bytes(bytes(data).ljust(8, b"\0"), "little")
    mask = ((1 << length) - 1) << start_bit
    word = (word & ~mask) | ((bits << start_bit) & mask)
    out = bytearray(word.to_bytes(8, "little")[: len(data)])
    if data_id is not None:
        out[0] = e2e_crc(out, data_id)
    return bytes(out)


def _copy(frame: can.Message, data: bytes) -> can.Message:
    return can.Message(
        arbitration_id=frame.arbitration_id,
        data=data,
        dlc=len(data),
        is_extended_id=frame.is_extended_id,
        timestamp=frame.timestamp,
    )


# ---------------------------------------------------------------------- the transmit layer
class FrameFaultLayer:
    """Applies the frame faults, in their order, to each frame the plant transmits.

    :meth:`transmit` returns the frames to put on the bus now for one frame the plant wants to
    send (none, the frame, a changed copy, or more); :meth:`release` the delayed or held-back
    frames that are due. Counts what it did per fault kind (``stats``).
    """

    def __init__(self, faults: Sequence[FrameFault]) -> None:
        db = _database()
        self.faults = list(faults)
        self._ids = [{db.specs[n].frame_id for n in f.messages} for f in self.faults]
        self._seen: list[Counter[int]] = [Counter() for _ in self.faults]
        self._delayed: list[deque[tuple[float, can.Message]]] = [deque() for _ in self.faults]
        self._held: list[dict[int, can.Message]] = [{} for _ in self.faults]
        self._raw: list[dict[int, tuple[int, int, int, int]]] = []
        for f in self.faults:
            per_id: dict[int, tuple[int, int, int, int]] = {}
            if f.kind == "raw_value":
                for n in f.messages:
                    spec = db.specs[n]
                    sig = db.db.get_message_by_name(n).get_signal_by_name(f.signal)
                    per_id[spec.frame_id] = (
                        sig.start, sig.length, _raw_bits(sig, f.raw, f.physical), spec.data_id
                    )  # fmt: skip
            self._raw.append(per_id)
        self.stats: Counter[str] = Counter()

    def __bool__(self) -> bool:
        return bool(self.faults)

    def transmit(self, frame: can.Message, t_s: float) -> list[can.Message]:
        frames = [frame]
        for i in range(len(self.faults)):
            out: list[can.Message] = []
            for fr in frames:
                out.extend(self._apply(i, fr, t_s))
            frames = out
        return frames

    def release(self, t_s: float) -> list[can.Message]:
        """Delayed frames now due, and everything held by a fault that has ended (in order)."""
        out: list[can.Message] = []
        for i, f in enumerate(self.faults):
            q = self._delayed[i]
            ended = not f.active(t_s)
            while q and (ended or q[0][0] <= t_s + 1e-9):
                out.append(q.popleft()[1])
            if ended and self._held[i]:
                out.extend(self._held[i].values())
                self._held[i].clear()
        return out

    def _apply(self, i: int, frame: can.Message, t_s: float) -> list[can.Message]:
        f = self.faults[i]
        fid = frame.arbitration_id
        if fid not in self._ids[i] or not f.active(t_s):
            if self._delayed[i] and fid in self._ids[i]:
                # the fault ended: what it still holds goes first, order kept
                out = [fr for _, fr in self._delayed[i]] + [frame]
                self._delayed[i].clear()
                return out
            return [frame]
        self._seen[i][fid] += 1
        if f.kind == "delay":
            # a delayed message keeps its order: every frame of it waits, hit or not
            self.stats["delay"] += 1
            assert f.delay_s is not None
            self._delayed[i].append((t_s + f.delay_s, frame))
            return []
        if f.kind == "reorder":
            held = self._held[i].pop(fid, None)
            if held is not None:
                self.stats["reorder"] += 1
                return [frame, held]
            if (self._seen[i][fid] - 1) % f.every_nth == 0:
                self._held[i][fid] = frame
                return []
            return [frame]
        if (self._seen[i][fid] - 1) % f.every_nth != 0:
            return [frame]
        self.stats[f.kind] += 1
        if f.kind in ("drop", "silence"):
            return []
        if f.kind == "duplicate":
            return [frame, _copy(frame, bytes(frame.data))]
        if f.kind == "bit_flip":
            data = bytearray(frame.data)
            for b in f.bits:
                if b // 8 < len(data):
                    data[b // 8] ^= 1 << (b % 8)
            return [_copy(frame, bytes(data))]
        if f.kind == "wrong_dlc":
            assert f.dlc is not None
            return [_copy(frame, bytes(frame.data)[: f.dlc])]
        start, length, bits, data_id = self._raw[i][fid]
        return [_copy(frame, set_raw_signal(bytes(frame.data), start, length, bits, data_id))]
