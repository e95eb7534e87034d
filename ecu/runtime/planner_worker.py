"""The planner worker: runs a :class:`ecu.planning.planner.Planner` away from the 20 ms control
task (DESIGN.md §4 "Rates").

``submit`` never blocks (at most one request is in flight; a newer request replaces a pending
one), ``latest`` returns the newest finished plan without waiting. The default worker is a
separate process: OSQP's Python binding holds the GIL while it solves (measured in
benchmarks/bench_planning.py), so a planning thread would stall the control thread for a whole
solve. ``deterministic=True`` is the lockstep mode: every request is planned in order and a new
plan becomes visible only through ``latest(wait=True)``, which blocks until the plan of the last
submitted request is ready; the loop submits at step k and waits at step k + m, so runs are
reproducible whatever the machine's speed. It implements the core's
:class:`ecu.core.PlanningPort`.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import threading
import time
import traceback
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from ecu.planning.plan import Plan
from ecu.planning.planner import Planner, PlannerSetup, PlanningRequest

__all__ = ["PlannerWorker", "WorkerStats"]


@dataclass
class WorkerStats:
    submitted: int = 0
    planned: int = 0
    replaced: int = 0
    errors: int = 0
    last_error: str = ""
    fallbacks: int = 0
    max_compute_s: float = 0.0
    compute_times_s: list[float] = field(default_factory=list)


def _run_one(planner: Planner, seq: int, request: PlanningRequest) -> tuple:
    t0 = time.perf_counter()
    try:
        plan = planner.plan(request)
    except Exception:  # a bug must not kill the worker: report it, keep serving
        return ("error", seq, traceback.format_exc(), time.perf_counter() - t0)
    dt = time.perf_counter() - t0
    return ("plan", seq, replace(plan, solve_time_s=dt), dt)


def _process_main(conn: Any, setup: PlannerSetup) -> None:
    try:
        if setup.config.scheduling.worker_nice:
            os.nice(setup.config.scheduling.worker_nice)
        planner = setup.build()
    except Exception:
        conn.send(("dead", -1, traceback.format_exc(), 0.0))
        return
    conn.send(("ready", -1, None, 0.0))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        seq, request = msg
        conn.send(_run_one(planner, seq, request))


class _ThreadChannel:
    """Thread worker with the same message protocol as the process worker."""

    def __init__(self, setup: PlannerSetup) -> None:
        self._to: queue.Queue = queue.Queue()
        self._from: queue.Queue = queue.Queue()
        self._peeked: list[Any] = []
        self._thread = threading.Thread(target=self._main, args=(setup,), daemon=True)
        self._thread.start()

    def _main(self, setup: PlannerSetup) -> None:
        try:
            planner = setup.build()
        except Exception:
            self._from.put(("dead", -1, traceback.format_exc(), 0.0))
            return
        self._from.put(("ready", -1, None, 0.0))
        while True:
            msg = self._to.get()
            if msg is None:
                return
            seq, request = msg
            self._from.put(_run_one(planner, seq, request))

    def send(self, msg: Any) -> None:
        self._to.put(msg)

    def poll(self, timeout: float | None = 0.0) -> bool:
        if self._peeked:
            return True
        try:
            if timeout == 0.0:
                self._peeked.append(self._from.get_nowait())
            else:
                self._peeked.append(self._from.get(timeout=timeout))
        except queue.Empty:
            return False
        return True

    def recv(self) -> Any:
        if self._peeked:
            return self._peeked.pop(0)
        return self._from.get()

    def close(self, timeout: float) -> None:
        self._to.put(None)
        self._thread.join(timeout)

    def alive(self) -> bool:
        return self._thread.is_alive()


class _ProcessChannel:
    def __init__(self, setup: PlannerSetup) -> None:
        ctx = mp.get_context("spawn")  # no fork of a multi-threaded parent
        self._conn, child = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(target=_process_main, args=(child, setup), daemon=True)
        self._proc.start()
        child.close()

    def send(self, msg: Any) -> None:
        self._conn.send(msg)

    def poll(self, timeout: float | None = 0.0) -> bool:
        try:
            return self._conn.poll(timeout)
        except (EOFError, OSError):
            return False

    def recv(self) -> Any:
        return self._conn.recv()

    def close(self, timeout: float) -> None:
        try:
            self._conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout)
        self._conn.close()

    def alive(self) -> bool:
        return self._proc.is_alive()


class PlannerWorker:
    """Runs plans away from the control task. See the module docstring for the protocol."""

    def __init__(
        self,
        setup: PlannerSetup,
        *,
        mode: Literal["process", "thread", "inline"] | None = None,
        deterministic: bool = False,
        start_timeout_s: float | None = None,
    ) -> None:
        sched = setup.config.scheduling
        self.mode = mode or sched.worker
        self.deterministic = deterministic
        self.stats = WorkerStats()
        self._seq = 0
        self._in_flight: int | None = None
        self._pending: list[tuple[int, PlanningRequest]] = []
        self._latest: Plan | None = None
        self._latest_seq = -1
        self._unreleased: Plan | None = None
        self._unreleased_seq = -1
        self._error_seq = -1
        self._closed = False
        timeout = sched.start_timeout_s if start_timeout_s is None else start_timeout_s
        if self.mode == "inline":
            self._planner: Planner | None = setup.build()
            self._chan: Any = None
            return
        if self.mode not in ("process", "thread"):
            raise ValueError(f"unknown worker mode {self.mode!r}")
        self._planner = None
        self._chan = _ProcessChannel(setup) if self.mode == "process" else _ThreadChannel(setup)
        if not self._chan.poll(timeout):
            self._chan.close(1.0)
            raise RuntimeError(f"planner worker did not start within {timeout} s")
        kind, _, info, _ = self._chan.recv()
        if kind != "ready":
            self._chan.close(1.0)
            raise RuntimeError(f"planner worker failed to start:\n{info}")

    # ---- control-task side ---------------------------------------------------------------
    def submit(self, request: PlanningRequest) -> int:
        """Queue a request (never blocks); returns its sequence number."""
        if self._closed:
            raise RuntimeError("planner worker is closed")
        self._seq += 1
        seq = self._seq
        self.stats.submitted += 1
        if self._planner is not None:  # inline
            self._accept(_run_one(self._planner, seq, request))
            return seq
        self._collect()
        if self._in_flight is None:
            self._send(seq, request)
        elif self.deterministic:
            self._pending.append((seq, request))
        else:
            if self._pending:
                self.stats.replaced += 1
            self._pending = [(seq, request)]
        return seq

    def latest(self, *, wait: bool = False, timeout_s: float | None = None) -> Plan | None:
        """Newest finished plan (``None`` before the first).

        ``wait=True`` blocks until the plan of the most recently submitted request has
        arrived (or ``timeout_s`` passed: then the newest one so far is returned). In
        deterministic mode plans become visible only through ``wait=True``.
        """
        if self.mode != "inline":
            self._collect()
            if wait:
                deadline = None if timeout_s is None else time.monotonic() + timeout_s
                while self._latest_seq_any() < self._seq and self._chan.alive():
                    remaining = None if deadline is None else deadline - time.monotonic()
                    if remaining is not None and remaining <= 0:
                        break
                    if self._chan.poll(remaining if remaining is not None else 0.5):
                        self._collect()
        if self.deterministic:
            if wait and self._unreleased is not None:
                self._latest, self._latest_seq = self._unreleased, self._unreleased_seq
            return self._latest
        return self._latest

    @property
    def alive(self) -> bool:
        return self.mode == "inline" or (not self._closed and self._chan.alive())

    def close(self, timeout_s: float = 5.0) -> None:
        if self._closed:
            return
        self._closed = True
        if self._chan is not None:
            self._chan.close(timeout_s)

    def __enter__(self) -> PlannerWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- internals -----------------------------------------------------------------------
    def _latest_seq_any(self) -> int:
        """Sequence number of the newest answered request (a plan or an error)."""
        return max(self._latest_seq, self._unreleased_seq, self._error_seq)

    def _send(self, seq: int, request: PlanningRequest) -> None:
        self._in_flight = seq
        self._chan.send((seq, request))

    def _collect(self) -> None:
        while self._chan.poll(0.0):
            try:
                msg = self._chan.recv()
            except (EOFError, OSError):
                break
            self._accept(msg)
            if msg[1] == self._in_flight:
                self._in_flight = None
                if self._pending:
                    seq, req = self._pending.pop(0)
                    self._send(seq, req)

    def _accept(self, msg: tuple) -> None:
        kind, seq, payload, dt = msg
        if kind == "error":
            self.stats.errors += 1
            self.stats.last_error = payload
            self._error_seq = seq
            return
        if kind != "plan":
            return
        self.stats.planned += 1
        self.stats.max_compute_s = max(self.stats.max_compute_s, dt)
        if len(self.stats.compute_times_s) < 100_000:
            self.stats.compute_times_s.append(dt)
        if payload.fallback or payload.speed_fallback:
            self.stats.fallbacks += 1
        if self.deterministic and self.mode != "inline":
            self._unreleased, self._unreleased_seq = payload, seq
        else:
            self._latest, self._latest_seq = payload, seq
