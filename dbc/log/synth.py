"""Synthetic candump logs of the DBC's periodic traffic (tests, benchmarks)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from dbc.bus.logger import format_candump_line
from dbc.codec import CanDatabase, FramePacker


def synthetic_log(
    database: CanDatabase,
    duration_s: float,
    *,
    iface: str = "vcan0",
    t0_s: float = 1_700_000_000.0,
    jitter_s: float = 0.0,
    seed: int = 0,
    names: Iterable[str] | None = None,
) -> Iterator[str]:
    """candump -l lines of every periodic DBC message (or ``names``) at its cycle time.

    Frames are valid (CRC and counters in sequence; multiplexed messages send their
    ``FramesPerCycle`` slots 1 us apart each cycle). Each cycle's frames get an independent
    uniform delay in ``[0, jitter_s]`` (below every cycle time); lines are in time order.
    The payloads of a message repeat every 16 frames (one per counter value): fast to make."""
    packer = FramePacker(database)
    rng = np.random.default_rng(seed)
    specs = [database.specs[n] for n in names] if names is not None else database.specs.values()
    times: list[np.ndarray] = []
    which: list[np.ndarray] = []
    pools: list[list[str]] = []
    for spec in specs:
        if spec.cycle_time_s <= 0:
            continue
        k = spec.frames_per_cycle
        msgs = []
        for i in range(16):
            values = {spec.multiplexer: i % k} if spec.multiplexer else {}
            msgs.append(packer.encode(spec.name, values))
        pools.append([format_candump_line(0.0, iface, m).split(" ", 1)[1] for m in msgs])
        cycle_us = round(spec.cycle_time_s * 1e6)
        n_cycles = int(duration_s * 1e6 // cycle_us)
        t = (np.arange(n_cycles, dtype=np.int64)[:, None] * cycle_us + np.arange(k)).ravel()
        if jitter_s > 0:
            jitter_us = round(jitter_s * 1e6)
            if jitter_us + k >= cycle_us:
                raise ValueError(f"jitter {jitter_s} s is not below the cycle of {spec.name}")
            t = t + np.repeat(rng.integers(0, jitter_us + 1, size=n_cycles), k)  # per burst
        times.append(t)
        which.append(np.full(t.size, len(pools) - 1, dtype=np.int64))
    if not times:
        return
    t_all = np.concatenate(times)
    w_all = np.concatenate(which)
    seq = np.concatenate([np.arange(t.size) for t in times])
    order = np.lexsort((seq, w_all, t_all))
    base_us = round(t0_s * 1e6)
    for t, w, i in zip(
        t_all[order].tolist(), w_all[order].tolist(), seq[order].tolist(), strict=True
    ):
        us = base_us + t
        yield f"({us // 1_000_000:010d}.{us % 1_000_000:06d}) {pools[w][i % 16]}"


def damaged_log(
    database: CanDatabase, duration_s: float, *, seed: int = 0, rate: float = 0.05
) -> Iterator[str]:
    """:func:`synthetic_log` with about ``rate`` of its lines damaged as a hostile bus or a
    careless user would: bad lines (garbage, truncated, bad hex, non-ASCII), CAN FD, remote
    and error frames, unknown standard and extended IDs, bad CRCs, repeated and dropped
    frames (counter errors), random payloads with a valid CRC (range and multiplexer
    errors), wrong lengths, ``_D`` DLCs, ``.``-separated data, direction flags, a second
    interface and a time stamp of another width. For tests and benchmarks of the log tools."""
    from dbc.codec import e2e_crc

    rng = np.random.default_rng(seed)
    ids = sorted(database.by_id)
    for line in synthetic_log(database, duration_s, jitter_s=0.001, seed=seed):
        if rng.random() >= rate:
            yield line
            continue
        ts, iface, frame = line.split(" ")
        ident, _, body = frame.partition("#")
        kind = int(rng.integers(0, 20))
        payload = bytearray(bytes.fromhex(body))
        if kind == 0:
            yield ts + " " + iface + " garbage#" + body
        elif kind == 1:
            yield line[: int(rng.integers(1, len(line)))]
        elif kind == 2:
            yield ts + " " + iface + " " + ident + "##" + str(int(rng.integers(0, 4)))
            yield from ()
        elif kind == 3:
            yield f"{ts} {iface} {ident}#R"
        elif kind == 4:
            yield f"{ts} {iface} 20000004#0000000000000000"
        elif kind == 5:
            unknown = int(rng.integers(0, 0x800))
            if unknown not in database.by_id:
                yield f"{ts} {iface} {unknown:03X}#{body}"
        elif kind == 6:
            yield f"{ts} {iface} {int(rng.integers(0, 1 << 29)):08X}#{body}"
        elif kind == 7:
            payload[0] ^= 1 << int(rng.integers(0, 8))
            yield f"{ts} {iface} {ident}#{payload.hex().upper()}"
        elif kind == 8:
            yield line
            yield line  # the same counter twice
        elif kind == 9:
            continue  # a dropped frame: the next one skips a counter value
        elif kind in (10, 11):
            fid = int(ident, 16)
            spec = database.by_id.get(fid) or database.by_id[ids[0]]
            payload = bytearray(rng.integers(0, 256, size=8, dtype=np.uint8).tobytes())
            payload[0] = e2e_crc(payload, spec.data_id)
            yield f"{ts} {iface} {spec.frame_id:03X}#{payload.hex().upper()}"
        elif kind == 12:
            yield f"{ts} {iface} {ident}#{body[: 2 * int(rng.integers(0, 8))]}"
        elif kind == 13:
            yield f"{ts} {iface} {ident}#{body}_{int(rng.integers(9, 16)):X}"
        elif kind == 14:
            yield f"{ts} {iface} {ident}#" + ".".join(body[i : i + 2] for i in range(0, 16, 2))
        elif kind == 15:
            yield f"{line} {'RT'[int(rng.integers(0, 2))]}"
        elif kind == 16:
            yield f"{ts} vcan1 {frame}"
        elif kind == 17:
            yield f"({ts[1:-1].lstrip('0') or '0'}) {iface} {frame}"  # fewer digits
        elif kind == 18:
            yield f"{ts} {iface} {ident}##1{body}{'00' * 4}"
        else:
            yield line.replace("#", "#\xe9", 1) if rng.random() < 0.5 else ""
