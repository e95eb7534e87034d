"""Path planning QP over lateral offsets (paper sec. 2.1, eqs. 4-19).

Decision variable: the offsets L_0..L_n from the road reference line at n + 1 equally spaced
stations s_i = s_0 + iΔs ahead of the host (eq. 4). Cost (eq. 19):

    λ1 B² + λ2 S² + λ3 K² + λ4 P² (+ λ5 H t²),   subject to  Dr ≤ L ≤ Dl,

with every term written as a Riemann sum of an integral, so that the weights do not depend on
n or Δs:

- B² (eq. 5)  = Δs Σ (L_i - Ld_i)², Ld a per-point reference (lane centre, or the Table-1
  lane-change profile);
- S² (eq. 7-9) = (1/Δs) Σ |R_{i+1} - R_i|², R_i = R_c(s_i) + L_i e_n(s_i) the world points
  (exact chord lengths, as in the paper);
- K² (eq. 11-16) = Δs Σ κ_path(s_i)², the squared curvature of the path. Deviation from the
  paper: eqs. 11-16 fit natural splines through the world coordinates and sum
  x''² + y''², which equals the squared curvature only for an arc-length parametrisation; for
  the offset curve R = R_c + L e_n (parameter s, |R'| = 1 - κL) it is κ_path² (1 - κL)⁴ plus
  tangential terms, and the natural spline through world samples forces the *road*
  curvature to zero at both window ends. Here the natural spline (Appendix 1) is fitted
  through L instead, and the path curvature is used in its exact first-order form

      κ_path = κ / (1 - κL) + L'' / (1 - κL)² + O(L', L)²  ≈  κ̄ + κ̄² L + L'' ,

  linear in the variables, with κ̄_i the road curvature averaged over the cell
  [s_i - Δs/2, s_i + Δs/2] (a curvature step of the road then moves continuously with the
  grid instead of snapping to a node). L'' = m is the natural-spline second derivative
  (eq. A12) kept as an auxiliary variable bound by the sparse tridiagonal system T m = R L
  (and D = G L by M D = 3 N L, eq. A10-A11, for the heading conditions). The QP stays sparse
  (3(n+1) variables, O(n) non-zeros) and its constraint matrix is constant: only P's values,
  q, l and u change from one road window to the next. The paper's commutation of diag(χ)
  with HᵀH in eq. 14 (exact only on a straight road) is not needed.
- P² (eq. 17-18) = (1/Δs) Σ (L_i - L_{i-1})².
- Extension (λ5 = 0 gives the paper's four terms): H t² with t ≥ |κ̄_i + L''_i| at every
  point, H the horizon. ∫κ² alone turns a bend into a bell-shaped curvature profile whose peak
  stays at the arc's curvature when the lane leaves little room; the peak term flattens it
  (lower peak curvature, hence a higher curvature speed limit). Variables 3(n+1) + 1.
- Terminal conditions: the path ends parallel to the reference (spline slope D_n pinned) and
  λ1 rises over the last ``terminal_fraction`` of the window, so the window's end does not
  swing out to shed curvature it will meet after the horizon (which would also make the speed
  planner see too little curvature ahead).

Bounds: the corridor is the allowed lanes (and the road edges) minus half the vehicle width
and a margin; obstacles occupying a station interval (predicted from the relative speed) raise
the lower or lower the upper bound on the side they are on. The corridor is a *soft*
constraint (extension): slacks e >= 0 with L + e >= Dr, L - e <= Dl and an exact L1 penalty
(plus a small quadratic term), so the path keeps it whenever that costs less than the penalty,
and a tight start costs centimetres of margin instead of a curvature spike or a solve that does
not converge. The *hard* bounds are the physical ones: the drivable road and the obstacles'
sides, each less half the vehicle width and a smaller hard margin. The start is pinned: L_0 to
the host's offset, the spline slope D_0 to its heading relative to the road (eq. 17 inverted)
and, when given, the second derivative to the path curvature the previous plan had there (the
natural condition otherwise), so consecutive plans join with continuous curvature. Near the
start the corridor widens to contain the host (quintic blend back over the re-entry distance)
and the hard bounds also to contain the lateral excursion of its heading, so a host outside is
led back. A problem with Dr > Dl anywhere is rejected before solving (as Apollo does) and
answered by the defined fallback: the reference path blended smoothly from the host offset,
flagged ``fallback`` (the speed planner then stops before the blocking obstacle).

OSQP is set up once per grid size and updated in place (Px, q, l, u), warm-started from the
previous solution shifted to the new stations, with fixed settings for reproducibility.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ecu.calib.osqp_settings import OsqpSettings
from ecu.calib.planning_config import PathConfig, PathWeights
from ecu.calib.road import Road
from ecu.planning.spline import derivative_systems, natural_spline_matrices
from ecu.solvers.qp import Blocks, Qp, QpStatus, UpperTriangularPattern

__all__ = ["PathPlanner", "PathResult", "RoadObstacle", "cell_curvature", "path_geometry"]

_SLACK_UNIT_M = 0.01
"""Unit of the corridor slack variables (cm): their cost gradient is then O(1) like the
other terms' (in m the penalty's 150 set the scale of OSQP's relative tolerance: the straight
road kept its reference only to 2 mm)."""


@dataclass(frozen=True)
class RoadObstacle:
    """An object in road coordinates: centre station/offset, footprint and speed along s."""

    station_m: float
    offset_m: float
    length_m: float
    width_m: float
    speed_mps: float = 0.0
    object_id: int = 0

    def __post_init__(self) -> None:
        for name in ("station_m", "offset_m", "length_m", "width_m", "speed_mps"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"RoadObstacle.{name} must be finite, got {v!r}")
        if self.length_m <= 0 or self.width_m <= 0:
            raise ValueError("RoadObstacle length and width must be > 0")

    def occupied_stations(
        self, host_station_m: float, host_speed_mps: float, host_length_m: float, margin_m: float
    ) -> tuple[float, float] | None:
        """Stations where the host would overlap the obstacle longitudinally.

        Constant-speed prediction: the host reaches station s at t = (s - s_h)/v_h, when the
        obstacle is at s_o + v_o t. ``None`` if the host never catches up with it.
        """
        half = 0.5 * (self.length_m + host_length_m) + margin_m
        v_h = max(host_speed_mps, 0.5)
        rho = self.speed_mps / v_h
        gap = self.station_m - host_station_m
        if rho < 0.98:
            lo = host_station_m + (gap - half) / (1.0 - rho)
            hi = host_station_m + (gap + half) / (1.0 - rho)
            return (lo, hi) if hi > host_station_m else None
        if abs(gap) <= half:  # alongside and not falling behind: occupied from here on
            return host_station_m - half, math.inf
        return None


@dataclass(frozen=True)
class PathResult:
    """A planned path on the n + 1 stations, with its geometry and solver outcome."""

    stations_m: np.ndarray
    offset_m: np.ndarray
    slope: np.ndarray  # dL/ds
    offset_curvature_1pm: np.ndarray  # d²L/ds²
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    curvature_1pm: np.ndarray
    arc_length_m: np.ndarray  # cumulative along the path, 0 at the first point
    lower_m: np.ndarray
    upper_m: np.ndarray
    reference_m: np.ndarray
    solved: bool
    fallback: bool
    status: str
    iterations: int = 0
    solve_time_s: float = 0.0
    blocked_station_m: float = math.nan
    """First station where the corridor is closed (NaN if none)."""
    corridor_violation_m: float = 0.0
    """Largest excursion of the path beyond the (soft) corridor [m]."""


def path_geometry(
    road: Road, stations_m: np.ndarray, L: np.ndarray, dL: np.ndarray, ddL: np.ndarray
) -> tuple[np.ndarray, ...]:
    """World points, heading, curvature and arc length of the path R = R_c + L e_n (eq. 3).

    With A = 1 - κL, B = L': R' = A e_t + B e_n, R'' = (A' - Bκ) e_t + (Aκ + B') e_n, so
    κ_path = (A(Aκ + B') - B(A' - Bκ)) / (A² + B²)^{3/2}, heading = θ_road + atan2(B, A).
    κ is the road curvature averaged over each point's cell (as in the QP), so a curvature
    step of the road shows as the ramp a sampled path can have, not as a one-node spike.
    """
    s = np.asarray(stations_m, dtype=float)
    th = road.heading(s)
    k, kr = cell_curvature(road, s)
    x, y = road.to_world(s, L)
    A = 1.0 - k * L
    B = dL
    dA = -kr * L - k * dL
    curv = (A * (A * k + ddL) - B * (dA - B * k)) / (A * A + B * B) ** 1.5
    heading = th + np.arctan2(B, A)
    g = np.sqrt(A * A + B * B)
    arc = np.concatenate(([0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(s))))
    return x, y, heading, curv, arc


def cell_curvature(road: Road, stations_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Road curvature averaged over each point's cell [s - Δs/2, s + Δs/2] and its rate.

    Exact (from the heading); used consistently by the QP, the start conditions and the
    output geometry.
    """
    s = np.asarray(stations_m, dtype=float)
    ds = (s[-1] - s[0]) / (s.size - 1)
    k = (road.heading(s + 0.5 * ds) - road.heading(s - 0.5 * ds)) / ds
    return k, np.gradient(k, s)


