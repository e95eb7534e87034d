"""Path QP (eqs. 4-19): straight/curve behaviour, Test 1 geometry, bounds, fallback, solver."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from ecu.calib.planning_config import load_planning_config
from ecu.calib.road import Road, load_road
from ecu.planning.path import PathPlanner, RoadObstacle, cell_curvature, path_geometry

ROOT = Path(__file__).resolve().parents[1]
CFG = load_planning_config(ROOT / "ecu/calib/data/ecu/planning.yaml").path
WIDTH, LENGTH = 1.85, 5.0


def planner(map_name: str, **overrides) -> PathPlanner:
    cfg = dataclasses.replace(CFG, **overrides) if overrides else CFG
    return PathPlanner(
        load_road(ROOT / "ecu/calib/data/maps" / f"{map_name}.yaml"),
        cfg,
        vehicle_width_m=WIDTH,
        vehicle_length_m=LENGTH,
    )


def lane_keep(pp: PathPlanner, s0: float, lane: int = 0, **kw):
    s = pp.stations(s0)
    Ld = np.full(s.size, pp.road.lane_centre_offset_m(lane))
    lo, hi = pp.corridor(s, (lane, lane), Ld)
    return pp.plan(s, Ld, lo, hi, start_offset_m=kw.pop("L0", Ld[0]), **kw)


def test_straight_road_keeps_the_reference_exactly():
    pp = planner("t4_straight")
    for lane in (0, 1):
        r = lane_keep(pp, 20.0, lane)
        assert r.solved and not r.fallback
        assert np.max(np.abs(r.offset_m - pp.road.lane_centre_offset_m(lane))) < 1e-3
        assert np.max(np.abs(r.curvature_1pm)) < 1e-5
        assert np.max(np.abs(r.heading_rad)) < 1e-4


def test_curve_cuts_curvature_inside_lane_bounds():
    """Full 90 deg bend in the window: smoother and lower-peak curvature than the lane centre."""
    pp = planner("t3_bend90")
    r = lane_keep(pp, 60.0)  # window 60..210 m holds the whole bend (100..178.5 m)
    assert r.solved
    s = r.stations_m
    Ld = np.full(s.size, pp.road.lane_centre_offset_m(0))
    _, _, _, k_lane, _ = path_geometry(pp.road, s, Ld, np.zeros_like(s), np.zeros_like(s))
    peak = np.max(np.abs(r.curvature_1pm))
    assert peak < 1.0 / 50.0  # below the centreline's curvature (R = 50 m)
    assert peak < np.max(np.abs(k_lane))  # and below the lane centre's (R = 51.9 m)
    # the curvature ramps instead of stepping (the first interval joins the pinned start
    # curvature, here the natural condition L'' = 0)
    dk = np.abs(np.diff(r.curvature_1pm))[1:-1]
    assert np.max(dk) < 0.15 * np.max(np.abs(np.diff(k_lane)))
    # the corridor is soft (exact L1 penalty): held to the solver tolerance
    assert np.all(r.offset_m >= r.lower_m - 1e-3) and np.all(r.offset_m <= r.upper_m + 1e-3)
    half = 0.5 * WIDTH
    assert np.all(r.offset_m - half >= pp.road.lanes.lane_right_edge_offset_m(0))
    assert np.all(r.offset_m + half <= pp.road.lanes.lane_left_edge_offset_m(0))
    assert np.max(r.offset_m) - np.min(r.offset_m) > 0.5  # it does use the lane


def _box(cx, cy, heading, length, width):
    c, s = math.cos(heading), math.sin(heading)
    dx = np.array([1, 1, -1, -1]) * 0.5 * length
    dy = np.array([1, -1, -1, 1]) * 0.5 * width
    return np.column_stack((cx + c * dx - s * dy, cy + s * dx + c * dy))


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex quadrilaterals."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def test_paper_test1_collision_free_smooth_path():
    """Cubic road, static obstacle 100 m ahead in the host lane, goal 200 m ahead, same lane."""
    pp = planner("t1_cubic", horizon_m=200.0)
    road = pp.road
    host_L = road.lane_centre_offset_m(0)  # -2.0 m: right lane (lane width 4 m)
    assert host_L == pytest.approx(-2.0)
    s = pp.stations(0.0)
    Ld = np.full(s.size, host_L)
    obstacle = RoadObstacle(station_m=100.0, offset_m=-2.0, length_m=5.0, width_m=1.9)
    lo, hi = pp.corridor(s, (0, 1), Ld, (obstacle,), host_station_m=0.0, host_speed_mps=15.0)
    r = pp.plan(s, Ld, lo, hi, start_offset_m=host_L)
    assert r.solved and not r.fallback
    # goal reached: back in the lane centre at 200 m
    assert abs(r.offset_m[-1] - host_L) < 0.05
    # collision free: host footprint along the path never overlaps the obstacle
    ox, oy = road.to_world(100.0, -2.0)
    obox = _box(ox, oy, road.heading(100.0), 5.0, 1.9)
    fine = np.linspace(0.0, 200.0, 2001)
    L = np.interp(fine, s, r.offset_m)
    xs, ys = road.to_world(fine, L)
    hs = np.interp(fine, s, r.heading_rad)
    for x, y, h in zip(xs, ys, hs, strict=True):
        assert not _overlap(_box(x, y, h, LENGTH, WIDTH), obox)
    # lateral clearance to the obstacle side at its station
    assert np.interp(100.0, s, r.offset_m) - 0.5 * WIDTH > -2.0 + 0.95 + 0.3
    # inside the road
    assert np.all(r.offset_m + 0.5 * WIDTH < road.left_edge_offset_m)
    assert np.all(r.offset_m - 0.5 * WIDTH > road.right_edge_offset_m)
    # smooth: bounded curvature and curvature rate, no kinks
    assert np.max(np.abs(r.curvature_1pm)) < 0.01
    assert np.max(np.abs(np.diff(r.curvature_1pm) / np.diff(s))) < 2e-3


def test_start_is_pinned_to_host_offset_heading_and_curvature():
    pp = planner("t3_bend90")
    r = lane_keep(pp, 120.0, L0=-1.5, start_heading_rel_rad=0.02, start_curvature_1pm=0.015)
    assert r.offset_m[0] == pytest.approx(-1.5, abs=1e-6)
    assert r.heading_rad[0] - pp.road.heading(120.0) == pytest.approx(0.02, abs=1e-5)
    assert r.curvature_1pm[0] == pytest.approx(0.015, abs=1e-6)


def test_host_outside_corridor_is_led_back_not_infeasible():
    pp = planner("t4_straight")
    r = lane_keep(pp, 10.0, L0=-0.3)  # 1.6 m left of the lane centre, corridor ends at -1.125
    assert r.solved and not r.fallback
    assert r.offset_m[0] == pytest.approx(-0.3, abs=1e-6)
    far = r.stations_m - r.stations_m[0] > CFG.reentry_distance_m
    assert np.all(r.offset_m[far] <= r.upper_m[far] + 1e-4)


def test_replanning_is_consistent_on_the_overlap():
    pp = planner("t3_bend90")
    road = pp.road
    r0 = lane_keep(pp, 100.0)
    for shift in (1.5, 1.6, 4.0):
        s1 = 100.0 + shift
        L0 = float(np.interp(s1, r0.stations_m, r0.offset_m))
        th = float(np.interp(s1, r0.stations_m, r0.heading_rad)) - road.heading(s1)
        k = float(np.interp(s1, r0.stations_m, r0.curvature_1pm))
        r1 = lane_keep(pp, s1, L0=L0, start_heading_rel_rad=th, start_curvature_1pm=k)
        near = r1.stations_m < 200.0
        prev = np.interp(r1.stations_m[near], r0.stations_m, r0.offset_m)
        assert np.max(np.abs(r1.offset_m[near] - prev)) < 0.01


def test_obstacle_side_and_corridor():
    pp = planner("t4_straight")
    s = pp.stations(0.0)
    Ld = np.full(s.size, -1.875)
    # obstacle in the left lane next to the host's reference: only the upper bound shrinks
    left = RoadObstacle(station_m=60.0, offset_m=1.0, length_m=5.0, width_m=1.9)
    lo, hi = pp.corridor(s, (0, 1), Ld, (left,))
    at = (s > 50) & (s < 70)
    assert np.all(hi[at] == pytest.approx(1.0 - 0.95 - 0.5 * WIDTH - CFG.obstacle_lateral_margin_m))
    assert np.all(lo == pytest.approx(-3.75 + 0.5 * WIDTH + CFG.edge_margin_m))
    assert np.all(hi[s < 40] == pytest.approx(3.75 - 0.5 * WIDTH - CFG.edge_margin_m))
    # an obstacle the host never catches (faster, ahead) does not shrink anything
    fast = RoadObstacle(station_m=30.0, offset_m=-1.875, length_m=5.0, width_m=1.9, speed_mps=30.0)
    lo2, hi2 = pp.corridor(s, (0, 1), Ld, (fast,), host_station_m=0.0, host_speed_mps=20.0)
    assert np.all(lo2 == lo[0]) and np.all(hi2 == hi[0])


def test_occupied_stations_prediction():
    ob = RoadObstacle(station_m=50.0, offset_m=0.0, length_m=5.0, width_m=1.9, speed_mps=15.0)
    lo, hi = ob.occupied_stations(0.0, 20.0, 5.0, 5.0)  # catches up at 4x the gap
    assert lo == pytest.approx((50.0 - 10.0) / 0.25) and hi == pytest.approx((50.0 + 10.0) / 0.25)
    static = RoadObstacle(station_m=50.0, offset_m=0.0, length_m=5.0, width_m=1.9)
    assert static.occupied_stations(0.0, 20.0, 5.0, 5.0) == pytest.approx((40.0, 60.0))
    alongside = RoadObstacle(station_m=2.0, offset_m=0.0, length_m=5.0, width_m=1.9, speed_mps=25.0)
    lo, hi = alongside.occupied_stations(0.0, 20.0, 5.0, 1.0)
    assert lo < 0.0 and hi == math.inf
    assert (
        RoadObstacle(
            station_m=-30.0, offset_m=0.0, length_m=5.0, width_m=1.9, speed_mps=10.0
        ).occupied_stations(0.0, 20.0, 5.0, 5.0)
        is None
    )
    with pytest.raises(ValueError):
        RoadObstacle(station_m=float("nan"), offset_m=0.0, length_m=5.0, width_m=1.9)


def test_blocked_corridor_is_rejected_before_solving_with_flagged_fallback():
    pp = planner("t4_straight")
    s = pp.stations(0.0)
    Ld = np.full(s.size, -1.875)
    blocker = RoadObstacle(station_m=80.0, offset_m=-1.875, length_m=5.0, width_m=1.9)
    lo, hi = pp.corridor(s, (0, 0), Ld, (blocker,))
    assert np.any(lo > hi)
    r = pp.plan(s, Ld, lo, hi, start_offset_m=-1.875)
    assert r.fallback and not r.solved and r.status == "bounds_infeasible"
    assert 60.0 < r.blocked_station_m < 80.0
    assert np.allclose(r.offset_m, -1.875)  # the defined fallback: the reference (lane centre)
    assert r.iterations == 0


def test_fallback_blends_from_host_offset():
    pp = planner("t4_straight")
    s = pp.stations(0.0)
    Ld = np.full(s.size, -1.875)
    lo, hi = np.full(s.size, 1.0), np.full(s.size, -1.0)  # nonsense bounds: infeasible
    r = pp.plan(s, Ld, lo, hi, start_offset_m=-1.0)
    assert r.fallback and r.offset_m[0] == pytest.approx(-1.0)
    assert np.allclose(r.offset_m[s > CFG.reentry_distance_m], -1.875)
    assert np.all(np.abs(np.diff(r.offset_m)) < 0.15)


def test_same_sequence_gives_identical_plans():
    outs = []
    for _ in range(2):
        pp = planner("t5_curved")
        seq = [lane_keep(pp, s0, lane=1) for s0 in (0.0, 2.0, 4.0, 100.0, 102.0)]
        outs.append(np.concatenate([r.offset_m for r in seq]))
    assert np.array_equal(outs[0], outs[1])


def _reference_qp_solution(pp: PathPlanner, r) -> np.ndarray:
    """Solve the planner's own QP data with Clarabel (independent interior-point solver)."""
    import clarabel

    N = r.stations_m.size
    pq = pp._qps[N]
    Px, q = pp._cost(
        pq,
        r.stations_m,
        r.stations_m[1] - r.stations_m[0],
        r.reference_m,
        pp.config.weights,
        cell_curvature(pp.road, r.stations_m)[0],
    )
    P = pq.P.matrix(Px)
    A = pq.qp.A_matrix()
    lo, up = pq.qp.l.copy(), pq.qp.u.copy()
    eq = lo == up
    fin_u = ~eq & np.isfinite(up)
    fin_l = ~eq & np.isfinite(lo)
    Aeq, Au, Al = A[eq], A[fin_u], -A[fin_l]
    AA = sp.vstack([Aeq, Au, Al], format="csc")
    b = np.concatenate((up[eq], up[fin_u], -lo[fin_l]))
    cones = [clarabel.ZeroConeT(Aeq.shape[0]), clarabel.NonnegativeConeT(Au.shape[0] + Al.shape[0])]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    sol = clarabel.DefaultSolver(P, q, AA, b, cones, settings).solve()
    assert str(sol.status) == "Solved"
    return np.asarray(sol.x)[:N]


