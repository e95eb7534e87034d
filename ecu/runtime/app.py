"""The ECU process: the bus, the clock and the loops around the pure core (DESIGN.md §4).

Each cycle: drain the received frames (never waits; realtime), build the core's inputs
(:mod:`ecu.io.carstate`), run :meth:`ecu.core.EcuCore.step`, wait for the transmit phase
(realtime), put its outputs on the bus (:mod:`ecu.io.carcontroller`: the command frames, the
plan/debug and diagnostic frames, the status frame last) and write its log events.

Three modes (:class:`RunMode`): ``realtime`` (absolute 20 ms deadlines on the monotonic clock),
``lockstep`` (one cycle per ``SIM_Sync`` frame of the plant, on simulated time; the plan
requested at step k is waited for at step k + 1, so runs are reproducible) and ``replay``
(lockstep on a recorded log, :class:`ecu.runtime.replay.ReplayBus`, ending with the log).
"""

from __future__ import annotations

import faulthandler
import json
import resource
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import TextIO

import can

from dbc.codec import CanDatabase, FramePacker
from dbc.secoc import SecOcReceiver
from ecu.calib.ecu_config import EcuConfig
from ecu.calib.road import Road, load_road
from ecu.calib.vehicle import VehicleCalibration, load_vehicle
from ecu.core import CoreConfig, CycleOutputs, EcuCore, Event
from ecu.io import carcontroller, carstate
from ecu.io.carcontroller import Frame, LoopTiming
from ecu.io.rx import RxLayer, VerdictLog
from ecu.planning.planner import PlannerSetup
from ecu.runtime.config import Overrides, bus_timing, resolve_config
from ecu.runtime.loop import (
    CycleScheduler,
    CycleSlot,
    MonotonicClock,
    StealMeter,
    collect_in_slack,
    harden,
    rusage_delta,
    steal_delta_ms,
)
from ecu.runtime.planner_worker import PlannerWorker
from ecu.runtime.replay import ReplayBus
from ecu.safety.plausibility import InputPlausibility
from ecu.safety.supervision import FaultCode


class RunMode(Enum):
    REALTIME = "realtime"
    LOCKSTEP = "lockstep"
    REPLAY = "replay"
    """Lockstep on a :class:`ReplayBus`: the run ends when the log does."""


@dataclass
class LoopStats:
    """The runtime's own figures (the core's counters are :class:`ecu.core.CoreStats`)."""

    compute_s: float = 0.0
    qp_solve_s: float = 0.0
    deadline_misses: int = 0
    own_overruns: int = 0
    """Deadline misses with more CPU time than the budget: the ECU's own compute."""
    platform_stalls: int = 0
    """Deadline misses within the CPU budget: the process was not running in time."""
    cycles: int = 0


