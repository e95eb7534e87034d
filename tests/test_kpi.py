"""The HIL judge's KPIs (hil_tests.kpi, defined in docs/kpis.md) on synthetic run logs with
known answers. Each log is built in memory the way read_run_log decodes a lockstep log: truth
frames at the plant's step times, the ECU's frames a few microseconds after them."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from ecu.calib.road import Road
from ecu.safety.supervision import ControllerState, FaultCode
from ecu.tactical.state_machine import TacticalState
from hil_tests import kpi
from hil_tests.kpi import Geometry, RunLog, Series, compute_kpis

DT = 0.02
W = 3.75  # lane width
LANE0, LANE1 = -0.5 * W, 0.5 * W
HOST_L, HOST_W, DX = 5.0, 1.85, -0.125  # the E-class box, 0.125 m behind the CoG
GEOM = Geometry(HOST_L, HOST_W, (4.8,), (1.85,), host_box_ahead_of_cog_m=DX)
STRAIGHT = Road.from_segments([{"type": "straight", "length_m": 2000.0}], lane_width_m=W)
LK, FOLLOW, LC, LKP, RB = (int(x) for x in TacticalState)


def _full(x, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(x, dtype=float), (n,)).copy()


def make_run(
    t: np.ndarray,
    *,
    station,
    offset,
    road: Road = STRAIGHT,
    yaw=None,
    vx=20.0,
    vy=0.0,
    yaw_rate=0.0,
    ax=0.0,
    ay=0.0,
    controller=int(ControllerState.ACTIVE),
    tactical=LK,
    target_lane=0,
    fault=0,
    traffic: dict[int, dict] | None = None,
    sim_status: dict | None = None,
    plan_points: Series | None = None,
    diag: dict[str, Series] | None = None,
) -> RunLog:
    """A RunLog of a host moving on ``road``: truth at ``t``, one ADAS_Status and ADAS_Plan
    frame 10 us after each truth sample; traffic {index: {t, station, offset, speed}}."""
    n = t.size
    s, L = _full(station, n), _full(offset, n)
    heading = np.asarray(road.heading(s), float)
    yaw = heading if yaw is None else _full(yaw, n)
    x, y = road.to_world(s, L)
    wrapped = (yaw + math.pi) % (2 * math.pi) - math.pi  # the DBC's +-pi
    series = {
        "SIM_TruthPose": Series(t, {"TruthX": np.asarray(x), "TruthY": np.asarray(y)}),
        "SIM_TruthMotion": Series(
            t + 1e-6,
            {
                "TruthYaw": wrapped,
                "TruthVx": _full(vx, n),
                "TruthVy": _full(vy, n),
                "TruthYawRate": _full(yaw_rate, n),
            },
        ),  # fmt: skip
        "SIM_TruthAccel": Series(
            t + 2e-6,
            {"TruthAx": _full(ax, n), "TruthAy": _full(ay, n), "TruthStation": s, "TruthOffset": L},
        ),  # fmt: skip
        "ADAS_Status": Series(
            t + 1e-5,
            {
                "TacticalState": _full(tactical, n),
                "ControllerState": _full(controller, n),
                "FaultCode": _full(fault, n),
                "CycleComputeTime": np.zeros(n),
                "QpSolveTime": np.zeros(n),
                "DeadlineMissCount": np.zeros(n),
                "CmdSource": np.zeros(n),
                "PlanValid": np.ones(n),
            },
        ),  # fmt: skip
        "ADAS_Plan": Series(
            t + 1.1e-5,
            {
                "TargetOffset": L.copy(),
                "TargetSpeed": _full(vx, n),
                "LeadGap": np.zeros(n),
                "LeadValid": np.zeros(n),
                "TargetLane": _full(target_lane, n),
            },
        ),  # fmt: skip
    }
    if sim_status is not False:
        st = {"Collision": 0.0, "RoadDeparture": 0.0, "CmdTimeout": 0.0, "LockstepTimeouts": 0.0,
              "ImpactSpeed": 0.0, **(sim_status or {})}  # fmt: skip
        series["SIM_Status"] = Series(
            t + 3e-6, {k: _full(v, n) for k, v in st.items()} | {"SimTime": t.copy()}
        )
    if plan_points is not None:
        series["ADAS_PlanPoint"] = plan_points
    tr = {
        i: Series(np.asarray(v["t"], float), {k: np.asarray(v[k], float)
                                               for k in ("station", "offset", "speed")})
        for i, v in (traffic or {}).items()
    }  # fmt: skip
    return RunLog(series, tr, Counter(), {}, [], 0, diag or {})


def _t(duration_s: float) -> np.ndarray:
    return np.arange(int(round(duration_s / DT)) + 1) * DT


def _kpis(run: RunLog, road: Road = STRAIGHT, **kw) -> dict:
    return compute_kpis(run, GEOM, road=road, **kw)


# ---------------------------------------------------------------------- lane deviation
def test_lane_deviation_is_the_offset_from_the_target_lane_centre() -> None:
    t = _t(10.0)
    k = _kpis(make_run(t, station=100 + 20 * t, offset=LANE0 + 0.5))
    assert k["lane_deviation_max_m"] == pytest.approx(0.5)
    assert k["lane_deviation_rms_m"] == pytest.approx(0.5)
    # the lane the tactical layer targets, not the lane the host is in
    lkp = make_run(t, station=100 + 20 * t, offset=LANE0 + 0.5, tactical=LKP, target_lane=1)
    assert _kpis(lkp)["lane_deviation_max_m"] == pytest.approx(LANE1 - LANE0 - 0.5)


def test_lane_deviation_excludes_lane_changes_returns_and_the_first_second() -> None:
    t = _t(10.0)
    off = np.full(t.size, LANE0 + 0.2)
    off[t < 0.9] = LANE0 + 2.0  # the first second after engagement
    tact = np.full(t.size, LK)
    lc, rb = (t > 3) & (t < 4), (t > 6) & (t < 7)
    tact[lc], tact[rb] = LC, RB
    off[(t > 3.1) & (t < 3.9) | (t > 6.1) & (t < 6.9)] = LANE0 + 1.5
    k = _kpis(make_run(t, station=100 + 20 * t, offset=off, tactical=tact))
    assert k["lane_deviation_max_m"] == pytest.approx(0.2)
    # the same offsets in lane keeping count, the first second still not
    k = _kpis(make_run(t, station=100 + 20 * t, offset=off))
    assert k["lane_deviation_max_m"] == pytest.approx(1.5)
    _, dev = kpi.lane_deviation_series(make_run(t, station=100 + 20 * t, offset=off), STRAIGHT)
    assert np.nanmax(np.abs(dev)) == pytest.approx(2.0)  # the series has every sample


def test_lane_deviation_starts_one_second_after_each_engagement() -> None:
    t = _t(10.0)
    ctrl = np.where((t >= 2.0) & (t < 5.0) | (t >= 6.0), 1, 0)
    off = np.where((t > 6.1) & (t < 6.9), LANE0 + 0.8, LANE0 + 0.1)
    k = _kpis(make_run(t, station=100 + 20 * t, offset=off, controller=ctrl))
    assert k["lane_deviation_max_m"] == pytest.approx(0.1)
    off2 = np.where((t > 7.1) & (t < 7.5), LANE0 + 0.8, LANE0 + 0.1)
    k = _kpis(make_run(t, station=100 + 20 * t, offset=off2, controller=ctrl))
    assert k["lane_deviation_max_m"] == pytest.approx(0.8)


def test_a_kpi_with_no_sample_in_its_window_is_nan() -> None:
    t = _t(5.0)
    run = make_run(t, station=100 + 20 * t, offset=LANE0 + 0.5)
    k = _kpis(run, window=((100.0, 101.0),))
    for key in ("lane_deviation_max_m", "max_speed_mps", "ax_min_mps2", "min_clearance_m",
                "jerk_long_max_mps3", "road_edge_margin_min_m", "final_speed_mps",
                "monitor_interventions", "lockstep_timeouts"):  # fmt: skip
        assert math.isnan(k[key]), key
    assert k["collision"] is None and k["road_departure"] is None
    assert k["tactical_sequence"] == []
    # a window that holds samples gives values
    k = _kpis(run, window=kpi.time_window(run, 2.0, 3.0))
    assert k["lane_deviation_max_m"] == pytest.approx(0.5)


def test_windows_restrict_the_samples_after_computing_on_the_whole_run() -> None:
    t = _t(10.0)
    off = np.where(t < 5.0, LANE0 + 0.3, LANE0 - 0.6)
    run = make_run(t, station=100 + 20 * t, offset=off)
    assert _kpis(run, window=kpi.time_window(run, 1.0, 4.9))["lane_deviation_max_m"] == (
        pytest.approx(0.3)
    )
    assert _kpis(run, window=kpi.station_window(run, 210.0, 250.0))["lane_deviation_max_m"] == (
        pytest.approx(0.6)
    )
    w = kpi.tactical_window(run, ["FOLLOW"])
    assert w == () and math.isnan(_kpis(run, window=w)["lane_deviation_max_m"])
    assert kpi.run_time_origin(run) == 0.0


def test_lane_deviation_leaves_the_course_to_the_course_kpis() -> None:
    road = Road(
        _course_spec(),
    )
    course = road.reference_path(HOST_W)
    t = _t(12.0)
    s = 20.0 + 20.0 * t
    k = _kpis(make_run(t, station=s, offset=LANE0 + 0.05, road=road), road=road)
    # driving on in lane 0, 5 cm left of its centre: in the course that is 3.45 m off the
    # offset gate's centre, which is the course's business, not the lane deviation's
    assert k["lane_deviation_max_m"] == pytest.approx(0.05)
    assert k["course_deviation_max_m"] == pytest.approx(3.45)
    gate = course.gates[1]
    assert k["cone_gates_hit"] == 1  # the offset gate only
    assert k["max_gate_excursion_m"] == pytest.approx(gate.right_m - (LANE0 + 0.05 - 0.925))
    on = np.asarray(course.offset_m(s))
    k = _kpis(make_run(t, station=s, offset=on, road=road), road=road)
    assert k["course_deviation_max_m"] == pytest.approx(0.0, abs=1e-12)
    assert k["lane_deviation_max_m"] == pytest.approx(0.0, abs=1e-12)
    # a map without a course: no course KPIs (NaN), not "no gate hit"
    k = _kpis(make_run(t, station=s, offset=LANE0))
    assert math.isnan(k["course_deviation_max_m"]) and math.isnan(k["cone_gates_hit"])


def _course_spec():
    from ecu.calib.loader import from_mapping
    from ecu.calib.road import MapSpec

    return from_mapping(
        MapSpec,
        {
            "name": "dlc",
            "lanes": {"count": 2, "width_m": W},
            "speed_limit_mps": 25.0,
            "friction": 0.9,
            "segments": [{"type": "straight", "length_m": 400.0}],
            "reference_path": {
                "start_station_m": 100.0,
                "lane": 0,
                "sections": [
                    {
                        "length_m": 15.0,
                        "offset_m": 0.0,
                        "gate": {"vehicle_width_factor": 1.1, "extra_width_m": 0.25},
                    },
                    {"length_m": 30.0},
                    {
                        "length_m": 25.0,
                        "offset_m": 3.5,
                        "gate": {"vehicle_width_factor": 1.2, "extra_width_m": 0.25},
                    },
                    {"length_m": 25.0},
                    {
                        "length_m": 15.0,
                        "offset_m": 0.0,
                        "gate": {"vehicle_width_factor": 1.3, "extra_width_m": 0.25},
                    },
                ],
            },
        },  # fmt: skip
        "map",
    )


# ---------------------------------------------------------------------- plan tracking
def _plans(times: np.ndarray, offsets: np.ndarray, s0: np.ndarray, span_m: float = 40.0):
    """ADAS_PlanPoint frames: one plan at each time, 8 points from s0 over span_m, each plan's
    points at one offset; PlanSeq wraps at 256."""
    rows = []
    for k, (tk, lk, sk) in enumerate(zip(times, offsets, s0, strict=True)):
        for i in range(8):
            rows.append((tk + i * 1e-6, i, k % 256, sk + span_m * i / 7, lk, 20.0))
    a = np.array(rows)
    return Series(a[:, 0], {"PointIndex": a[:, 1], "PlanSeq": a[:, 2], "PointStation": a[:, 3],
                            "PointOffset": a[:, 4], "PointSpeed": a[:, 5]})  # fmt: skip


def test_plan_tracking_holds_the_truth_against_the_plan_made_a_second_before() -> None:
    t = _t(6.0)
    s = 100 + 20 * t
    pt = np.arange(0, 60) * 0.1 + 0.01  # a plan every 100 ms, plan k at offset LANE0 + k cm
    plans = _plans(pt, LANE0 + 0.01 * np.arange(pt.size), 100 + 20 * pt - 5.0)
    run = make_run(t, station=s, offset=LANE0, plan_points=plans)
    tt, err = kpi.plan_tracking_series(run)
    i = int(np.argmin(np.abs(tt - 3.05)))  # newest plan made by 2.05 s: the one at 2.01 s
    assert err[i] == pytest.approx(-0.20)
    # the newest plan would have hidden it: the one at 3.01 s predicted 0.30
    assert np.all(np.isnan(err[tt < 1.0]))  # no plan is a second old yet
    k = _kpis(run, window=kpi.time_window(run, 2.0, 2.095))
    assert k["plan_tracking_error_max_m"] == pytest.approx(0.10)


def test_plan_tracking_only_where_the_plan_covers_the_station_and_the_engagement() -> None:
    t = _t(6.0)
    s = 100 + 20 * t
    pt = np.array([0.5, 2.5])
    plans = _plans(pt, [LANE0 + 1.0, LANE0 + 0.3], 100 + 20 * pt, span_m=35.0)
    run = make_run(t, station=s, offset=LANE0, plan_points=plans)
    tt, err = kpi.plan_tracking_series(run)
    # the plan at 2.5 s covers s = 150 .. 185 m, i.e. t = 2.5 .. 4.25 s: judged from 3.5 s on
    judged = np.isfinite(err)
    late = judged & (tt > 3.0)
    assert tt[late].min() == pytest.approx(3.5, abs=DT) and tt[late].max() <= 4.25 + 1e-9
    np.testing.assert_allclose(err[late], -0.3)
    # the plan at 0.5 s covers 110 .. 145 m: t = 1.5 .. 2.25 s
    early = judged & (tt < 3.0)
    assert tt[early].min() == pytest.approx(1.5, abs=DT) and tt[early].max() <= 2.25 + 1e-9
    np.testing.assert_allclose(err[early], -1.0)
    # a plan made before the ECU engaged is not held against it
    ctrl = np.where(t >= 1.0, 1, 0)
    run = make_run(t, station=s, offset=LANE0, plan_points=plans, controller=ctrl)
    _, err = kpi.plan_tracking_series(run)
    assert np.all(np.isnan(err[tt < 3.0]))


# ---------------------------------------------------------------------- other vehicles
def _one_vehicle(t, station, offset, speed):
    n = t.size
    return {0: {"t": t, "station": _full(station, n), "offset": _full(offset, n),
                "speed": _full(speed, n)}}  # fmt: skip


def test_side_by_side_boxes_have_a_clearance_and_no_gap() -> None:
    t = _t(4.0)
    s = 100 + 20 * t
    lt = LANE0 + 0.5 * HOST_W + 1.44 + 0.5 * 1.85  # 1.44 m between the facing sides
    tr = _one_vehicle(t[::3], s[::3] + DX, lt, 20.0)
    k = _kpis(make_run(t, station=s, offset=LANE0, traffic=tr))
    assert k["min_clearance_m"] == pytest.approx(1.44, abs=1e-9)
    assert math.isnan(k["min_gap_m"]) and math.isnan(k["min_ttc_s"])  # nobody in the path


def test_gap_ttc_and_headway_to_a_vehicle_ahead_in_the_path() -> None:
    t = _t(4.0)
    s = 100 + 20 * t
    tr = _one_vehicle(t, s + 30.0 - 5.0 * t, LANE0 + 0.3, 15.0)  # closing at 5 m/s
    gap0 = 30.0 - 2.4 - (2.5 + DX)  # the host's box is 0.125 m behind its CoG
    run = make_run(t, station=s, offset=LANE0, traffic=tr, tactical=FOLLOW)
    k = _kpis(run)
    gap_end = gap0 - 5.0 * t[-1]
    assert k["min_gap_m"] == pytest.approx(gap_end, abs=1e-4)
    assert k["min_clearance_m"] == pytest.approx(gap_end, abs=1e-4)  # aligned on a straight
    assert k["min_ttc_s"] == pytest.approx(gap_end / 5.0, abs=1e-4)
    assert k["min_time_headway_s"] == pytest.approx(gap_end / 20.0, abs=1e-4)
    tg, gap = kpi.gap_series(run, GEOM, STRAIGHT)
    np.testing.assert_allclose(gap, gap0 - 5.0 * tg, atol=1e-4)  # truth 2 us after traffic
    # headway only while following; no TTC while opening
    assert math.isnan(_kpis(make_run(t, station=s, offset=LANE0, traffic=tr))["min_time_headway_s"])
    opening = _one_vehicle(t, s + 30.0 + 5.0 * t, LANE0, 25.0)
    assert math.isnan(_kpis(make_run(t, station=s, offset=LANE0, traffic=opening))["min_ttc_s"])


def test_min_gap_counts_a_vehicle_behind_in_the_path() -> None:
    t = _t(2.0)
    s = 100 + 20 * t
    tr = _one_vehicle(t, s - 30.0, LANE0, 20.0)
    k = _kpis(make_run(t, station=s, offset=LANE0, traffic=tr))
    assert k["min_gap_m"] == pytest.approx(30.0 - 2.4 - (2.5 - DX), abs=1e-4)
    assert math.isnan(k["min_ttc_s"])


def test_gap_along_a_curve_is_measured_along_the_lane() -> None:
    r = 100.0
    road = Road.from_segments(
        [{"type": "arc", "length_m": 300.0, "radius_m": r, "direction": "left"}], lane_width_m=W
    )
    t = _t(2.0)
    s = 50 + 10 * t
    tr = _one_vehicle(t, s + 30.0, LANE0, 10.0)
    metric = 1.0 - LANE0 / r
    k = compute_kpis(make_run(t, station=s, offset=LANE0, road=road, vx=10.0 * metric,
                              traffic=tr), GEOM, road=road)  # fmt: skip
    assert k["min_gap_m"] == pytest.approx(30.0 * metric - 2.4 - 2.5 - DX, abs=1e-6)
    assert math.isnan(k["min_ttc_s"])  # same speed along the road: not closing


def test_clearance_uses_the_other_vehicle_heading_from_its_lateral_rate() -> None:
    t = _t(2.0)
    s = 100 + 10 * t
    lt = LANE1 + 0.3 + 1.0 * t  # moving left at 1 m/s, at 10 m/s along the road
    tr = _one_vehicle(t, s + DX, lt, 10.0)
    run = make_run(t, station=s, offset=LANE0, vx=10.0, traffic=tr)
    tc, c = kpi.clearance_series(run, GEOM, STRAIGHT)
    rel = math.atan2(1.0, 10.0)
    nearest_corner = lt - 2.4 * math.sin(rel) - 0.925 * math.cos(rel)  # its rear right corner
    want = nearest_corner - (LANE0 + 0.5 * HOST_W)
    np.testing.assert_allclose(c[5:-5], want[5:-5], atol=1e-5)


def test_box_distance() -> None:
    def box(cx, cy, hd, length=2.0, width=2.0):
        a = np.atleast_1d
        return kpi._box_corners(a(cx), a(cy), a(hd), a(length), a(width))

    a = box(0.0, 0.0, 0.0)
    assert kpi.box_distance(a, box(5.0, 6.0, 0.0))[0] == pytest.approx(5.0)  # corner to corner
    assert kpi.box_distance(a, box(3.5, 0.3, 0.0))[0] == pytest.approx(1.5)  # side to side
    assert kpi.box_distance(a, box(1.5, 1.5, 0.3))[0] == 0.0  # overlap
    # a diamond whose corner points at the box's side
    d = box(1.0 + 0.5 + math.sqrt(2.0), 0.0, math.pi / 4)
    assert kpi.box_distance(a, d)[0] == pytest.approx(0.5)


def test_a_traffic_vehicle_the_geometry_does_not_know_is_an_error() -> None:
    t = _t(1.0)
    tr = _one_vehicle(t, 150.0, LANE0, 0.0)
    run = make_run(t, station=100 + 20 * t, offset=LANE0, traffic=tr)
    with pytest.raises(ValueError, match="traffic vehicle 0"):
        compute_kpis(run, Geometry(HOST_L, HOST_W), road=STRAIGHT)


# ---------------------------------------------------------------------- comfort, road edge
def test_constant_jerk_ramps() -> None:
    t = _t(10.0)
    run = make_run(t, station=100 + 20 * t, offset=LANE0, ax=-0.4 * t, ay=0.3 * t)
    k = _kpis(run)
    assert k["jerk_long_max_mps3"] == pytest.approx(0.4, rel=1e-9)
    assert k["jerk_lat_max_mps3"] == pytest.approx(0.3, rel=1e-3)
    _, j = kpi.jerk_long_series(run)
    assert np.all(np.isnan(j[t < 0.5 - 1e-5])) and np.all(np.isfinite(j[(t > 0.5) & (t < 9.5)]))


def test_lateral_jerk_is_low_pass_filtered_as_un_r79_says() -> None:
    t = _t(10.0)
    ay = 0.5 * np.sin(2 * np.pi * 5.0 * t)  # 5 Hz: raw jerk amplitude 15.7 m/s^3
    k = _kpis(make_run(t, station=100 + 20 * t, offset=LANE0, ay=ay))
    assert k["jerk_lat_max_mps3"] < 0.05
    # a 0.2 Hz sway passes: 0.5 x 2 pi 0.2 = 0.63 m/s^3 (less the filter's gain at 0.2 Hz)
    slow = 0.5 * np.sin(2 * np.pi * 0.2 * t)
    k = _kpis(make_run(t, station=100 + 20 * t, offset=LANE0, ay=slow))
    assert 0.5 < k["jerk_lat_max_mps3"] < 0.64


def test_accelerations_are_judged_while_engaged_only() -> None:
    t = _t(6.0)
    ctrl = np.where(t >= 1.0, 1, 0)
    ax = np.where(t < 1.0, -6.0, -1.0)
    ay = np.where(t < 1.0, 5.0, 0.5)
    k = _kpis(make_run(t, station=100 + 20 * t, offset=LANE0, ax=ax, ay=ay, controller=ctrl))
    assert k["ax_min_mps2"] == -1.0 and k["max_abs_ay_mps2"] == 0.5
    # a silent ECU is not engaged, whatever its last frame said; nor is it while the plant's
    # gateway drives (command timeout)
    ax = np.where(t > 3.1, -6.0, -1.0)
    run = make_run(t, station=100 + 20 * t, offset=LANE0, ax=ax)
    st = run.series["ADAS_Status"]
    keep = st.t < 3.0
    run.series["ADAS_Status"] = Series(st.t[keep], {k: v[keep] for k, v in st.values.items()})
    assert _kpis(run)["ax_min_mps2"] == -1.0
    timeout = (t > 3.0).astype(float)
    run = make_run(t, station=100 + 20 * t, offset=LANE0, ax=ax, sim_status={"CmdTimeout": timeout})
    assert _kpis(run)["ax_min_mps2"] == -1.0
    assert _kpis(make_run(t, station=100 + 20 * t, offset=LANE0, ax=ax))["ax_min_mps2"] == -6.0


def test_road_edge_margin_is_the_nearest_body_corner() -> None:
    t = _t(2.0)
    k = _kpis(make_run(t, station=100 + 20 * t, offset=LANE0))
    assert k["road_edge_margin_min_m"] == pytest.approx(W + LANE0 - 0.5 * HOST_W)
    psi = 0.1  # yawed left: the right rear corner comes closest to the right edge
    k = _kpis(make_run(t, station=100 + 20 * t, offset=LANE0, yaw=psi))
    corner = LANE0 + (DX - 0.5 * HOST_L) * math.sin(psi) - 0.5 * HOST_W * math.cos(psi)
    assert k["road_edge_margin_min_m"] == pytest.approx(corner + W, abs=1e-6)
    k = _kpis(make_run(t, station=100 + 20 * t, offset=-W + 0.5))
    assert k["road_edge_margin_min_m"] == pytest.approx(0.5 - 0.5 * HOST_W)  # off the road


# ---------------------------------------------------------------------- flags and counters
def test_no_plant_status_claims_nothing() -> None:
    t = _t(2.0)
    k = _kpis(make_run(t, station=100 + 20 * t, offset=LANE0, sim_status=False))
    assert k["collision"] is None and k["road_departure"] is None
    assert k["plant_command_timeout"] is None
    assert math.isnan(k["impact_speed_mps"]) and math.isnan(k["lockstep_timeouts"])
    k = _kpis(make_run(t, station=100 + 20 * t, offset=LANE0))
    assert k["collision"] is False and k["impact_speed_mps"] == 0.0
    assert math.isnan(k["collision_time_s"])


def test_collision_time_and_impact_speed() -> None:
    t = _t(4.0)
    hit = (t >= 2.5).astype(float)
    run = make_run(t, station=100 + 20 * t, offset=LANE0,
                   sim_status={"Collision": hit, "ImpactSpeed": 4.5 * hit})  # fmt: skip
    k = _kpis(run)
    assert k["collision"] is True
    assert k["collision_time_s"] == pytest.approx(2.5, abs=1e-5)
    assert k["impact_speed_mps"] == 4.5


def test_controller_states_leave_out_the_shutdown_frame() -> None:
    t = _t(2.0)
    ctrl = np.where(t < 1.98, 1, 0)
    fault = np.where(t < 1.98, 0, int(FaultCode.SHUTDOWN))
    k = _kpis(make_run(t, station=100 + 20 * t, offset=LANE0, controller=ctrl, fault=fault))
    assert k["controller_states"] == ["ACTIVE"]
    k = _kpis(make_run(t, station=100 + 20 * t, offset=LANE0, controller=ctrl))
    assert k["controller_states"] == ["ACTIVE", "OFF"]


def test_monitor_interventions_and_planner_failures_count_the_rises() -> None:
    t = _t(4.0)
    ct = np.arange(0.0, 4.0, 0.14)
    mon = np.minimum(np.floor(ct), 2.0)  # rises by 1 at 1 s and 2 s
    mon[ct > 3.0] = np.array([0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])[: int((ct > 3.0).sum())]
    diag = {
        "MonitorInterventions": Series(ct, {"value": mon}),
        "PlannerFailures": Series(ct, {"value": np.zeros(ct.size)}),
    }
    run = make_run(t, station=100 + 20 * t, offset=LANE0, diag=diag)
    k = _kpis(run)
    assert k["monitor_interventions"] == 3  # 1 + 1, then a restarted ECU counts 1 again
    assert k["planner_failures"] == 0
    assert _kpis(run, window=kpi.time_window(run, 1.5, 2.9))["monitor_interventions"] == 1
    assert math.isnan(_kpis(make_run(t, station=100, offset=LANE0))["monitor_interventions"])


def test_the_reported_keys() -> None:
    t = _t(2.0)
    k = _kpis(make_run(t, station=100 + 20 * t, offset=LANE0))
    for key in (
        "lane_deviation_max_m", "lane_deviation_rms_m", "course_deviation_max_m",
        "plan_tracking_error_max_m", "min_clearance_m", "min_gap_m", "min_ttc_s",
        "min_time_headway_s", "jerk_long_max_mps3", "jerk_lat_max_mps3",
        "road_edge_margin_min_m", "cone_gates_hit", "max_gate_excursion_m",
        "collision_time_s", "impact_speed_mps", "monitor_interventions", "planner_failures",
        "max_abs_lateral_error_m", "rms_lateral_error_m",
    ):  # fmt: skip
        assert key in k, key


# ---------------------------------------------------------------------- docs/kpis.md edge rules
def _keep(s: Series, keep: np.ndarray) -> Series:
    return Series(s.t[keep], {k: v[keep] for k, v in s.values.items()})


def test_old_lateral_error_at_a_plan_frame_just_after_the_last_truth_sample() -> None:
    """§1.2's interpolation (G = 50 ms) holds the last truth sample a few µs on: a lockstep
    ECU's plan frame answering the last step has an error like every other."""
    t = _t(2.0)
    run = make_run(t, station=100 + 20 * t, offset=LANE0)
    acc = run.series["SIM_TruthAccel"]
    run.series["SIM_TruthAccel"] = _keep(acc, acc.t < t[-1])  # the last step's truth is lost
    plan = run.series["ADAS_Plan"]
    plan.values["TargetOffset"][-1] = LANE0 - 1.0  # its plan frame is 20 ms after the last
    assert _kpis(run)["max_abs_lateral_error_m"] == pytest.approx(1.0)
    # more than 50 ms after the last truth sample: no truth offset there, no error
    run.series["SIM_TruthAccel"] = _keep(acc, acc.t < t[-4])
    assert _kpis(run)["max_abs_lateral_error_m"] == pytest.approx(0.0)


