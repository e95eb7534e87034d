"""Tactical layer: the driving-mode state machine of paper §4.1-4.2 (Figure 5).

Modes: lane keeping (default), adaptive following, and overtaking in three phases: lane change
(LC), lane keeping to pass (LKP) and returning back (RB). Inputs are the host's road pose and
speed and the radar objects converted to road coordinates; outputs are the mode, the target
lane, the lead vehicle and the desired time headway handed to the ACC, and whether the planner
must replan at once (a tactical event).

Criteria (thresholds in ``ecu/calib/data/ecu/ecu.yaml``, section ``tactical``):

* time headway ``h = gap / v_host``, gap bumper to bumper along the road;
* LANE_KEEP when no object is in the host lane within radar range or ``h > free_headway_s``
  (5 s, paper), left only when ``h < free_headway_s - headway_hysteresis_s``;
* FOLLOW when a lead is closer and a lane change is not possible: ``h < lane_change_headway_s``
  (2.5 s, paper) or the adjacent lane is not free. While following a lead slower than the
  desired speed with the adjacent lane free, the ACC targets ``prepare_headway_s`` (> 2.5 s) so
  that the host "slows down to increase the time headway" until the lane-change criterion holds
  (paper §5.4); otherwise it targets ``follow_headway_s`` (τd = 2.0 s, Table A1);
* LANE_CHANGE when a slower lead is within ``free_headway_s``, ``h ≥ lane_change_headway_s`` and
  the adjacent lane is free over the manoeuvre (objects there, projected over the lane-change
  duration, keep ``adjacent_gap_front_m`` ahead and ``adjacent_gap_rear_m`` behind);
* LANE_KEEP_PASS once the host is in the target lane; RETURN_BACK once it has passed the
  overtaken vehicle by ``pass_distance_m`` (D = 20 m, paper) and the original lane is free;
  LANE_KEEP once back in the original lane. A lane change whose target lane fills up is aborted
  (RETURN_BACK to the original lane).

Every transition has a minimum dwell time so modes do not chatter. Pure logic: no I/O, no clock
(the caller passes the ECU time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dbc.enums import TacticalState
from ecu.calib.ecu_config import TacticalParams


@dataclass(frozen=True)
class RoadObject:
    """An object in road coordinates: centre station/offset [m], speed along the road [m/s]."""

    track_id: int
    station_m: float
    offset_m: float
    speed_mps: float
    length_m: float
    """Assumed for a radar track (``objects.length_m`` of the ECU calibration)."""


@dataclass(frozen=True)
class HostState:
    station_m: float
    offset_m: float
    speed_mps: float
    length_m: float
    desired_speed_mps: float


@dataclass(frozen=True)
class LaneInfo:
    """What the tactical layer needs of the road's lanes."""

    count: int
    width_m: float

    def centre(self, lane: int) -> float:
        return (lane + 0.5) * self.width_m - 0.5 * self.count * self.width_m

    def lane_of(self, offset_m: float) -> int:
        idx = math.floor((offset_m + 0.5 * self.count * self.width_m) / self.width_m)
        return min(max(idx, 0), self.count - 1)


@dataclass(frozen=True)
class TacticalDecision:
    state: TacticalState
    target_lane: int
    original_lane: int
    lead: RoadObject | None
    headway_s: float
    desired_headway_s: float
    event: bool
    """True on the cycle of a transition: the planner must replan at once."""
    overtaken_id: int | None = None


@dataclass
class _Memory:
    state: TacticalState = TacticalState.LANE_KEEP
    since_s: float = -math.inf
    original_lane: int | None = None
    target_lane: int | None = None
    overtaken_id: int | None = None
    overtaken: RoadObject | None = None
    overtaken_seen_s: float = -math.inf


