"""Shared geometry of the planner comparison (paper sec. 5.1, Test 1).

Every planner of the study (the path QP of :mod:`ecu.planning.path` and the three baselines)
solves the same problem, described by a :class:`PlanningScenario`: a road, a start and a goal
in road coordinates (s, L) (L positive to the left, eq. 3), static obstacles and the vehicle's
dimensions. All of them must keep the vehicle's reference point inside the *same* corridor as
the path QP: the road edges minus half the vehicle width and ``edge_margin_m``, and, over the
stations where the host would overlap an obstacle longitudinally
(:meth:`RoadObstacle.occupied_stations`), the obstacle's side plus half the vehicle width and
``obstacle_lateral_margin_m`` (:meth:`PathPlanner.corridor`). :class:`FreeSpace` is that
corridor as a two-sided configuration space (road band minus one box per obstacle), which a
sampling or potential planner needs because it does not choose a side in advance; a test
checks it against :meth:`PathPlanner.corridor`.

Evaluation (:func:`evaluate_path`) treats every method alike: the method's final path points
are converted to the world (eq. 3), an interpolating cubic spline (not-a-knot, parameter =
chord length) is fitted through them and resampled every 0.5 m of arc length; curvature κ comes
from the spline's derivatives and dκ/ds from central differences on that grid. The same
resampled curve is checked against the corridor, for road departure (footprint corners) and
for collision (footprint box against the obstacle box, separating-axis distance).

Pure numerics: no I/O, no clock.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from ecu.calib.planning_config import PathConfig
from ecu.calib.road import Road
from ecu.planning.path import PathPlanner, RoadObstacle

__all__ = [
    "FreeSpace",
    "OccupancyGrid",
    "PathMetrics",
    "PlannedPath",
    "PlanningScenario",
    "curvature_profile",
    "evaluate_path",
    "footprint_corners",
    "plan_path_qp",
    "polygon_distance",
    "rasterise",
]


# ------------------------------------------------------------------------------------------
# Scenario and free space
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlanningScenario:
    """One planning problem in road coordinates (the Test-1 geometry or any other).

    ``lanes`` are the lanes the path may use (inclusive; ``None``: all lanes), as in
    :meth:`PathPlanner.corridor`. ``host_speed_mps`` only matters for moving obstacles (their
    occupied stations are predicted at constant speeds).
    """

    road: Road
    path_config: PathConfig
    vehicle_width_m: float
    vehicle_length_m: float
    start_station_m: float
    start_offset_m: float
    goal_station_m: float
    goal_offset_m: float
    obstacles: tuple[RoadObstacle, ...] = ()
    lanes: tuple[int, int] | None = None
    host_speed_mps: float = 20.0

    def __post_init__(self) -> None:
        for name in (
            "vehicle_width_m",
            "vehicle_length_m",
            "start_station_m",
            "start_offset_m",
            "goal_station_m",
            "goal_offset_m",
            "host_speed_mps",
        ):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"PlanningScenario.{name} must be finite, got {v!r}")
        if self.vehicle_width_m <= 0 or self.vehicle_length_m <= 0:
            raise ValueError("PlanningScenario: vehicle dimensions must be > 0")
        if not self.goal_station_m - self.start_station_m >= 10.0:
            raise ValueError("PlanningScenario: the goal must be at least 10 m ahead of the start")
        if self.lanes is not None:
            lo, hi = self.lanes
            if not 0 <= min(lo, hi) <= max(lo, hi) < self.road.lanes.count:
                raise ValueError(f"PlanningScenario.lanes {self.lanes!r} outside the road")
        object.__setattr__(self, "obstacles", tuple(self.obstacles))

    @property
    def lane_range(self) -> tuple[int, int]:
        return self.lanes if self.lanes is not None else (0, self.road.lanes.count - 1)

    @property
    def length_m(self) -> float:
        """Station distance from the start to the goal [m]."""
        return self.goal_station_m - self.start_station_m

    def corridor_planner(self) -> PathPlanner:
        """A :class:`PathPlanner` used only for its corridor (no solver is set up)."""
        return PathPlanner(
            self.road,
            self.path_config,
            vehicle_width_m=self.vehicle_width_m,
            vehicle_length_m=self.vehicle_length_m,
        )

    def corridor(self, stations_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The path QP's bounds (Dr, Dl) at ``stations_m`` (reference: the goal offset)."""
        s = np.asarray(stations_m, dtype=float)
        ref = np.full(s.shape, self.goal_offset_m)
        return self.corridor_planner().corridor(
            s,
            self.lane_range,
            ref,
            self.obstacles,
            host_station_m=self.start_station_m,
            host_speed_mps=self.host_speed_mps,
        )


