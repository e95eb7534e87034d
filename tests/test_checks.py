"""The scenario checks (hil_tests/checks.py): the schema, windows, missing values, the report.

The KPI list is held to what ``compute_kpis`` returns on the recorded T4 log, so that the two
cannot drift apart. That every check of every bundled scenario can fail is
tests/test_check_mutation.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ecu.calib.loader import ConfigError
from ecu.calib.road import load_road
from hil_tests.checks import (
    EMPTY_WINDOW,
    KPI_NAMES,
    OWN_CHECK_KPIS,
    RUN_KPIS,
    Bound,
    ChecksSection,
    MonitorLimits,
    Window,
    evaluate,
    evaluate_faults,
    parse_sections,
    window_intervals,
    windowed_kpis,
)
from hil_tests.kpi import RunLog, Series, compute_kpis, read_run_log
from hil_tests.runner import _judgement, geometry_of, scenario_path
from plant_sim.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
REFERENCE_LOG = REPO / "hil_tests" / "reference" / "t4_overtake_straight.log.gz"


@pytest.fixture(scope="module")
def t4():
    """The recorded T4 log (15 s: follow, lane change, pass), its scenario and KPIs."""
    path = scenario_path("t4_overtake_straight")
    sc = load_scenario(path)
    run = read_run_log(REFERENCE_LOG)
    road = load_road(sc.map_path)

    def kpis(window=None):
        return compute_kpis(run, geometry_of(sc), None, road=road, window=window)

    return sc, path, run, kpis


def _checks(raw: dict) -> ChecksSection:
    return parse_sections({}, raw)[1]


# ------------------------------------------------------------------ the KPI list


def _numeric_keys(kpis: dict) -> set[str]:
    out = set()
    for k, v in kpis.items():
        if k in OWN_CHECK_KPIS:
            continue
        if isinstance(v, dict):
            out |= {f"{k}.{sub}" for sub in v}
        else:
            out.add(k)
    return out


def test_the_kpi_list_is_what_compute_kpis_returns(t4):
    """Every key of compute_kpis is a checkable number (KPI_NAMES, a dict as NAME.KEY) or one
    of the KPIs with checks of their own; and every checkable KPI is computed."""
    *_, kpis = t4
    k = kpis()
    numeric = _numeric_keys(k)
    assert numeric == set(KPI_NAMES), (
        f"computed but not checkable: {sorted(numeric - set(KPI_NAMES))}; "
        f"checkable but not computed: {sorted(set(KPI_NAMES) - numeric)}"
    )
    assert set(OWN_CHECK_KPIS) <= set(k)
    for name in sorted(numeric):
        head, _, sub = name.partition(".")
        v = k[head][sub] if sub else k[head]
        assert v is None or (isinstance(v, int | float) and not isinstance(v, bool)), (name, v)


def test_run_kpis_are_the_ones_a_window_does_not_change(t4):
    """With a window after the end of the run, every windowed KPI has no value (NaN/None)
    and the KPIs of the whole run (RUN_KPIS) keep theirs: the list of KPIs that refuse a
    window is what compute_kpis does."""
    *_, run, kpis = t4
    whole, none = kpis(), kpis(window=((1e6, 1e6 + 1.0),))
    for name in KPI_NAMES:
        head, _, sub = name.partition(".")
        a = whole[head][sub] if sub else whole[head]
        b = none[head][sub] if sub else none[head]
        if name in RUN_KPIS:
            assert a == b, (name, a, b)
        elif not (isinstance(a, float) and math.isnan(a)):  # NaN on this log anyway
            assert b is None or math.isnan(b), f"{name} = {b} in an empty window: add to RUN_KPIS?"


# ------------------------------------------------------------------ schema


def test_a_kpi_takes_one_bound_or_a_list_of_windowed_ones():
    c = _checks({
        "max_speed_mps": {"max": 25.5},
        "ax_min_mps2": [
            {"min": -3.5},
            {"min": -2.0, "during": {"tactical": ["LANE_KEEP", "FOLLOW"]}},
            {"min": -1.0, "during": {"station_m": [100, 300], "time_s": [0, 5]}},
        ],
        "limits": {"min_ttc_s": {"min": 1.5, "allow_missing": True}},
    })  # fmt: skip
    assert c.limits["max_speed_mps"] == (Bound(max=25.5),)
    assert len(c.limits["ax_min_mps2"]) == 3
    assert c.limits["ax_min_mps2"][1].during == Window(tactical=("LANE_KEEP", "FOLLOW"))
    assert c.limits["min_ttc_s"][0].allow_missing
    assert [w.label for w in c.windows()] == [
        "tactical=LANE_KEEP|FOLLOW",
        "station_m=100..300, time_s=0..5",
    ]
    names = [n for n, _ in c.kpi_bounds(realtime=True)]
    assert names == ["min_ttc_s", "max_speed_mps", "ax_min_mps2", "ax_min_mps2",
                     "ax_min_mps2", "e2e_errors", "log_line_errors", "aeb_activations",
                     "deadline_misses_ecu"]  # fmt: skip


def test_a_scenario_bound_replaces_a_default():
    c = _checks({"e2e_errors": {"max": 1000}, "deadline_misses": {"max": 3}})
    bounds = c.kpi_bounds(realtime=True)
    assert [(n, b.max) for n, b in bounds if n == "e2e_errors"] == [("e2e_errors", 1000)]
    assert "deadline_misses_ecu" not in [n for n, _ in bounds]
    assert ("log_line_errors", Bound(max=0)) in bounds
    assert c.kpi_bounds(realtime=True, default_limits=False) == [
        ("e2e_errors", Bound(max=1000)), ("deadline_misses", Bound(max=3))]  # fmt: skip


@pytest.mark.parametrize(
    ("checks", "expected"),
    [
        ({"limits": {"lane_deviaton_max_m": {"max": 1}}},
         "checks.limits: unknown KPI(s) lane_deviaton_max_m (known: duration_s, "),
        ({"lane_deviaton_max_m": {"max": 1}},
         "checks: unknown key(s) lane_deviaton_max_m (allowed: "),
        ({"max_speed_mps": {"max": 25, "during": {}}},
         "checks.limits.max_speed_mps.during: give tactical, station_m, time_s or speed_mps"),
        ({"max_speed_mps": {"max": 25, "during": {"tactical": ["CRUISE"]}}},
         "checks.limits.max_speed_mps.during.tactical: unknown TacticalState 'CRUISE' (known: "),
        ({"max_speed_mps": {"max": 25, "during": {"station_m": [300, 100]}}},
         "checks.limits.max_speed_mps.during.station_m: expected [a, b] with a < b"),
        ({"max_speed_mps": {"max": 25, "during": {"time_s": [1, 2, 3]}}},
         "checks.limits.max_speed_mps.during.time_s: expected [a, b] with a < b"),
        ({"max_speed_mps": {"max": 25, "during": {"time_s": [-1, 2]}}},
         "checks.limits.max_speed_mps.during.time_s: must start at or after 0"),
        ({"max_speed_mps": {"max": 25, "during": {"lap": 2}}},
         "checks.limits.max_speed_mps.during: unknown key(s) lap"),
        ({"max_speed_mps": {"min": 30, "max": 25}},
         "checks.limits.max_speed_mps: min 30 is above max 25"),
        ({"max_speed_mps": [{"max": 25}, {"max": 26}]},
         "checks.limits.max_speed_mps[1]: the same window as [0] (the whole run)"),
        ({"max_speed_mps": []}, "checks.limits.max_speed_mps: give at least one bound"),
        ({"max_speed_mps": [{"max": 25}, 3]},
         "checks.limits.max_speed_mps[1]: expected a mapping for Bound"),
        ({"max_speed_mps": {"max": 25}, "limits": {"max_speed_mps": {"max": 26}}},
         "checks.max_speed_mps: bounded both here and under checks.limits"),
        ({"e2e_errors": {"max": 0, "during": {"time_s": [0, 5]}}},
         "checks.limits.e2e_errors.during: a KPI of the whole run has no window"),
        ({"max_speed_mps": {"max": 25, "allow_missing": "yes"}},
         "checks.limits.max_speed_mps.allow_missing: expected true/false"),
        ({"diag_counters": {"RxTimeouts": {"min": 1, "during": {"time_s": [0, 1]}}}},
         "checks.diag_counters.RxTimeouts.during: a counter is checked on its highest value"),
        ({"allowed_controller_states": ["OFF", "ACTIVE", "DEGRADED", "SAFE_STOP", "FAULT"]},
         "checks.allowed_controller_states: lists every controller state"),
        ({"tactical_sequence": []}, "checks.tactical_sequence: give at least one state"),
        ({"tactical_prefix": ["FLY"]}, "checks.tactical_prefix: unknown tactical state 'FLY'"),
    ],
)  # fmt: skip
def test_schema_errors_are_one_line_and_say_where(checks, expected):
    with pytest.raises(ConfigError) as info:
        parse_sections({}, checks)
    msg = str(info.value)
    assert msg.startswith(expected), msg
    assert "\n" not in msg


def test_a_typo_lists_every_known_kpi():
    for raw in ({"limits": {"lane_dev": {"max": 1}}}, {"lane_dev": {"max": 1}}):
        with pytest.raises(ConfigError) as info:
            parse_sections({}, raw)
        assert all(name in str(info.value) for name in KPI_NAMES), str(info.value)


# ------------------------------------------------------------------ windows


def test_windows_on_the_recorded_log(t4):
    *_, run, _ = t4
    t0 = float(run.get("SIM_TruthAccel").t[0])
    follow = window_intervals(run, Window(tactical=("FOLLOW",)))
    change = window_intervals(run, Window(tactical=("LANE_CHANGE",)))
    assert len(follow) == 1 and len(change) == 1
    assert follow[0][1] < change[0][0]  # FOLLOW first, then the lane change
    assert window_intervals(run, Window(tactical=("RETURN_BACK",))) == ()  # not in these 15 s
    both = window_intervals(run, Window(tactical=("FOLLOW", "LANE_CHANGE")))
    assert both[0][0] == follow[0][0] and both[-1][1] == change[0][1]
    (a, b), *_ = window_intervals(run, Window(time_s=(2.0, 4.0)))
    assert a == pytest.approx(t0 + 2.0) and b == pytest.approx(t0 + 4.0)
    acc = run.get("SIM_TruthAccel")
    iv = window_intervals(run, Window(station_m=(100.0, 150.0)))
    inside = (acc["TruthStation"] >= 100) & (acc["TruthStation"] <= 150)
    assert iv == ((float(acc.t[inside][0]), float(acc.t[inside][-1])),)
    # ISO 15622's speed bands: the host's true speed over ground
    mot = run.get("SIM_TruthMotion")
    v = np.hypot(mot["TruthVx"], mot["TruthVy"])
    fast = window_intervals(run, Window(speed_mps=(19.0, 100.0)))
    slow = window_intervals(run, Window(speed_mps=(0.0, 15.0)))
    assert fast and slow and fast != slow
    for (a, b), band in ((fast[0], (19.0, 100.0)), (slow[0], (0.0, 15.0))):
        inside = (mot.t >= a) & (mot.t <= b)
        assert np.all((v[inside] >= band[0] - 0.05) & (v[inside] <= band[1] + 0.05))
    assert window_intervals(run, Window(speed_mps=(60.0, 100.0))) == ()
    # keys intersect: the lane change within 2 s of its start
    lc0 = change[0][0] - t0
    cut = window_intervals(run, Window(tactical=("LANE_CHANGE",), time_s=(lc0, lc0 + 2.0)))
    assert cut == ((pytest.approx(change[0][0]), pytest.approx(change[0][0] + 2.0)),)
    assert window_intervals(run, Window(tactical=("FOLLOW",), time_s=(lc0 + 1, lc0 + 2))) == ()


def test_a_windowed_check_is_judged_on_its_window(t4):
    sc, path, run, kpis = t4
    c = _checks({
        "ax_min_mps2": [{"min": -3.5}, {"min": -0.5, "during": {"tactical": ["LANE_CHANGE"]}},
                        {"min": -2.0, "during": {"tactical": ["FOLLOW"]}}],
        "max_abs_ay_mps2": {"max": 3.0, "during": {"tactical": ["RETURN_BACK"]}},
        "min_ttc_s": {"min": 0.5, "allow_missing": True, "during": {"tactical": ["RETURN_BACK"]}},
    })  # fmt: skip
    res = {r["name"]: r for r in _judgement(run, sc, path, c, None, False)["checks"]}
    follow = res["ax_min_mps2[tactical=FOLLOW]"]
    assert follow["value"] == pytest.approx(-2.9) and not follow["passed"]  # ACC braking
    assert follow["window"] == {"tactical": ["FOLLOW"]}
    lc = res["ax_min_mps2[tactical=LANE_CHANGE]"]
    assert lc["value"] > -0.5 and lc["passed"]
    assert res["ax_min_mps2"]["passed"]
    # RETURN_BACK never came in this log: an empty window fails unless it may be empty
    assert res["max_abs_ay_mps2[tactical=RETURN_BACK]"]["value"] == EMPTY_WINDOW
    assert not res["max_abs_ay_mps2[tactical=RETURN_BACK]"]["passed"]
    assert res["min_ttc_s[tactical=RETURN_BACK]"]["passed"]
    # the same values as compute_kpis gives for those intervals
    w = Window(tactical=("FOLLOW",))
    assert kpis(window_intervals(run, w))["ax_min_mps2"] == follow["value"]


def test_windowed_kpis_computes_each_window_once():
    c = _checks({"ax_min_mps2": {"min": -1, "during": {"time_s": [0, 1]}},
                 "ax_max_mps2": {"max": 1, "during": {"time_s": [0, 1]}}})  # fmt: skip
    calls = []
    run = RunLog({"SIM_TruthAccel": Series(np.arange(0, 3, 0.02), {})}, {}, None, {}, [], 0)

    def compute(iv):
        calls.append(iv)
        return {}

    out = windowed_kpis(run, c, compute)
    assert list(out) == [Window(time_s=(0.0, 1.0))] and len(calls) == 1


# ------------------------------------------------------------------ no evidence, no pass


BASE = {"collision": False, "road_departure": False, "e2e_errors": 0, "log_line_errors": 0,
        "controller_states": ["OFF", "ACTIVE"], "tactical_sequence": ["LANE_KEEP"]}  # fmt: skip


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, None, "n/a"])
def test_a_missing_value_fails_unless_allowed(value):
    kpis = {**BASE, "min_gap_m": value}
    strict = _checks({"min_gap_m": {"min": 2.0}})
    lax = _checks({"min_gap_m": {"min": 2.0, "allow_missing": True}})
    for c, want in ((strict, False), (lax, True)):
        (r,) = [r for r in evaluate(kpis, c, realtime=False) if r.name == "min_gap_m"]
        assert r.passed is want, (value, r)
    absent = {k: v for k, v in BASE.items()}  # not computed at all
    (r,) = [r for r in evaluate(absent, strict, realtime=False) if r.name == "min_gap_m"]
    assert not r.passed


def test_an_infinite_gap_does_not_pass_a_min_bound():
    c = _checks({"min_gap_m": {"min": 2.0}})
    res = {r.name: r for r in evaluate({**BASE, "min_gap_m": math.inf}, c, realtime=False)}
    assert not res["min_gap_m"].passed
    assert res["min_gap_m"].as_dict()["value"] == "inf"


def test_an_empty_window_fails_unless_allowed():
    w = Window(tactical=("RETURN_BACK",))
    for allow in (False, True):
        c = _checks({"max_abs_ay_mps2": {"max": 3, "allow_missing": allow,
                                         "during": {"tactical": ["RETURN_BACK"]}}})  # fmt: skip
        (r,) = [
            r for r in evaluate(BASE, c, realtime=False, windowed={w: None})
            if r.name.startswith("max_abs_ay")
        ]  # fmt: skip
        assert (r.value, r.passed) == (EMPTY_WINDOW, allow)
    with pytest.raises(ValueError, match="no KPIs computed for the window"):
        evaluate(BASE, c, realtime=False)


@pytest.mark.parametrize("flag", ["collision", "road_departure"])
def test_no_sim_status_fails_collision_and_road_departure(flag):
    res = {r.name: r for r in evaluate({**BASE, flag: None}, ChecksSection(), realtime=False)}
    assert not res[flag].passed
    res = {r.name: r for r in evaluate(BASE, ChecksSection(), realtime=False)}
    assert res[flag].passed


def test_no_status_frame_fails_the_controller_state_check():
    res = {r.name: r for r in evaluate({**BASE, "controller_states": []}, ChecksSection(),
                                       realtime=False)}  # fmt: skip
    assert not res["controller_states"].passed


def _empty_run() -> RunLog:
    return RunLog({}, {}, None, {}, [], 0)


def test_fault_checks_without_evidence_fail():
    """No steering command, no status frame: nothing to judge is no pass."""
    c = _checks({"steer_within_monitor": True, "max_status_frames_per_cycle": 2,
                 "diag_counters": {"RxTimeouts": {"max": 10}},
                 "final_controller_states": ["ACTIVE"]})  # fmt: skip
    monitor = MonitorLimits(1.0, 0.1, 0.02)
    res, _ = evaluate_faults(_empty_run(), c, monitor)
    assert res and not any(r.passed for r in res), res
    by = {r.name: r for r in res}
    assert by["max_abs_steer_cmd_deg"].value == "no enabled steering command"
    assert by["max_status_frames_per_cycle"].value == "no ADAS_Status"


def test_engagement_needs_the_measured_angle():
    t = np.arange(0.0, 1.0, 0.02)
    cmd = Series(t, {"SteerWheelAngleReq": np.zeros(t.size), "SteerReqEnable": np.ones(t.size)})
    run = RunLog({"ADAS_SteerCmd": cmd}, {}, None, {}, [], 0)
    res, _ = evaluate_faults(run, _checks({"steer_within_monitor": True}),
                             MonitorLimits(1.0, 0.1, 0.02))  # fmt: skip
    by = {r.name: r for r in res}
    assert by["max_steer_cmd_step_deg"].passed and by["max_abs_steer_cmd_deg"].passed
    assert (by["engage_steer_jump_deg"].value, by["engage_steer_jump_deg"].passed) == (
        "no EPS_Status", False)  # fmt: skip


# ------------------------------------------------------------------ report.md


def test_report_shows_the_allowed_states_as_a_set_and_windows(t4, tmp_path):
    from hil_tests.report import write_markdown

    sc, path, run, _ = t4
    c = _checks({"ax_min_mps2": [{"min": -3.5},
                                 {"min": -2.0, "during": {"tactical": ["FOLLOW"],
                                                          "station_m": [0, 200]}}],
                 "min_ttc_s": {"min": 0.5, "allow_missing": True,
                               "during": {"time_s": [1, 5]}}})  # fmt: skip
    report = {"scenario": sc.name, "mode": "lockstep", "description": "", "wall_time_s": 1.0,
              **_judgement(run, sc, path, c, None, False), "log": "x.log"}  # fmt: skip
    write_markdown(report, tmp_path / "report.md")
    md = (tmp_path / "report.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| controller_states |"))
    assert "any of {OFF, ACTIVE, DEGRADED}" in row and "→" not in row.split("|")[4], row
    row = next(
        line
        for line in md.splitlines()
        if line.startswith("| ax_min_mps2[tactical=FOLLOW, station_m=0..200] |")
    )
    assert "tactical state any of {FOLLOW}; station 0 … 200 m" in row, row
    assert "**FAIL**" in row  # the ACC brakes at 2.9 m/s² while following
    row = next(line for line in md.splitlines() if line.startswith("| min_ttc_s[time_s=1..5] |"))
    assert "t 1 … 5 s" in row and "(or no value)" in row, row
    row = next(line for line in md.splitlines() if line.startswith("| tactical_sequence |"))
    assert "FOLLOW → LANE_CHANGE" in row, row  # a sequence stays a sequence
