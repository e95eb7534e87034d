"""The 20 ms cycle: absolute deadlines on a monotonic clock, overrun handling, RT hardening.

Cycle k starts at ``t0 + k·T`` (never ``previous end + T``, so there is no drift). A cycle whose
work ends after the start of the next one is a deadline miss: the scheduler counts it and
resynchronises to the next slot in the future (the missed slots are skipped, never run in a
burst). The clock is injected, so that tests drive it deterministically.
"""

from __future__ import annotations

import gc
import math
import os
import resource
import time
from dataclasses import dataclass
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class MonotonicClock:
    """The OS monotonic clock; sleeps with a short spin at the end for accuracy."""

    def __init__(self, spin_s: float = 0.0003) -> None:
        self._spin_s = spin_s

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        while True:
            dt = t - time.monotonic()
            if dt <= 0:
                return
            if dt > self._spin_s:
                time.sleep(dt - self._spin_s)


@dataclass(frozen=True)
class CycleSlot:
    index: int
    """Cycle number since start (slots skipped after an overrun are not numbered twice)."""
    deadline_s: float
    """Nominal start of this cycle; its work must end before ``deadline_s + period``."""
    skipped: int
    """Slots skipped before this one (because the previous cycle overran)."""


class CycleScheduler:
    """Absolute-deadline scheduler.

    A slot whose start has already passed by more than ``max_late_fraction`` of a period when
    the previous cycle finally ends is skipped: the next cycle starts at the next slot in the
    future, so two cycles never start closer than ``(1 - max_late_fraction)`` periods apart.
    """

    def __init__(
        self,
        clock: Clock,
        period_s: float = 0.02,
        start_s: float | None = None,
        max_late_fraction: float = 0.5,
    ):
        if not period_s > 0:
            raise ValueError("period must be positive")
        if not 0 <= max_late_fraction < 1:
            raise ValueError("max_late_fraction must be in [0, 1)")
        self.clock = clock
        self.period_s = period_s
        self.max_late_s = max_late_fraction * period_s
        self.t0 = clock.now() if start_s is None else start_s
        self._k = 0
        self.deadline_misses = 0
        self.skipped_slots = 0
        self.cycles = 0

    def wait_next(self) -> CycleSlot:
        """Sleep until the start of the next cycle and return it."""
        k = self._k
        start = self.t0 + k * self.period_s
        skipped = 0
        now = self.clock.now()
        if now > start + self.max_late_s:
            # too late for this slot: resynchronise on the next slot in the future
            k_next = math.floor((now - self.t0) / self.period_s) + 1
            skipped = k_next - k
            k = k_next
            start = self.t0 + k * self.period_s
            self.skipped_slots += skipped
        self.clock.sleep_until(start)
        self._k = k + 1
        self.cycles += 1
        return CycleSlot(index=k, deadline_s=start, skipped=skipped)

    def finish(self, slot: CycleSlot) -> bool:
        """Call when the cycle's work is done; returns True (and counts) on a deadline miss."""
        late = self.clock.now() > slot.deadline_s + self.period_s
        if late:
            self.deadline_misses += 1
        return late


@dataclass(frozen=True)
class HardeningReport:
    gc_frozen: bool
    sched_fifo: str
    mlockall: str
    affinity: str

    def as_dict(self) -> dict[str, object]:
        return {
            "gc_frozen": self.gc_frozen,
            "sched_fifo": self.sched_fifo,
            "mlockall": self.mlockall,
            "affinity": self.affinity,
        }


def harden(
    *, sched_fifo_priority: int | None = None, cpus: set[int] | None = None, lock_memory: bool
) -> HardeningReport:
    """Real-time hardening where the OS allows it; reports what took effect.

    ``gc.freeze()`` moves everything allocated at start-up out of the collector's view, and
    automatic collection is switched off: the loop collects in its slack time instead
    (:func:`collect_in_slack`).
    """
    gc.collect()
    gc.freeze()
    gc.disable()
    fifo = "not requested"
    if sched_fifo_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(sched_fifo_priority))
            fifo = f"priority {sched_fifo_priority}"
        except (PermissionError, OSError) as exc:
            fifo = f"refused ({exc.strerror or exc})"
    mlock = "not requested"
    if lock_memory:
        mlock = _mlockall()
    aff = "not requested"
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
            aff = f"cpus {sorted(cpus)}"
        except OSError as exc:
            aff = f"refused ({exc.strerror or exc})"
    return HardeningReport(True, fifo, mlock, aff)


def _mlockall() -> str:
    import ctypes
    import ctypes.util

    libc_name = ctypes.util.find_library("c")
    if libc_name is None:
        return "unavailable (no libc)"
    libc = ctypes.CDLL(libc_name, use_errno=True)
    mcl_current, mcl_future = 1, 2
    if libc.mlockall(mcl_current | mcl_future) != 0:
        return f"refused ({os.strerror(ctypes.get_errno())})"
    return "locked"


def collect_in_slack(clock: Clock, deadline_s: float, min_slack_s: float = 0.005) -> bool:
    """Run a young-generation collection if at least ``min_slack_s`` remains before
    ``deadline_s``; returns whether it ran."""
    if deadline_s - clock.now() >= min_slack_s:
        gc.collect(0)
        return True
    return False


def rusage_delta(before: resource.struct_rusage, after: resource.struct_rusage) -> dict[str, float]:
    """What a thread spent between two ``getrusage(RUSAGE_THREAD)`` readings: user and system
    CPU time (ms), minor and major page faults, voluntary and involuntary context switches."""
    return {
        "user_ms": round((after.ru_utime - before.ru_utime) * 1e3, 2),
        "sys_ms": round((after.ru_stime - before.ru_stime) * 1e3, 2),
        "minflt": after.ru_minflt - before.ru_minflt,
        "majflt": after.ru_majflt - before.ru_majflt,
        "nvcsw": after.ru_nvcsw - before.ru_nvcsw,
        "nivcsw": after.ru_nivcsw - before.ru_nivcsw,
    }


class StealMeter:
    """Time the hypervisor did not run this VM's CPUs (``steal`` in ``/proc/stat``, per CPU).

    A guest charges such time to whichever thread was on the CPU, so a thread's CPU time alone
    cannot tell its own overrun from a paused virtual CPU; the steal counter can. Readings are
    seconds per CPU, in steps of one clock tick (10 ms); ``None`` where ``/proc/stat`` is not
    readable. One ``pread`` of a kept descriptor, ~3 us."""

    def __init__(self, path: str = "/proc/stat") -> None:
        self._tick_s = 1.0 / os.sysconf("SC_CLK_TCK")
        try:
            self._fd: int | None = os.open(path, os.O_RDONLY)
        except OSError:
            self._fd = None

    def read(self) -> tuple[float, ...] | None:
        if self._fd is None:
            return None
        try:
            text = os.pread(self._fd, 65536, 0)
        except OSError:
            return None
        steal = []
        for line in text.split(b"\n"):
            if line.startswith(b"cpu") and line[3:4].isdigit():
                fields = line.split()
                steal.append(int(fields[8]) * self._tick_s if len(fields) > 8 else 0.0)
            elif steal:
                break
        return tuple(steal)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def steal_delta_ms(
    before: tuple[float, ...] | None, after: tuple[float, ...] | None
) -> list[float]:
    """Steal time per CPU between two :meth:`StealMeter.read` readings, ms (empty if unknown)."""
    if before is None or after is None or len(before) != len(after):
        return []
    return [round((a - b) * 1e3, 1) for b, a in zip(before, after, strict=True)]