def test_old_lateral_error_holds_the_status_at_most_a_tenth_of_a_second() -> None:
    """§2.3: the ADAS_Status at a plan frame is the held one (§1.3, 0.1 s), as everywhere."""
    t = _t(2.0)
    off = np.where(t > 1.5, LANE0 + 0.7, LANE0)
    run = make_run(t, station=100 + 20 * t, offset=off)
    run.series["ADAS_Plan"].values["TargetOffset"][:] = LANE0
    st = run.series["ADAS_Status"]
    run.series["ADAS_Status"] = _keep(st, st.t < 1.0)  # status frames stop, plan frames not
    k = _kpis(run)
    assert k["max_abs_lateral_error_m"] == pytest.approx(0.0)  # only up to 1.1 s judged


def test_sources_that_repeat_a_time_keep_its_first_frame() -> None:
    """§1.1 time order: a truth frame not later than the one before it (the start of an
    older bench's log) is left out of the host track, not interpolated through."""
    t = _t(2.0)
    run = make_run(t, station=100 + 20 * t, offset=LANE0, ax=np.where(t < 0.03, -3.0, 0.0))
    for name in ("SIM_TruthPose", "SIM_TruthMotion", "SIM_TruthAccel"):
        s = run.series[name]
        s.t[1] = s.t[0]  # step 1 stamped with step 0's time
    h = kpi.host_track(run)
    assert h.t.size == t.size - 1 and np.all(np.diff(h.t) > 0)
    assert h.ax[0] == -3.0 and h.station[0] == 100.0  # the first of the two frames
    assert np.all(np.isfinite(h.vx))


