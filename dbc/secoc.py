"""AUTOSAR SecOC-style authentication of the ECU's commands and the lockstep sync (issue #23).

The profile (docs/secoc.md; AUTOSAR SWS SecOC R22-11 and its freshness value manager idea):

* **MAC**: AES-128-CMAC (NIST SP 800-38B, RFC 4493) through the ``cryptography`` library,
  truncated to its most significant bits (SecOC "truncated MAC"), over
  ``data ID (2 bytes) || bytes 1..7 of each authentic PDU (MAC field zero) || FV (8 bytes)``.
  The E2E CRC (byte 0) is computed after the MAC and covers it, so a corrupted frame is
  rejected as a CRC error before any MAC is computed.
* **Secured PDUs** (:data:`PROFILE`):

  - ``SIM_Sync``: its own 16-bit MAC; freshness value = the full ``Step`` (a time: simulated
    20 ms steps), carried in the frame; a receiver accepts a step only above the last one
    it accepted.
  - the ECU's command bundle of one cycle: ``ADAS_TorqueCmd`` then ``ADAS_SteerCmd``, one
    23-bit MAC carried in ``ADAS_SteerCmd`` (the only command frame with free bits)
    authenticates both. Freshness value = ``step * 16 + counter``: ``step`` the full
    ``SIM_Sync`` step the cycle answers (time) and ``counter`` the steering frame's E2E alive
    counter; on the bus it is truncated to ``StepEcho`` (8 bits) and ``E2E_Counter`` (4 bits).
    The receiver rebuilds the full step from its own time (the newest step it knows) and
    accepts it within ``window_steps`` of that time and after the last accepted value. So
    freshness is resynchronised by time: after a gap, an ECU restart or a spoofing burst
    the next authentic bundle is accepted at once, and a forged frame, which fails its MAC,
    never moves the receiver's freshness state (an attacker one counter ahead cannot make the
    receiver reject the ECU's own frames).

Keys: 16 bytes as 32 hex digits in a file (:func:`load_key`), named by a CLI option or the
environment variable :data:`KEY_ENV`; the bench writes a random key per run into the run's
folder (:func:`write_random_key`). :data:`TEST_KEY` (the RFC 4493 example key) is for unit
tests and the replay reference only.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

KEY_ENV = "CAO_SECOC_KEY_FILE"
"""Environment variable naming the key file (when no ``--secoc-key`` option is given)."""
KEY_BYTES = 16
TEST_KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
"""RFC 4493's example AES-128 key: unit tests and the replay reference only, never a bench run."""
MAC_SIGNAL = "SecOC_MAC"
COUNTER_MODULO = 16
STEP_ECHO_MODULO = 256


class SecOcKeyError(ValueError):
    """A key file that is missing or not 16 bytes of hex (one-line message)."""


@dataclass(frozen=True)
class SecuredPdu:
    """One authenticator: carried in ``carrier``, covering ``partners`` (sent before it in the
    same cycle) and the carrier itself."""

    carrier: str
    partners: tuple[str, ...]
    mac_bits: int
    freshness: str
    """``"step"``: FV = the frame's full ``Step``; ``"step_echo"``: FV = full step x 16 + E2E
    counter, truncated on the bus to ``StepEcho`` and the counter."""


PROFILE: dict[str, SecuredPdu] = {
    "SIM_Sync": SecuredPdu("SIM_Sync", (), 16, "step"),
    "ADAS_SteerCmd": SecuredPdu("ADAS_SteerCmd", ("ADAS_TorqueCmd",), 23, "step_echo"),
}
PARTNERS: dict[str, str] = {p: c for c, s in PROFILE.items() for p in s.partners}
"""Authentic PDU -> the carrier of its authenticator."""
SECURED: frozenset[str] = frozenset(PROFILE) | frozenset(PARTNERS)


class AuthReject(StrEnum):
    MAC = "mac"
    FRESHNESS = "freshness"


