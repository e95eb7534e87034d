"""Planning layer facade and its scheduling (DESIGN.md §4 "Rates").

- :class:`PlanningRequest`: everything one planning run needs (ECU time stamp, host road pose,
  manoeuvre, obstacles in road coordinates, speed caps / ACC profile). Immutable, picklable.
- :class:`Planner`: ``plan(request) -> Plan``, synchronous and pure numerically (no I/O, no
  clock): the path QP (:mod:`ecu.planning.path`), then the speed plan on the planned path
  (:mod:`ecu.planning.speed`). Its state is the solvers' warm start and the previous plan,
  from which a new plan is stitched when the host is on it (same curvature at the start, the
  previous plan's acceleration over the first interval), so the same sequence of requests
  gives the same plans and consecutive plans join without curvature or acceleration steps.
- :class:`PlannerSetup`: the picklable recipe of a :class:`Planner`.

The worker that runs a planner away from the 20 ms control task is
:class:`ecu.runtime.planner_worker.PlannerWorker` (a process, a thread or inline).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ecu.calib.planning_config import PlanningConfig, load_planning_config
from ecu.calib.road import MapSpec, Road, load_road
from ecu.calib.vehicle import VehicleCalibration, load_vehicle
from ecu.planning.course import CourseLookahead
from ecu.planning.lane_change import LaneChangeProfile
from ecu.planning.path import PathPlanner, PathResult, RoadObstacle, path_geometry
from ecu.planning.plan import Plan, PlanKind
from ecu.planning.speed import SpeedPlanner, SpeedResult

__all__ = [
    "ExternalSpeedProfile",
    "Planner",
    "PlannerSetup",
    "PlanningRequest",
    "RoadObstacle",
]


@dataclass(frozen=True)
class ExternalSpeedProfile:
    """A speed profile from outside the planner (the ACC MPC in following mode)."""

    station_m: np.ndarray
    speed_mps: np.ndarray

    def __post_init__(self) -> None:
        s = np.asarray(self.station_m, dtype=float)
        v = np.asarray(self.speed_mps, dtype=float)
        if s.ndim != 1 or s.shape != v.shape or s.size < 1:
            raise ValueError("external speed profile: station_m and speed_mps of equal length")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(v))) or np.any(v < 0):
            raise ValueError("external speed profile must be finite with speeds >= 0")
        if np.any(np.diff(s) <= 0):
            raise ValueError("external speed profile stations must increase")

    def at(self, station_m: np.ndarray) -> np.ndarray:
        """Speed at stations (held constant beyond the ends)."""
        return np.interp(station_m, self.station_m, self.speed_mps)


@dataclass(frozen=True)
class PlanningRequest:
    """Inputs of one planning run, sampled by the control task at ``stamp_s``.

    Host pose in road coordinates (the control task projects its localisation each cycle
    with ``Road.to_road`` and a hint): station, offset (positive left), heading relative to the
    road tangent, speed and acceleration. ``kind`` is the tactical manoeuvre; ``target_lane``
    the lane to keep (LANE_KEEP, FOLLOW, LANE_KEEP_PASS, STOP); ``lane_change`` the Table-1
    profile for LANE_CHANGE / RETURN_BACK (fixed at the start of the manoeuvre).
    ``speed_cap_mps`` is the scenario's maximum speed; ``external_speed`` the ACC profile used
    as the speed plan in FOLLOW mode; ``lateral_accel_max_mps2`` overrides the calibration's
    lateral acceleration limit (scenario).
    """

    stamp_s: float
    station_m: float
    offset_m: float
    speed_mps: float
    heading_rel_rad: float = 0.0
    accel_mps2: float = 0.0
    kind: PlanKind = PlanKind.LANE_KEEP
    target_lane: int = 0
    lane_change: LaneChangeProfile | None = None
    obstacles: tuple[RoadObstacle, ...] = ()
    speed_cap_mps: float = math.inf
    external_speed: ExternalSpeedProfile | None = None
    lateral_accel_max_mps2: float | None = None
    lateral_jerk_max_mps3: float | None = None
    """The lateral jerk the speed plan keeps (``v^3 |dkappa/ds|``, ISO 11270; the run's
    :class:`ecu.calib.limits.Limits`); None: no lateral-jerk bound."""
    lead_gap_m: float = math.nan
    path_curvature_1pm: float | None = None
    """Curvature the new path must start with; None: stitched from the previous plan."""
    path_planning: bool = True
    """False (paper Test 2 baselines): no path QP; the plan is the raw reference (the map's
    reference course where it applies, else the target lane's centre) and the speed plan uses
    the road's curvature only (see :meth:`Planner.plan`)."""

    def __post_init__(self) -> None:
        for name in (
            "stamp_s",
            "station_m",
            "offset_m",
            "speed_mps",
            "heading_rel_rad",
            "accel_mps2",
        ):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"PlanningRequest.{name} must be finite, got {v!r}")
        if self.speed_mps < 0:
            raise ValueError("PlanningRequest.speed_mps must be >= 0")
        if math.isnan(self.speed_cap_mps) or self.speed_cap_mps < 0:
            raise ValueError("PlanningRequest.speed_cap_mps must be >= 0")
        if self.kind in (PlanKind.LANE_CHANGE, PlanKind.RETURN_BACK) and self.lane_change is None:
            raise ValueError(f"a {self.kind.name} request needs its lane_change profile")
        if self.lateral_accel_max_mps2 is not None and not self.lateral_accel_max_mps2 > 0:
            raise ValueError("lateral_accel_max_mps2 must be > 0")
        if self.lateral_jerk_max_mps3 is not None and not self.lateral_jerk_max_mps3 > 0:
            raise ValueError("lateral_jerk_max_mps3 must be > 0")


