"""Object tracking in road coordinates: detections of one or more sensors -> tracks with IDs.

Pure logic (no I/O, no clock: the caller passes the ECU time). The input is a list of
:class:`Detection` in road coordinates (station, offset, speed along the road), each tagged
with the sensor that made it, so that more sensors (the corner radars of the surround-sensing
issue) feed the same tracks. Each cycle :meth:`ObjectTracker.step`:

1. predicts every track to ``now_s`` (constant speed along the road, the estimated
   deceleration applied down to standstill; constant lateral speed);
2. associates the detections of new scans with the predicted tracks by gating (a rectangular
   gate in station and offset; global nearest neighbour, greedy on the normalised distance);
3. updates the associated tracks with an alpha-beta filter (station/speed/deceleration,
   offset/lateral speed), opens a tentative track for every unassociated detection, and
   confirms it after ``confirm_hits`` associated scans;
4. coasts unassociated tracks: up to ``coast_max_s`` when the object should have been seen
   (a dropout), without limit while the object is in the sensors' blind zone just ahead of
   the host (closer than the radar's minimum range, or outside its field of view at close
   range) and was last seen within the zone's depth - a close object never vanishes, a far
   one is not predicted into it. While unseen in that zone the object is assumed
   not to move away from the host (its predicted speed is at most the host's), and it cannot
   be predicted into the host (its rear stays at or ahead of the host's front bumper).

Only confirmed tracks are reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ecu.calib.ecu_config import SensorCoverage, TrackerParams


@dataclass(frozen=True)
class Detection:
    """One detected object of one sensor scan, in road coordinates (SI units)."""

    sensor_id: int
    """Which sensor (:class:`ecu.calib.ecu_config.SensorCoverage` ``sensor_id``)."""
    sensor_track_id: int
    """The sensor's own object id (a hint only; association is by gating)."""
    station_m: float
    """Centre of the assumed object footprint along the road."""
    offset_m: float
    speed_mps: float
    """Speed along the road (>= 0 for traffic in the host's direction)."""


@dataclass(frozen=True)
class HostPose:
    """What the tracker needs of the host: CoG station/offset, speed, the front bumper."""

    station_m: float
    offset_m: float
    speed_mps: float
    front_bumper_dx_m: float
    """Front bumper ahead of the CoG [m]."""
    width_m: float


@dataclass(frozen=True)
class Track:
    """A confirmed track (road coordinates, SI units)."""

    track_id: int
    station_m: float
    offset_m: float
    speed_mps: float
    accel_mps2: float
    """Estimated acceleration along the road (filtered)."""
    lateral_speed_mps: float
    """Estimated rate of change of the offset (positive to the left)."""
    length_m: float
    width_m: float
    age_s: float
    since_update_s: float
    """Time since the last associated detection (0: measured this cycle)."""
    in_blind_zone: bool
    """Unseen but in the blind zone ahead of the host (coasting without limit)."""


@dataclass
class _State:
    track_id: int
    s: float
    L: float
    v: float
    a: float
    vl: float
    t_update: float
    t_born: float
    hits: int
    confirmed: bool
    seen_gap_m: float = float("inf")
    """Gap to the host at the last detection: only a track seen entering the blind zone
    (within ``blind_zone_gap_m``) coasts there without limit."""
    blind: bool = False
    sensors: set[int] = field(default_factory=set)


