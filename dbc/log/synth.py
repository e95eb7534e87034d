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
