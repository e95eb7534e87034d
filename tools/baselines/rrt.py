"""RRT in road coordinates with steering constraints and spline smoothing (paper ref. 51).

The paper compares against an "improved RRT variant" with "searching angle constraints" and a
spline for smoothing (sec. 5.1, ref. 51). That reference is not at hand; this is the textbook
method (LaValle's RRT) with the automotive adaptations the paper names, written from their
description:

- the tree grows in the road's (s, L) frame (eq. 3), inside the path QP's corridor
  (:class:`FreeSpace`: road band minus the obstacles grown by half the vehicle width and the
  margins), so the road boundary is a hard constraint of every extension;
- a sample is the goal with probability ``goal_bias``, otherwise uniform over the corridor
  between the start and the goal stations; the nearest node (Euclidean in (s, L)) is extended
  by ``step_m`` towards it, its direction clamped by the *searching angle constraints*: the
  heading change per extension is at most ``step_m · max_curvature_1pm`` (the steering-angle
  limit δ_max = atan(κ_max · wheelbase) of a kinematic single track) and the heading relative
  to the road at most ``max_heading_deg``; an extension is kept if the straight edge is free
  (checked every ``collision_step_m``);
- a node within ``goal_connect_distance_m`` of the goal tries to reach it with the cubic
  L(s) that starts at the node's offset and heading and ends at the goal parallel to the road;
  the connection is accepted if its |L''| stays below ``max_curvature_1pm`` and it is free;
- post-processing: greedy shortcut (from each waypoint, the farthest later waypoint reachable by
  a free straight segment), then a C2 cubic spline L(s) through the remaining waypoints with
  the start and goal headings clamped to the road's; where the spline leaves the corridor the
  tree node halfway between the two bracketing waypoints is put back and the spline refitted.

What the paper's "improved" variant may have that this one lacks: a biased sampling along the
road (lane-centre or Gaussian sampling), RRT* rewiring or a cost-aware parent choice, and a
curvature-continuous steering function for every extension instead of straight edges.

Randomness: a ``numpy.random.Generator`` seeded by the ``seed`` argument of :meth:`plan`, so a
run is reproducible and 50 runs with seeds 0..49 differ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from ecu.calib.loader import rng
from tools.baselines.common import FreeSpace, PlannedPath, PlanningScenario

__all__ = ["RrtConfig", "RrtPlanner"]

_BATCH = 1024  # random numbers drawn per batch (fewer Python-level generator calls)


@dataclass(frozen=True)
class RrtConfig:
    """Parameters of :class:`RrtPlanner` (module docstring)."""

    step_m: float = field(default=4.0, metadata=rng(gt=0, le=50, doc="extension length"))
    max_curvature_1pm: float = field(
        default=0.02, metadata=rng(gt=0, le=1, doc="steering limit: heading change / step")
    )
    max_heading_deg: float = field(
        default=12.0, metadata=rng(gt=0, lt=90, doc="heading relative to the road")
    )
    goal_bias: float = field(default=0.1, metadata=rng(ge=0, le=1))
    max_iterations: int = field(default=30000, metadata=rng(ge=1))
    goal_connect_distance_m: float = field(
        default=30.0, metadata=rng(gt=0, doc="try the cubic goal connection within this")
    )
    collision_step_m: float = field(default=0.25, metadata=rng(gt=0, le=5))
    output_step_m: float = field(default=0.5, metadata=rng(gt=0, le=5))
    max_refinements: int = field(default=50, metadata=rng(ge=0))
    shortcut: bool = True


class RrtPlanner:
    """RRT with searching-angle constraints and shortcut + spline smoothing (ref. 51)."""

    method = "rrt"

    def __init__(self, config: RrtConfig | None = None) -> None:
        self.config = config or RrtConfig()

    def plan(self, sc: PlanningScenario, seed: int = 0) -> PlannedPath:
        """Plan from the start to the goal of ``sc`` with random stream ``seed``."""
        cfg = self.config
        fs = FreeSpace.from_scenario(sc)
        gen = np.random.default_rng(seed)
        s0, l0 = sc.start_station_m, sc.start_offset_m
        sg, lg = sc.goal_station_m, sc.goal_offset_m
        for name, (s, L) in (("start", (s0, l0)), ("goal", (sg, lg))):
            if not bool(fs.is_free(s, L)):
                return _failed(f"{name}_not_free", 0)
        n_max = cfg.max_iterations + 1
        S = np.empty(n_max)
        L = np.empty(n_max)
        TH = np.empty(n_max)
        PARENT = np.empty(n_max, dtype=np.int64)
        S[0], L[0], TH[0], PARENT[0] = s0, l0, 0.0, -1
        n = 1
        dth = cfg.step_m * cfg.max_curvature_1pm
        th_max = math.radians(cfg.max_heading_deg)
        goal_curve: np.ndarray | None = None
        it = 0
        u = np.empty((0, 3))
        for it in range(cfg.max_iterations):
            k = it % _BATCH
            if k == 0:
                u = gen.random((_BATCH, 3))
            if u[k, 0] < cfg.goal_bias:
                qs, ql = sg, lg
            else:
                qs = s0 + u[k, 1] * (sg - s0)
                ql = fs.lower_m + u[k, 2] * (fs.upper_m - fs.lower_m)
            j = int(np.argmin((S[:n] - qs) ** 2 + (L[:n] - ql) ** 2))
            th_j = TH[j]
            want = math.atan2(ql - L[j], qs - S[j])
            th = min(max(want, th_j - dth, -th_max), th_j + dth, th_max)
            ns = S[j] + cfg.step_m * math.cos(th)
            nl = L[j] + cfg.step_m * math.sin(th)
            if ns > sg or not fs.segment_free(S[j], L[j], ns, nl, cfg.collision_step_m):
                continue
            S[n], L[n], TH[n], PARENT[n] = ns, nl, th, j
            n += 1
            if sg - ns <= cfg.goal_connect_distance_m:
                goal_curve = self._connect(fs, ns, nl, th, sg, lg)
                if goal_curve is not None:
                    break
        if goal_curve is None:
            return _failed("goal_not_reached", it + 1, nodes=n)
        chain = [n - 1]
        while PARENT[chain[-1]] >= 0:
            chain.append(int(PARENT[chain[-1]]))
        chain.reverse()
        ws = np.concatenate((S[chain], goal_curve[0, 1:]))
        wl = np.concatenate((L[chain], goal_curve[1, 1:]))
        s_out, l_out, status, kept = self._smooth(fs, ws, wl)
        return PlannedPath(
            method=self.method,
            station_m=s_out,
            offset_m=l_out,
            success=status == "ok",
            status=status,
            iterations=it + 1,
            diagnostics={"nodes": n, "waypoints": int(ws.size), "kept_waypoints": kept},
        )

    def _connect(
        self, fs: FreeSpace, s: float, L: float, th: float, sg: float, lg: float
    ) -> np.ndarray | None:
        """Cubic L(s) from (s, L, tan th) to (sg, lg, slope 0), if gentle and free."""
        cfg = self.config
        d = sg - s
        if d <= 1e-6:
            return None
        m0 = math.tan(th)
        # Hermite cubic: L'' at both ends (L'' is linear, so these are its extremes)
        dd0 = (6.0 * (lg - L) - 4.0 * m0 * d) / (d * d)
        dd1 = (-6.0 * (lg - L) + 2.0 * m0 * d) / (d * d)
        if max(abs(dd0), abs(dd1)) > cfg.max_curvature_1pm:
            return None
        n = max(2, math.ceil(d / cfg.collision_step_m) + 1)
        t = np.linspace(0.0, 1.0, n)
        h00, h10, h01 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2
        ss = s + t * d
        ll = h00 * L + h10 * d * m0 + h01 * lg
        if not np.all(fs.is_free(ss, ll)):
            return None
        step = max(1, int(round(cfg.step_m / cfg.collision_step_m)))
        idx = np.unique(np.concatenate((np.arange(0, n, step), [n - 1])))
        return np.vstack((ss[idx], ll[idx]))

    def _smooth(
        self, fs: FreeSpace, ws: np.ndarray, wl: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, str, int]:
        """Greedy shortcut, then a clamped cubic spline L(s), refined until it is free."""
        cfg = self.config
        n = ws.size
        keep = [0]
        if cfg.shortcut:
            i = 0
            while i < n - 1:
                j = n - 1
                while j > i + 1 and not fs.segment_free(
                    ws[i], wl[i], ws[j], wl[j], cfg.collision_step_m
                ):
                    j -= 1
                keep.append(j)
                i = j
        else:
            keep = list(range(n))
        status = "ok"
        for _ in range(cfg.max_refinements + 1):
            ks = ws[keep]
            spline = CubicSpline(ks, wl[keep], bc_type=((1, 0.0), (1, 0.0)))
            m = max(int(math.ceil((ks[-1] - ks[0]) / cfg.output_step_m)), 3)
            s_out = np.linspace(ks[0], ks[-1], m + 1)
            dense = np.linspace(ks[0], ks[-1], max(int((ks[-1] - ks[0]) / 0.1), m) + 1)
            bad = ~fs.is_free(dense, spline(dense))
            if not bad.any():
                return s_out, spline(s_out), status, len(keep)
            k = int(np.searchsorted(ks, dense[int(np.argmax(bad))]))
            k = min(max(k, 1), len(keep) - 1)
            a, b = keep[k - 1], keep[k]
            if b - a <= 1:
                status = "smoothing_collides"
                break
            keep.insert(k, (a + b) // 2)
        else:
            status = "smoothing_collides"
        return s_out, spline(s_out), status, len(keep)


def _failed(status: str, iterations: int, **diag: int) -> PlannedPath:
    return PlannedPath(
        method=RrtPlanner.method,
        station_m=np.zeros(0),
        offset_m=np.zeros(0),
        success=False,
        status=status,
        iterations=iterations,
        diagnostics=dict(diag),
    )
