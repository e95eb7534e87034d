"""Worst-case bus load of the DBC's periodic traffic.

A classic CAN data frame with an 11-bit identifier and ``n`` data bytes takes at most
``34 + 8n + 13 + floor((34 + 8n - 1) / 4)`` bit times: 34 header/CRC bits subject to bit
stuffing, 8n data bits, 13 bits of delimiters, end of frame and interframe space that are not
stuffed, and one stuff bit per 4 stuffable bits in the worst case (Davis et al., 2007).
8 bytes: 135 bits = 270 us at 500 kbit/s.

:func:`frame_bits_exact` gives the bit times of logged frames with the stuff bits their actual
content needs (ISO 11898-1 layout, CAN CRC-15); :func:`frame_bits_worst_case` is the bound
above, vectorised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbc.codec import CanDatabase

BITRATE_BPS = 500_000


def worst_case_frame_bits(data_bytes: int, extended_id: bool = False) -> int:
    g = 54 if extended_id else 34
    return g + 8 * data_bytes + 13 + (g + 8 * data_bytes - 1) // 4


_CRC15_POLY = 0x4599  # CAN CRC-15: x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1, init 0
#: Bits after the CRC sequence that are never stuffed: CRC delimiter, ACK slot and delimiter,
#: end of frame (7) and interframe space (3).
TRAILER_BITS = 13


def _make_crc15_table() -> np.ndarray:
    table = np.zeros(256, dtype=np.uint16)
    for i in range(256):
        crc = i << 7
        for _ in range(8):
            crc = ((crc << 1) ^ _CRC15_POLY) if crc & 0x4000 else crc << 1
            crc &= 0x7FFF
        table[i] = crc
    return table


def _make_stuff_tables() -> tuple[np.ndarray, np.ndarray]:
    """Bit-stuffing state machine over whole bytes. State ``4 * last_bit + (run - 1)`` with
    run 1..4 (a run reaching 5 inserts the complementary stuff bit, which starts a new run of
    1 and counts towards it); per (state, byte): next state and stuff bits inserted."""
    nxt = np.zeros(8 * 256, dtype=np.int64)
    cnt = np.zeros(8 * 256, dtype=np.int64)
    for state in range(8):
        for byte in range(256):
            last, run, stuffed = state >> 2, (state & 3) + 1, 0
            for k in range(7, -1, -1):
                b = (byte >> k) & 1
                if b == last:
                    run += 1
                else:
                    last, run = b, 1
                if run == 5:
                    stuffed += 1
                    last, run = 1 - b, 1
            nxt[state * 256 + byte] = 4 * last + run - 1
            cnt[state * 256 + byte] = stuffed
    return nxt, cnt


_CRC15_TABLE = _make_crc15_table()
_STUFF_NEXT, _STUFF_COUNT = _make_stuff_tables()


def _crc15(bits: np.ndarray) -> np.ndarray:
    """CAN CRC-15 of each row of a 0/1 bit matrix (first column sent first)."""
    m, n = bits.shape
    pad = np.zeros((m, (-n) % 8), dtype=np.uint8)  # leading zeros: no effect, init is 0
    packed = np.packbits(np.concatenate([pad, bits], axis=1), axis=1).astype(np.uint16)
    crc = np.zeros(m, dtype=np.uint16)
    for j in range(packed.shape[1]):
        crc = ((crc << 8) & 0x7FFF) ^ _CRC15_TABLE[((crc >> 7) ^ packed[:, j]) & 0xFF]
    return crc


def _stuff_bits(bits: np.ndarray) -> np.ndarray:
    """Stuff bits a CAN transmitter inserts into each row of a 0/1 bit matrix."""
    m, n = bits.shape
    p = (-n) % 8
    # an alternating prefix ending in 1 aligns the rows to whole bytes and inserts nothing;
    # the start state makes its first bit (or the SOF) begin a fresh run
    prefix = np.array([(p - 1 - k) % 2 == 0 for k in range(p)], dtype=np.uint8)
    packed = np.packbits(np.concatenate([np.tile(prefix, (m, 1)), bits], axis=1), axis=1)
    if p:
        state = np.full(m, 4 * (1 - int(prefix[0])), dtype=np.int64)
    elif n:
        state = 4 * (1 - bits[:, 0].astype(np.int64))
    else:
        return np.zeros(m, dtype=np.int64)
    stuff = np.zeros(m, dtype=np.int64)
    for j in range(packed.shape[1]):
        idx = state * 256 + packed[:, j]
        stuff += _STUFF_COUNT[idx]
        state = _STUFF_NEXT[idx]
    return stuff


def frame_bits_exact(
    frame_ids: np.ndarray,
    extended: np.ndarray,
    remote: np.ndarray,
    dlc: np.ndarray,
    payload: np.ndarray,
    n_bytes: np.ndarray,
) -> np.ndarray:
    """Bit times of classic CAN frames with the stuff bits their actual content needs.

    ``payload`` is an (N, 8) uint8 matrix (bytes past ``n_bytes`` ignored). Frame layout
    (ISO 11898-1): SOF, identifier (11, or 11 + SRR + IDE + 18), RTR, IDE/r1, r0, DLC (4),
    data, CRC-15 -- all stuffed -- then :data:`TRAILER_BITS` unstuffed bits. The result lies
    between the unstuffed length and :func:`dbc.busload.worst_case_frame_bits`."""
    ids = np.asarray(frame_ids, dtype=np.uint64)
    ext = np.asarray(extended, dtype=bool)
    rtr = np.asarray(remote, dtype=bool)
    dlc_a = np.asarray(dlc, dtype=np.uint64) & 0xF
    nb = np.where(rtr, 0, np.asarray(n_bytes, dtype=np.int64))
    pay = np.asarray(payload, dtype=np.uint8).reshape(len(ids), 8)
    out = np.zeros(len(ids), dtype=np.int64)
    for is_ext in (False, True):
        for n in np.unique(nb[ext == is_ext]):
            sel = np.flatnonzero((ext == is_ext) & (nb == n))
            i, r, d = ids[sel], rtr[sel].astype(np.uint64), dlc_a[sel]
            if is_ext:
                head = (
                    ((i >> np.uint64(18)) << np.uint64(27))
                    | np.uint64(0b11 << 25)
                    | ((i & np.uint64(0x3FFFF)) << np.uint64(7))
                    | (r << np.uint64(6))
                    | d
                )
                h_bits = 39
            else:
                head = ((i & np.uint64(0x7FF)) << np.uint64(7)) | (r << np.uint64(6)) | d
                h_bits = 19
            shifts = np.arange(h_bits - 1, -1, -1, dtype=np.uint64)
            header = ((head[:, None] >> shifts) & np.uint64(1)).astype(np.uint8)
            data_bits = np.unpackbits(pay[sel, : int(n)], axis=1)
            body = np.concatenate([header, data_bits], axis=1)
            crc = _crc15(body)
            crc_bits = ((crc[:, None] >> np.arange(14, -1, -1, dtype=np.uint16)) & 1).astype(
                np.uint8
            )
            stuffed = np.concatenate([body, crc_bits], axis=1)
            out[sel] = stuffed.shape[1] + _stuff_bits(stuffed) + TRAILER_BITS
    return out


def frame_bits_worst_case(extended: np.ndarray, n_bytes: np.ndarray) -> np.ndarray:
    """Vectorised :func:`dbc.busload.worst_case_frame_bits`."""
    g = np.where(np.asarray(extended, dtype=bool), 54, 34)
    s = g + 8 * np.asarray(n_bytes, dtype=np.int64)
    return s + TRAILER_BITS + (s - 1) // 4


@dataclass(frozen=True)
class LoadRow:
    name: str
    frames_per_s: float
    bits_per_s: float
    load: float


def bus_load(database: CanDatabase, bitrate_bps: int = BITRATE_BPS) -> tuple[float, list[LoadRow]]:
    """Total worst-case load (fraction of the bit rate) and a row per periodic message."""
    rows = []
    for spec in database.specs.values():
        if spec.cycle_time_s <= 0:
            continue
        fps = spec.frames_per_cycle / spec.cycle_time_s
        bps = fps * worst_case_frame_bits(spec.length)
        rows.append(LoadRow(spec.name, fps, bps, bps / bitrate_bps))
    rows.sort(key=lambda r: -r.load)
    return sum(r.load for r in rows), rows


def main() -> None:
    total, rows = bus_load(CanDatabase())
    for r in rows:
        print(f"{r.name:<18} {r.frames_per_s:7.1f} frames/s {100 * r.load:6.2f} %")
    print(f"{'total':<18} {sum(r.frames_per_s for r in rows):7.1f} frames/s {100 * total:6.2f} %")


if __name__ == "__main__":
    main()
