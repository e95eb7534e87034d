"""The ISO 3888-1 double lane change as map data (ecu.calib.road reference_path), its use by the
planner (Test 2, with and without path planning) and the course KPIs of hil_tests.kpi."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from ecu.calib.loader import ConfigError
from ecu.calib.planning_config import load_planning_config
from ecu.calib.road import load_road
from ecu.calib.vehicle import load_vehicle
from ecu.planning.plan import PlanKind
from ecu.planning.planner import Planner, PlanningRequest
from hil_tests.kpi import RunLog, Series, course_kpis

ROOT = Path(__file__).resolve().parents[1]
MAP = ROOT / "ecu/calib/data/maps/t2_straight.yaml"
VEHICLE = load_vehicle(ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml")
B = VEHICLE.chassis.width_m
ROAD = load_road(MAP)
COURSE = ROAD.reference_path(B)


def test_geometry_matches_iso_3888_1() -> None:
    assert COURSE is not None
    lane0 = ROAD.lane_centre_offset_m(0)
    gates = COURSE.gates
    assert [g.s_end_m - g.s_start_m for g in gates] == [15.0, 25.0, 15.0]
    assert [g.s_start_m for g in gates] == [100.0, 145.0, 195.0]  # 15 + 30, + 25 + 25
    assert COURSE.length_m == 110.0
    np.testing.assert_allclose(
        [g.width_m for g in gates], [1.1 * B + 0.25, 1.2 * B + 0.25, 1.3 * B + 0.25]
    )
    np.testing.assert_allclose(
        [g.centre_offset_m - lane0 for g in gates], [0.0, 3.5, 0.0], atol=1e-12
    )


def test_original_profile_is_piecewise_linear_through_the_gate_centres() -> None:
    lane0 = ROAD.lane_centre_offset_m(0)
    s = np.array([50.0, 100.0, 115.0, 130.0, 145.0, 160.0, 182.5, 195.0, 210.0, 300.0])
    want = lane0 + np.array([0.0, 0.0, 0.0, 1.75, 3.5, 3.5, 1.75, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(COURSE.offset_m(s), want, atol=1e-12)
    np.testing.assert_allclose(COURSE.slope(np.array([120.0, 150.0, 180.0])),
                               [3.5 / 30.0, 0.0, -3.5 / 25.0])  # fmt: skip
    assert COURSE.gate_index(107.0) == 0 and COURSE.gate_index(130.0) == -1
    lo, hi = COURSE.gate_bounds(np.array([107.0, 130.0]), margin_m=0.0)
    half = 0.5 * (1.1 * B + 0.25) - 0.5 * B
    assert lo[0] == pytest.approx(lane0 - half) and hi[0] == pytest.approx(lane0 + half)
    assert lo[1] == -np.inf and hi[1] == np.inf


def _write(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load(MAP.read_text())
    data = copy.deepcopy(data)
    edit(data)
    p = tmp_path / "map.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _secs(d):
    return d["reference_path"]["sections"]


@pytest.mark.parametrize(
    ("edit", "field", "message"),
    [
        (lambda d: _secs(d)[0].pop("gate"), "reference_path.sections[0].gate", "give its width"),
        (lambda d: _secs(d)[2].update(gate={"vehicle_width_factor": "wide"}),
         "reference_path.sections[2].gate.vehicle_width_factor", "expected a number"),
        (lambda d: _secs(d)[1].update(gate={"vehicle_width_factor": 1.2}),
         "reference_path.sections[1].offset_m", "needs the offset_m"),
        (lambda d: _secs(d).pop(0), "reference_path.sections[0]", "must be gates"),
        (lambda d: _secs(d)[2]["gate"].update(vehicle_width_factor=0.5, extra_width_m=0.0),
         "reference_path.sections[2].gate.vehicle_width_factor",
         "narrower than the vehicle"),
        (lambda d: _secs(d)[0].update(length_m=-1.0), "reference_path.sections[0].length_m",
         "must be > 0"),
        (lambda d: d["reference_path"].update(lane=2), "reference_path.lane", "outside 0..1"),
        (lambda d: d["reference_path"].update(start_station_m=350.0),
         "reference_path.sections", "beyond the road"),
        (lambda d: d["reference_path"].update(gates=[]), "reference_path", "unknown key"),
    ],
)  # fmt: skip
def test_bad_yaml_errors_name_the_field(tmp_path, edit, field, message) -> None:
    path = _write(tmp_path, edit)
    with pytest.raises(ConfigError) as exc:
        load_road(path)
    assert f"{field}: " in str(exc.value)
    assert message in str(exc.value)
    assert str(path) in str(exc.value)


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner(ROAD, load_planning_config(ROOT / "ecu/calib/data/ecu/planning.yaml"), VEHICLE)


def test_course_path_is_smooth_and_inside_the_gates(planner: Planner) -> None:
    cp = planner.course_path()
    assert cp.solved and not cp.fallback
    assert cp is planner.course_path()  # computed once
    s = cp.stations_m
    lo, hi = COURSE.gate_bounds(s)
    assert np.all(cp.offset_m >= lo - 1e-6) and np.all(cp.offset_m <= hi + 1e-6)
    assert s[0] <= COURSE.start_station_m and s[-1] >= COURSE.end_station_m
    assert np.max(np.abs(cp.curvature_1pm)) < 0.01  # the raw corners: ~0.04 on this grid
    assert np.max(np.abs(cp.offset_m - COURSE.offset_m(s))) < 0.5


def _request(s0: float, planning: bool) -> PlanningRequest:
    return PlanningRequest(
        stamp_s=0.0, station_m=s0, offset_m=float(COURSE.offset_m(s0)), speed_mps=20.0,
        speed_cap_mps=20.0, lateral_accel_max_mps2=7.6, path_planning=planning,
    )  # fmt: skip


@pytest.mark.parametrize("s0", [10.0, 120.0, 200.0])
def test_plans_through_the_course(planner: Planner, s0: float) -> None:
    planned = planner.plan(_request(s0, True))
    raw = planner.plan(_request(s0, False))
    for p in (planned, raw):
        assert p.kind == PlanKind.LANE_KEEP and not p.fallback
        assert p.station_m[0] <= s0 and p.station_m[-1] >= s0 + 100.0
        np.testing.assert_allclose(p.speed_mps, 20.0, atol=1e-3)  # constant 20 m/s
    cp = planner.course_path()
    on = (planned.station_m >= cp.stations_m[0]) & (planned.station_m <= cp.stations_m[-1])
    np.testing.assert_allclose(planned.offset_m[on],
                               np.interp(planned.station_m[on], cp.stations_m, cp.offset_m),
                               atol=1e-9)  # fmt: skip
    # no planning: the raw profile itself, its vertices on the polyline
    np.testing.assert_allclose(raw.offset_m, COURSE.offset_m(raw.station_m), atol=1e-12)
    inside = COURSE.vertex_station_m[
        (COURSE.vertex_station_m > raw.station_m[0]) & (COURSE.vertex_station_m < raw.station_m[-1])
    ]
    assert np.all(np.isin(inside, raw.station_m))


def _run(station: np.ndarray, offset: np.ndarray, yaw: np.ndarray) -> RunLog:
    t = np.arange(station.size) * 0.02
    acc = Series(t, {"TruthStation": station, "TruthOffset": offset,
                     "TruthAy": np.zeros(t.size), "TruthAx": np.zeros(t.size)})  # fmt: skip
    mot = Series(t, {"TruthYaw": yaw})
    return RunLog({"SIM_TruthAccel": acc, "SIM_TruthMotion": mot}, {}, {}, {}, [], 0)  # type: ignore[arg-type]


def test_course_kpis_judge_the_body_against_the_cone_lines() -> None:
    s = np.arange(50.0, 260.0, 0.4)
    kw = {"host_length_m": 5.0, "host_width_m": B}
    exact = course_kpis(_run(s, COURSE.offset_m(s), np.zeros(s.size)), ROAD, COURSE, **kw)
    assert exact["course_max_abs_lateral_error_m"] < 1e-12
    # driving the raw profile, the body's corners still cross cone lines at the corners
    straight = course_kpis(_run(s, np.full(s.size, -1.875), np.zeros(s.size)), ROAD, COURSE, **kw)
    assert straight["course_max_abs_lateral_error_m"] == pytest.approx(3.5)
    assert straight["cone_gates_hit"] == 1  # only the offset gate
    g = COURSE.gates[1]
    far_corner = -1.875 - 0.5 * B
    assert straight["max_gate_excursion_m"] == pytest.approx(g.right_m - far_corner)
    # a yawed body sticks out by its half length x sin(yaw)
    yawed = course_kpis(_run(s, COURSE.offset_m(s), np.full(s.size, 0.3)), ROAD, COURSE, **kw)
    assert yawed["cone_gates_hit"] == 3