@pytest.mark.parametrize(("map_name", "s0"), [("t3_bend90", 60.0), ("t5_curved", 30.0)])
def test_osqp_solution_matches_clarabel(map_name, s0):
    pp = planner(map_name)
    r = lane_keep(pp, s0)
    L_ref = _reference_qp_solution(pp, r)
    assert np.max(np.abs(r.offset_m - L_ref)) < 1e-2  # OSQP eps 1e-4: a few mm


def test_output_curvature_matches_numerical_curvature_of_world_points():
    pp = planner("t5_curved")
    r = lane_keep(pp, 50.0, lane=1)
    from scipy.interpolate import CubicSpline

    arc = r.arc_length_m
    cx, cy = CubicSpline(arc, r.x_m), CubicSpline(arc, r.y_m)
    num = cx(arc, 1) * cy(arc, 2) - cy(arc, 1) * cx(arc, 2)
    inner = slice(5, -5)
    assert np.max(np.abs(num[inner] - r.curvature_1pm[inner])) < 2e-4
    hd = np.arctan2(cy(arc, 1), cx(arc, 1))
    assert np.max(np.abs(hd[inner] - r.heading_rad[inner])) < 1e-3


def test_bad_input():
    pp = planner("t4_straight")
    s = pp.stations(0.0)
    Ld = np.full(s.size, -1.875)
    with pytest.raises(ValueError):
        pp.plan(s[::-1], Ld, Ld - 1, Ld + 1, start_offset_m=0.0)
    with pytest.raises(ValueError):
        pp.plan(s, Ld, Ld - 1, Ld + np.nan, start_offset_m=0.0)
    with pytest.raises(ValueError):
        pp.plan(s, Ld, Ld - 1, Ld + 1, start_offset_m=0.0, start_heading_rel_rad=2.0)
    with pytest.raises(ValueError):
        PathPlanner(
            Road.from_segments([{"type": "straight", "length_m": 10}]),
            CFG,
            vehicle_width_m=0,
            vehicle_length_m=5,
        )