class TacticalLayer:
    """The mode state machine; call :meth:`step` once per control cycle."""

    def __init__(self, params: TacticalParams, lanes: LaneInfo) -> None:
        self.p = params
        self.lanes = lanes
        self._m = _Memory()
        self.overtaking_allowed = params.overtaking_enabled
        """Cleared by supervision in degraded mode (e.g. radar lost: no lane changes)."""

    @property
    def state(self) -> TacticalState:
        return self._m.state

    def reset(self) -> None:
        self._m = _Memory()

    # ------------------------------------------------------------------ helpers
    def _gap(self, host: HostState, obj: RoadObject) -> float:
        return obj.station_m - host.station_m - 0.5 * (obj.length_m + host.length_m)

    def _lead_in_lane(self, host: HostState, objects: list[RoadObject], lane: int):
        ahead = [
            o
            for o in objects
            if self.lanes.lane_of(o.offset_m) == lane
            and 0.0 < o.station_m - host.station_m
            and self._gap(host, o) <= self.p.radar_range_m
        ]
        return min(ahead, key=lambda o: o.station_m, default=None)

    def _headway(self, host: HostState, lead: RoadObject | None) -> float:
        if lead is None:
            return math.inf
        return max(self._gap(host, lead), 0.0) / max(host.speed_mps, self.p.headway_speed_floor_mps)

    def _lane_free(
        self,
        host: HostState,
        objects: list[RoadObject],
        lane: int,
        duration_s: float | None = None,
    ) -> bool:
        """No object in ``lane`` conflicts with the host over ``duration_s`` (default: a
        whole lane change), both projected at constant speed."""
        t = self.p.lane_change_duration_s if duration_s is None else duration_s
        for o in objects:
            if self.lanes.lane_of(o.offset_m) != lane and not self._straddles(o, lane):
                continue
            for tau in (0.0, 0.5 * t, t):
                rel = (o.station_m + o.speed_mps * tau) - (host.station_m + host.speed_mps * tau)
                half = 0.5 * (o.length_m + host.length_m)
                if -(self.p.adjacent_gap_rear_m + half) < rel < self.p.adjacent_gap_front_m + half:
                    return False
        return True

    def _straddles(self, o: RoadObject, lane: int) -> bool:
        return abs(o.offset_m - self.lanes.centre(lane)) < 0.5 * self.lanes.width_m + 0.5

    def _adjacent_lane(self, lane: int) -> int | None:
        if lane + 1 < self.lanes.count:
            return lane + 1  # overtake on the left
        return None

    def _in_lane(self, host: HostState, lane: int) -> bool:
        return abs(host.offset_m - self.lanes.centre(lane)) < self.p.in_lane_tolerance_m

    def _go(self, new: TacticalState, now_s: float) -> bool:
        if new == self._m.state:
            return False
        self._m.state = new
        self._m.since_s = now_s
        return True

    # ------------------------------------------------------------------ the state machine
    def step(self, now_s: float, host: HostState, objects: list[RoadObject]) -> TacticalDecision:
        m, p = self._m, self.p
        host_lane = self.lanes.lane_of(host.offset_m)
        if m.original_lane is None:
            m.original_lane = host_lane
            m.target_lane = host_lane
        dwell_ok = now_s - m.since_s >= p.min_dwell_s
        event = False
        lane_now = m.target_lane if m.target_lane is not None else host_lane
        lead = self._lead_in_lane(host, objects, lane_now)
        h = self._headway(host, lead)
        adj = self._adjacent_lane(m.original_lane)
        state = m.state

        if state in (TacticalState.LANE_KEEP, TacticalState.FOLLOW):
            slower = lead is not None and lead.speed_mps < (
                host.desired_speed_mps - p.overtake_speed_margin_mps
            )
            can_overtake = (
                self.overtaking_allowed
                and slower
                and adj is not None
                and self._lane_free(host, objects, adj)
            )
            if state == TacticalState.LANE_KEEP:
                # a close lead does not wait for the dwell time (only a far one does)
                urgent = h < p.lane_change_headway_s
                if (
                    lead is not None
                    and h < p.free_headway_s - p.headway_hysteresis_s
                    and (dwell_ok or urgent)
                ):
                    if can_overtake and h >= p.lane_change_headway_s:
                        event = self._go(TacticalState.LANE_CHANGE, now_s)
                    else:
                        event = self._go(TacticalState.FOLLOW, now_s)
            else:  # FOLLOW
                if (lead is None or h > p.free_headway_s) and dwell_ok:
                    event = self._go(TacticalState.LANE_KEEP, now_s)
                elif can_overtake and h >= p.lane_change_headway_s and dwell_ok:
                    event = self._go(TacticalState.LANE_CHANGE, now_s)
            if m.state == TacticalState.LANE_CHANGE:
                m.target_lane = adj
                m.overtaken_id = lead.track_id if lead else None
                m.overtaken = lead
                m.overtaken_seen_s = now_s
        elif state == TacticalState.LANE_CHANGE:
            assert m.target_lane is not None
            if not self.overtaking_allowed or not self._lane_free_for_merge(host, objects):
                m.target_lane = m.original_lane
                event = self._go(TacticalState.RETURN_BACK, now_s)  # abort
            elif self._in_lane(host, m.target_lane):
                event = self._go(TacticalState.LANE_KEEP_PASS, now_s)
        elif state == TacticalState.LANE_KEEP_PASS:
            passed = self._passed(now_s, host, objects)
            back_free = self._return_free(now_s, host, objects)
            if passed and back_free and dwell_ok:
                m.target_lane = m.original_lane
                event = self._go(TacticalState.RETURN_BACK, now_s)
        elif state == TacticalState.RETURN_BACK:
            assert m.original_lane is not None
            if self._in_lane(host, m.original_lane):
                m.target_lane = m.original_lane
                m.overtaken_id, m.overtaken, m.overtaken_seen_s = None, None, -math.inf
                back_lead = self._lead_in_lane(host, objects, m.original_lane)
                close = self._headway(host, back_lead) < p.free_headway_s
                event = self._go(TacticalState.FOLLOW if close else TacticalState.LANE_KEEP, now_s)

        # the lead that matters is the one in the lane the plan leads to
        lane_now = m.target_lane if m.target_lane is not None else host_lane
        lead = self._lead_in_lane(host, objects, lane_now)
        h = self._headway(host, lead)
        desired_h = p.follow_headway_s
        if m.state == TacticalState.FOLLOW and adj is not None and self.overtaking_allowed:
            slower = lead is not None and lead.speed_mps < (
                host.desired_speed_mps - p.overtake_speed_margin_mps
            )
            if slower and self._lane_free(host, objects, adj):
                desired_h = p.prepare_headway_s
        return TacticalDecision(
            state=m.state,
            target_lane=lane_now,
            original_lane=m.original_lane,
            lead=lead,
            headway_s=h,
            desired_headway_s=desired_h,
            event=event,
            overtaken_id=m.overtaken_id,
        )

    def _lane_free_for_merge(self, host: HostState, objects: list[RoadObject]) -> bool:
        """During a lane change: is the target lane still free (ignore the overtaken car)?"""
        assert self._m.target_lane is not None
        others = [o for o in objects if o.track_id != self._m.overtaken_id]
        # already under way: only the remaining half of the manoeuvre matters
        half = 0.5 * self.p.lane_change_duration_s
        return self._lane_free(host, others, self._m.target_lane, duration_s=half)

    def _overtaken_now(self, now_s: float, objects: list[RoadObject]) -> RoadObject | None:
        """The overtaken vehicle: as seen now, or (out of the forward radar's view once the
        host is alongside) predicted at constant speed from where it was last seen."""
        m = self._m
        ov = next((o for o in objects if o.track_id == m.overtaken_id), None)
        if ov is not None:
            m.overtaken, m.overtaken_seen_s = ov, now_s
            return ov
        last = m.overtaken
        if last is None:
            return None
        dt = max(now_s - m.overtaken_seen_s, 0.0) if math.isfinite(m.overtaken_seen_s) else 0.0
        return RoadObject(
            last.track_id, last.station_m + last.speed_mps * dt, last.offset_m,
            last.speed_mps, last.length_m,
        )  # fmt: skip

    def _passed(self, now_s: float, host: HostState, objects: list[RoadObject]) -> bool:
        ov = self._overtaken_now(now_s, objects)
        if ov is None:
            return True
        host_rear = host.station_m - 0.5 * host.length_m
        obj_front = ov.station_m + 0.5 * ov.length_m
        return host_rear - obj_front >= self.p.pass_distance_m

    def _return_free(self, now_s: float, host: HostState, objects: list[RoadObject]) -> bool:
        m = self._m
        assert m.original_lane is not None
        others = [o for o in objects if o.track_id != m.overtaken_id]
        if not self._lane_free(host, others, m.original_lane):
            return False
        ov = self._overtaken_now(now_s, objects)
        if ov is None:
            return True
        # the overtaken car must stay behind us with margin while we merge back
        t = self.p.lane_change_duration_s
        rel_end = (host.station_m + host.speed_mps * t) - (ov.station_m + ov.speed_mps * t)
        return rel_end - 0.5 * (host.length_m + ov.length_m) >= self.p.pass_distance_m * 0.5