def _shift(
    v: np.ndarray, blocks: Blocks, n_grid: int, old_s: np.ndarray, new_s: np.ndarray
) -> np.ndarray:
    """Blocks of ``v`` on the grid ``old_s`` (those of ``n_grid`` entries) interpolated to
    ``new_s``, the others copied."""
    out = []
    for name in blocks:
        seg = v[blocks[name]]
        out.append(np.interp(new_s, old_s, seg) if seg.size == n_grid else seg)
    return np.concatenate(out)


class _PathQp:
    """The path QP for one grid size N = n + 1 (set up once, then updated in place).

    Variables x = [L (N), D (N), m (N), tau (1), e (N)]; constraint rows, in this order:
    hard bounds on L (N; row 0 pins L_0), M D = 3 N L (N), T m = R L (N), the two slope
    pins, the peak-curvature epigraph (2N), the soft corridor L + e >= Dr and L - e <= Dl
    (2N), and e >= 0 (N).
    """

    def __init__(self, N: int, settings: OsqpSettings) -> None:
        self.N = N
        iN = np.arange(N)
        nv = 4 * N + 1
        cols = Blocks()
        for name, size in (("L", N), ("D", N), ("m", N), ("tau", 1), ("e", N)):
            cols.add(name, size)
        rows = Blocks()
        for name, size in (
            ("hard", N), ("slope_system", N), ("curvature_system", N),
            ("terminal_heading", 1), ("start_heading", 1), ("peak_upper", N), ("peak_lower", N),
            ("corridor_lower", N), ("corridor_upper", N), ("slack", N),
        ):  # fmt: skip
            rows.add(name, size)
        # P pattern: LL tridiagonal (upper), Lm and mm diagonals, tau (entry order of _cost)
        p_rows = np.concatenate((iN, iN[:-1], iN, 2 * N + iN, [3 * N], 3 * N + 1 + iN))
        p_cols = np.concatenate((iN, iN[1:], 2 * N + iN, 2 * N + iN, [3 * N], 3 * N + 1 + iN))
        self.P = UpperTriangularPattern((nv, nv), p_rows, p_cols)
        sysm = derivative_systems(N, 1.0)  # t-parametrised (paper's G, H): constant matrices
        eye = sp.identity(N, format="csc")
        zero = sp.csc_matrix((N, N))
        col0 = sp.csc_matrix((N, 1))
        slopes = sp.csc_matrix(([1.0, 1.0], ([0, 1], [2 * N - 1, N])), shape=(2, nv))
        # peak rows: |m_i + κ̄_i Δs²| <= tau  ->  m_i - tau <= -κ̄Δs²,  m_i + tau >= -κ̄Δs²
        one = sp.csc_matrix(np.ones((N, 1)))
        A = sp.vstack(
            [
                sp.hstack([eye, zero, zero, col0, zero]),  # hard: Dr_h <= L <= Dl_h
                sp.hstack([-sysm.N1, sysm.M, zero, col0, zero]),  # M D = 3 N L   (eq. A10)
                sp.hstack([-sysm.R, zero, sysm.T, col0, zero]),  # T m = R L     (eq. A12)
                slopes,  # D_n (terminal heading), D_0 (start heading)
                sp.hstack([zero, zero, eye, -one, zero]),  # peak curvature epigraph
                sp.hstack([zero, zero, eye, one, zero]),
                sp.hstack([eye, zero, zero, col0, _SLACK_UNIT_M * eye]),  # soft: L + e >= Dr
                sp.hstack([eye, zero, zero, col0, -_SLACK_UNIT_M * eye]),  # soft: L - e <= Dl
                sp.hstack([zero, zero, zero, col0, eye]),  # e >= 0
            ],
            format="csc",
        )
        A.sort_indices()
        init = np.concatenate(
            (np.ones(N), np.zeros(N - 1), np.zeros(N), np.ones(N), [1.0], np.ones(N))
        )
        p0 = self.P.matrix(self.P.data(init))  # PSD placeholder with the full pattern
        self.qp = Qp(p0, A, settings, rows=rows, cols=cols)
        self.prev_stations: np.ndarray | None = None
        self.prev_x: np.ndarray | None = None
        self.prev_y: np.ndarray | None = None