def test_clothoid_hairpin_tight_start_solves_with_soft_corridor():
    """Regression (clothoid_road, R = 60 m hairpin): the host 6 cm outside its corridor at the
    outer edge, heading out, with the previous plan's curvature pinned. With a hard corridor
    the bound multipliers reached 1e3-1e4 and OSQP hit max_iter (fallback, then SAFE_STOP);
    the soft corridor solves it, leaves the corridor by a few cm only and stays on the road."""
    pp = planner("clothoid_loop")
    for s0, L0, psi, k0, v in (
        (742.7, -2.586, -0.0119, 0.0211, 11.3),
        (739.3, -2.556, -0.0263, 0.0211, 12.4),
    ):
        s = pp.stations(s0)
        Ld = np.full(s.size, -1.875)
        lo, hi = pp.corridor(s, (0, 0), Ld)
        assert L0 < lo[0]  # starts outside the corridor
        r = pp.plan(
            s, Ld, lo, hi, start_offset_m=L0, start_heading_rel_rad=psi,
            start_curvature_1pm=k0, host_speed_mps=v,
        )  # fmt: skip
        assert r.solved and not r.fallback, r.status
        assert r.offset_m[0] == pytest.approx(L0, abs=1e-9)
        assert r.curvature_1pm[0] == pytest.approx(k0, abs=1e-4)
        assert 0.0 < r.corridor_violation_m < 0.1
        road_lo, _ = pp.physical_corridor(s, Ld)
        assert np.all(r.offset_m >= road_lo - 1e-4)  # hard: on the road
        far = r.stations_m - s0 > 40.0
        assert np.all(r.offset_m[far] >= lo[far] - 1e-3)  # led back into the corridor


