"""Table 1 lane-change profile, its clamps, and the path QP through it (straight and curved)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from ecu.calib.planning_config import LaneChangeConfig, load_planning_config
from ecu.calib.road import load_road
from ecu.planning.lane_change import (
    LaneChangeProfile,
    lane_change_distance_m,
    plan_lane_change,
    plan_return,
)
from ecu.planning.path import PathPlanner, RoadObstacle

ROOT = Path(__file__).resolve().parents[1]
PCFG = load_planning_config(ROOT / "ecu/calib/data/ecu/planning.yaml")
LC = PCFG.lane_change


def test_distance_is_ttc_times_host_speed():
    lc = dataclasses.replace(LC, max_distance_m=200.0)  # clamps well outside the cases below
    # gap 25 m, closing 5 m/s -> TTC 5 s -> D = 5 * 20 = 100 m (inside the clamps)
    assert lane_change_distance_m(25.0, 20.0, 15.0, lc) == pytest.approx(100.0)
    assert lane_change_distance_m(30.0, 20.0, 15.0, lc) == pytest.approx(120.0)


def test_distance_clamps():
    d_min = max(LC.min_distance_m, 2 * LC.anchor_distance_m + 20.0 * LC.min_duration_s)
    assert lane_change_distance_m(2.0, 20.0, 10.0, LC) == pytest.approx(d_min)  # too close
    assert lane_change_distance_m(500.0, 20.0, 19.0, LC) == pytest.approx(LC.max_distance_m)
    assert lane_change_distance_m(30.0, 15.0, 20.0, LC) == pytest.approx(
        LC.max_distance_m
    )  # opening
    assert lane_change_distance_m(30.0, 5.0, 0.0, LC) == pytest.approx(LC.min_distance_m)  # slow
    with pytest.raises(ValueError):
        lane_change_distance_m(math.nan, 20.0, 15.0, LC)


def test_anchor_points_and_reference():
    lanes = load_road(ROOT / "ecu/calib/data/maps/t4_straight.yaml").lanes
    p = plan_lane_change(
        lanes,
        host_station_m=10.0,
        host_offset_m=-1.9,
        host_speed_mps=20.0,
        target_lane=1,
        config=LC,
        gap_m=25.0,
        obstacle_speed_mps=15.0,
    )
    s, L = p.anchors()
    assert list(s) == pytest.approx([10.0, 30.0, 90.0, 110.0])
    assert list(L) == pytest.approx([-1.9, -1.9, 1.875, 1.875])
    ref = p.reference_offset_m(np.array([0.0, 20.0, 60.0, 100.0, 300.0]))
    assert list(ref) == pytest.approx([-1.9, -1.9, 0.5 * (-1.9 + 1.875), 1.875, 1.875])
    assert p.lanes == (0, 1) and p.start_lane == 0 and p.end_station_m == pytest.approx(110.0)
    back = plan_return(
        lanes,
        host_station_m=200.0,
        host_offset_m=1.875,
        host_speed_mps=20.0,
        original_lane=0,
        config=LC,
    )
    assert back.distance_m == pytest.approx(20.0 * LC.return_duration_s)
    assert back.target_offset_m == pytest.approx(-1.875) and back.lanes == (0, 1)
    with pytest.raises(ValueError):
        LaneChangeProfile(0.0, 0.0, 1.0, 30.0, 20.0, 0, 1)  # no room for the ramp


def test_config_validation():
    from ecu.calib.loader import ConfigError, from_mapping

    with pytest.raises(ConfigError, match="min_distance_m"):
        from_mapping(LaneChangeConfig, {**vars(PCFG.lane_change), "anchor_distance_m": 40.0})
    with pytest.raises(ConfigError, match="max_distance_m"):
        from_mapping(LaneChangeConfig, {**vars(PCFG.lane_change), "max_distance_m": 50.0})


def _plan_through(
    map_name: str, s0: float, host_L: float, target_lane: int, speed: float, obstacles=()
):
    road = load_road(ROOT / "ecu/calib/data/maps" / f"{map_name}.yaml")
    pp = PathPlanner(road, PCFG.path, vehicle_width_m=1.85, vehicle_length_m=5.0)
    prof = plan_lane_change(
        road.lanes,
        host_station_m=s0,
        host_offset_m=host_L,
        host_speed_mps=speed,
        target_lane=target_lane,
        config=LC,
        gap_m=25.0,
        obstacle_speed_mps=15.0,
    )
    s = pp.stations(s0)
    Ld = prof.reference_offset_m(s)
    lo, hi = pp.corridor(s, prof.lanes, Ld, obstacles, s0, speed)
    r = pp.plan(
        s,
        Ld,
        lo,
        hi,
        start_offset_m=host_L,
        weights=PCFG.path.lane_change_weights,
        host_speed_mps=speed,
    )
    return road, prof, r


@pytest.mark.parametrize("map_name", ["t4_straight", "t5_curved"])
def test_path_through_the_profile_reaches_the_target_lane_smoothly(map_name):
    speed = 20.0
    road, prof, r = _plan_through(map_name, 40.0, -1.875, 1, speed)
    assert r.solved and not r.fallback
    s, L = r.stations_m, r.offset_m
    target = road.lane_centre_offset_m(1)
    after = s >= prof.end_station_m + 10.0
    assert np.all(np.abs(L[after] - target) < 0.15)
    assert np.max(L) - target < 0.15  # little overshoot into the target lane
    assert np.all(L + 0.925 < road.left_edge_offset_m) and np.all(
        L - 0.925 > road.right_edge_offset_m
    )
    # lateral acceleration of the manoeuvre relative to the road at 20 m/s stays comfortable
    k_road = road.curvature(s)
    ay_rel = np.abs(r.curvature_1pm - k_road / (1 - k_road * L)) * speed**2
    assert np.max(ay_rel[1:-1]) < 1.5
    # the Table-1 plateau: still in the start lane 20 m after the start
    assert np.interp(prof.start_station_m + 10.0, s, L) < -1.5


def test_lane_change_respects_the_overtaken_obstacle():
    speed = 20.0
    ob = RoadObstacle(
        station_m=40.0 + 30.0, offset_m=-1.875, length_m=5.0, width_m=1.9, speed_mps=15.0
    )
    road, prof, r = _plan_through("t4_straight", 40.0, -1.875, 1, speed, (ob,))
    assert r.solved
    span = ob.occupied_stations(40.0, speed, 5.0, PCFG.path.obstacle_longitudinal_margin_m)
    inside = (r.stations_m >= span[0]) & (r.stations_m <= span[1])
    clearance = r.offset_m[inside] - 0.925 - (ob.offset_m + 0.95)
    assert np.all(clearance >= PCFG.path.obstacle_lateral_margin_m - 1e-3)


def test_lane_change_weights_override_is_used():
    assert PCFG.path.lane_change_weights is not None
    w = dataclasses.replace(PCFG.path.lane_change_weights)
    assert w.curvature < PCFG.path.weights.curvature