def load_key(path: str | Path) -> bytes:
    """The 16-byte key in ``path`` (32 hex digits; whitespace and ``#`` comment lines ignored)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise SecOcKeyError(f"SecOC key file {p}: cannot be read ({exc})") from None
    digits = "".join(line.strip() for line in text.splitlines() if not line.strip().startswith("#"))
    try:
        key = bytes.fromhex(digits)
    except ValueError:
        raise SecOcKeyError(f"SecOC key file {p}: not hexadecimal") from None
    if len(key) != KEY_BYTES:
        raise SecOcKeyError(f"SecOC key file {p}: {len(key)} bytes, an AES-128 key has {KEY_BYTES}")
    return key


def resolve_key(path: str | Path | None, env: Mapping[str, str] = os.environ) -> bytes | None:
    """The key from ``path``, else from the file named by :data:`KEY_ENV`, else None."""
    if path is not None:
        return load_key(path)
    named = env.get(KEY_ENV)
    return load_key(named) if named else None


def require_key(path: str | Path | None, env: Mapping[str, str] = os.environ) -> bytes:
    """:func:`resolve_key`, or :class:`SecOcKeyError` when no key is given at all."""
    key = resolve_key(path, env)
    if key is None:
        raise SecOcKeyError(f"no SecOC key: give --secoc-key FILE or set {KEY_ENV} (docs/secoc.md)")
    return key


def write_random_key(path: str | Path) -> Path:
    """Write a fresh random key (``os.urandom``) readable by the owner only; returns the path."""
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write("# SecOC test key of one bench run (docs/secoc.md)\n")
        fh.write(os.urandom(KEY_BYTES).hex() + "\n")
    return p


# ---------------------------------------------------------------------------- the MAC
@dataclass(frozen=True)
class Field:
    """A little-endian (Intel) bit field of an 8-byte payload."""

    start: int
    length: int

    def get(self, data: bytes | bytearray) -> int:
        return (int.from_bytes(bytes(data), "little") >> self.start) & ((1 << self.length) - 1)

    def put(self, data: bytearray, value: int) -> None:
        mask = ((1 << self.length) - 1) << self.start
        word = int.from_bytes(bytes(data), "little") & ~mask
        word |= (value << self.start) & mask
        data[:] = word.to_bytes(len(data), "little")


def truncated_mac(key: bytes, parts: list[tuple[int, bytes]], fv: int, bits: int) -> int:
    """The ``bits`` most significant bits of AES-CMAC(key, id || bytes 1..7 ... || FV)."""
    c = CMAC(algorithms.AES(key))
    for frame_id, data in parts:
        c.update(frame_id.to_bytes(2, "big") + bytes(data[1:8]))
    c.update((fv & (2**64 - 1)).to_bytes(8, "big"))
    tag = c.finalize()
    return int.from_bytes(tag[:4], "big") >> (32 - bits)


class _Layout:
    """Where a secured message's fields are (from the DBC)."""

    def __init__(self, db) -> None:  # a cantools Database
        self.ids: dict[str, int] = {}
        self.mac: dict[str, Field] = {}
        self.step: dict[str, Field] = {}
        for name in SECURED:
            msg = db.get_message_by_name(name)
            self.ids[name] = msg.frame_id
            sigs = {s.name: s for s in msg.signals}
            if name in PROFILE:
                s = sigs.get(MAC_SIGNAL)
                if (
                    s is None
                    or s.length != PROFILE[name].mac_bits
                    or s.byte_order != "little_endian"
                ):
                    raise ValueError(f"{name}: no {PROFILE[name].mac_bits}-bit {MAC_SIGNAL} field")
                self.mac[name] = Field(s.start, s.length)
                step_sig = sigs["Step" if PROFILE[name].freshness == "step" else "StepEcho"]
                self.step[name] = Field(step_sig.start, step_sig.length)
        self.names = {v: k for k, v in self.ids.items()}


def _zero_mac(data: bytes | bytearray, f: Field) -> bytes:
    b = bytearray(data)
    f.put(b, 0)
    return bytes(b)


class SecOcSender:
    """Adds the authenticators (one per transmitting node). The packer calls :meth:`protect`
    on each frame after its E2E counter and before its CRC."""

    def __init__(self, db, key: bytes) -> None:
        self.key = key
        self.layout = _Layout(db)
        self._partners: dict[str, bytes] = {}

    def protect(self, name: str, data: bytearray, step: int | None) -> None:
        if name in PARTNERS:
            self._partners[name] = bytes(data)
            return
        sp = PROFILE.get(name)
        if sp is None:
            return
        lay = self.layout
        if sp.freshness == "step":
            fv = lay.step[name].get(data)
        else:
            if step is None:
                raise ValueError(f"{name}: the full SIM_Sync step is needed for its freshness")
            if step % STEP_ECHO_MODULO != lay.step[name].get(data):
                raise ValueError(f"{name}: StepEcho is not the low byte of step {step}")
            fv = step * COUNTER_MODULO + (data[1] & 0x0F)
        parts = []
        for p in sp.partners:
            pdata = self._partners.pop(p, None)
            if pdata is None:
                raise ValueError(f"{name}: its authentic PDU {p} was not sent before it")
            parts.append((lay.ids[p], pdata))
        lay.mac[name].put(data, 0)
        parts.append((lay.ids[name], bytes(data)))
        lay.mac[name].put(data, truncated_mac(self.key, parts, fv, sp.mac_bits))