def test_soft_corridor_is_exact_when_feasible_and_hard_bounds_are_physical():
    pp = planner("t4_straight")
    s = pp.stations(0.0)
    Ld = np.full(s.size, -1.875)
    ob = RoadObstacle(station_m=60.0, offset_m=1.0, length_m=5.0, width_m=1.9)
    lo, hi = pp.corridor(s, (0, 1), Ld, (ob,))
    p_lo, p_hi = pp.physical_corridor(s, Ld, (ob,))
    at = (s > 50) & (s < 70)
    half = 0.5 * WIDTH
    assert np.all(p_hi[at] == pytest.approx(1.0 - 0.95 - half - CFG.hard_obstacle_margin_m))
    assert np.all(p_lo == pytest.approx(-3.75 + half + CFG.hard_edge_margin_m))
    assert np.all(p_lo <= lo) and np.all(p_hi >= hi)  # the corridor lies inside
    # a target beyond the corridor edge: the path stops at the (soft) edge, not beyond it
    Ld_out = np.full(s.size, -2.9)
    r = pp.plan(s, Ld_out, lo, hi, start_offset_m=-1.875, hard_lower_m=p_lo, hard_upper_m=p_hi)
    assert r.solved and r.corridor_violation_m < 1e-3
    assert np.min(r.offset_m) == pytest.approx(lo[0], abs=1e-3)
    # a host start beyond the physical bound (already off the road) is still contained
    r2 = pp.plan(s, Ld, lo, hi, start_offset_m=-3.0)
    assert r2.solved and r2.offset_m[0] == pytest.approx(-3.0)
    with pytest.raises(ValueError):
        pp.plan(s, Ld, lo, hi, start_offset_m=-1.875, hard_lower_m=p_lo + np.nan)


def test_hard_margins_must_not_exceed_the_corridor_margins(tmp_path):
    from ecu.calib.loader import ConfigError

    text = (ROOT / "ecu/calib/data/ecu/planning.yaml").read_text()
    bad = tmp_path / "planning.yaml"
    bad.write_text(text.replace("hard_obstacle_margin_m: 0.1", "hard_obstacle_margin_m: 0.9"))
    with pytest.raises(ConfigError, match="path.hard_obstacle_margin_m"):
        load_planning_config(bad)