@dataclass(frozen=True)
class FreeSpace:
    """The QP corridor as configuration space: road band minus obstacle boxes, in (s, L).

    ``boxes`` has one row (s_min, s_max, L_min, L_max) per relevant obstacle: the stations it
    occupies for the host and its lateral extent grown by half the vehicle width and the
    lateral margin. A point is free when it lies in the road band and in no box's interior.
    """

    lower_m: float
    upper_m: float
    boxes: np.ndarray = field(repr=False)

    @classmethod
    def from_scenario(cls, sc: PlanningScenario) -> FreeSpace:
        s0 = np.array([sc.start_station_m])
        lo, hi = sc.corridor_planner().corridor(s0, sc.lane_range, np.full(1, sc.goal_offset_m), ())
        margin_lat = 0.5 * sc.vehicle_width_m + sc.path_config.obstacle_lateral_margin_m
        rows = []
        for ob in sc.obstacles:
            span = ob.occupied_stations(
                sc.start_station_m,
                sc.host_speed_mps,
                sc.vehicle_length_m,
                sc.path_config.obstacle_longitudinal_margin_m,
            )
            if span is None:
                continue
            L_min = ob.offset_m - 0.5 * ob.width_m - margin_lat
            L_max = ob.offset_m + 0.5 * ob.width_m + margin_lat
            if L_min >= hi[0] or L_max <= lo[0]:
                continue  # off the drivable band
            rows.append((span[0], min(span[1], 1e9), L_min, L_max))
        boxes = np.array(rows, dtype=float).reshape(-1, 4)
        return cls(float(lo[0]), float(hi[0]), boxes)

    def is_free(self, s: Any, L: Any) -> np.ndarray:
        """Whether the points (s, L) are free (boundaries count as free)."""
        s_arr, L_arr = np.broadcast_arrays(np.asarray(s, float), np.asarray(L, float))
        ok = (L_arr >= self.lower_m) & (L_arr <= self.upper_m)
        for s_lo, s_hi, l_lo, l_hi in self.boxes:
            ok &= ~((s_arr > s_lo) & (s_arr < s_hi) & (L_arr > l_lo) & (L_arr < l_hi))
        return ok

    def segment_free(self, s0: float, L0: float, s1: float, L1: float, step_m: float) -> bool:
        """Whether the straight segment (s0, L0)-(s1, L1) is free (sampled every ``step_m``)."""
        n = max(2, math.ceil(math.hypot(s1 - s0, L1 - L0) / step_m) + 1)
        t = np.linspace(0.0, 1.0, n)
        return bool(np.all(self.is_free(s0 + t * (s1 - s0), L0 + t * (L1 - L0))))

    def signed_clearance(self, s: Any, L: Any) -> np.ndarray:
        """Distance in the (s, L) plane to the nearest occupied point (negative inside)."""
        s_arr, L_arr = np.broadcast_arrays(np.asarray(s, float), np.asarray(L, float))
        d = np.minimum(L_arr - self.lower_m, self.upper_m - L_arr)
        for s_lo, s_hi, l_lo, l_hi in self.boxes:
            cs, hs = 0.5 * (s_lo + s_hi), 0.5 * (s_hi - s_lo)
            cl, hl = 0.5 * (l_lo + l_hi), 0.5 * (l_hi - l_lo)
            qs, ql = np.abs(s_arr - cs) - hs, np.abs(L_arr - cl) - hl
            outside = np.hypot(np.maximum(qs, 0.0), np.maximum(ql, 0.0))
            inside = np.minimum(np.maximum(qs, ql), 0.0)
            d = np.minimum(d, outside + inside)
        return d


