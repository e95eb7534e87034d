"""The bench's simulated clock, as a log carries it: each frame's simulated send time.

In lockstep the plant sends a batch of frames every 10 ms of simulated time: at the start of
step k (t_k = 20 k ms) the frames due then, followed by ``SIM_Sync(k)`` that lets the ECU run
its cycle; the ECU's frames of step k; then, half-way through the step, the 10 ms messages due
at t_k + 10 ms. Before every batch the plant sends ``SIM_Clock`` with the batch's simulated
time, so that every frame of a log can be placed at the instant it was sent, the ECU's frames
at the time of the sync they answer:

* a frame after ``SIM_Clock(t)`` is at ``t`` plus 1 µs per frame before it in the batch (the
  order on the bus, which a logger must keep);
* ``SIM_Clock`` frames are E2E-checked like every frame: a forged or corrupted one is counted
  and ignored, it never moves the clock; given the bench's SecOC key, a ``SIM_Sync`` must also
  pass its MAC and freshness check (docs/secoc.md) before it can place a batch;
* a log of an older bench without ``SIM_Clock`` falls back to the lockstep ``SIM_Sync`` step
  (20 ms each), which places the start-of-step batch one step early.

Lockstep logs are written from the fixed epoch :data:`LOCKSTEP_EPOCH_S` (a realistic wall-clock
date, so that can-utils' ``log2asc`` and other tools that take a zero second for "no time yet"
read them right); realtime logs carry the wall clock.
"""

from __future__ import annotations

import can

from dbc.codec import CanDatabase, FrameParser
from dbc.secoc import SecOcReceiver

LOCKSTEP_EPOCH_S = 1_767_225_600
"""2026-01-01 00:00:00 UTC: simulated time 0 of every lockstep log (whole seconds, so a log's
stamps minus this epoch are the simulated times to the microsecond)."""
FRAME_SPACING_S = 1e-6
"""Spacing of consecutive frames within one batch on the simulated clock."""


class BenchClock:
    """Simulated send time of each frame, from the ``SIM_Clock`` (or, in old logs, the
    lockstep ``SIM_Sync``) frames seen so far; feed every frame in bus order."""

    def __init__(self, database: CanDatabase | None = None, key: bytes | None = None) -> None:
        db = database or CanDatabase()
        secoc = SecOcReceiver(db.db, key) if key is not None else None
        self._clock_id = db.specs["SIM_Clock"].frame_id
        self._sync_id = db.specs["SIM_Sync"].frame_id
        self._sync_step_s = db.specs["SIM_Sync"].cycle_time_s
        self.parser = FrameParser(db, accept=("SIM_Clock", "SIM_Sync"), secoc=secoc)
        self._batch_us = 0
        self._index = 0
        self._seen_clock = False

    @property
    def rejected(self) -> int:
        """Clock and sync frames that failed their E2E check (ignored)."""
        return int(sum(self.parser.rejected.values()))

    def stamp_us(self, msg: can.Message) -> int:
        """Simulated send time of ``msg`` in whole microseconds since simulated time 0."""
        fid = msg.arbitration_id
        if fid == self._clock_id or (fid == self._sync_id and not self._seen_clock):
            frame = self.parser.decode(msg)
            if frame is not None and frame.name == "SIM_Clock":
                self._seen_clock = True
                self._batch_us = round(frame.values["SimTime"] * 1e6)
                self._index = 0
            elif frame is not None and int(frame.values["Mode"]) == 1:
                # an older bench: the sync step, after the batch it closes
                self._batch_us = round(frame.values["Step"] * self._sync_step_s * 1e6)
                self._index = 0
        t = self._batch_us + self._index
        self._index += 1
        return t

    def stamp_s(self, msg: can.Message) -> float:
        """:meth:`stamp_us` in seconds."""
        return self.stamp_us(msg) * FRAME_SPACING_S
