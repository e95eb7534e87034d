"""Elastic band on an artificial hazard potential (paper ref. 41; Quinlan & Khatib 1993).

The paper compares against "the elastic band based on artificial potential" (sec. 5.1, ref.
41), which "needs to build hazard potential map and solve nonlinear algebraic equation sets".
That reference is not at hand; this is the textbook elastic band in the form used for road
vehicles (a chain of nodes pulled straight by internal contraction forces and pushed by the
repulsive potential of obstacles and road boundaries, relaxed to equilibrium), written from
that description:

1. Hazard potential map. The path QP's free space (:class:`FreeSpace`: road band minus the
   obstacles grown by half the vehicle width and the margins) is rasterised on an (s, L) grid
   of the road (eq. 3 frame); two distance transforms (scipy.ndimage, Euclidean, anisotropic
   cells) give the signed clearance to the road boundaries and to the obstacles; each becomes
   a quadratic barrier V = k (1 - d/ρ)² for d < ρ (continued inside, 0 beyond the influence
   distance ρ), and the sum is interpolated by a bicubic spline (value, gradient, Hessian).
2. Band. N + 1 nodes p_i = (s_i, L_i) spaced ``node_spacing_m``; the first two and the last
   two are fixed (start and goal, each with the road's heading). The discrete energy
   Σ T/(2h) |p_{i+1} - p_i|² + Σ h V(p_i) gives the forces on a node

       F_i = (T/h) (p_{i-1} - 2 p_i + p_{i+1})  -  h (I - t_i t_iᵀ) ∇V(p_i),

   t_i the unit chord (p_{i+1} - p_{i-1}); as in Quinlan & Khatib only the normal component
   of the external force acts (the tangential one would bunch nodes), and the linear springs
   keep the spacing even. At equilibrium the band curvature is |∇V_n| / T.
3. Equilibrium F(p) = 0 (the nonlinear algebraic equation set, 2(N - 3) unknowns) by Newton
   with pseudo-transient continuation: (I/Δτ - J) δ = F, Δτ grown by twice the residual
   ratio (switched evolution relaxation with a base growth), J the analytic
   block-tridiagonal Jacobian, solved as a banded system. Initial band: the straight line
   from start to goal with the nodes inside an obstacle moved laterally to the middle of the
   wider free side (the coarse collision-free path Quinlan & Khatib deform).
4. Checks, on the map's clearance layer: every node free and every segment free (sampled
   every ``check_step_m``). Quinlan & Khatib guarantee the same with overlapping free-space
   bubbles (radius = clearance) and insert nodes where two bubbles do not overlap; with the
   fixed spacing here the sampled check replaces that condition (the smallest bubble is
   reported in the diagnostics).

What the paper's variant may have that this one lacks: moving-obstacle potentials over time,
node insertion/deletion while relaxing (the spacing is fixed here), and any vehicle-dynamics
force. There is no lane-keeping potential: the band is a
taut string around the obstacle, so it leaves the lane as early as the contraction allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.interpolate import RectBivariateSpline
from scipy.linalg import solve_banded

from ecu.calib.loader import rng
from tools.baselines.common import (
    FreeSpace,
    PlannedPath,
    PlanningScenario,
    endpoint_not_free,
    failed_path,
    rasterise,
)

__all__ = ["ElasticBandConfig", "ElasticBandPlanner", "HazardMap", "build_hazard_map"]


@dataclass(frozen=True)
class ElasticBandConfig:
    """Parameters of :class:`ElasticBandPlanner` (module docstring)."""

    node_spacing_m: float = field(default=1.0, metadata=rng(gt=0, le=20))
    tension: float = field(default=1.0, metadata=rng(gt=0, doc="T, contraction stiffness"))
    obstacle_gain: float = field(default=0.02, metadata=rng(ge=0, doc="k of the obstacle layer"))
    obstacle_influence_m: float = field(default=2.0, metadata=rng(gt=0, doc="ρ, obstacles"))
    edge_gain: float = field(default=0.02, metadata=rng(ge=0, doc="k of the road-edge layer"))
    edge_influence_m: float = field(default=0.5, metadata=rng(gt=0, doc="ρ, road edges"))
    map_cell_station_m: float = field(default=0.25, metadata=rng(gt=0, le=5))
    map_cell_offset_m: float = field(default=0.05, metadata=rng(gt=0, le=1))
    map_margin_m: float = field(
        default=10.0, metadata=rng(ge=0, doc="map extends this far beyond start and goal")
    )
    max_iterations: int = field(default=200, metadata=rng(ge=1))
    force_tolerance: float = field(default=1e-8, metadata=rng(gt=0))
    step_tolerance_m: float = field(default=1e-6, metadata=rng(gt=0))
    initial_pseudo_time: float = field(default=1.0, metadata=rng(gt=0))
    check_step_m: float = field(
        default=0.1, metadata=rng(gt=0, le=5, doc="segment check spacing on the map")
    )


@dataclass(frozen=True)
class HazardMap:
    """Bicubic hazard potential V(s, L) and the clearance map it was built from."""

    potential: RectBivariateSpline
    clearance: RectBivariateSpline
    s_m: np.ndarray
    L_m: np.ndarray


def _signed_distance(occupied: np.ndarray, sampling: tuple[float, float]) -> np.ndarray:
    """Signed distance of every cell to the occupied set (negative inside), half a cell
    offset so that the zero level lies between free and occupied cell centres."""
    half = 0.5 * min(sampling)
    if not occupied.any():
        return np.full(occupied.shape, 1e6)
    out = ndimage.distance_transform_edt(~occupied, sampling=sampling) - half
    inside = ndimage.distance_transform_edt(occupied, sampling=sampling) - half
    return np.where(occupied, -inside, out)


def _barrier(d: np.ndarray, influence_m: float) -> np.ndarray:
    x = np.maximum(influence_m - d, 0.0) / influence_m
    return x * x


def build_hazard_map(sc: PlanningScenario, fs: FreeSpace, cfg: ElasticBandConfig) -> HazardMap:
    """Step 1 of the module docstring: raster, distance transforms, barriers, bicubic fit."""
    road = sc.road
    grid = rasterise(
        fs,
        sc.start_station_m - cfg.map_margin_m,
        sc.goal_station_m + cfg.map_margin_m,
        cfg.map_cell_station_m,
        cfg.map_cell_offset_m,
        L_min_m=road.right_edge_offset_m,
        L_max_m=road.left_edge_offset_m,
        conservative=False,
    )
    sampling = (grid.ds_m, grid.dL_m)
    d_edge = _signed_distance(~grid.road_free, sampling)
    d_obs = _signed_distance(grid.road_free & ~grid.free, sampling)
    V = cfg.edge_gain * _barrier(d_edge, cfg.edge_influence_m)
    V += cfg.obstacle_gain * _barrier(d_obs, cfg.obstacle_influence_m)
    potential = RectBivariateSpline(grid.s_m, grid.L_m, V, kx=3, ky=3, s=0)
    clearance = RectBivariateSpline(grid.s_m, grid.L_m, np.minimum(d_edge, d_obs), kx=1, ky=1, s=0)
    return HazardMap(potential, clearance, grid.s_m, grid.L_m)


class ElasticBandPlanner:
    """Elastic band relaxed on a hazard potential map (module docstring)."""

    method = "elastic_band"

    def __init__(self, config: ElasticBandConfig | None = None) -> None:
        self.config = config or ElasticBandConfig()

    def plan(self, sc: PlanningScenario, seed: int = 0) -> PlannedPath:
        """Build the hazard map and relax the band from start to goal (``seed`` unused)."""
        del seed  # deterministic method; same signature as the other planners
        cfg = self.config
        fs = FreeSpace.from_scenario(sc)
        if (blocked := endpoint_not_free(sc, fs)) is not None:
            return _failed(blocked)
        hazard = build_hazard_map(sc, fs, cfg)
        P = self._initial_band(sc, fs)
        P, iterations, residual, converged = self._relax(P, hazard)
        s, L = P[:, 0], P[:, 1]
        status = "ok" if converged else "not_converged"
        bubbles = hazard.clearance.ev(s, L)
        seg_len = float(np.max(np.hypot(np.diff(s), np.diff(L))))
        k = max(int(math.ceil(seg_len / cfg.check_step_m)), 1)
        w = np.arange(k) / k
        ss = (s[:-1, None] + w * np.diff(s)[:, None]).ravel()
        ll = (L[:-1, None] + w * np.diff(L)[:, None]).ravel()
        if not np.all(np.diff(s) > 0):
            status = "band_folded"
        elif converged and np.min(bubbles) < 0.0:
            status = "node_in_collision"
        elif converged and np.min(hazard.clearance.ev(ss, ll)) < 0.0:
            status = "segment_in_collision"
        return PlannedPath(
            method=self.method,
            station_m=s,
            offset_m=L,
            success=status == "ok",
            status=status,
            iterations=iterations,
            diagnostics={
                "residual": residual,
                "nodes": int(s.size),
                "min_bubble_m": float(np.min(bubbles)),
            },
        )

    def _initial_band(self, sc: PlanningScenario, fs: FreeSpace) -> np.ndarray:
        h_req = self.config.node_spacing_m
        n = max(int(round(sc.length_m / h_req)), 6)
        h = sc.length_m / n
        s = sc.start_station_m + h * np.arange(n + 1)
        s[-1] = sc.goal_station_m
        L = np.linspace(sc.start_offset_m, sc.goal_offset_m, n + 1)
        for s_lo, s_hi, l_lo, l_hi in fs.boxes:
            hit = (s > s_lo - h) & (s < s_hi + h) & (L > l_lo) & (L < l_hi)
            room_left, room_right = fs.upper_m - l_hi, l_lo - fs.lower_m
            if not hit.any() or max(room_left, room_right) <= 0:
                continue
            L[hit] = l_hi + 0.5 * room_left if room_left >= room_right else l_lo - 0.5 * room_right
        # the road's heading at both ends: second and second-last nodes on the end offsets
        L[1], L[-2] = L[0], L[-1]
        return np.column_stack((s, L))

    def _forces(self, P: np.ndarray, hazard: HazardMap, h: float, jacobian: bool):
        """F at the free nodes 2..N-2 and (optionally) the banded Jacobian dF/dp."""
        cfg = self.config
        T = cfg.tension
        pm, p, pp = P[1:-3], P[2:-2], P[3:-1]
        ch = P[3:-1] - P[1:-3]
        ln = np.linalg.norm(ch, axis=1)
        t = ch / ln[:, None]
        pot = hazard.potential
        gs = pot.ev(p[:, 0], p[:, 1], dx=1)
        gl = pot.ev(p[:, 0], p[:, 1], dy=1)
        g = np.column_stack((gs, gl))
        gt = np.sum(g * t, axis=1)
        F = (T / h) * (pm - 2.0 * p + pp) - h * (g - gt[:, None] * t)
        if not jacobian:
            return F, None
        m = p.shape[0]
        H = np.empty((m, 2, 2))
        H[:, 0, 0] = pot.ev(p[:, 0], p[:, 1], dx=2)
        H[:, 1, 1] = pot.ev(p[:, 0], p[:, 1], dy=2)
        H[:, 0, 1] = H[:, 1, 0] = pot.ev(p[:, 0], p[:, 1], dx=1, dy=1)
        eye = np.eye(2)
        proj = eye - t[:, :, None] * t[:, None, :]  # I - t tᵀ
        diag = -(2.0 * T / h) * eye - h * (proj @ H)
        # d/dt [(g·t) t] = t gᵀ + (g·t) I; dt/dp_{i±1} = ±(I - t tᵀ)/|c|
        dchord = h * (t[:, :, None] * g[:, None, :] + gt[:, None, None] * eye) @ proj
        dchord /= ln[:, None, None]
        upper = (T / h) * eye + dchord  # dF_i / dp_{i+1}
        lower = (T / h) * eye - dchord  # dF_i / dp_{i-1}
        # banded storage (interleaved unknowns: 2 per node; bandwidth 3 on each side)
        nv = 2 * m
        ab = np.zeros((7, nv))
        u = 3
        for r in range(2):
            for c in range(2):
                rows = 2 * np.arange(m) + r
                cols = 2 * np.arange(m) + c
                ab[u + rows - cols, cols] = diag[:, r, c]
                ab[u + rows[:-1] - (cols[1:]), cols[1:]] = upper[:-1, r, c]
                ab[u + rows[1:] - (cols[:-1]), cols[:-1]] = lower[1:, r, c]
        return F, ab

    def _relax(self, P: np.ndarray, hazard: HazardMap) -> tuple[np.ndarray, int, float, bool]:
        """Step 3 of the module docstring (pseudo-transient Newton on F(p) = 0)."""
        cfg = self.config
        h = float(P[1, 0] - P[0, 0])
        P = P.copy()
        F, ab = self._forces(P, hazard, h, True)
        res = float(np.max(np.abs(F)))
        dtau = cfg.initial_pseudo_time
        for it in range(1, cfg.max_iterations + 1):
            A = -ab
            A[3] += 1.0 / dtau
            delta = solve_banded((3, 3), A, F.ravel())
            if not np.all(np.isfinite(delta)):
                return P, it, res, False
            P[2:-2] += delta.reshape(-1, 2)
            F, ab = self._forces(P, hazard, h, True)
            res_new = float(np.max(np.abs(F)))
            step = float(np.max(np.abs(delta)))
            # SER with a base growth: the band's long-wavelength modes are soft (eigenvalue
            # ~ T π² / (h N²)), a constant Δτ would creep along them without reducing F
            ratio = res / max(res_new, 1e-300)
            dtau = min(dtau * min(max(2.0 * ratio, 0.25), 100.0), 1e12)
            res = res_new
            if res < cfg.force_tolerance and step < cfg.step_tolerance_m:
                return P, it, res, True
            if not math.isfinite(res):
                return P, it, res, False
        return P, cfg.max_iterations, res, False


def _failed(status: str) -> PlannedPath:
    return failed_path(ElasticBandPlanner.method, status)