@dataclass(frozen=True)
class OccupancyGrid:
    """A raster of the free space on a regular (s, L) grid of cell centres (a hazard map's
    input). ``free[i, j]`` refers to station ``s_m[i]`` and offset ``L_m[j]``."""

    s_m: np.ndarray
    L_m: np.ndarray
    free: np.ndarray
    road_free: np.ndarray
    """Free with respect to the road band only (obstacles ignored)."""

    @property
    def ds_m(self) -> float:
        return float(self.s_m[1] - self.s_m[0])

    @property
    def dL_m(self) -> float:
        return float(self.L_m[1] - self.L_m[0])


def rasterise(
    fs: FreeSpace,
    s_min_m: float,
    s_max_m: float,
    ds_m: float,
    dL_m: float,
    *,
    L_min_m: float | None = None,
    L_max_m: float | None = None,
    conservative: bool = True,
) -> OccupancyGrid:
    """Rasterise ``fs`` on cell centres s_min..s_max (step ds), L_min..L_max (step dL).

    ``conservative``: a cell is free only if its whole extent is free (walls of the raster then
    lie inside the corridor); otherwise its centre decides. L limits default to the road band.
    """
    if not (ds_m > 0 and dL_m > 0 and s_max_m > s_min_m):
        raise ValueError("rasterise: need ds, dL > 0 and s_max > s_min")
    L_lo = fs.lower_m if L_min_m is None else L_min_m
    L_hi = fs.upper_m if L_max_m is None else L_max_m
    ns = int(round((s_max_m - s_min_m) / ds_m)) + 1
    nl = int(round((L_hi - L_lo) / dL_m)) + 1
    s = s_min_m + ds_m * np.arange(ns)
    L = L_lo + dL_m * np.arange(nl)
    hs, hl = (0.5 * ds_m, 0.5 * dL_m) if conservative else (0.0, 0.0)
    road = (L - hl >= fs.lower_m - 1e-9) & (L + hl <= fs.upper_m + 1e-9)
    road_free = np.broadcast_to(road[None, :], (ns, nl)).copy()
    free = road_free.copy()
    for s_lo, s_hi, l_lo, l_hi in fs.boxes:
        in_s = (s + hs > s_lo) & (s - hs < s_hi)
        in_l = (L + hl > l_lo) & (L - hl < l_hi)
        free &= ~(in_s[:, None] & in_l[None, :])
    return OccupancyGrid(s, L, free, road_free)


# ------------------------------------------------------------------------------------------
# Planner output and evaluation
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlannedPath:
    """A planner's final path as points in road coordinates, ordered from start to goal."""

    method: str
    station_m: np.ndarray
    offset_m: np.ndarray
    success: bool
    status: str
    iterations: int = 0
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        s = np.asarray(self.station_m, dtype=float)
        L = np.asarray(self.offset_m, dtype=float)
        if s.ndim != 1 or s.shape != L.shape:
            raise ValueError("PlannedPath: station_m and offset_m must be 1-D of equal length")
        object.__setattr__(self, "station_m", s)
        object.__setattr__(self, "offset_m", L)


@dataclass(frozen=True)
class PathMetrics:
    """Geometry and safety figures of one path (see :func:`evaluate_path`)."""

    success: bool
    reason: str
    length_m: float
    max_abs_curvature_1pm: float
    mean_abs_curvature_rate_1pm2: float
    p95_abs_curvature_rate_1pm2: float
    max_abs_curvature_rate_1pm2: float
    min_obstacle_clearance_m: float
    corridor_violation_m: float
    road_departure_m: float
    goal_error_m: float
    arc_m: np.ndarray = field(repr=False)
    x_m: np.ndarray = field(repr=False)
    y_m: np.ndarray = field(repr=False)
    station_m: np.ndarray = field(repr=False)
    offset_m: np.ndarray = field(repr=False)
    curvature_1pm: np.ndarray = field(repr=False)
    curvature_rate_1pm2: np.ndarray = field(repr=False)


