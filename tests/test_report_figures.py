"""The report's figures, drawn from a real lockstep log (the reference T4 overtaking run, read
by the report's own reader), checked through matplotlib's objects; and the value formatter of
the console's check lines and report.md."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from ecu.calib.road import load_road  # noqa: E402
from hil_tests import report  # noqa: E402
from hil_tests.checks import CheckResult  # noqa: E402
from hil_tests.fmt import (  # noqa: E402
    LOCKSTEP_NA,
    decimals_of,
    format_check,
    format_limit,
    format_value,
)
from hil_tests.kpi import Series, read_run_log  # noqa: E402
from hil_tests.runner import geometry_of, scenario_path  # noqa: E402
from plant_sim.scenario import load_scenario  # noqa: E402

REFERENCE_LOG = (
    Path(__file__).resolve().parents[1] / "hil_tests/reference/t4_overtake_straight.log.gz"
)


@pytest.fixture(scope="module")
def t4():
    sc = load_scenario(scenario_path("t4_overtake_straight"))
    run = read_run_log(REFERENCE_LOG)
    return run, load_road(sc.map_path), sc, geometry_of(sc)


def _axis(fig, label: str):
    found = [a for a in fig.axes if a.get_label() == label]
    assert len(found) == 1, [a.get_label() for a in fig.axes]
    return found[0]


def _lines(ax, label: str) -> list[Line2D]:
    return [ln for ln in ax.get_lines() if ln.get_label() == label]


def _with_collision(run, i: int, impact_mps: float):
    """The run with the plant reporting a collision from status frame ``i`` on."""
    st = run.get("SIM_Status")
    values = dict(st.values)
    hit = np.zeros(len(st))
    hit[i:] = 1.0
    imp = np.zeros(len(st))
    imp[i] = impact_mps
    values["Collision"], values["ImpactSpeed"] = hit, imp
    return replace(run, series={**run.series, "SIM_Status": Series(st.t, values)})


# ---------------------------------------------------------------------- path.png
def test_path_figure_has_road_coordinates_and_a_global_view(t4) -> None:
    run, road, sc, geometry = t4
    fig = report._path_figure(run, road, sc, geometry)
    ax, glob = _axis(fig, "road"), _axis(fig, "global")
    assert "station" in ax.get_xlabel() and "lateral offset" in ax.get_ylabel()
    assert ax.get_aspect() == "auto"  # stretched laterally ...
    assert glob.get_aspect() == 1.0  # ... the global view at equal aspect
    # the lateral motion is clearly visible on the 450 m straight: the host's lane change
    # spans a good part of the lateral axis (the road, 7.5 m, and a margin)
    (host,) = _lines(ax, "host (CoG)")
    lat = host.get_ydata()
    lo, hi = ax.get_ylim()
    assert lo <= road.right_edge_offset_m and hi >= road.left_edge_offset_m
    assert hi - lo < 12.0
    assert np.ptp(lat) > 3.0 and np.ptp(lat) / (hi - lo) > 0.3
    # road edges and the lane line in road coordinates (horizontal lines at their offsets)
    horizontal = {round(float(ln.get_ydata()[0]), 3) for ln in ax.get_lines()
                  if np.ptp(ln.get_ydata()) == 0}  # fmt: skip
    assert {road.left_edge_offset_m, road.right_edge_offset_m, 0.0} <= horizontal
    assert _lines(ax, "obstacle") and _lines(glob, "obstacle")


def test_path_figure_draws_body_boxes_every_second_with_the_time(t4) -> None:
    run, road, sc, geometry = t4
    fig = report._path_figure(run, road, sc, geometry)
    ax = _axis(fig, "road")
    boxes = [p for p in ax.patches if isinstance(p, Polygon)]
    seconds = int(run.get("SIM_TruthAccel").t[-1])  # 0 .. 14 s: 15 per vehicle
    assert len(boxes) == 2 * (seconds + 1)
    labels = [t.get_text() for t in ax.texts]
    assert labels.count("0 s") == 2 and labels.count(f"{seconds} s") == 2
    # each box is the vehicle's body: the host's 5.0 m x 1.85 m
    host = [p for p in boxes if p.get_facecolor()[:3] == boxes[0].get_facecolor()[:3]]
    xy = host[0].get_xy()[:4]
    assert np.ptp(xy[:, 0]) == pytest.approx(geometry.host_length_m, abs=0.05)
    assert np.ptp(xy[:, 1]) == pytest.approx(geometry.host_width_m, abs=0.05)


def test_path_figure_marks_a_collision_with_its_impact_speed(t4) -> None:
    run, road, sc, geometry = t4
    st = run.get("SIM_Status")
    i = int(np.searchsorted(st.t, st.t[0] + 5.0))
    fig = report._path_figure(_with_collision(run, i, 3.25), road, sc, geometry)
    ax = _axis(fig, "road")
    (mark,) = _lines(ax, "collision")
    s_hit = np.interp(
        st.t[i], run.get("SIM_TruthAccel").t, run.get("SIM_TruthAccel")["TruthStation"]
    )
    assert mark.get_xdata()[0] == pytest.approx(s_hit, abs=0.5)
    text = " ".join(t.get_text() for t in ax.texts)
    assert "collision at 5.00 s" in text and "impact speed 3.25 m/s" in text
    assert _lines(_axis(fig, "global"), "collision")
    assert not _lines(_axis(report._path_figure(run, road, sc, geometry), "road"), "collision")


def test_path_figure_draws_the_cones_of_a_course(t4) -> None:
    run, _, sc, geometry = t4
    road = load_road(load_scenario(scenario_path("t2_dlc_ltv_mpc")).map_path)
    course = road.reference_path(geometry.host_width_m)
    fig = report._path_figure(run, road, sc, geometry)
    (cones,) = _lines(_axis(fig, "road"), "cones")
    offsets = set(np.round(cones.get_ydata(), 6))
    assert offsets == {round(x, 6) for g in course.gates for x in (g.left_m, g.right_m)}
    for g in course.gates:  # cones at both ends of every gate
        assert {g.s_start_m, g.s_end_m} <= set(cones.get_xdata())


# ---------------------------------------------------------------------- signals.png
def test_signals_figure_has_gap_ttc_headway_and_lane_deviation_panels(t4) -> None:
    run, road, sc, geometry = t4
    fig = report._signals_figure(run, road, sc, geometry, REFERENCE_LOG)
    labels = {a.get_label() for a in fig.axes}
    assert {"tactical", "compute", "speed", "torque", "steering", "accel", "gap", "lane"} <= labels
    gap = _axis(fig, "gap")
    assert _lines(gap, "gap ahead (in path)") and _lines(gap, "clearance (any vehicle)")
    times = _axis(fig, "gap-time")
    (ttc,) = _lines(times, "TTC")
    (thw,) = _lines(times, "time headway")
    # following the obstacle at the start: a finite gap and headway
    assert np.isfinite(_lines(gap, "gap ahead (in path)")[0].get_ydata()[:100]).any()
    assert np.nanmin(thw.get_ydata()) > 0.0
    lane = _axis(fig, "lane")
    (dev,) = _lines(lane, "lane deviation (CoG from target lane centre)")
    (lc,) = _lines(lane, "lane change / return (not judged)")
    # judged where the KPI judges it: T4's hand-over 0.33 m short of the lane centre is the
    # largest; the lane change itself (a jump by a lane width) is drawn apart
    assert np.nanmax(np.abs(dev.get_ydata())) == pytest.approx(0.33, abs=0.01)
    assert np.nanmax(np.abs(lc.get_ydata())) > 1.0
    assert lane.get_ylim()[1] < 2.0  # the judged deviation is readable


def test_signals_figure_marks_the_tactical_transitions(t4) -> None:
    run, road, sc, geometry = t4
    fig = report._signals_figure(run, road, sc, geometry, REFERENCE_LOG)
    want = report._tactical_transitions(run, run.get("SIM_TruthPose").t[0])
    assert [n for _, n in want] == ["FOLLOW", "LANE_CHANGE", "LANE_KEEP_PASS"]
    tactical = _axis(fig, "tactical")
    assert [t.get_text().strip() for t in tactical.texts] == [n for _, n in want]
    for label in ("speed", "gap", "lane"):
        vlines = [
            ln.get_xdata()[0]
            for ln in _axis(fig, label).get_lines()
            if np.ptp(ln.get_xdata()) == 0 and ln.get_linestyle() == ":"
        ]
        assert vlines == pytest.approx([t for t, _ in want], abs=1e-6)


def test_write_figures_writes_both_pngs(t4, tmp_path) -> None:
    _, _, sc, _ = t4
    paths = report.write_figures(REFERENCE_LOG, sc, tmp_path)
    assert [Path(p).name for p in paths] == ["path.png", "signals.png"]
    for p in paths:
        assert Path(p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------- formatter
@pytest.mark.parametrize(
    ("name", "value", "text"),
    [
        ("min_gap_m", 22.520759867286895, "22.52 m"),
        ("max_abs_lateral_error_m", 0.015004502025911748, "0.015 m"),  # 5 mm DBC steps
        ("lane_deviation_max_m", 0.12345, "0.123 m"),
        ("max_speed_mps", 25.000544494070525, "25.00 m/s"),
        ("max_abs_yaw_rate_dps", 4.6499999999999995, "4.65 deg/s"),
        ("ax_min_mps2", -2.9, "-2.90 m/s²"),
        ("ax_min_mps2", -0.001, "0.00 m/s²"),  # no "-0.00"
        ("min_ttc_s", 3.14159, "3.14 s"),
        ("jerk_lat_max_mps3", 1.23456, "1.23 m/s³"),
        ("ran_to_the_end", 23.979991, "23.98 s"),
        ("reaction SAFE_STOP after scheduled t=5s", 0.0400001, "0.040 s"),
        ("reaction SAFE_STOP after scheduled t=5s", "never", "never"),
        ("ax_min_mps2[tactical=FOLLOW]", -2.904, "-2.90 m/s²"),  # a windowed check
        ("reaction SAFE_STOP after scheduled t=5.5s", 0.0400001, "0.040 s"),
        ("e2e_errors", 0, "0"),
        ("diag:RxCounterErrors", 5.0, "5"),
        ("lockstep_timeouts", 0.0, "0"),
        ("collision", False, "no"),
        ("collision", None, "n/a"),
        ("tactical_sequence", ["FOLLOW", "LANE_CHANGE"], "FOLLOW → LANE_CHANGE"),
        ("processes_exited_cleanly", {"ecu": 0, "plant": 0}, "ecu 0, plant 0"),
        (
            "cycle_compute_ms",
            {"p50": 1.2500001, "p99": 3.4, "max": 5.0},
            "p50 1.25, p99 3.40, max 5.00 ms",
        ),
    ],
)
def test_format_value_rounds_to_the_resolution(name, value, text) -> None:
    assert format_value(name, value) == text


def test_decimals_follow_the_dbc_signal_and_never_coarser_than_the_unit() -> None:
    assert decimals_of("max_abs_lateral_error_m") == 3  # TruthOffset: 0.005 m
    assert decimals_of("min_gap_m") == 2  # TruthStation 0.1 m, the unit's 0.01 m
    assert decimals_of("some_new_distance_m") == 2
    assert decimals_of("some_new_rate_dps") == 1
    assert decimals_of("frames") is None


def test_not_a_number_says_why() -> None:
    nan = math.nan
    stats = {"p50": nan, "p99": nan, "max": nan}
    assert format_value("cycle_compute_ms", stats, lockstep=True) == LOCKSTEP_NA
    assert format_value("qp_solve_ms", "nan", lockstep=True) == LOCKSTEP_NA  # from report.json
    assert format_value("cycle_compute_ms.p99", nan, lockstep=True) == LOCKSTEP_NA
    assert format_value("cycle_compute_ms", stats, lockstep=False) == "n/a"
    assert format_value("max_speed_mps", nan, lockstep=True) == "n/a"  # not a timing KPI
    assert format_value("min_gap_m", math.inf) == "∞ (no vehicle in the path)"
    assert format_value("min_gap_m", "inf") == "∞ (no vehicle in the path)"
    assert format_value("min_ttc_s", math.inf) == "∞ (never closing)"
    assert format_value("min_time_headway_s", math.inf) == "∞ (no vehicle ahead)"


def test_format_limit_and_check() -> None:
    assert format_limit("max_speed_mps", {"max": 25.5}) == "≤ 25.5 m/s"
    assert format_limit("min_gap_m", {"min": 5.0}) == "≥ 5 m"
    assert format_limit("x_m", {"min": 1, "max": 2}) == "1 … 2 m"
    assert format_limit("collision", False) == "no"
    assert format_limit("controller_states", ["OFF", "ACTIVE"]) == "one of OFF, ACTIVE"
    assert format_limit("tactical_prefix", ["FOLLOW"]) == "FOLLOW → …"
    assert format_limit("ran_to_the_end", 24.0) == "24 s"
    assert format_limit("ax_min_mps2[tactical=FOLLOW]", {"min": -2.95}) == "≥ -2.95 m/s²"
    c = CheckResult("min_gap_m", 22.520759867286895, {"min": 5.0}, True)
    assert format_check(c) == ("22.52 m", "≥ 5 m")
    assert format_check(c.as_dict()) == ("22.52 m", "≥ 5 m")