COURSE_APPROACH_M = 20.0
"""Length of lane before and after a reference course included in its path QP [m]."""


class Planner:
    """Path then speed planning for one request (synchronous)."""

    def __init__(self, road: Road, config: PlanningConfig, vehicle: VehicleCalibration) -> None:
        self.road = road
        self.config = config
        self.vehicle = vehicle
        self.path = PathPlanner(
            road,
            config.path,
            vehicle_width_m=vehicle.chassis.width_m,
            vehicle_length_m=vehicle.chassis.length_m,
        )
        self.speed = SpeedPlanner(config.speed, vehicle.gravity_mps2)
        self.reference = road.reference_path(vehicle.chassis.width_m)
        """The map's reference course (cone gates), if it has one."""
        self._previous: Plan | None = None
        self._previous_path_fallback = False
        self._course_path: PathResult | None = None
        self._lookahead: dict[tuple[float, float | None, bool], CourseLookahead] = {}

    def reset(self) -> None:
        """Forget the previous plan (no curvature stitching on the next one)."""
        self._previous = None

    def _on_previous(self, request: PlanningRequest) -> Plan | None:
        """The previous plan if the host is on it (stitching), else None."""
        prev = self._previous
        cfg = self.config.path
        if prev is None or not cfg.stitch_curvature or self._previous_path_fallback:
            return None
        s0 = request.station_m
        if not prev.station_m[0] <= s0 <= prev.station_m[-1]:
            return None
        L_prev = float(np.interp(s0, prev.station_m, prev.offset_m))
        if abs(L_prev - request.offset_m) > cfg.stitch_max_offset_m:
            return None
        return prev

    def _start_curvature(self, request: PlanningRequest) -> float | None:
        """Curvature at the host's station of the previous plan (C2 join)."""
        if request.path_curvature_1pm is not None:
            return float(request.path_curvature_1pm)
        prev = self._on_previous(request)
        if prev is None:
            return None
        return float(np.interp(request.station_m, prev.station_m, prev.curvature_1pm))

    def _start_accel(self, request: PlanningRequest) -> float | None:
        """Acceleration of the previous plan at the host's station, if its speed matches."""
        prev = self._on_previous(request)
        if prev is None:
            return None
        s0 = request.station_m
        v_prev = float(np.interp(s0, prev.station_m, prev.speed_mps))
        if abs(v_prev - request.speed_mps) > self.config.speed.stitch_max_speed_error_mps:
            return None
        # mean acceleration of the previous plan over the new plan's first interval
        s1 = s0 + self.config.path.horizon_m / self.config.path.n_intervals
        b0p, b1p = np.interp([s0, s1], prev.station_m, prev.speed_mps) ** 2
        l0p, l1p = np.interp([s0, s1], prev.station_m, prev.arc_length_m)
        if l1p - l0p <= 1e-6:
            return None
        return float((b1p - b0p) / (2.0 * (l1p - l0p)))

    def _course_applies(self, kind: PlanKind, target_lane: int, s: np.ndarray) -> bool:
        """Whether the map's reference course is the reference Ld of this window (lane keeping
        in the course's lane, the window meeting the course)."""
        ref = self.reference
        return (
            ref is not None
            and kind == PlanKind.LANE_KEEP
            and target_lane == ref.lane
            and ref.overlaps(float(s[0]), float(s[-1]))
        )

    def plan(self, request: PlanningRequest) -> Plan:
        road = self.road
        s = self.path.stations(request.station_m)
        kind = PlanKind(request.kind)
        if not request.path_planning:
            return self._raw_plan(request, s, kind)
        if self._course_applies(kind, int(request.target_lane), s):
            return self._course_plan(request, s, kind)
        if kind in (PlanKind.LANE_CHANGE, PlanKind.RETURN_BACK):
            assert request.lane_change is not None
            Ld = request.lane_change.reference_offset_m(s)
            lanes = request.lane_change.lanes
            target_lane = request.lane_change.target_lane
            weights = self.config.path.lane_change_weights
        else:
            target_lane = int(request.target_lane)
            Ld = np.full(s.shape, road.lane_centre_offset_m(target_lane))
            host_lane = int(road.lane_of_offset(request.offset_m))
            lanes = (target_lane, target_lane)
            weights = None
            if abs(request.offset_m - Ld[0]) > 0.5 * road.lanes.width_m:
                lanes = (min(host_lane, target_lane), max(host_lane, target_lane))
        obstacles = () if kind == PlanKind.FOLLOW else tuple(request.obstacles)
        lo, hi = self.path.corridor(s, lanes, Ld, obstacles, request.station_m, request.speed_mps)
        path = self.path.plan(
            s,
            Ld,
            lo,
            hi,
            start_offset_m=request.offset_m,
            start_heading_rel_rad=request.heading_rel_rad,
            start_curvature_1pm=self._start_curvature(request),
            weights=weights,
            host_speed_mps=request.speed_mps,
        )
        return self._finish(request, path, kind, target_lane)

    def course_path(self) -> PathResult:
        """The optimised path of the map's reference course (paper Test 2, Figure 8(a)).

        One path QP (eq. 19) over the whole course plus ``COURSE_APPROACH_M`` before and after
        it, on the planner's station spacing: Ld the original profile, corridor the gates
        (:meth:`ecu.calib.road.ReferencePath.gate_bounds`, with the course's margin) inside the
        gates, the whole road between them, the course lane outside the course; hard bounds
        the gates (the same) and the drivable road; start on the lane centre, parallel
        to the road, with zero curvature. Computed once from the map and cached: the course is
        a fixed feature of the map, and a plan re-made from the host every cycle would have
        the path QP's start-region widening (re-entry, ``PathPlanner.plan``) relax the gate
        bounds that lie within 20-40 m ahead across the host's offset.
        """
        if self._course_path is not None:
            return self._course_path
        ref = self.reference
        if ref is None:
            raise ValueError("the map has no reference course")
        cfg = self.config.path
        ds = cfg.horizon_m / cfg.n_intervals
        s_a = ref.start_station_m - COURSE_APPROACH_M
        n = int(math.ceil((ref.length_m + 2.0 * COURSE_APPROACH_M) / ds))
        s = s_a + ds * np.arange(n + 1)
        Ld = ref.offset_m(s)
        lo_lane, hi_lane = self.path.corridor(s, (ref.lane, ref.lane), Ld)
        lo_road, hi_road = self.path.corridor(s, (0, self.road.lanes.count - 1), Ld)
        inside = (s >= ref.start_station_m) & (s <= ref.end_station_m)
        g_lo, g_hi = ref.gate_bounds(s)
        lo = np.maximum(np.where(inside, lo_road, lo_lane), g_lo)
        hi = np.minimum(np.where(inside, hi_road, hi_lane), g_hi)
        # the cones are physical obstacles: the gates are hard bounds too, like the road
        p_lo, p_hi = self.path.physical_corridor(s, Ld)
        self._course_path = self.path.plan(
            s, Ld, lo, hi, start_offset_m=float(Ld[0]), start_heading_rel_rad=0.0,
            start_curvature_1pm=0.0, hard_lower_m=np.maximum(p_lo, g_lo),
            hard_upper_m=np.minimum(p_hi, g_hi),
        )  # fmt: skip
        return self._course_path

    def _course_plan(self, request: PlanningRequest, s: np.ndarray, kind: PlanKind) -> Plan:
        """Lane keeping through the course with path planning: the cached course path
        (:meth:`course_path`), continued along the lane centre before and after it on the same
        station grid, from one interval behind the host to at least the planning window."""
        cp = self.course_path()
        ref = self.reference
        assert ref is not None
        st = cp.stations_m
        ds = float(st[1] - st[0])
        k0 = int(math.floor((request.station_m - st[0]) / ds)) - 1
        k1 = int(math.ceil((float(s[-1]) - st[0]) / ds))
        k = np.arange(k0, k1 + 1)
        stations = st[0] + ds * k
        on = (k >= 0) & (k < st.size)
        idx = np.clip(k, 0, st.size - 1)
        centre = float(self.road.lane_centre_offset_m(ref.lane))
        L = np.where(on, cp.offset_m[idx], centre)
        dL = np.where(on, cp.slope[idx], 0.0)
        ddL = np.where(on, cp.offset_curvature_1pm[idx], 0.0)
        xw, yw, th, curv, arc = path_geometry(self.road, stations, L, dL, ddL)
        lo = np.where(on, cp.lower_m[idx], -np.inf)
        hi = np.where(on, cp.upper_m[idx], np.inf)
        path = replace(
            cp, stations_m=stations, offset_m=L, slope=dL, offset_curvature_1pm=ddL, x_m=xw,
            y_m=yw, heading_rad=th, curvature_1pm=curv, arc_length_m=arc, lower_m=lo, upper_m=hi,
            reference_m=ref.offset_m(stations), solve_time_s=0.0,
        )  # fmt: skip
        return self._finish(request, path, kind, ref.lane)

    def _raw_plan(self, request: PlanningRequest, s: np.ndarray, kind: PlanKind) -> Plan:
        """No path planning: the raw reference as the plan (Test 2 baselines).

        The offsets are the reference itself: the map's course profile (vertices inserted
        into the grid, so the polyline is exact) where it applies, else the target lane's
        centre (a lane change's Table-1 profile while changing lanes). The speed plan sees
        the road's own curvature, not the corners of the raw profile (which would call for a
        stop at every vertex): the baselines run at the set speed, as in the paper.
        """
        target_lane = int(request.target_lane)
        ref = self.reference
        if self._course_applies(kind, target_lane, s):
            assert ref is not None
            vs = ref.vertex_station_m
            s = np.union1d(s, vs[(vs > s[0]) & (vs < s[-1])])
            L = ref.offset_m(s)
        elif kind in (PlanKind.LANE_CHANGE, PlanKind.RETURN_BACK):
            assert request.lane_change is not None
            L = request.lane_change.reference_offset_m(s)
            target_lane = request.lane_change.target_lane
        else:
            L = np.full(s.shape, float(self.road.lane_centre_offset_m(target_lane)))
        dL = np.gradient(L, s)
        ddL = np.gradient(dL, s)  # the raw profile's corners show as curvature spikes
        xw, yw, th, curv, arc = path_geometry(self.road, s, L, dL, ddL)
        inf = np.full(s.shape, np.inf)
        path = PathResult(
            stations_m=s, offset_m=L, slope=dL, offset_curvature_1pm=ddL,
            x_m=xw, y_m=yw, heading_rad=th, curvature_1pm=curv, arc_length_m=arc,
            lower_m=-inf, upper_m=inf, reference_m=L, solved=True, fallback=False, status="raw",
        )  # fmt: skip
        speed_path = replace(path, curvature_1pm=np.asarray(self.road.curvature(s), dtype=float))
        plan = self._finish(request, speed_path, kind, target_lane)
        return replace(plan, curvature_1pm=curv)

    def _finish(
        self, request: PlanningRequest, path: PathResult, kind: PlanKind, target_lane: int
    ) -> Plan:
        """The speed plan on ``path`` and the Plan of both (kept for stitching)."""
        speed = self._speed(request, path, kind)
        plan = Plan(
            stamp_s=request.stamp_s,
            kind=kind,
            station_m=path.stations_m,
            offset_m=path.offset_m,
            x_m=path.x_m,
            y_m=path.y_m,
            heading_rad=path.heading_rad,
            curvature_1pm=path.curvature_1pm,
            speed_mps=speed.speed_mps,
            valid=True,
            solve_time_s=path.solve_time_s + speed.solve_time_s,
            fallback=path.fallback,
            speed_fallback=speed.fallback,
            target_lane=target_lane,
            lead_gap_m=request.lead_gap_m,
            course_infeasible=speed.infeasible_start or speed.lateral_jerk_relaxed,
        )
        self._previous = plan
        self._previous_path_fallback = path.fallback
        return plan

    def lookahead(
        self, lateral_accel_max_mps2: float, lateral_jerk_max_mps3: float | None, course: bool
    ) -> CourseLookahead:
        """The course's backward speed envelope over the whole map (:mod:`ecu.planning.course`)
        for these limits, cached: the road centreline's curvature (lateral acceleration only:
        the path QP smooths its steps) and, with ``course``, the optimised path of the map's
        reference course (:meth:`course_path`) over its stations (lateral jerk too)."""
        key = (float(lateral_accel_max_mps2), lateral_jerk_max_mps3, course)
        la = self._lookahead.get(key)
        if la is None:
            ds = self.config.path.horizon_m / self.config.path.n_intervals
            road = self.road
            s = np.arange(0.0, road.length_m + ds, ds)
            k = np.asarray(road.curvature(s), dtype=float)
            on = np.zeros(s.shape, dtype=bool)
            if course and self.reference is not None:
                cp = self.course_path()
                on = (s >= cp.stations_m[0]) & (s <= cp.stations_m[-1])
                k = np.where(on, np.interp(s, cp.stations_m, cp.curvature_1pm), k)
            la = self._lookahead[key] = CourseLookahead.build(
                s, k, np.asarray(road.speed_limit_mps(s), dtype=float),
                lateral_accel_max_mps2=lateral_accel_max_mps2,
                lateral_jerk_max_mps3=lateral_jerk_max_mps3,
                jerk_mask=on, speed_config=self.config.speed,
            )  # fmt: skip
        return la

    def _end_speed_max(self, request: PlanningRequest, path: PathResult, kind: PlanKind) -> float:
        """Cap of the plan's last point from the course beyond the window (look-ahead)."""
        if kind == PlanKind.STOP:
            return math.inf
        ay = request.lateral_accel_max_mps2
        ay = self.config.speed.lateral_accel_max_mps2 if ay is None else ay
        ay = min(ay, self.config.speed.friction_usage * float(np.min(self.road.friction(
            path.stations_m))) * self.vehicle.gravity_mps2)  # fmt: skip
        la = self.lookahead(ay, request.lateral_jerk_max_mps3, request.path_planning)
        return la.end_speed_max_mps(float(path.stations_m[-1]))

    def _speed(self, request: PlanningRequest, path: PathResult, kind: PlanKind) -> SpeedResult:
        s = path.stations_m
        cap = np.full(s.shape, float(request.speed_cap_mps))
        if kind == PlanKind.STOP:
            cap[:] = 0.0
        elif request.speed_mps > request.speed_cap_mps:
            # a set-speed cap below the host speed (DEGRADED's cautious speed, a lower
            # scenario maximum) is reached with comfort braking, not within the first metre
            # (which would be an infeasible start and an emergency-braking plan)
            v0 = request.speed_mps
            travelled = path.arc_length_m - path.arc_length_m[0]
            ramp_b = v0 * v0 - 2.0 * self.config.speed.decel_max_mps2 * travelled
            cap = np.maximum(cap, np.sqrt(np.maximum(ramp_b, 0.0)))
        if math.isfinite(path.blocked_station_m):
            # corridor closed by an obstacle: do not reach it faster than it moves
            stop_at = path.blocked_station_m - self.config.speed.obstacle_standoff_m
            v_block = min(
                (max(o.speed_mps, 0.0) for o in request.obstacles if _blocks(o, path)),
                default=0.0,
            )
            cap[s >= stop_at] = np.minimum(cap[s >= stop_at], v_block)
        ext = None
        if kind == PlanKind.FOLLOW and request.external_speed is not None:
            ext = request.external_speed.at(s)
        return self.speed.plan(
            path.arc_length_m,
            path.curvature_1pm,
            self.road.friction(s),
            self.road.speed_limit_mps(s),
            start_speed_mps=request.speed_mps,
            speed_cap_mps=cap,
            lateral_accel_max_mps2=request.lateral_accel_max_mps2,
            external_speed_mps=ext,
            start_accel_mps2=self._start_accel(request),
            lateral_jerk_max_mps3=request.lateral_jerk_max_mps3 if request.path_planning else None,
            end_speed_max_mps=self._end_speed_max(request, path, kind),
        )


def _blocks(ob: RoadObstacle, path: PathResult) -> bool:
    """Whether ``ob`` spans the station where the corridor closed (for its speed)."""
    return abs(ob.station_m - path.blocked_station_m) < 200.0


# ------------------------------------------------------------------------------------------
# The recipe a worker builds its planner from
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlannerSetup:
    """Picklable recipe for a :class:`Planner` (a worker process builds its own)."""

    map_spec: MapSpec
    config: PlanningConfig
    vehicle: VehicleCalibration

    @classmethod
    def from_files(
        cls, map_path: str | Path, planning_path: str | Path, vehicle_path: str | Path
    ) -> PlannerSetup:
        return cls(
            load_road(map_path).spec,
            load_planning_config(planning_path),
            load_vehicle(vehicle_path),
        )

    def build(self) -> Planner:
        return Planner(Road(self.map_spec), self.config, self.vehicle)