def curvature_profile(
    x_m: np.ndarray, y_m: np.ndarray, step_m: float = 0.5
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Resample a planar curve uniformly (spacing ≤ ``step_m``); curvature and its rate.

    An interpolating cubic spline (not-a-knot ends) in the chord-length parameter is fitted
    through the points; arc length is integrated from the spline (Gauss-Legendre, 4 nodes per
    sub-interval), κ = (x'y'' - y'x'') / |r'|³ from its derivatives, dκ/ds by central
    differences on the resampled grid. Returns (arc, x, y, κ, dκ/ds).
    """
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    if x.ndim != 1 or x.shape != y.shape or x.size < 4:
        raise ValueError("curvature_profile: need at least 4 points in 1-D x and y")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))) or not step_m > 0:
        raise ValueError("curvature_profile: points must be finite and step_m > 0")
    chord = np.hypot(np.diff(x), np.diff(y))
    keep = np.concatenate(([True], chord > 1e-9))
    x, y = x[keep], y[keep]
    if x.size < 4:
        raise ValueError("curvature_profile: fewer than 4 distinct points")
    u = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
    sx, sy = CubicSpline(u, x), CubicSpline(u, y)
    # arc length of the spline on a fine parameter grid (≤ 0.1 m sub-intervals)
    n_sub = max(int(math.ceil(u[-1] / 0.1)), 8)
    uf = np.linspace(0.0, u[-1], n_sub + 1)
    nodes, weights = np.polynomial.legendre.leggauss(4)
    mid, half = 0.5 * (uf[1:] + uf[:-1]), 0.5 * np.diff(uf)
    uq = mid[:, None] + half[:, None] * nodes
    speed = np.hypot(sx(uq, 1), sy(uq, 1))
    arc_f = np.concatenate(([0.0], np.cumsum(half * (speed @ weights))))
    n_out = max(int(math.ceil(arc_f[-1] / step_m - 1e-9)), 3)
    arc = np.linspace(0.0, arc_f[-1], n_out + 1)  # uniform, spacing ≤ step_m
    ur = np.interp(arc, arc_f, uf)
    dx, dy = sx(ur, 1), sy(ur, 1)
    ddx, ddy = sx(ur, 2), sy(ur, 2)
    kappa = (dx * ddy - dy * ddx) / np.hypot(dx, dy) ** 3
    dkappa = np.gradient(kappa, arc)
    return arc, sx(ur), sy(ur), kappa, dkappa


def footprint_corners(
    x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray, length_m: float, width_m: float
) -> np.ndarray:
    """Corners (n, 4, 2) of boxes centred at (x, y) with the given heading, counter-clockwise."""
    x, y, h = np.broadcast_arrays(
        np.asarray(x_m, float), np.asarray(y_m, float), np.asarray(heading_rad, float)
    )
    c, s = np.cos(h)[..., None], np.sin(h)[..., None]
    dx = np.array([1.0, -1.0, -1.0, 1.0]) * 0.5 * length_m
    dy = np.array([1.0, 1.0, -1.0, -1.0]) * 0.5 * width_m
    px = x[..., None] + c * dx - s * dy
    py = y[..., None] + s * dx + c * dy
    return np.stack((px, py), axis=-1)


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def polygon_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance between convex quadrilaterals a (n, 4, 2) and b (n, 4, 2) or (4, 2).

    Zero where they overlap (separating-axis test); otherwise the smallest vertex-edge distance
    (exact for disjoint convex polygons).
    """
    a = np.asarray(a, float)
    b = np.broadcast_to(np.asarray(b, float), a.shape)
    sep = np.zeros(a.shape[0], dtype=bool)
    for poly in (a, b):
        for i in range(4):
            edge = poly[:, (i + 1) % 4] - poly[:, i]
            axis = np.stack((-edge[:, 1], edge[:, 0]), -1)
            pa = np.einsum("nkd,nd->nk", a, axis)
            pb = np.einsum("nkd,nd->nk", b, axis)
            sep |= (pa.max(1) < pb.min(1)) | (pb.max(1) < pa.min(1))
    d = np.full(a.shape[0], np.inf)
    for p_poly, e_poly in ((a, b), (b, a)):
        for k in range(4):
            for i in range(4):
                d = np.minimum(
                    d,
                    _point_segment_distance(p_poly[:, k], e_poly[:, i], e_poly[:, (i + 1) % 4]),
                )
    return np.where(sep, d, 0.0)


def evaluate_path(
    sc: PlanningScenario,
    path: PlannedPath,
    *,
    step_m: float = 0.5,
    goal_tolerance_m: float = 0.1,
    corridor_tolerance_m: float = 0.01,
) -> PathMetrics:
    """Metrics of ``path`` on ``sc`` from its resampled world geometry (module docstring).

    Success: the planner reports success, the path starts at the start and ends within
    ``goal_tolerance_m`` of the goal, stays inside the QP corridor (within
    ``corridor_tolerance_m``) at every resampled point, and the vehicle box never overlaps an
    obstacle box nor leaves the road.
    """
    road = sc.road
    xw, yw = road.to_world(path.station_m, path.offset_m)
    arc, x, y, kappa, dkappa = curvature_profile(np.asarray(xw), np.asarray(yw), step_m)
    # road coordinates of the resampled points (hint: station interpolated along the path)
    u = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(xw), np.diff(yw)))))
    hint = np.interp(arc * (u[-1] / max(arc[-1], 1e-9)), u, path.station_m)
    s_r, L_r = road.to_road(x, y, hint)
    s_r, L_r = np.asarray(s_r), np.asarray(L_r)
    heading = np.arctan2(np.gradient(y, arc), np.gradient(x, arc))
    lo, hi = sc.corridor(s_r)
    violation = float(max(np.max(lo - L_r), np.max(L_r - hi), 0.0))
    corners = footprint_corners(x, y, heading, sc.vehicle_length_m, sc.vehicle_width_m)
    cs, cl = road.to_road(corners[..., 0].ravel(), corners[..., 1].ravel(), np.repeat(s_r, 4))
    cl = np.asarray(cl)
    departure = float(
        max(np.max(cl - road.left_edge_offset_m), np.max(road.right_edge_offset_m - cl), 0.0)
    )
    clearance = math.inf
    for ob in sc.obstacles:
        ox, oy = road.to_world(ob.station_m, ob.offset_m)
        obox = footprint_corners(
            np.array([ox]),
            np.array([oy]),
            np.array([road.heading(ob.station_m)]),
            ob.length_m,
            ob.width_m,
        )[0]
        near = np.abs(s_r - ob.station_m) < 0.5 * (ob.length_m + sc.vehicle_length_m) + 30.0
        if near.any():
            clearance = min(clearance, float(np.min(polygon_distance(corners[near], obox))))
    goal_err = math.hypot(float(s_r[-1]) - sc.goal_station_m, float(L_r[-1]) - sc.goal_offset_m)
    start_err = math.hypot(float(s_r[0]) - sc.start_station_m, float(L_r[0]) - sc.start_offset_m)
    reasons = []
    if not path.success:
        reasons.append(f"planner: {path.status}")
    if start_err > goal_tolerance_m:
        reasons.append(f"start missed by {start_err:.3f} m")
    if goal_err > goal_tolerance_m:
        reasons.append(f"goal missed by {goal_err:.3f} m")
    if violation > corridor_tolerance_m:
        reasons.append(f"corridor violated by {violation:.3f} m")
    if departure > 0.0:
        reasons.append(f"leaves the road by {departure:.3f} m")
    if clearance <= 0.0:
        reasons.append("collides with an obstacle")
    adk = np.abs(dkappa)
    return PathMetrics(
        success=not reasons,
        reason="; ".join(reasons) if reasons else "ok",
        length_m=float(arc[-1]),
        max_abs_curvature_1pm=float(np.max(np.abs(kappa))),
        mean_abs_curvature_rate_1pm2=float(np.mean(adk)),
        p95_abs_curvature_rate_1pm2=float(np.percentile(adk, 95)),
        max_abs_curvature_rate_1pm2=float(np.max(adk)),
        min_obstacle_clearance_m=clearance,
        corridor_violation_m=violation,
        road_departure_m=departure,
        goal_error_m=goal_err,
        arc_m=arc,
        x_m=x,
        y_m=y,
        station_m=s_r,
        offset_m=L_r,
        curvature_1pm=kappa,
        curvature_rate_1pm2=dkappa,
    )


