"""The 20 ms scheduler, driven by an injected clock (no wall-clock thresholds)."""

from __future__ import annotations

import os
import time

import pytest

from ecu.runtime.loop import (
    CycleScheduler,
    StealMeter,
    collect_in_slack,
    harden,
    rusage_delta,
    steal_delta_ms,
)
from tests.conftest import FakeClock


def test_no_drift_over_10000_cycles():
    clock = FakeClock(5.0)
    sched = CycleScheduler(clock, 0.02)
    starts = []
    for k in range(10_000):
        slot = sched.wait_next()
        starts.append(clock.now())
        clock.work(0.003 + 0.012 * ((k * 7919) % 13) / 13)  # variable work, always in budget
        assert not sched.finish(slot)
    assert starts[-1] == pytest.approx(5.0 + 9999 * 0.02, abs=1e-9)
    for k, t in enumerate(starts):
        assert t == pytest.approx(5.0 + k * 0.02, abs=1e-9)
    assert sched.deadline_misses == 0 and sched.skipped_slots == 0


def test_overrun_is_counted_and_resynchronises_without_burst():
    clock = FakeClock(0.0)
    sched = CycleScheduler(clock, 0.02)
    slot = sched.wait_next()
    clock.work(0.005)
    sched.finish(slot)
    slot = sched.wait_next()  # cycle 1 at 0.02
    assert clock.now() == pytest.approx(0.02)
    clock.work(0.047)  # overruns: ends at 0.067, past slots 2 (0.04) and 3 (0.06)
    assert sched.finish(slot)
    slot = sched.wait_next()
    assert slot.index == 4 and slot.skipped == 2
    assert clock.now() == pytest.approx(0.08)  # the next slot in the future, not a burst
    clock.work(0.001)
    assert not sched.finish(slot)
    slot = sched.wait_next()
    assert slot.index == 5 and clock.now() == pytest.approx(0.10)
    assert sched.deadline_misses == 1 and sched.skipped_slots == 2


def test_slightly_late_cycle_starts_at_once_then_back_on_grid():
    clock = FakeClock(0.0)
    sched = CycleScheduler(clock, 0.02)
    slot = sched.wait_next()
    clock.work(0.0225)  # 2.5 ms into the next slot: start it now
    assert sched.finish(slot)
    slot = sched.wait_next()
    assert slot.index == 1 and slot.skipped == 0
    assert clock.now() == pytest.approx(0.0225)
    clock.work(0.002)
    sched.finish(slot)
    slot = sched.wait_next()
    assert clock.now() == pytest.approx(0.04)  # absolute grid: no drift from the late start


def test_cycle_starts_are_never_closer_than_half_a_period():
    clock = FakeClock(0.0)
    sched = CycleScheduler(clock, 0.02)
    starts = []
    works = [0.001, 0.029, 0.011, 0.001, 0.035, 0.0, 0.0195, 0.0205, 0.001] * 50
    for w in works:
        slot = sched.wait_next()
        starts.append(clock.now())
        clock.work(w)
        sched.finish(slot)
    gaps = [b - a for a, b in zip(starts, starts[1:], strict=False)]
    assert min(gaps) >= 0.01 - 1e-12


def test_bad_period_rejected():
    with pytest.raises(ValueError):
        CycleScheduler(FakeClock(), 0.0)


def test_hardening_reports_and_gc_in_slack():
    import gc

    try:
        rep = harden(sched_fifo_priority=None, cpus=None, lock_memory=False)
        assert rep.gc_frozen and not gc.isenabled()
        assert rep.sched_fifo == "not requested"
        clock = FakeClock(0.0)
        assert collect_in_slack(clock, deadline_s=0.02)
        assert not collect_in_slack(clock, deadline_s=0.001)
    finally:
        gc.unfreeze()
        gc.enable()


def test_thread_rusage_and_steal_readings():
    import resource

    a = resource.getrusage(resource.RUSAGE_THREAD)
    end = time.thread_time() + 0.02
    while time.thread_time() < end:
        pass
    d = rusage_delta(a, resource.getrusage(resource.RUSAGE_THREAD))
    assert d["user_ms"] + d["sys_ms"] >= 15.0 and d["majflt"] >= 0
    meter = StealMeter()
    r0, r1 = meter.read(), meter.read()
    if os.path.exists("/proc/stat"):
        assert r0 is not None and len(r0) == os.cpu_count()
        assert all(x >= 0 for x in steal_delta_ms(r0, r1))
    meter.close()
    assert meter.read() is None and steal_delta_ms(None, r1) == []
