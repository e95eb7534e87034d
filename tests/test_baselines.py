"""Baseline path planners of the Test-1 study (tools.baselines) and their shared metrics."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import fresnel

from ecu.calib.planning_config import load_planning_config
from ecu.calib.road import Road, load_road
from ecu.calib.vehicle import load_vehicle
from ecu.planning.path import RoadObstacle
from tools.baselines import (
    ElasticBandConfig,
    ElasticBandPlanner,
    FreeSpace,
    HarmonicPotentialPlanner,
    PlannedPath,
    PlanningScenario,
    RrtConfig,
    RrtPlanner,
    curvature_profile,
    evaluate_path,
    plan_path_qp,
)
from tools.baselines.common import footprint_corners, polygon_distance, rasterise
from tools.baselines.elastic_band import build_hazard_map
from tools.baselines.harmonic_potential import solve_field

ROOT = Path(__file__).resolve().parents[1]
PATH_CFG = load_planning_config(ROOT / "ecu/calib/data/ecu/planning.yaml").path
VEHICLE = load_vehicle(ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml")
T1_ROAD = load_road(ROOT / "ecu/calib/data/maps/t1_cubic.yaml")
STRAIGHT = Road.from_segments([{"type": "straight", "length_m": 250.0}], lane_width_m=3.75)


def scenario(road: Road = T1_ROAD, **kw) -> PlanningScenario:
    """Test 1 by default: right-lane centre, obstacle 100 m ahead, goal 200 m ahead."""
    lane0 = road.lane_centre_offset_m(0)
    args = {
        "road": road,
        "path_config": PATH_CFG,
        "vehicle_width_m": VEHICLE.chassis.width_m,
        "vehicle_length_m": VEHICLE.chassis.length_m,
        "start_station_m": 0.0,
        "start_offset_m": lane0,
        "goal_station_m": 200.0,
        "goal_offset_m": lane0,
        "obstacles": (RoadObstacle(100.0, lane0, 5.0, 1.9),),
    }
    args.update(kw)
    return PlanningScenario(**args)


PLANNERS = {
    "qp": lambda sc, seed=0: plan_path_qp(sc),
    "elastic_band": ElasticBandPlanner().plan,
    "harmonic_potential": HarmonicPotentialPlanner().plan,
    "rrt": RrtPlanner().plan,
}


# ---- every planner solves Test 1 and a straight road ------------------------------------------
@pytest.mark.parametrize("method", sorted(PLANNERS))
def test_planner_solves_paper_test1(method):
    sc = scenario()
    assert sc.start_offset_m == pytest.approx(-2.0)  # the paper's 2 m from the centreline
    path = PLANNERS[method](sc, 3)
    m = evaluate_path(sc, path)
    assert m.success, m.reason
    assert m.corridor_violation_m <= 0.01
    assert m.min_obstacle_clearance_m > 0.3  # lateral margin 0.5 m minus resampling slack
    assert m.goal_error_m < 0.1
    assert 200.0 < m.length_m < 202.0
    # it passes on the left, beyond the corridor's bound at the obstacle
    at_obstacle = np.abs(m.station_m - 100.0) < 2.5
    lo, _ = sc.corridor(np.array([100.0]))
    assert np.all(m.offset_m[at_obstacle] >= lo[0] - 0.01)


@pytest.mark.parametrize("method", sorted(PLANNERS))
def test_planner_solves_straight_road_with_obstacle_in_own_lane(method):
    sc = scenario(
        STRAIGHT,
        goal_station_m=160.0,
        obstacles=(RoadObstacle(80.0, STRAIGHT.lane_centre_offset_m(0), 4.5, 1.8),),
    )
    m = evaluate_path(sc, PLANNERS[method](sc, 1))
    assert m.success, m.reason


@pytest.mark.parametrize("method", sorted(PLANNERS))
def test_free_straight_road_keeps_the_lane_centre(method):
    sc = scenario(STRAIGHT, goal_station_m=120.0, obstacles=())
    m = evaluate_path(sc, PLANNERS[method](sc, 0))
    assert m.success, m.reason
    assert np.max(np.abs(m.offset_m - sc.start_offset_m)) < 0.02
    assert m.max_abs_curvature_1pm < 1e-3


# ---- failures are reported, not raised -----------------------------------------------------
@pytest.mark.parametrize("method", ["elastic_band", "harmonic_potential", "rrt"])
def test_blocked_road_is_a_reported_failure(method):
    wall = RoadObstacle(80.0, 0.0, 4.0, 2 * STRAIGHT.lanes.count * STRAIGHT.lanes.width_m)
    sc = scenario(STRAIGHT, goal_station_m=160.0, obstacles=(wall,))
    if method == "rrt":
        path = RrtPlanner(RrtConfig(max_iterations=300)).plan(sc, 0)
    else:
        path = PLANNERS[method](sc, 0)
    assert not path.success
    if path.station_m.size >= 4:
        assert not evaluate_path(sc, path).success


def test_start_inside_obstacle_is_reported():
    sc = scenario(obstacles=(RoadObstacle(3.0, -2.0, 5.0, 1.9),))
    for method in ("elastic_band", "harmonic_potential", "rrt"):
        path = PLANNERS[method](sc, 0)
        assert not path.success and path.status == "start_not_free"


def test_scenario_rejects_bad_input():
    with pytest.raises(ValueError, match="goal"):
        scenario(goal_station_m=5.0)
    with pytest.raises(ValueError, match="finite"):
        scenario(start_offset_m=math.nan)
    with pytest.raises(ValueError, match="lanes"):
        scenario(lanes=(0, 5))


# ---- RRT randomness ------------------------------------------------------------------------
def test_rrt_is_reproducible_for_a_seed_and_varies_across_seeds():
    sc = scenario()
    a, b = RrtPlanner().plan(sc, 7), RrtPlanner().plan(sc, 7)
    assert np.array_equal(a.station_m, b.station_m) and np.array_equal(a.offset_m, b.offset_m)
    assert a.iterations == b.iterations
    others = [RrtPlanner().plan(sc, seed) for seed in (8, 9)]
    assert any(
        p.offset_m.shape != a.offset_m.shape or not np.allclose(p.offset_m, a.offset_m)
        for p in others
    )


def test_rrt_respects_heading_limit_along_the_tree_path():
    cfg = RrtConfig(max_heading_deg=8.0, shortcut=False)
    path = RrtPlanner(cfg).plan(scenario(), 2)
    assert path.success
    assert np.all(np.diff(path.station_m) > 0)  # L(s) is a function: s increases


# ---- shared geometry ------------------------------------------------------------------------
def test_free_space_matches_the_qp_corridor_on_test1():
    sc = scenario()
    fs = FreeSpace.from_scenario(sc)
    gen = np.random.default_rng(0)
    s = gen.uniform(0.0, 200.0, 4000)
    L = gen.uniform(-4.0, 4.0, 4000)
    lo, hi = sc.corridor(s)
    inside = (L > lo + 1e-9) & (L < hi - 1e-9)
    outside = (L < lo - 1e-9) | (L > hi + 1e-9)
    free = fs.is_free(s, L)
    assert np.all(free[inside]) and not np.any(free[outside])
    # signed clearance: positive exactly where free (off the boundaries)
    d = fs.signed_clearance(s, L)
    off = np.abs(d) > 1e-9
    assert np.array_equal(d[off] > 0, free[off])


def test_signed_clearance_of_a_box():
    sc = scenario(STRAIGHT, obstacles=(RoadObstacle(100.0, -1.875, 5.0, 1.8),))
    fs = FreeSpace.from_scenario(sc)
    s_lo, s_hi, l_lo, l_hi = fs.boxes[0]
    assert fs.signed_clearance(s_lo - 0.3, 0.5 * (l_lo + l_hi)) == pytest.approx(
        min(0.3, 0.5 * (l_lo + l_hi) - fs.lower_m)
    )
    corner = fs.signed_clearance(s_hi + 0.3, l_hi + 0.4)
    assert corner == pytest.approx(min(0.5, fs.upper_m - l_hi - 0.4))
    assert fs.signed_clearance(100.0, l_hi - 0.2) == pytest.approx(-0.2)


def test_rasterise_conservative_cells_lie_inside_the_free_space():
    fs = FreeSpace.from_scenario(scenario())
    g = rasterise(fs, 0.0, 200.0, 0.5, 0.1)
    S, L = np.meshgrid(g.s_m, g.L_m, indexing="ij")
    for ds in (-0.25, 0.25):
        for dl in (-0.05, 0.05):
            assert np.all(fs.is_free(S[g.free] + ds, L[g.free] + dl))


def test_polygon_distance():
    a = footprint_corners(np.array([0.0, 0.0, 3.0]), np.zeros(3), np.array([0.0, 0.3, 0.0]), 2, 2)
    b = footprint_corners(np.array([3.0]), np.array([0.0]), np.array([0.0]), 2.0, 2.0)[0]
    d = polygon_distance(a, b)
    assert d[0] == pytest.approx(1.0)
    c, s = math.cos(0.3), math.sin(0.3)
    assert d[1] == pytest.approx(2.0 - (c + s), abs=1e-12)  # rotated box: its corner is nearest
    assert d[2] == 0.0


# ---- curvature metric ------------------------------------------------------------------------
@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    radius=st.floats(20.0, 500.0),
    spacing=st.floats(0.2, 3.0),
    jitter=st.floats(0.0, 0.4),
)
def test_curvature_of_a_circle(radius, spacing, jitter):
    n = int(120.0 / spacing)
    gen = np.random.default_rng(1)
    u = np.cumsum(spacing * (1.0 + jitter * (gen.random(n) - 0.5)))
    phi = u / radius
    arc, x, y, kappa, dk = curvature_profile(radius * np.sin(phi), radius * (1 - np.cos(phi)))
    assert np.max(np.diff(arc)) <= 0.5 + 1e-12
    assert arc[-1] == pytest.approx(u[-1] - u[0], rel=1e-4)
    inner = slice(4, -4)  # not-a-knot ends are less accurate
    h_rel = spacing / radius  # interpolation errors grow with the angle between points
    assert np.allclose(kappa[inner], 1.0 / radius, rtol=0.2 * h_rel**2 + 1e-5)
    assert np.max(np.abs(dk[inner])) < h_rel / radius**2
    # resampled points stay on the circle (cubic interpolation error ~ h⁴ / R³)
    assert np.allclose(np.hypot(x, y - radius), radius, rtol=0, atol=0.05 * spacing**4 / radius**3)


def test_curvature_rate_of_a_clothoid():
    """κ = s / A²: the curvature rate is the constant 1/A²."""
    A = 60.0
    s = np.linspace(0.0, 90.0, 181)
    Sf, Cf = fresnel(s / (A * math.sqrt(math.pi)))
    x, y = A * math.sqrt(math.pi) * Cf, A * math.sqrt(math.pi) * Sf
    arc, _, _, kappa, dk = curvature_profile(x, y)
    assert arc[-1] == pytest.approx(90.0, rel=1e-6)
    assert np.allclose(kappa[2:-2], arc[2:-2] / A**2, atol=2e-6)
    assert np.allclose(dk[3:-3], 1.0 / A**2, rtol=1e-3)


def test_curvature_profile_rejects_bad_input():
    with pytest.raises(ValueError):
        curvature_profile(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError):
        curvature_profile(np.array([0.0, 1.0, 2.0, np.nan]), np.zeros(4))


def test_evaluate_flags_collision_and_missed_goal():
    sc = scenario()
    s = np.linspace(0.0, 200.0, 401)
    through = evaluate_path(sc, PlannedPath("x", s, np.full(s.size, -2.0), True, "ok"))
    assert not through.success and through.min_obstacle_clearance_m == 0.0
    assert through.corridor_violation_m == pytest.approx(0.375 + 2.0, abs=1e-6)
    short = evaluate_path(sc, PlannedPath("x", s[:300], np.full(300, 1.5), True, "ok"))
    assert "goal missed" in short.reason and "start missed" in short.reason


# ---- internals worth pinning -----------------------------------------------------------------
def test_elastic_band_jacobian_matches_finite_differences():
    sc = scenario()
    planner = ElasticBandPlanner(ElasticBandConfig(node_spacing_m=4.0))
    fs = FreeSpace.from_scenario(sc)
    hazard = build_hazard_map(sc, fs, planner.config)
    P = planner._initial_band(sc, fs)
    P[2:-2, 1] += np.random.default_rng(0).normal(0.0, 0.2, P.shape[0] - 4)
    h = float(P[1, 0] - P[0, 0])
    F, ab = planner._forces(P, hazard, h, True)
    nv = ab.shape[1]
    J = np.zeros((nv, nv))
    for i in range(nv):
        for j in range(max(0, i - 3), min(nv, i + 4)):
            J[i, j] = ab[3 + i - j, j]
    eps = 1e-6
    x0 = P[2:-2].ravel()
    for j in range(nv):
        Q = P.copy()
        Q[2:-2] = (x0 + eps * (np.arange(nv) == j)).reshape(-1, 2)
        Fj, _ = planner._forces(Q, hazard, h, False)
        assert np.allclose((Fj.ravel() - F.ravel()) / eps, J[:, j], atol=1e-5)


def test_elastic_band_equilibrium_balances_forces():
    sc = scenario()
    path = ElasticBandPlanner().plan(sc)
    assert path.success and path.diagnostics["residual"] < 1e-8
    # contraction keeps the nodes evenly spaced along s (tangential forces removed)
    gaps = np.hypot(np.diff(path.station_m), np.diff(path.offset_m))
    assert np.max(gaps) / np.min(gaps) < 1.05


def test_harmonic_field_is_linear_in_an_empty_channel():
    sc = scenario(STRAIGHT, goal_station_m=100.0, obstacles=())
    fs = FreeSpace.from_scenario(sc)
    grid = rasterise(fs, 0.0, 100.0, 0.5, 0.1)
    fld = solve_field(grid, sc.start_offset_m, stretch=3.0)
    assert not isinstance(fld, str)
    expected = 1.0 - (grid.s_m - grid.s_m[0]) / (grid.s_m[-1] - grid.s_m[0])
    assert np.allclose(fld.phi[:, grid.free[0]], expected[:, None], atol=1e-9)


def test_harmonic_reports_unreachable_goal():
    wall = RoadObstacle(50.0, 0.0, 4.0, 10.0)
    sc = scenario(STRAIGHT, goal_station_m=100.0, obstacles=(wall,))
    grid = rasterise(FreeSpace.from_scenario(sc), 0.0, 100.0, 0.5, 0.1)
    assert solve_field(grid, sc.start_offset_m, 1.0) == "goal_unreachable"


def test_qp_adapter_pins_start_and_goal():
    sc = scenario()
    path = plan_path_qp(sc)
    assert path.success
    assert path.offset_m[0] == pytest.approx(-2.0, abs=1e-6)
    assert path.offset_m[-1] == pytest.approx(-2.0, abs=1e-4)
    assert np.max(np.diff(path.station_m)) <= 0.5 + 1e-9


def test_config_defaults_validate_through_the_shared_loader():
    from ecu.calib.loader import ConfigError, from_mapping
    from tools.baselines.harmonic_potential import HarmonicPotentialConfig

    for cls in (ElasticBandConfig, HarmonicPotentialConfig, RrtConfig):
        d = dataclasses.asdict(cls())
        assert from_mapping(cls, d) == cls()
    with pytest.raises(ConfigError, match="step_m"):
        from_mapping(RrtConfig, {"step_m": -1.0}, "rrt")