class ObjectTracker:
    """Multi-object tracker (module docstring); call :meth:`step` once per control cycle."""

    def __init__(self, params: TrackerParams, length_m: float, width_m: float) -> None:
        self.p = params
        self.length_m = length_m
        self.width_m = width_m
        self._coverage: dict[int, SensorCoverage] = {c.sensor_id: c for c in params.sensors}
        self.reset()

    def reset(self) -> None:
        self._tracks: list[_State] = []
        self._next_id = 1
        self._t: float | None = None

    # ------------------------------------------------------------------ helpers
    def _new_id(self) -> int:
        used = {t.track_id for t in self._tracks}
        while True:
            tid = self._next_id
            self._next_id = 1 if tid >= 255 else tid + 1
            if tid not in used:
                return tid

    def gap_m(self, s_obj: float, host: HostPose) -> float:
        """Object rear to host front bumper along the road."""
        return s_obj - 0.5 * self.length_m - (host.station_m + host.front_bumper_dx_m)

    def _visible(self, s_obj: float, L_obj: float, host: HostPose) -> bool:
        """Would any sensor see an object there (the plant's front radar: the centre of the
        rear face within [min_range, range] and the field of view)?"""
        gap = self.gap_m(s_obj, host)
        dy = L_obj - host.offset_m
        for c in self._coverage.values():
            if c.min_range_m <= gap <= c.range_m and abs(dy) <= gap * math.tan(
                math.radians(c.half_fov_deg)
            ):
                return True
        return False

    def _in_blind_zone(self, s_obj: float, L_obj: float, host: HostPose) -> bool:
        """Close ahead of the host, overlapping it laterally, and seen by no sensor."""
        gap = self.gap_m(s_obj, host)
        overlap = abs(L_obj - host.offset_m) < 0.5 * (self.width_m + host.width_m) + (
            self.p.blind_zone_lateral_margin_m
        )
        return (
            overlap
            and -self.p.blind_zone_rear_m <= gap <= self.p.blind_zone_gap_m
            and not self._visible(s_obj, L_obj, host)
        )

    def _predict(self, tr: _State, dt: float, host: HostPose) -> None:
        if dt <= 0.0:
            return
        a = min(tr.a, 0.0) if tr.blind else tr.a
        v0 = tr.v
        if a < 0.0:
            tau = min(dt, max(v0, 0.0) / -a)  # a braking object stops, it does not reverse
            tr.s += v0 * tau + 0.5 * a * tau * tau
            tr.v = max(v0 + a * dt, 0.0)
        else:
            tr.s += v0 * dt + 0.5 * a * dt * dt
            tr.v = max(v0 + a * dt, 0.0)
        tr.L += tr.vl * dt
        if tr.blind:
            # unseen close ahead: assumed not to move away, and never inside the host
            tr.v = min(tr.v, max(host.speed_mps, 0.0))
            tr.vl = 0.0
            s_min = host.station_m + host.front_bumper_dx_m + 0.5 * self.length_m
            tr.s = max(tr.s, s_min)

    # ------------------------------------------------------------------ the step
    def step(
        self, now_s: float, host: HostPose, detections: list[Detection], *, new_scan: bool = True
    ) -> list[Track]:
        """One cycle at ECU time ``now_s``. ``new_scan`` False: the detections are the same
        scan as last cycle's (the radar sends every 50 ms, the ECU runs every 20 ms): the
        tracks are predicted, not updated."""
        p = self.p
        dt = 0.0 if self._t is None else max(now_s - self._t, 0.0)
        self._t = now_s
        for tr in self._tracks:
            self._predict(tr, dt, host)
        if new_scan:
            self._associate(now_s, detections, host)
        kept = []
        for tr in self._tracks:
            unseen = now_s - tr.t_update
            tr.blind = (
                unseen > 0.0
                and tr.seen_gap_m <= p.blind_zone_gap_m
                and self._in_blind_zone(tr.s, tr.L, host)
            )
            if tr.blind and tr.confirmed:
                kept.append(tr)
            elif unseen <= (p.coast_max_s if tr.confirmed else p.tentative_coast_max_s) + 1e-9:
                kept.append(tr)
        self._tracks = kept
        return [self._report(tr, now_s) for tr in self._tracks if tr.confirmed]

    def _associate(self, now_s: float, detections: list[Detection], host: HostPose) -> None:
        p = self.p
        pairs = []
        for i, tr in enumerate(self._tracks):
            for j, d in enumerate(detections):
                ds = abs(d.station_m - tr.s)
                dl = abs(d.offset_m - tr.L)
                gs = p.gate_station_m + p.gate_station_per_speed_s * abs(d.speed_mps - tr.v)
                if ds <= gs and dl <= p.gate_offset_m:
                    pairs.append(((ds / gs) ** 2 + (dl / p.gate_offset_m) ** 2, i, j))
        pairs.sort()
        used_t: set[int] = set()
        used_d: set[int] = set()
        for _, i, j in pairs:
            if i in used_t or j in used_d:
                continue
            used_t.add(i)
            used_d.add(j)
            self._update(self._tracks[i], detections[j], now_s)
            self._tracks[i].seen_gap_m = self.gap_m(detections[j].station_m, host)
        for j, d in enumerate(detections):
            if j not in used_d:
                self._tracks.append(
                    _State(
                        track_id=self._new_id(), s=d.station_m, L=d.offset_m, v=d.speed_mps,
                        a=0.0, vl=0.0, t_update=now_s, t_born=now_s, hits=1,
                        confirmed=p.confirm_hits <= 1, sensors={d.sensor_id},
                        seen_gap_m=self.gap_m(d.station_m, host),
                    )
                )  # fmt: skip

    def _update(self, tr: _State, d: Detection, now_s: float) -> None:
        """Alpha-beta update (the state is already predicted to ``now_s``)."""
        p = self.p
        dt = max(now_s - tr.t_update, 1e-3)
        rs = d.station_m - tr.s
        rl = d.offset_m - tr.L
        rv = d.speed_mps - tr.v
        tr.s += p.alpha_station * rs
        tr.v += p.alpha_speed * rv
        tr.a += p.beta_accel * rv / dt
        tr.a = min(max(tr.a, -p.accel_abs_max_mps2), p.accel_abs_max_mps2)
        tr.L += p.alpha_offset * rl
        tr.vl += p.beta_lateral * rl / dt
        tr.vl = min(max(tr.vl, -p.lateral_speed_abs_max_mps), p.lateral_speed_abs_max_mps)
        tr.t_update = now_s
        tr.hits += 1
        tr.sensors.add(d.sensor_id)
        if tr.hits >= p.confirm_hits:
            tr.confirmed = True

    def _report(self, tr: _State, now_s: float) -> Track:
        return Track(
            track_id=tr.track_id,
            station_m=tr.s,
            offset_m=tr.L,
            speed_mps=max(tr.v, 0.0),
            accel_mps2=tr.a,
            lateral_speed_mps=tr.vl,
            length_m=self.length_m,
            width_m=self.width_m,
            age_s=now_s - tr.t_born,
            since_update_s=now_s - tr.t_update,
            in_blind_zone=tr.blind,
        )