# ------------------------------------------------------------------------------------------
# The proposed method through the same interface
# ------------------------------------------------------------------------------------------
def plan_path_qp(
    sc: PlanningScenario, planner: PathPlanner | None = None, *, output_step_m: float = 0.5
) -> PlannedPath:
    """The paper's path QP (:class:`PathPlanner`, eqs. 4-19) from the start to the goal.

    One window from the start to the goal (horizon = goal distance, ``n_intervals`` from the
    calibration), the lanes of ``sc``, reference = the goal offset, corridor from
    :meth:`PathPlanner.corridor`, start pinned to the start offset with the road's heading
    (eq. 17), and the goal pinned through the last station's bounds. The natural spline of the
    solution (values and slopes at the knots) is evaluated every ``output_step_m``.
    ``planner`` (optional) reuses an existing workspace; its horizon must equal the goal
    distance.
    """
    if planner is None:
        cfg = dataclasses.replace(sc.path_config, horizon_m=sc.length_m)
        planner = PathPlanner(
            sc.road, cfg, vehicle_width_m=sc.vehicle_width_m, vehicle_length_m=sc.vehicle_length_m
        )
    elif abs(planner.config.horizon_m - sc.length_m) > 1e-9:
        raise ValueError("plan_path_qp: the planner's horizon must equal the goal distance")
    s = planner.stations(sc.start_station_m)
    ref = np.full(s.size, sc.goal_offset_m)
    lo, hi = planner.corridor(
        s, sc.lane_range, ref, sc.obstacles, sc.start_station_m, sc.host_speed_mps
    )
    lo[-1] = hi[-1] = sc.goal_offset_m
    r = planner.plan(
        s, ref, lo, hi, start_offset_m=sc.start_offset_m, host_speed_mps=sc.host_speed_mps
    )
    n_out = max(int(math.ceil(sc.length_m / output_step_m)), 4)
    s_out = np.linspace(s[0], s[-1], n_out + 1)
    L_out = CubicHermiteSpline(r.stations_m, r.offset_m, r.slope)(s_out)
    return PlannedPath(
        method="qp",
        station_m=s_out,
        offset_m=L_out,
        success=bool(r.solved and not r.fallback),
        status=r.status,
        iterations=r.iterations,
        diagnostics={"osqp_run_time_s": r.solve_time_s, "n_points": int(s.size)},
    )


def failed_path(method: str, status: str) -> PlannedPath:
    """The result of a planner that found no path."""
    return PlannedPath(
        method=method, station_m=np.zeros(0), offset_m=np.zeros(0), success=False, status=status
    )


def endpoint_not_free(sc: PlanningScenario, fs: FreeSpace) -> str | None:
    """``"start_not_free"`` / ``"goal_not_free"`` if an end of the query is blocked."""
    for name, (s, L) in (
        ("start", (sc.start_station_m, sc.start_offset_m)),
        ("goal", (sc.goal_station_m, sc.goal_offset_m)),
    ):
        if not bool(fs.is_free(s, L)):
            return f"{name}_not_free"
    return None