class EcuApp:
    def __init__(
        self,
        config: CoreConfig,
        vehicle: VehicleCalibration,
        road: Road,
        bus: can.BusABC,
        *,
        mode: RunMode,
        planner_mode: str | None = None,
        log: TextIO | None = None,
        timer: Callable[[], float] = time.perf_counter,
        err: TextIO | None = None,
        secoc_key: bytes | None = None,
    ) -> None:
        if (mode is RunMode.REPLAY) != isinstance(bus, ReplayBus):
            raise ValueError("replay mode runs on a ReplayBus, and a ReplayBus only replays")
        self.cfg = config
        self.mode = mode
        self.lockstep = mode is not RunMode.REALTIME
        self._replay = bus if isinstance(bus, ReplayBus) else None
        self.err = err if err is not None else sys.stderr
        """Where a caught exception's traceback goes (once per kind)."""
        self.timer = timer
        """Measures each cycle's compute time (injected in tests: no wall-clock thresholds)."""
        self._clock: MonotonicClock | None = None
        self._tx_at_s: float | None = None
        """Realtime: the monotonic time at which this cycle's frames are sent."""
        self.road = road
        self.bus = bus
        self.log = log if log is not None else sys.stdout
        self.db = CanDatabase()
        # SecOC (docs/secoc.md): the commands authenticated, the sync verified; without a key
        # (in-process tests of other layers) plain E2E; the ``ecu`` command requires one
        self.packer = FramePacker(self.db, secoc_key)
        self._tx_step = 0
        """The full SIM_Sync step of the frames sent last (the commands' freshness)."""
        self.stats = LoopStats()
        self._stop = False
        self._implausible_logged: set[str] = set()
        self._exception_kinds: set[tuple[str, str, str, int]] = set()
        self.plausibility = InputPlausibility(road, config.ecu.plausibility)
        self.verdicts = VerdictLog(config.ecu.supervision.messages)
        self.rx = RxLayer(
            bus, self.db, self.verdicts, plausibility=self._plausible,
            secoc=SecOcReceiver(self.db.db, secoc_key, config.ecu.secoc.window_steps)
            if secoc_key is not None else None,
        )  # fmt: skip
        self.planner = PlannerWorker(
            PlannerSetup(road.spec, config.planning, vehicle),
            deterministic=self.lockstep,
            mode=planner_mode,  # type: ignore[arg-type]  # checked by the worker (ValueError)
        )
        try:
            self.core = EcuCore(
                config, vehicle, road, self.planner, bus_timing(self.db), timer=timer
            )
        except BaseException:
            self.planner.close()
            raise

    # ------------------------------------------------------------------ logging
    def emit(self, event: str, **fields: object) -> None:
        rec = {"event": event, **fields}
        self.log.write(json.dumps(rec, default=str) + "\n")
        self.log.flush()

    def _emit_events(self, events: Iterable[Event]) -> None:
        for ev in events:
            self.emit(ev.name, **ev.fields)

    def stop(self) -> None:
        self._stop = True

    def _plausible(self, name: str, values: dict[str, float], now_s: float) -> FaultCode | None:
        """The receive layer's plausibility hook (:mod:`ecu.safety.plausibility`): the fault
        code of an implausible frame (its first per message logged with the reason), else
        None. A check that raises rejects the frame (never used) and is contained as any
        exception."""
        try:
            fault = self.plausibility.check(name, values, now_s)
        except Exception as exc:  # noqa: BLE001 - DESIGN.md §9: no frame may crash the loop
            self._contain(exc, now_s, f"plausibility check of {name}")
            return FaultCode.LOC_IMPLAUSIBLE if name.startswith("LOC") else FaultCode.INPUT_RANGE
        if fault is not None and name not in self._implausible_logged:
            self._implausible_logged.add(name)
            self.emit(
                "input_implausible",
                t=round(now_s, 3),
                message=name,
                fault=fault.name,
                reason=self.plausibility.last_reason,
            )
        return fault

    # ------------------------------------------------------------------ one cycle
    def cycle(self, now_s: float, step_echo: int, t_start: float, stall_s: float = 0.0) -> None:
        """One control cycle (:meth:`_cycle`). No exception leaves it (DESIGN.md §9: no frame,
        however valid its CRC, may crash or stall the 20 ms loop): one raised inside is
        counted (``ADAS_Diag.CycleExceptions``), logged (its traceback on stderr once per
        kind), and latches FAULT with INTERNAL_ERROR (the ECU's own state is unknown: its
        commands are disabled at once and the vehicle's gateway takes over); the cycle's
        command, diagnostic and status frames are still sent, and the loop goes on."""
        self._out: CycleOutputs | None = None
        self._tx_step = step_echo
        try:
            self._cycle(now_s, step_echo, t_start, stall_s)
        except Exception as exc:  # noqa: BLE001 - contained, counted and reported
            done = self._out
            self._emit_events(done.events if done is not None else self.core.take_events())
            self._contain(exc, now_s, "cycle")
            self._send_fault_frames(now_s, step_echo)

    def _cycle(self, now_s: float, step_echo: int, t_start: float, stall_s: float = 0.0) -> None:
        """rx -> core.step -> (transmit phase) -> tx -> log."""
        if not self.lockstep:
            self.rx.drain(now_s)
        inputs = carstate.cycle_inputs(
            step_echo, self.rx.latest, self.rx.radar_tracks,
            spoofed_frames=self.rx.spoofed_total, verdicts=self.verdicts.take(),
            stall_s=stall_s, cycle_start_s=t_start,
        )  # fmt: skip
        out = self._out = self.core.step(inputs, now_s)
        held_s = self._hold_for_tx_phase()
        self._send(carcontroller.cycle_frames(out, self.rx, self._timing()))
        t_now = self.timer()
        self.core.stats.stage_s["tx"] = t_now - out.stage_mark_s - held_s
        self.stats.compute_s = t_now - t_start - held_s
        self.stats.qp_solve_s = out.qp_solve_s
        self.stats.cycles += 1
        self._emit_events(out.events)

    def _timing(self) -> LoopTiming:
        """The runtime's figures for the frames (compute times 0 in lockstep: wall-clock
        figures would make lockstep logs differ run to run)."""
        st = self.stats
        if self.lockstep:
            return LoopTiming(deadline_misses=st.deadline_misses)
        return LoopTiming(st.compute_s, st.qp_solve_s, st.deadline_misses)

    def _send(self, frames: Iterable[Frame]) -> None:
        for name, values in frames:
            self.bus.send(self.packer.encode(name, values, step=self._tx_step))

    def _contain(self, exc: BaseException, now_s: float, where: str) -> None:
        """Count a caught exception, latch INTERNAL_ERROR, log it (traceback once per kind:
        where, type and the raising line). Never raises."""
        self.core.note_exception()
        try:
            frames = traceback.extract_tb(exc.__traceback__)
            last = frames[-1] if frames else None
            raised_at = (last.filename, last.lineno or 0) if last is not None else ("", 0)
            kind = (where, type(exc).__name__, *raised_at)
            if kind in self._exception_kinds:
                return
            self._exception_kinds.add(kind)
            self.err.write(
                f"ecu: exception in the {where} at t = {now_s:.3f} s: counted, FAULT "
                "(INTERNAL_ERROR); further ones of this kind are only counted\n"
                + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
            )
            self.err.flush()
            self.emit(
                "cycle_exception",
                t=round(now_s, 3),
                where=where,
                error=f"{type(exc).__name__}: {exc}",
                at=f"{kind[2]}:{kind[3]}",
                count=self.core.stats.cycle_exceptions,
            )
        except Exception:  # noqa: BLE001, S110 - a failing log must not end the loop either
            pass

    def _send_fault_frames(self, now_s: float, step_echo: int) -> None:
        """The frames of a cycle abandoned by an exception (:meth:`ecu.core.EcuCore.abandon`)."""
        self.stats.cycles += 1
        try:
            out = self.core.abandon(now_s, step_echo)
            self._send(carcontroller.cycle_frames(out, self.rx, self._timing()))
            self._emit_events(out.events)
        except Exception as exc:  # noqa: BLE001 - e.g. the bus refuses frames: counted, logged
            self._contain(exc, now_s, "fault frames")

    def _hold_for_tx_phase(self) -> float:
        """Realtime: wait until the cycle's transmit instant (``loop.tx_phase_s`` after its
        start) so that the command frames keep their 20 ms period however the compute time
        varies; work that ends later sends at once. Returns the seconds waited (not compute)."""
        if self._tx_at_s is None or self._clock is None:
            return 0.0
        if self._tx_at_s <= self._clock.now():
            return 0.0
        t0 = self.timer()
        self._clock.sleep_until(self._tx_at_s)
        return self.timer() - t0

    def send_disengage(self, fault: FaultCode = FaultCode.SHUTDOWN) -> None:
        """Final frames on shutdown: commands disabled, status says why."""
        self._send(
            carcontroller.disengage_frames(self.core.last_cmd[0], self._tx_step & 0xFF, fault)
        )

    # ------------------------------------------------------------------ realtime
    def run_realtime(self, duration_s: float | None = None) -> None:
        """Absolute 20 ms deadlines on the monotonic clock (:class:`CycleScheduler`)."""
        clock = MonotonicClock()
        sched = CycleScheduler(clock, self.cfg.ecu.loop.cycle_time_s)
        self._clock = clock
        steal = StealMeter()
        steal_before = steal.read()  # since the end of the previous cycle: sleep, wake, work
        while not self._stop:
            slot = sched.wait_next()
            now_s = slot.deadline_s - sched.t0
            steal_before = self._realtime_cycle(clock, sched, slot, steal, steal_before)
            if self.cfg.ecu.loop.gc_in_slack:
                collect_in_slack(clock, slot.deadline_s + sched.period_s)
            if duration_s is not None and now_s >= duration_s:
                break

    def _realtime_cycle(
        self,
        clock: MonotonicClock,
        sched: CycleScheduler,
        slot: CycleSlot,
        steal: StealMeter,
        steal_before: tuple[float, ...] | None,
    ) -> tuple[float, ...] | None:
        """One realtime cycle in its slot; a missed deadline is counted and classified.
        Returns the steal reading at its end."""
        loop = self.cfg.ecu.loop
        woke_s = clock.now()
        tx_phase_s, stall_trace_s = loop.tx_phase_s, loop.stall_trace_s
        self._tx_at_s = slot.deadline_s + tx_phase_s if tx_phase_s > 0 else None
        t_start = self.timer()
        now_s = slot.deadline_s - sched.t0
        if stall_trace_s is not None:
            faulthandler.dump_traceback_later(
                max(stall_trace_s - (clock.now() - slot.deadline_s), 1e-3)
            )
        ru_start = resource.getrusage(resource.RUSAGE_THREAD)
        stall_s = slot.skipped * sched.period_s  # the ECU's own gap is no input timeout
        self.cycle(now_s, self.rx.sync_step or 0, t_start, stall_s=stall_s)
        if stall_trace_s is not None:
            faulthandler.cancel_dump_traceback_later()
        missed = sched.finish(slot)
        steal_after = steal.read()
        if missed:
            self.stats.deadline_misses += 1
            ru = rusage_delta(ru_start, resource.getrusage(resource.RUSAGE_THREAD))
            self._classify_miss(
                now_s, slot.deadline_s, woke_s, clock.now(), ru,
                steal_delta_ms(steal_before, steal_after),
            )  # fmt: skip
        return steal_after

    def _classify_miss(
        self,
        now_s: float,
        slot_start: float,
        woke_s: float,
        end_s: float,
        rusage: dict[str, float],
        steal_ms: list[float],
    ) -> None:
        """A missed deadline is the ECU's own overrun when the cycle used more CPU time than
        its budget; otherwise the process was not running (woken late, descheduled): a
        platform stall. Both count in DeadlineMissCount; the log line says which and where
        the time went (stages, the thread's rusage, steal time per CPU).

        Only a hint: a virtual machine's guest charges the time its host did not run the CPU
        as CPU time of the running thread, and steal time need not show it. The bench's
        platform witnesses (hil_tests/platform_monitor.py, docs/timing.md) tell the two apart
        from outside."""
        cpu_ms = rusage["user_ms"] + rusage["sys_ms"]  # the loop thread's CPU time this cycle
        own = cpu_ms > self.cfg.ecu.loop.compute_budget_s * 1e3
        if own:
            self.stats.own_overruns += 1
        else:
            self.stats.platform_stalls += 1
        self.emit(
            "deadline_miss",
            t=round(now_s, 3),
            monotonic_s=round(slot_start, 4),
            cause="compute" if own else "platform_stall",
            woke_late_ms=round((woke_s - slot_start) * 1e3, 2),
            compute_ms=round(self.stats.compute_s * 1e3, 2),
            cpu_ms=round(cpu_ms, 2),
            cycle_ms=round((end_s - slot_start) * 1e3, 2),
            stages_ms={k: round(v * 1e3, 2) for k, v in self.core.stats.stage_s.items()},
            thread=rusage,
            steal_ms=steal_ms,
        )

    # ------------------------------------------------------------------ lockstep
    def run_lockstep(self, duration_s: float | None = None) -> None:
        """One cycle per SIM_Sync; time is the plant's simulated time."""
        last_step = -1
        waited_since = time.monotonic()
        period_s = self.cfg.ecu.loop.cycle_time_s
        while not self._stop:
            frame = self.bus.recv(timeout=0.2)
            if frame is None:
                if self._replay is not None and self._replay.exhausted:
                    break  # a replayed log has ended
                if time.monotonic() - waited_since > self.cfg.ecu.loop.lockstep_sync_timeout_s:
                    self.emit("sync_lost", last_step=last_step)
                    waited_since = time.monotonic()
                continue
            step = self._receive_lockstep(frame, (last_step + 1) * period_s)
            if step is None or step <= last_step:
                continue
            last_step = step
            waited_since = time.monotonic()
            now_s = step * period_s
            if self.core.awaiting_plan:
                # deterministic planning: the plan requested at step k-1 is used from step k on;
                # waiting for it is not compute time of this cycle
                self.core.collect_plan(wait=True)
            self.cycle(now_s, step, self.timer())
            if duration_s is not None and now_s >= duration_s:
                break

    def _receive_lockstep(self, frame: can.Message, sim_now_s: float) -> int | None:
        """Take one frame at the next step's time; returns the newest SIM_Sync step."""
        try:
            self.rx.handle(frame, sim_now_s)
        except Exception as exc:  # noqa: BLE001 - DESIGN.md §9: no frame may crash the loop
            self._contain(exc, sim_now_s, "receive path")
        return self.rx.sync_step

    # ------------------------------------------------------------------ the process
    def run(self, duration_s: float | None = None, ready_file: Path | None = None) -> None:
        self.core.warm_up()
        loop = self.cfg.ecu.loop
        rep = harden(
            sched_fifo_priority=loop.sched_fifo_priority,
            cpus=set(loop.cpus) or None,
            lock_memory=loop.lock_memory,
        )
        self.emit(
            "start",
            mode="lockstep" if self.lockstep else "realtime",
            road=self.road.name,
            controller=self.core.controller.config.controller,
            hardening=rep.as_dict(),
        )
        if ready_file is not None:
            ready_file.touch()
        try:
            if self.lockstep:
                self.run_lockstep(duration_s)
            else:
                self.run_realtime(duration_s)
        finally:
            self.send_disengage()
            self.planner.close()
            self._emit_stop()

    def _emit_stop(self) -> None:
        st, core = self.stats, self.core.stats
        self.emit(
            "stop",
            cycles=st.cycles,
            deadline_misses=st.deadline_misses,
            own_overruns=st.own_overruns,
            platform_stalls=st.platform_stalls,
            fallback_cycles=core.fallback_cycles,
            monitor_interventions=core.monitor_interventions,
            monitor_limits=carcontroller.monitor_limit_values(self.core.counters().monitor_limits),
            plans_adopted=core.plans_adopted,
            plan_reports=core.plan_reports,
            rejected={str(k): v for k, v in self.rx.reject_counts().items()},
            spoofed=self.rx.spoofed_total,
            implausible=dict(self.rx.implausible),
            cycle_exceptions=core.cycle_exceptions,
        )


def build_app(
    config: EcuConfig,
    vehicle_path: str,
    map_path: str,
    bus: can.BusABC,
    *,
    mode: RunMode,
    overrides: Overrides | None = None,
    planner_mode: str | None = None,
    log: TextIO | None = None,
    secoc_key: bytes | None = None,
) -> EcuApp:
    """The ECU process from its calibration files, the configuration resolved once."""
    vehicle = load_vehicle(vehicle_path)
    road = load_road(map_path)
    resolved = resolve_config(config, overrides, lockstep=mode is not RunMode.REALTIME)
    return EcuApp(
        resolved, vehicle, road, bus, mode=mode, planner_mode=planner_mode, log=log,
        secoc_key=secoc_key,
    )  # fmt: skip