def test_longitudinal_jerk_does_not_bridge_a_gap_in_the_truth() -> None:
    t = _t(6.0)
    run = make_run(t, station=100 + 20 * t, offset=LANE0, ax=-0.4 * t)
    acc = run.series["SIM_TruthAccel"]
    run.series["SIM_TruthAccel"] = _keep(acc, (t < 2.0) | (t > 2.5))  # 0.5 s lost
    tj, j = kpi.jerk_long_series(run)
    lo, hi = acc.t[t < 2.0][-1], acc.t[t > 2.5][0]  # the samples around the gap
    gap = np.zeros(tj.shape, bool)
    for end in (tj + 0.5, tj - 0.5):
        gap |= (end > lo + 1e-6) & (end < hi - 1e-6)
    assert gap.any() and np.all(np.isnan(j[gap]))
    inner = ~gap & (tj >= 0.5 - 1e-9) & (tj <= 5.5 + 1e-9)
    np.testing.assert_allclose(j[inner], -0.4, rtol=1e-9)


def test_plan_tracking_where_plan_points_share_a_station() -> None:
    """§2.3: the plan's polyline in PointIndex order steps where points share a station; at
    that station the later point holds."""
    t = _t(4.0)
    s = 100 + 20 * t
    rows = []
    stations = [120.0, 130.0, 140.0, 140.0, 150.0, 160.0, 170.0, 180.0]
    offsets = [LANE0, LANE0, LANE0, LANE0 + 1.0, LANE0 + 1.0, LANE0 + 1.0, LANE0 + 1.0, LANE0]
    for i, (si, li) in enumerate(zip(stations, offsets, strict=True)):
        rows.append((0.5 + i * 1e-6, i, 0, si, li, 20.0))
    a = np.array(rows)
    plans = Series(a[:, 0], {"PointIndex": a[:, 1], "PlanSeq": a[:, 2], "PointStation": a[:, 3],
                             "PointOffset": a[:, 4], "PointSpeed": a[:, 5]})  # fmt: skip
    run = make_run(t, station=s, offset=LANE0, plan_points=plans)
    tt, err = kpi.plan_tracking_series(run)
    at = {round(float(x), 2): e for x, e in zip(s, err, strict=True)}
    assert at[139.6] == pytest.approx(0.0)  # before the step: the earlier point
    assert at[140.0] == pytest.approx(-1.0)  # at it: the later point
    assert at[170.0] == pytest.approx(-1.0) and at[180.0] == pytest.approx(0.0)
    assert at[176.0] == pytest.approx(-0.4)