@dataclass
class Verified:
    """The result of offering a frame: ``partners`` are the authentic PDUs (frame id, data)
    the carrier authenticated; ``dropped``: pending ones that will never be authenticated."""

    reject: AuthReject | None
    partners: tuple[tuple[int, bytes], ...] = ()
    dropped: tuple[tuple[int, bytes], ...] = ()


class SecOcReceiver:
    """Verifies secured frames (one per receiving node) and keeps the freshness state.

    ``now_step``: the receiver's time (the newest step; the plant sets it each step, an ECU
    learns it from the authenticated ``SIM_Sync``). ``window_steps``: how old a command's step
    may be. ``pending_max``: authentic PDUs kept while waiting for their carrier.
    """

    def __init__(self, db, key: bytes, window_steps: int = 5, pending_max: int = 4) -> None:
        if not 0 <= window_steps < STEP_ECHO_MODULO:
            raise ValueError("window_steps must be in 0..255")
        self.key = key
        self.layout = _Layout(db)
        self.window_steps = window_steps
        self.now_step: int | None = None
        self._pending: deque[tuple[int, bytes]] = deque()
        self._pending_max = pending_max
        self._last_sync: int | None = None
        self._last_step: int | None = None
        self._seen_counters: set[int] = set()

    def _mac_ok(self, parts: list[tuple[int, bytes]], fv: int, bits: int, mac: int) -> bool:
        """The one MAC comparison (the mutation tests replace it)."""
        return truncated_mac(self.key, parts, fv, bits) == mac

    def offer_partner(self, frame_id: int, data: bytes) -> Verified:
        """An authentic PDU (E2E-valid) waits for its carrier; the oldest is dropped beyond
        ``pending_max``."""
        self._pending.append((frame_id, bytes(data)))
        dropped = []
        while len(self._pending) > self._pending_max:
            dropped.append(self._pending.popleft())
        return Verified(None, dropped=tuple(dropped))

    def discard_pending(self) -> tuple[tuple[int, bytes], ...]:
        """Drop every authentic PDU still waiting (a node checking its own IDs: whatever the
        next carrier did not authenticate came from someone else)."""
        out = tuple(self._pending)
        self._pending.clear()
        return out

    def verify(self, name: str, data: bytes) -> Verified:
        """Verify a carrier (E2E-valid): MAC first, then freshness; the state changes only
        when both pass."""
        sp = PROFILE[name]
        lay = self.layout
        mac_field = lay.mac[name]
        mac = mac_field.get(data)
        own = (lay.ids[name], _zero_mac(data, mac_field))
        if sp.freshness == "step":
            step = lay.step[name].get(data)
            if not self._mac_ok([own], step, sp.mac_bits, mac):
                return Verified(AuthReject.MAC)
            if self._last_sync is not None and step <= self._last_sync:
                return Verified(AuthReject.FRESHNESS)
            self._last_sync = step
            self.now_step = step if self.now_step is None else max(self.now_step, step)
            return Verified(None)
        if self.now_step is None:
            return Verified(AuthReject.FRESHNESS)  # no time yet: nothing can be fresh
        echo = lay.step[name].get(data)
        step = self.now_step - ((self.now_step - echo) % STEP_ECHO_MODULO)
        counter = data[1] & 0x0F
        fv = step * COUNTER_MODULO + counter
        pid = {lay.ids[p] for p in sp.partners}
        # newest first: a forged partner between the ECU's own and its carrier costs a CMAC
        match = None
        for i in range(len(self._pending) - 1, -1, -1):
            fid, pdata = self._pending[i]
            if fid in pid and self._mac_ok([(fid, pdata), own], fv, sp.mac_bits, mac):
                match = i
                break
        if match is None:
            return Verified(AuthReject.MAC)
        stale = self.now_step - step > self.window_steps
        replayed = self._last_step is not None and (
            step < self._last_step or (step == self._last_step and counter in self._seen_counters)
        )
        if stale or replayed:
            return Verified(AuthReject.FRESHNESS)
        if step != self._last_step:
            self._seen_counters = set()
        self._last_step = step
        self._seen_counters.add(counter)
        items = list(self._pending)
        partner = items[match]
        dropped = tuple(items[:match])
        self._pending = deque(items[match + 1 :])
        return Verified(None, partners=(partner,), dropped=dropped)


__all__ = [
    "KEY_ENV",
    "PROFILE",
    "SECURED",
    "TEST_KEY",
    "AuthReject",
    "SecOcKeyError",
    "SecOcReceiver",
    "SecOcSender",
    "Verified",
    "load_key",
    "require_key",
    "resolve_key",
    "truncated_mac",
    "write_random_key",
]