class PathPlanner:
    """Builds bounds and solves the path QP; one instance per ECU (holds OSQP workspaces)."""

    def __init__(
        self, road: Road, config: PathConfig, *, vehicle_width_m: float, vehicle_length_m: float
    ) -> None:
        if vehicle_width_m <= 0 or vehicle_length_m <= 0:
            raise ValueError("vehicle dimensions must be > 0")
        self.road = road
        self.config = config
        self.vehicle_width_m = vehicle_width_m
        self.vehicle_length_m = vehicle_length_m
        self._qps: dict[int, _PathQp] = {}
        self._settings = config.osqp

    # ---- grid and bounds -----------------------------------------------------------------
    def stations(self, start_station_m: float) -> np.ndarray:
        n = self.config.n_intervals
        return start_station_m + np.linspace(0.0, self.config.horizon_m, n + 1)

    def corridor(
        self,
        stations_m: np.ndarray,
        lanes: tuple[int, int],
        reference_m: np.ndarray,
        obstacles: tuple[RoadObstacle, ...] = (),
        host_station_m: float = 0.0,
        host_speed_mps: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Corridor (Dr, Dl) for the lanes lanes[0]..lanes[1] (inclusive) and the obstacles.

        The lane edges less half the vehicle width and ``edge_margin_m``; an obstacle shrinks
        the bound on its side over the stations it is predicted to occupy, to its side plus
        half the vehicle width and ``obstacle_lateral_margin_m``. Its side is the side of its
        centre relative to the reference path there (the side with more room when the
        reference runs through it). The QP holds this corridor as a soft constraint.
        """
        cfg = self.config
        return self._bounds(
            stations_m, lanes, reference_m, obstacles, host_station_m, host_speed_mps,
            cfg.edge_margin_m, cfg.obstacle_lateral_margin_m,
        )  # fmt: skip

    def physical_corridor(
        self,
        stations_m: np.ndarray,
        reference_m: np.ndarray,
        obstacles: tuple[RoadObstacle, ...] = (),
        host_station_m: float = 0.0,
        host_speed_mps: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The hard bounds: the drivable road (all lanes) less half the vehicle width and
        ``hard_edge_margin_m``, obstacles plus half the width and ``hard_obstacle_margin_m``
        (same sides as :meth:`corridor` for the same reference)."""
        cfg = self.config
        all_lanes = (0, self.road.lanes.count - 1)
        return self._bounds(
            stations_m, all_lanes, reference_m, obstacles, host_station_m, host_speed_mps,
            cfg.hard_edge_margin_m, cfg.hard_obstacle_margin_m,
        )  # fmt: skip

    def _bounds(
        self,
        stations_m: np.ndarray,
        lanes: tuple[int, int],
        reference_m: np.ndarray,
        obstacles: tuple[RoadObstacle, ...],
        host_station_m: float,
        host_speed_mps: float,
        edge_margin_m: float,
        obstacle_margin_m: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        lanes_obj = self.road.lanes
        lo_lane, hi_lane = min(lanes), max(lanes)
        half = 0.5 * self.vehicle_width_m + edge_margin_m
        right = lanes_obj.lane_right_edge_offset_m(lo_lane) + half
        left = lanes_obj.lane_left_edge_offset_m(hi_lane) - half
        lower = np.full(stations_m.shape, right)
        upper = np.full(stations_m.shape, left)
        margin_lat = 0.5 * self.vehicle_width_m + obstacle_margin_m
        road_right = lanes_obj.right_edge_offset_m + half
        road_left = lanes_obj.left_edge_offset_m - half
        for ob in obstacles:
            span = ob.occupied_stations(
                host_station_m,
                host_speed_mps,
                self.vehicle_length_m,
                self.config.obstacle_longitudinal_margin_m,
            )
            if span is None:
                continue
            mask = (stations_m >= span[0]) & (stations_m <= span[1])
            if not mask.any():
                continue
            ob_left = ob.offset_m + 0.5 * ob.width_m
            ob_right = ob.offset_m - 0.5 * ob.width_m
            if ob_right - margin_lat >= road_left or ob_left + margin_lat <= road_right:
                continue  # entirely off the drivable road: irrelevant
            ref = float(np.mean(reference_m[mask]))
            if ref > ob_left:
                pass_left = True
            elif ref < ob_right:
                pass_left = False
            else:
                pass_left = (road_left - ob_left) >= (ob_right - road_right)
            if pass_left:
                lower[mask] = np.maximum(lower[mask], ob_left + margin_lat)
            else:
                upper[mask] = np.minimum(upper[mask], ob_right - margin_lat)
        return lower, upper

    # ---- solve ---------------------------------------------------------------------------
    def plan(
        self,
        stations_m: np.ndarray,
        reference_m: np.ndarray,
        lower_m: np.ndarray,
        upper_m: np.ndarray,
        *,
        start_offset_m: float,
        start_heading_rel_rad: float = 0.0,
        start_curvature_1pm: float | None = None,
        weights: PathWeights | None = None,
        host_speed_mps: float = 0.0,
        hard_lower_m: np.ndarray | None = None,
        hard_upper_m: np.ndarray | None = None,
    ) -> PathResult:
        """Solve eq. 19 on ``stations_m`` (uniform) for the reference Ld and corridor Dr, Dl.

        The corridor (``lower_m``, ``upper_m``: lane edges, obstacles, with their margins) is
        soft: an exact L1 penalty ``corridor_violation_weight`` per metre of violation and
        metre of road, so that a tight start (the host at the corridor edge, heading out, with
        its curvature pinned) costs a few centimetres of margin instead of a curvature spike
        or a non-converging solve. The hard bounds are the physical ones, ``hard_lower_m`` /
        ``hard_upper_m`` (default: the drivable road, see :meth:`physical_corridor`).

        The path starts at offset ``start_offset_m`` with heading ``start_heading_rel_rad``
        relative to the road (spline D_0 pinned) and, if given, path curvature
        ``start_curvature_1pm`` (spline second derivative at the start pinned instead of the
        natural condition): consecutive plans then join with continuous curvature.
        ``weights`` overrides the configured λ1..λ5 for this plan (lane changes);
        ``host_speed_mps`` sets the re-entry distance (max(reentry_distance_m, v ·
        reentry_time_s)).
        """
        s = np.asarray(stations_m, dtype=float)
        N = s.size
        if N < 4 or not np.all(np.isfinite(s)):
            raise ValueError("need at least 4 finite stations")
        ds = (s[-1] - s[0]) / (N - 1)
        if not ds > 0 or np.max(np.abs(np.diff(s) - ds)) > 1e-6 * max(1.0, ds):
            raise ValueError("stations must be uniformly spaced and increasing")
        Ld = np.broadcast_to(np.asarray(reference_m, dtype=float), (N,)).copy()
        lo = np.broadcast_to(np.asarray(lower_m, dtype=float), (N,)).copy()
        hi = np.broadcast_to(np.asarray(upper_m, dtype=float), (N,)).copy()
        road_lo, road_hi = self.physical_corridor(s, Ld)  # the drivable road
        hard_lo = np.broadcast_to(
            np.asarray(road_lo if hard_lower_m is None else hard_lower_m, dtype=float), (N,)
        ).copy()
        hard_hi = np.broadcast_to(
            np.asarray(road_hi if hard_upper_m is None else hard_upper_m, dtype=float), (N,)
        ).copy()
        for name, arr in (
            ("reference", Ld), ("lower", lo), ("upper", hi),
            ("hard lower", hard_lo), ("hard upper", hard_hi),
        ):  # fmt: skip
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"path {name} must be finite")
        L0 = float(start_offset_m)
        psi = float(start_heading_rel_rad)
        if not (math.isfinite(L0) and math.isfinite(psi)) or abs(psi) >= 0.5 * math.pi:
            raise ValueError("start offset/heading must be finite, |heading| < 90 deg")
        kbar, kbar_rate = cell_curvature(self.road, s)
        k0, kr0 = float(kbar[0]), float(kbar_rate[0])
        A0 = 1.0 - k0 * L0
        dL0 = A0 * math.tan(psi)  # eq. 17 inverted: heading relative to the road
        ddL0 = 0.0  # natural condition of Appendix 1
        if start_curvature_1pm is not None:
            kp = float(start_curvature_1pm)
            if not math.isfinite(kp):
                raise ValueError("start curvature must be finite")
            dA0 = -kr0 * L0 - k0 * dL0
            ddL0 = (kp * (A0 * A0 + dL0 * dL0) ** 1.5 + dL0 * (dA0 - dL0 * k0)) / A0 - A0 * k0
        # re-entry: the corridor widens near the start to contain the host (no more: room
        # beyond the host fed each plan's excursion into the next one, replan after replan),
        # the hard bounds also to contain the lateral excursion of its heading
        lo, hi = self._reentry(s, lo, hi, L0, 0.0, host_speed_mps)
        hard_lo, hard_hi = self._reentry(s, hard_lo, hard_hi, L0, dL0, host_speed_mps)
        # the drivable road: widening must lead back, not let the plan drift out, unless the
        # host already is out; and the corridor never reaches beyond the hard bounds
        hard_lo = np.maximum(hard_lo, np.minimum(road_lo, L0))
        hard_hi = np.minimum(hard_hi, np.maximum(road_hi, L0))
        lo, hi = np.maximum(lo, hard_lo), np.minimum(hi, hard_hi)
        hard_lo[0] = hard_hi[0] = L0  # the pinned start (QP row 0)
        bad = np.flatnonzero((lo > hi + 1e-9) | (hard_lo > hard_hi + 1e-9))
        if bad.size:
            return self._fallback(s, Ld, lo, hi, L0, "bounds_infeasible", float(s[bad[0]]))
        pq = self._qps.get(N)
        if pq is None:
            pq = self._qps[N] = _PathQp(N, self._settings)
        qp = pq.qp
        Px, q = self._cost(pq, s, ds, Ld, weights or self.config.weights, kbar)
        qp.set_bounds("hard", hard_lo, hard_hi)
        qp.fix("hard", L0, at=0)
        qp.fix("slope_system", 0.0)
        qp.fix("curvature_system", 0.0)
        m0 = ddL0 * ds * ds  # t-parametrised second derivative at the start
        qp.fix("curvature_system", m0, at=0)  # T row 0: m_0 = m0
        qp.fix("slope_system", -0.5 * m0, at=0)  # M row 0: 2 D_0 + D_1 - 3 (L_1 - L_0) = -m_0/2
        if self.config.pin_terminal_heading:  # end parallel to the reference: the path
            qp.fix("terminal_heading", Ld[-1] - Ld[-2])  # must complete the road's turn
        else:
            qp.set_bounds("terminal_heading", -np.inf, np.inf)
        if self.config.pin_heading:
            qp.fix("start_heading", dL0 * ds)
        else:
            qp.set_bounds("start_heading", -np.inf, np.inf)
        kb = kbar * ds * ds
        qp.set_bounds("peak_upper", -np.inf, -kb)
        qp.set_bounds("peak_lower", -kb, np.inf)
        qp.set_bounds("corridor_lower", lo, np.inf)
        qp.set_bounds("corridor_upper", -np.inf, hi)
        qp.set_bounds("slack", 0.0, np.inf)
        qp.set_P(Px)
        qp.q[:] = q
        warm_x, warm_y = self._warm_start(pq, s)
        sol = qp.solve(warm_x, warm_y)
        x = sol.x
        ok = sol.status in (QpStatus.SOLVED, QpStatus.SOLVED_INACCURATE)
        if ok:
            L = qp.variables(x, "L")
            viol = max(float(np.max(hard_lo - L)), float(np.max(L - hard_hi)), 0.0)
            ok = viol < 1e-3 if sol.status == QpStatus.SOLVED else viol < 1e-4
        if not ok:
            pq.prev_stations = None
            return self._fallback(s, Ld, lo, hi, L0, f"osqp_{sol.status_text}", math.nan)
        pq.prev_stations, pq.prev_x, pq.prev_y = s.copy(), x, sol.y
        L = np.clip(qp.variables(x, "L"), hard_lo, hard_hi)
        dL = qp.variables(x, "D") / ds
        ddL = qp.variables(x, "m") / ds**2
        outside = max(float(np.max(lo - L)), float(np.max(L - hi)), 0.0)
        return self._result(
            s, L, dL, ddL, lo, hi, Ld, solved=True, status=sol.status_text,
            iterations=sol.iterations, solve_time_s=sol.run_time_s,
            corridor_violation_m=outside,
        )  # fmt: skip

    def _reentry(
        self, s: np.ndarray, lo: np.ndarray, hi: np.ndarray, L0: float, dL0: float, v: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Bounds widened near the start to contain the host and its heading excursion.

        If the host is outside the bounds, or heading out of them so that even turning back
        with the curvature ``reentry_curvature_1pm`` would cross them, the bounds near the
        start widen to the furthest lateral point of that turn and blend back with a quintic
        smoothstep (zero slope and curvature at the start) over max(reentry_distance_m, v ·
        reentry_time_s): a host slightly out is led back smoothly.
        """
        cfg = self.config
        excursion = math.copysign(
            min(dL0 * dL0 / (2.0 * cfg.reentry_curvature_1pm), cfg.reentry_max_excursion_m), dL0
        )
        L_far = L0 + excursion
        d_re = max(cfg.reentry_distance_m, v * cfg.reentry_time_s)
        sig = np.clip((s - s[0]) / d_re, 0.0, 1.0)
        blend = sig**3 * (10.0 - 15.0 * sig + 6.0 * sig * sig)
        a, b = min(L0, L_far), max(L0, L_far)
        return np.minimum(lo, a + (lo - a) * blend), np.maximum(hi, b + (hi - b) * blend)

    def _cost(self, qp: _PathQp, s: np.ndarray, ds: float, Ld: np.ndarray, w: PathWeights, kbar):
        """P values (entry order of _PathQp.P) and q for eq. 19 on this road window."""
        N = qp.N
        xc, yc, th, _ = self.road.pose(s)
        nx, ny = -np.sin(th), np.cos(th)
        deg = np.full(N, 2.0)
        deg[[0, -1]] = 1.0
        # B² (eq. 5): Δs Σ (L - Ld)², weight raised towards the horizon end (terminal region)
        cfg = self.config
        frac = (s - s[0]) / (s[-1] - s[0])
        if cfg.terminal_fraction > 0:
            ramp = np.clip((frac - (1.0 - cfg.terminal_fraction)) / cfg.terminal_fraction, 0, 1)
        else:
            ramp = np.zeros(N)
        cB = 2.0 * w.lane_keeping * ds * (1.0 + (cfg.terminal_weight_factor - 1.0) * ramp**2)
        diag_LL = cB.copy()
        qL = -cB * Ld
        # S² (eq. 6-9): (1/Δs) Σ |ΔR_c + n_{i+1} L_{i+1} - n_i L_i|²
        cS = 2.0 * w.length / ds
        dxc, dyc = np.diff(xc), np.diff(yc)
        diag_LL += cS * deg
        off_LL = -cS * (nx[:-1] * nx[1:] + ny[:-1] * ny[1:])
        qL[1:] += cS * (dxc * nx[1:] + dyc * ny[1:])
        qL[:-1] -= cS * (dxc * nx[:-1] + dyc * ny[:-1])
        # P² (eq. 18): (1/Δs) Σ (L_i - L_{i-1})²
        cP = 2.0 * w.heading / ds
        diag_LL += cP * deg
        off_LL -= cP
        # K²: Δs Σ (κ̄ + κ̄² L + m / Δs²)²   (m: t-parametrised second derivative of L)
        cK = 2.0 * w.curvature * ds
        a, b, c = kbar * kbar, 1.0 / ds**2, kbar
        diag_LL += cK * a * a
        P_Lm = cK * a * b
        P_mm = np.full(N, cK * b * b)
        qL += cK * a * c
        qd = np.zeros(N)
        qm = cK * b * c
        # peak curvature (extension, λ5): H t², t >= |κ̄ + L''| at every point; tau = Δs² t
        P_tau = 2.0 * w.peak_curvature * (s[-1] - s[0]) / ds**4
        u2 = _SLACK_UNIT_M * _SLACK_UNIT_M
        P_ee = np.full(N, 2.0 * self.config.corridor_violation_quadratic_weight * ds * u2)
        vals = np.concatenate((diag_LL, off_LL, P_Lm, P_mm, [P_tau], P_ee))
        # soft corridor: exact L1 penalty Δs Σ e (e >= the violation at each point)
        qe = np.full(N, self.config.corridor_violation_weight * ds * _SLACK_UNIT_M)
        return qp.P.data(vals), np.concatenate((qL, qd, qm, [0.0], qe))

    @staticmethod
    def _warm_start(pq: _PathQp, s: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Previous solution (primal and dual) shifted to the new stations (None: none)."""
        if pq.prev_stations is None or pq.prev_x is None or pq.prev_y is None:
            return None, None
        return (
            _shift(pq.prev_x, pq.qp.cols, pq.N, pq.prev_stations, s),
            _shift(pq.prev_y, pq.qp.rows, pq.N, pq.prev_stations, s),
        )

    def _fallback(
        self,
        s: np.ndarray,
        Ld: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        L0: float,
        reason: str,
        blocked: float,
    ) -> PathResult:
        """Reference path blended smoothly (C2 smoothstep) from the host offset; flagged."""
        N = s.size
        ds = (s[-1] - s[0]) / (N - 1)
        sig = np.clip((s - s[0]) / self.config.reentry_distance_m, 0.0, 1.0)
        blend = 1.0 - sig**3 * (10.0 - 15.0 * sig + 6.0 * sig * sig)
        L = Ld + (L0 - Ld[0]) * blend
        feasible = lo <= hi
        L = np.where(feasible, np.clip(L, lo, hi), L)
        mats = natural_spline_matrices(N, ds)
        dL, ddL = mats.G @ L, mats.H @ L
        return self._result(
            s, L, dL, ddL, lo, hi, Ld, solved=False, status=reason, blocked_station_m=blocked
        )

    def _result(self, s, L, dL, ddL, lo, hi, Ld, *, solved: bool, status: str, **extra):
        """A PathResult with the path's world geometry (solved, or the flagged fallback)."""
        xw, yw, th, curv, arc = path_geometry(self.road, s, L, dL, ddL)
        return PathResult(
            stations_m=s, offset_m=L, slope=dL, offset_curvature_1pm=ddL, x_m=xw, y_m=yw,
            heading_rad=th, curvature_1pm=curv, arc_length_m=arc, lower_m=lo, upper_m=hi,
            reference_m=Ld, solved=solved, fallback=not solved, status=status, **extra,
        )  # fmt: skip
