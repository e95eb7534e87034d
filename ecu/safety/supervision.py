"""Input supervision and the controller state machine (DESIGN.md §7, §9; openpilot-style).

Per consumed message a :class:`MessageMonitor` tracks freshness against its DBC cycle time and
the codec's rejections (CRC, counter, length, range). A message becomes invalid after
``errors_to_invalid`` rejections within ``error_window_s`` or when no good frame arrived for
``timeout_factor`` cycle times, and recovers only after ``good_frames_to_recover`` good frames in
a row. Each invalid message raises its configured event:

* ``degrade``: DEGRADED (e.g. radar lost: no lane changes, cautious speed);
* ``soft_disable``: SAFE_STOP (stay in lane, decelerate smoothly to standstill);
* ``immediate_disable``: FAULT (commands disabled at once; the vehicle's gateway takes over).

While any required message is invalid the ECU does not engage (no-entry). Execution events
(QP failures, deadline misses, planner failures, spoofed command IDs, EPS fault) come from the
loop. Pure logic: the loop passes the ECU time.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import IntEnum

from dbc.enums import ControllerState, FaultCode
from ecu.calib.ecu_config import Reaction, SupervisionParams


class EventType(IntEnum):
    """Typed events, by severity."""

    NONE = 0
    NO_ENTRY = 1
    DEGRADE = 2
    SOFT_DISABLE = 3
    IMMEDIATE_DISABLE = 4


_REACTION_EVENT = {
    "degrade": EventType.DEGRADE,
    "soft_disable": EventType.SOFT_DISABLE,
    "immediate_disable": EventType.IMMEDIATE_DISABLE,
    "monitor": EventType.NONE,
}


_SPECIFIC_FAULTS = (FaultCode.LOC_IMPLAUSIBLE,)
"""A message's rejection cause reported as it is (not as the message's loss code), also when
the rejections make it time out: its frames arrive, they cannot be true."""


class MessageMonitor:
    """Validity of one consumed message."""

    def __init__(self, name: str, cycle_time_s: float, reaction: Reaction, p: SupervisionParams):
        self.name = name
        self.reaction = reaction
        self.timeout_s = max(p.timeout_factor * cycle_time_s, 3 * cycle_time_s)
        self._p = p
        self.valid = False
        self.last_good_s = -math.inf
        self.good_run = 0
        self._errors: deque[float] = deque()
        self.timeouts = 0
        self.last_error = FaultCode.NONE
        self._timed_out = False

    def good(self, now_s: float) -> None:
        self.last_good_s = now_s
        self.good_run += 1
        self._timed_out = False
        if not self.valid and self.good_run >= self._p.good_frames_to_recover:
            self.valid = True

    def error(self, now_s: float, code: FaultCode) -> None:
        self.good_run = 0
        self.last_error = code
        self._errors.append(now_s)
        self._trim(now_s)
        if len(self._errors) >= self._p.errors_to_invalid:
            self.valid = False

    def _trim(self, now_s: float) -> None:
        while self._errors and now_s - self._errors[0] > self._p.error_window_s:
            self._errors.popleft()

    def excuse(self, gap_s: float) -> None:
        """The ECU itself was not running for ``gap_s`` (a stall: missed cycles): that time
        does not count against the message's freshness. A message that really stopped during
        the stall is then detected at most ``gap_s`` later."""
        if math.isfinite(self.last_good_s):
            self.last_good_s += gap_s

    def check(self, now_s: float) -> None:
        """Freshness check, once per cycle."""
        self._trim(now_s)
        if now_s - self.last_good_s > self.timeout_s:
            if not self._timed_out and self.last_good_s > -math.inf:
                self.timeouts += 1
            if not self._timed_out:
                self._timed_out = True
                if not (self._errors and self.last_error in _SPECIFIC_FAULTS):
                    self.last_error = FaultCode.INPUT_TIMEOUT
            self.valid = False
            self.good_run = 0


@dataclass(frozen=True)
class SupervisionStatus:
    state: ControllerState
    event: EventType
    fault: FaultCode
    invalid: tuple[str, ...]
    state_changed: bool


_MESSAGE_FAULT = {"RADAR": FaultCode.RADAR_LOST, "LOC": FaultCode.LOC_LOST}


class Supervisor:
    """Message monitors + execution events -> controller state."""

    def __init__(self, params: SupervisionParams, cycle_times_s: dict[str, float]) -> None:
        self.p = params
        unknown = set(params.messages) - set(cycle_times_s)
        if unknown:
            raise ValueError(f"supervised messages not consumed: {', '.join(sorted(unknown))}")
        self.monitors = {
            name: MessageMonitor(name, cycle_times_s[name], reaction, params)
            for name, reaction in params.messages.items()
        }
        self.state = ControllerState.OFF
        self.fault = FaultCode.NONE
        self._valid_since = math.inf
        self._clear_since = math.inf
        self._latched: FaultCode | None = None
        self.qp_fallback_run = 0
        self.deadline_miss_run = 0
        self.planner_failure_run = 0
        self.engage_requested = True

    # ------------------------------------------------------------------ inputs
    def frame_ok(self, name: str, now_s: float) -> None:
        mon = self.monitors.get(name)
        if mon is not None:
            mon.good(now_s)

    def frame_rejected(self, name: str, now_s: float, code: FaultCode) -> None:
        mon = self.monitors.get(name)
        if mon is not None:
            mon.error(now_s, code)

    def excuse_stall(self, gap_s: float) -> None:
        """The ECU's own stall of ``gap_s`` (skipped cycles) is not an input timeout."""
        for mon in self.monitors.values():
            mon.excuse(gap_s)

    def immediate_fault(self, code: FaultCode) -> None:
        """An execution fault that disables at once (spoofing, EPS fault, ...); latched."""
        self._latched = code

    def execution(self, *, qp_fallback: bool, deadline_miss: bool, planner_failed: bool) -> None:
        self.qp_fallback_run = self.qp_fallback_run + 1 if qp_fallback else 0
        self.deadline_miss_run = self.deadline_miss_run + 1 if deadline_miss else 0
        self.planner_failure_run = self.planner_failure_run + 1 if planner_failed else 0

    # ------------------------------------------------------------------ evaluation
    def _worst(self) -> tuple[EventType, FaultCode, tuple[str, ...]]:
        event, fault, invalid = EventType.NONE, FaultCode.NONE, []
        for mon in self.monitors.values():
            if mon.valid:
                continue
            invalid.append(mon.name)
            ev = _REACTION_EVENT[mon.reaction]
            code = next((c for k, c in _MESSAGE_FAULT.items() if mon.name.startswith(k)), None)
            if mon.last_error in _SPECIFIC_FAULTS:
                code = mon.last_error
            code = code or mon.last_error or FaultCode.INPUT_TIMEOUT
            if ev > event:
                event, fault = ev, code
        p = self.p
        for run, limit, code in (
            (self.qp_fallback_run, p.qp_fallback_cycles_to_soft_disable, FaultCode.QP_FAILED),
            (self.deadline_miss_run, p.deadline_misses_to_soft_disable, FaultCode.DEADLINE_OVERRUN),
            (
                self.planner_failure_run,
                p.planner_failures_to_soft_disable,
                FaultCode.PLANNER_FAILED,
            ),
        ):
            if run >= limit and EventType.SOFT_DISABLE > event:
                event, fault = EventType.SOFT_DISABLE, code
        if self._latched is not None:
            event, fault = EventType.IMMEDIATE_DISABLE, self._latched
        return event, fault, tuple(invalid)

    def update(self, now_s: float, standstill: bool) -> SupervisionStatus:
        """Once per cycle, after all frames of the cycle were reported."""
        for mon in self.monitors.values():
            mon.check(now_s)
        event, fault, invalid = self._worst()
        old = self.state
        st = self.state
        if event == EventType.NONE:
            self._valid_since = min(self._valid_since, now_s)
            self._clear_since = min(self._clear_since, now_s)
        else:
            self._valid_since = math.inf
            if event >= EventType.SOFT_DISABLE:
                self._clear_since = math.inf
        if st == ControllerState.OFF:
            # not engaged: missing or bad inputs only prevent engagement (no-entry)
            if self._latched is not None:
                st = ControllerState.FAULT
            elif (
                self.engage_requested
                and event == EventType.NONE
                and now_s - self._valid_since >= self.p.engage_after_valid_s
            ):
                st = ControllerState.ACTIVE
        elif st == ControllerState.FAULT:
            pass  # latched until restart
        elif event == EventType.IMMEDIATE_DISABLE:
            st = ControllerState.FAULT
        elif event == EventType.SOFT_DISABLE:
            st = ControllerState.SAFE_STOP
        elif st == ControllerState.SAFE_STOP:
            if now_s - self._clear_since >= self.p.resume_after_s and not standstill:
                degraded = event == EventType.DEGRADE
                st = ControllerState.DEGRADED if degraded else ControllerState.ACTIVE
        elif event == EventType.DEGRADE:
            st = ControllerState.DEGRADED
        else:
            st = ControllerState.ACTIVE
        self.state = st
        if st == ControllerState.OFF and invalid:
            event = EventType.NO_ENTRY
        self.fault = fault
        return SupervisionStatus(st, event, fault, invalid, st != old)
