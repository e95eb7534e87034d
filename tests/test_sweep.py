"""Scenario sweeps (``hil sweep``, hil_tests/sweep*.py): the sweep file's schema and errors, the
expansion of grid/zip/random parameters, dotted paths, case ids, resumability, failure and
timeout reporting, the outputs (CSV, JSON, JUnit, summary grids). A fake case runner stands in
for ``hil run`` except in the slow tests at the end."""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from hil_tests import sweep_run
from hil_tests.sweep import (
    SWEEP_DIR,
    SweepError,
    case_id_of,
    count_cases,
    expand,
    format_path,
    load_sweep,
    materialise,
    param_values,
    parse_path,
    set_path,
)
from hil_tests.sweep_report import grid_markdown, grids, write_all
from hil_tests.sweep_run import case_result, finished_result, run_sweep

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "hil_tests" / "scenarios"


def write_sweep(tmp_path: Path, doc: dict, name: str = "s.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def base_doc(**extra) -> dict:
    doc = {"name": "t", "base": str(SCENARIOS / "acc_lead_brakes_to_stop.yaml")}
    doc.update(extra)
    return doc


def grid(*params) -> dict:
    return {"grid": list(params)}


def p(name, path, values, **kw) -> dict:
    return {"name": name, "path": path, "values": values, **kw}


# ---------------------------------------------------------------------------------------------
# the sweep file: each error kind, one line naming the file and the field
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"base": "x"}, "name: required key is missing"),
        (base_doc(bogus=1), "unknown key(s) bogus"),
        (base_doc(parameters={"grid": [p("a", "host.speed_mps", [])]}),
         "parameters.grid[0].values: give at least one value"),
        (base_doc(parameters={"zip": [p("a", "host.speed_mps", [1, 2]),
                                      p("b", "duration_s", [10])]}),
         "parameters.zip: zipped lists differ in length (a: 2, b: 1)"),
        (base_doc(parameters={"grid": [p("a", "host..speed", [1])]}),
         "parameters.grid[0].path: bad path 'host..speed'"),
        (base_doc(parameters={"grid": [p("a", "host.speed_mps", [1]),
                                       p("a", "duration_s", [10])]}),
         "parameter names must be unique: a"),
        (base_doc(parameters={"random": {"n": 3, "params": [
            {"name": "a", "path": "host.speed_mps", "uniform": [5, 1]}]}}),
         "parameters.random.params[0].uniform: expected [low, high] with low < high"),
        (base_doc(parameters={"random": {"n": 3, "params": [
            {"name": "a", "path": "host.speed_mps"}]}}),
         "give exactly one of uniform, choices"),
        (base_doc(parameters={"random": {"n": 0, "params": [
            {"name": "a", "path": "host.speed_mps", "choices": [1]}]}}),
         "parameters.random.n: give n >= 1 samples"),
        (base_doc(parameters={"grid": [p("a", "host.speed_mps", [1, 2],
                                         also={"duration_s": [1]})]}),
         "also.duration_s: 1 value(s), but values has 2"),
        (base_doc(parameters=grid(p("a", "host.speed_mps", [1])),
                  summary={"rows": "a", "columns": "zz"}),
         "summary.columns: 'zz' is not a parameter"),
        (base_doc(kpis=["min_gapp_m"]), "kpis: unknown KPI(s) min_gapp_m"),
        (base_doc(name="has space"), "name: 'has space': use letters"),
    ],
)  # fmt: skip
def test_sweep_file_errors_are_one_line_naming_file_and_field(tmp_path, doc, message):
    path = write_sweep(tmp_path, doc)
    with pytest.raises(SweepError) as exc:
        load_sweep(path)
    text = str(exc.value)
    assert text.startswith(f"{path}: "), text
    assert message in text, text
    assert "\n" not in text


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (grid(p("a", "traffic[3].gap_m", [10.0])),
         "parameter a (traffic[3].gap_m): path 'traffic[3].gap_m': index 3 is past the end of "
         "traffic (1 entry)"),
        (grid(p("a", "host.sped_mps", [10.0])),
         "path 'host.sped_mps': host has no field 'sped_mps' (fields: station_m, speed_mps"),
        (grid(p("a", "map.segments[0].radius", [10.0])),
         "path 'map.segments[0].radius': segments[0] has no field 'radius'"),
        (grid(p("a", "host.speed_mps.x", [10.0])), "host.speed_mps is not a mapping"),
        (grid(p("a", "base", ["no_such_scenario"])), "no scenario 'no_such_scenario'"),
    ],
)  # fmt: skip
def test_a_path_not_in_the_scenario_nor_its_schema_is_an_error(tmp_path, params, message):
    sweep = load_sweep(write_sweep(tmp_path, base_doc(parameters=params)))
    with pytest.raises(SweepError) as exc:
        expand(sweep, check=False)
    text = str(exc.value)
    assert text.startswith(f"{sweep.path}: case a="), text
    assert message in text, text


def test_a_bad_value_is_the_scenario_loaders_error_naming_case_and_parameter(tmp_path):
    doc = base_doc(parameters=grid(p("speed", "host.speed_mps", [20.0, 95.0])))
    sweep = load_sweep(write_sweep(tmp_path, doc))
    with pytest.raises(SweepError) as exc:
        expand(sweep)
    text = str(exc.value)
    assert text.startswith(f"{sweep.path}: case speed=95-"), text
    assert "(speed=95.0): host.speed_mps: must be <= 80, got 95" in text, text
    # a value the map refuses: the scenario's check against its map
    doc = base_doc(parameters=grid(p("lane", "host.lane", [0, 5])))
    with pytest.raises(SweepError, match=r"host.lane: lane 5 is not on the map"):
        expand(load_sweep(write_sweep(tmp_path, doc)))
    # a bad value in an ecu section: that loader's error
    doc = base_doc(parameters=grid(p("c", "ecu.controller", ["ltv_mpc", "pid"])))
    with pytest.raises(SweepError, match=r"ecu.controller: must be one of"):
        expand(load_sweep(write_sweep(tmp_path, doc)))


def test_a_realtime_case_is_refused(tmp_path):
    doc = {"name": "rt", "base": "fault_ecu_stall"}
    with pytest.raises(SweepError, match="its faults run in realtime"):
        expand(load_sweep(write_sweep(tmp_path, doc)))


# ---------------------------------------------------------------------------------------------
# expansion
# ---------------------------------------------------------------------------------------------


def test_grid_zip_random_counts_and_order(tmp_path):
    params = {
        "grid": [p("a", "host.speed_mps", [10, 20, 30]), p("b", "duration_s", [5, 6])],
        "zip": [p("c", "traffic[0].gap_m", [30, 40]), p("d", "host.station_m", [1, 2])],
        "random": {"n": 4, "seed": 7, "params": [
            {"name": "e", "path": "traffic[0].speed_mps", "uniform": [5, 15], "decimals": 2},
            {"name": "f", "path": "ecu.overtaking", "choices": [True, False]}]},
    }  # fmt: skip
    sweep = load_sweep(write_sweep(tmp_path, base_doc(parameters=params)))
    values = param_values(sweep.spec.parameters)
    assert count_cases(sweep.spec.parameters) == len(values) == 3 * 2 * 2 * 4
    # grid: the last list fastest; zip: stepped together
    assert [(v["a"], v["b"]) for v in values[::8]] == [(10, 5), (10, 6), (20, 5), (20, 6),
                                                        (30, 5), (30, 6)]  # fmt: skip
    assert {(v["c"], v["d"]) for v in values} == {(30, 1), (40, 2)}
    # random: seeded, in range, rounded; the same samples in every grid cell
    draws = [(v["e"], v["f"]) for v in values[:4]]
    assert all(5 <= e <= 15 and round(e, 2) == e for e, _ in draws)
    assert [(v["e"], v["f"]) for v in values[4:8]] == draws
    again = param_values(load_sweep(sweep.path).spec.parameters)
    assert again == values
    other = dict(params, random=dict(params["random"], seed=8))
    moved = param_values(load_sweep(write_sweep(tmp_path, base_doc(parameters=other),
                                                "o.yaml")).spec.parameters)  # fmt: skip
    assert [v["e"] for v in moved[:4]] != [e for e, _ in draws]


def test_no_parameters_is_one_case_the_base(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, base_doc()))
    (case,) = expand(sweep, check=False)
    assert case.params == {} and case.case_id.startswith("base-")


def test_materialised_case_holds_the_values_and_is_self_contained(tmp_path):
    doc = base_doc(
        set={"duration_s": 12.0, "ecu.calibration": {"control.acc.time_gap_s": 1.5}},
        parameters=grid(
            p("v", ["host.speed_mps", "traffic[0].speed_mps"], [15.0],
              also={"checks.max_speed_mps.max": [15.5]}),
            p("decel", "traffic[0].speed_profile[0].accel_mps2", [4.0]),
            p("mu", "map.friction", [0.4]),
            p("tg", "ecu.calibration.planning.speed.margin", [0.9]),
            p("hdg", "host.heading_offset_rad", [0.01]),  # optional: not in the base
        ),
        checks={"max_speed_mps": {"max": 30}, "min_gap_m": {"min": 1.0}},
    )  # fmt: skip
    sweep = load_sweep(write_sweep(tmp_path, doc))
    (case,) = expand(sweep, check=False)
    sc = yaml.safe_load(case.scenario_yaml)
    assert sc["host"]["speed_mps"] == sc["traffic"][0]["speed_mps"] == 15.0
    assert sc["traffic"][0]["speed_profile"][0]["accel_mps2"] == 4.0
    assert sc["host"]["heading_offset_rad"] == 0.01
    assert sc["duration_s"] == 12.0
    assert sc["checks"] == {"max_speed_mps": {"max": 15.5}, "min_gap_m": {"min": 1.0}}
    assert sc["ecu"]["calibration"] == {"control.acc.time_gap_s": 1.5,
                                        "planning.speed.margin": 0.9}  # fmt: skip
    assert (sc["map"], sc["vehicle"]) == ("map.yaml", "vehicle.yaml")
    assert yaml.safe_load(case.files["map.yaml"])["friction"] == 0.4
    # the base's map file itself is untouched
    assert (
        yaml.safe_load((REPO / "ecu/calib/data/maps/t4_straight.yaml").read_text())["friction"]
        != 0.4
    )
    scenario = case.write(tmp_path / "case")
    assert (tmp_path / "case" / "map.yaml").exists() and scenario.name == "scenario.yaml"


def test_sweep_over_base_scenarios_and_bundled_list_is_the_lockstep_suite():
    from hil_tests.runner import list_scenarios, run_mode, scenario_path
    from plant_sim.scenario import load_scenario

    sweep = load_sweep(SWEEP_DIR / "bundled_lockstep.yaml")
    names = sweep.spec.parameters.grid[0].values
    lockstep = [
        n for n in list_scenarios()
        if run_mode(load_scenario(scenario_path(n)), None, quiet=True) == "lockstep"
    ]  # fmt: skip
    assert names == lockstep
    case = materialise(sweep, 0, {"scenario": "cut_in"})
    sc = yaml.safe_load(case.scenario_yaml)
    assert sc["name"] == "cut_in" and case.base == "cut_in"
    assert sc["checks"] == load_scenario(scenario_path("cut_in")).checks


@pytest.mark.parametrize("name", sorted(p.stem for p in SWEEP_DIR.glob("*.yaml")))
def test_bundled_sweep_files_expand_and_validate(name):
    cases = expand(load_sweep(SWEEP_DIR / f"{name}.yaml"))
    assert 1 <= len(cases) <= 30


# ---------------------------------------------------------------------------------------------
# dotted paths
# ---------------------------------------------------------------------------------------------


def test_parse_path_examples_and_errors():
    assert parse_path("traffic[0].speed_profile[1].accel_mps2") == [
        "traffic", 0, "speed_profile", 1, "accel_mps2"]  # fmt: skip
    assert parse_path("ecu.calibration.control.acc.time_gap_s") == [
        "ecu", "calibration", "control.acc.time_gap_s"]  # fmt: skip
    assert parse_path("a[0][2]") == ["a", 0, 2]
    for bad in ("", "a.", ".a", "a[x]", "a[-1]", "a b", "0a", "a[0]b", "ecu.calibration.a[0]"):
        with pytest.raises(ValueError, match="bad path"):
            parse_path(bad)


_name = st.from_regex(r"[a-z_][a-z0-9_]{0,6}", fullmatch=True)
_key = st.one_of(_name, st.integers(0, 99))


@given(st.tuples(_name, st.lists(_key, max_size=6)))
def test_format_and_parse_path_are_inverse(keys):
    head, rest = keys
    ks = [head, *rest]
    if ks[:2] == ["ecu", "calibration"] and len(ks) > 2:
        return  # the calibration tail is one key (tested above)
    assert parse_path(format_path(ks)) == ks


def test_set_path_creates_optional_fields_only():
    from plant_sim.scenario import Scenario

    doc = {"host": {"station_m": 1, "speed_mps": 2, "lane": 0}, "traffic": [{"name": "x"}]}
    set_path(doc, ["traffic", 0, "lane_changes"], [], Scenario, path="p")
    set_path(doc, ["sensors", "radar", "range_m"], 100.0, Scenario, path="p")
    assert doc["sensors"] == {"radar": {"range_m": 100.0}}
    set_path(doc, ["checks", "min_gap_m", "min"], 3.0, Scenario, path="p")  # free form
    assert doc["checks"] == {"min_gap_m": {"min": 3.0}}
    set_path(doc, ["ecu", "calibration", "control.acc.time_gap_s"], 2.0, Scenario, path="p")
    assert doc["ecu"]["calibration"]["control.acc.time_gap_s"] == 2.0
    with pytest.raises(ValueError, match="ecu has no field 'desired_speed'"):
        set_path(doc, ["ecu", "desired_speed"], 2.0, Scenario, path="p")
    with pytest.raises(ValueError, match="the scenario has no field 'hosts'"):
        set_path(doc, ["hosts"], 2.0, Scenario, path="p")
    with pytest.raises(ValueError, match="traffic is not a mapping"):
        set_path(doc, ["traffic", "x"], 2.0, Scenario, path="p")
    with pytest.raises(ValueError, match="host is not a list"):
        set_path(doc, ["host", 0], 2.0, Scenario, path="p")


# ---------------------------------------------------------------------------------------------
# case ids
# ---------------------------------------------------------------------------------------------


def test_case_id_is_stable_and_distinguishes_values():
    a = case_id_of({"speed": 20.0, "gap": 12})
    assert a == case_id_of({"speed": 20.0, "gap": 12})
    assert a.startswith("speed=20__gap=12-")
    assert a != case_id_of({"speed": 20.0, "gap": 13})
    # values whose slugs collide still differ (the hash)
    assert case_id_of({"x": "a b"}) != case_id_of({"x": "a_b"})
    assert case_id_of({"scenario": "cut_in"}).startswith("scenario=cut_in-")
    assert "/" not in case_id_of({"s": "../../x/y.yaml"})


def test_case_id_and_hash_survive_a_grown_grid(tmp_path):
    small = base_doc(parameters=grid(p("v", "host.speed_mps", [10.0, 20.0])))
    big = base_doc(parameters=grid(p("v", "host.speed_mps", [5.0, 10.0, 20.0])))
    a = expand(load_sweep(write_sweep(tmp_path, small, "a.yaml")), check=False)
    b = expand(load_sweep(write_sweep(tmp_path, big, "b.yaml")), check=False)
    assert {c.case_id: c.case_hash for c in a}.items() <= {
        c.case_id: c.case_hash for c in b
    }.items()
    # a change of what the case runs changes its hash (it is run again)
    changed = base_doc(set={"duration_s": 9.0}, parameters=small["parameters"])
    c = expand(load_sweep(write_sweep(tmp_path, changed, "c.yaml")), check=False)
    assert [x.case_id for x in c] == [x.case_id for x in a]
    assert all(x.case_hash != y.case_hash for x, y in zip(a, c, strict=True))


# ---------------------------------------------------------------------------------------------
# running (a fake case runner), resumability, failures
# ---------------------------------------------------------------------------------------------


def fake_report(passed: bool, failed=(), known=(), **kpis) -> dict:
    checks = [{"name": "collision", "value": False, "limit": False, "passed": True}]
    for n in failed:
        checks.append({"name": n, "value": 1.0, "limit": {"max": 0.5}, "passed": False})
    for n in known:
        checks.append({"name": n, "value": 2.0, "limit": {"min": 3.0}, "passed": False,
                       "known_failure": {"cause": "c", "issue": 19}})  # fmt: skip
    return {"passed": passed, "judged": True, "failure": None, "checks": checks,
            "collision": False, "min_gap_m": kpis.get("min_gap_m", 5.0)}  # fmt: skip


class FakeRunner:
    """Stands in for ``hil run``: writes a report.json by the case's speed parameter."""

    def __init__(self, outcome):
        self.outcome = outcome
        self.ran: list[str] = []

    def __call__(self, case, case_dir):
        self.ran.append(case.case_id)
        case.write(case_dir)
        what = self.outcome(case.params)
        if what == "raise":
            raise RuntimeError("the runner broke")
        if what == "timeout":
            (case_dir / "ecu.out").write_text("line 1\nlast words of the ecu\n")
            res = case_result(case, case_dir, -9, 3.0, timed_out=True, limit_s=3.0)
        elif what == "crash":
            (case_dir / "hil.out").write_text("Traceback...\nBoom\n")
            res = case_result(case, case_dir, 2, 1.0)
        else:
            rc = 0 if what == "pass" else 1
            report = {"pass": fake_report(True), "fail": fake_report(False, ["lane_dev"]),
                      "known": fake_report(False, known=["plan_err"])}[what]  # fmt: skip
            (case_dir / "report.json").write_text(json.dumps(report))
            res = case_result(case, case_dir, rc, 2.0)
        sweep_run.write_result(case_dir, res)
        return res


OUTCOMES = {10.0: "pass", 12.0: "fail", 14.0: "known", 16.0: "crash", 18.0: "timeout",
            19.0: "raise"}  # fmt: skip


def fake_sweep(tmp_path, speeds=(10.0, 12.0, 14.0, 16.0, 18.0, 19.0)) -> Path:
    doc = base_doc(
        parameters=grid(p("speed", "host.speed_mps", list(speeds)),
                        p("gap", "traffic[0].gap_m", [30.0, 45.0])),
        summary={"rows": "speed", "columns": "gap", "value": "status"},
    )  # fmt: skip
    return write_sweep(tmp_path, doc)


def test_statuses_resumability_and_outputs(tmp_path):
    path = fake_sweep(tmp_path)
    out = tmp_path / "out"
    runner = FakeRunner(lambda params: OUTCOMES[params["speed"]])
    stream = io.StringIO()
    code, meta = run_sweep(path, out, workers=2, runner=runner, stream=stream, tty=False,
                           figures=False)  # fmt: skip
    assert code == 1 and len(runner.ran) == 12 and meta["run_now"] == 12
    res = json.loads((out / "results.json").read_text())
    status = {(c["params"]["speed"], c["params"]["gap"]): c["status"] for c in res["cases"]}
    assert status[(10.0, 30.0)] == "passed" and status[(12.0, 45.0)] == "failed"
    assert status[(14.0, 30.0)] == "known_failure" and status[(16.0, 30.0)] == "error"
    assert status[(18.0, 30.0)] == "timeout" and status[(19.0, 30.0)] == "error"
    assert res["counts"] == {"passed": 2, "known_failure": 2, "failed": 2, "error": 4,
                             "timeout": 2}  # fmt: skip
    by = {c["params"]["speed"]: c for c in res["cases"]}
    assert by[12.0]["failed_checks"] == [{"name": "lane_dev", "value": 1.0,
                                          "limit": {"max": 0.5}}]  # fmt: skip
    assert "last words of the ecu" in by[18.0]["output_tail"]["ecu.out"]
    assert "Boom" in by[16.0]["output_tail"]["hil.out"]
    assert "RuntimeError: the runner broke" in by[19.0]["failure"]
    # progress: one plain line per case (not a terminal), the count and an ETA
    lines = [ln for ln in stream.getvalue().splitlines() if ln.startswith("sweep: speed=")]
    assert len(lines) == 12 and "12/12" in lines[-1] and "ETA" in lines[0]
    # resumed: nothing runs again; --rerun-errors runs the errors and timeouts only
    again = FakeRunner(lambda params: "pass")
    code, meta = run_sweep(path, out, workers=2, runner=again, stream=io.StringIO(),
                           figures=False)  # fmt: skip
    assert again.ran == [] and meta["skipped_finished"] == 12 and code == 1
    code, _ = run_sweep(path, out, workers=2, runner=again, stream=io.StringIO(),
                        rerun_errors=True, figures=False)  # fmt: skip
    assert len(again.ran) == 6
    # a case whose result.json is of another case (changed base) or incomplete runs again
    case_dir = next((out / "cases").glob("speed=10__gap=30-*"))
    r = json.loads((case_dir / "result.json").read_text())
    (case_dir / "result.json").write_text(json.dumps({**r, "case_hash": "other"}))
    (next((out / "cases").glob("speed=10__gap=45-*")) / "result.json").write_text("{trunc")
    third = FakeRunner(lambda params: "pass")
    run_sweep(path, out, workers=1, runner=third, stream=io.StringIO(), figures=False)
    assert sorted(third.ran) == sorted(
        [case_dir.name, next((out / "cases").glob("speed=10__gap=45-*")).name]
    )


def test_csv_junit_and_summary_contents(tmp_path):
    path = fake_sweep(tmp_path, speeds=(10.0, 12.0, 14.0, 16.0, 18.0))
    out = tmp_path / "out"
    run_sweep(path, out, workers=2, runner=FakeRunner(lambda prm: OUTCOMES[prm["speed"]]),
              stream=io.StringIO(), figures=True)  # fmt: skip
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 10 and rows[0]["speed"] == "10" and rows[0]["gap"] == "30"
    assert rows[0]["status"] == "passed" and rows[0]["min_gap_m"] == "5"
    assert rows[2]["failed_checks"] == "lane_dev 1 (limit <= 0.5)"
    assert rows[4]["failed_checks"] == "plan_err 2 (limit >= 3) [known #19]"
    suite = ET.parse(out / "junit.xml").getroot()
    assert suite.get("tests") == "10" and suite.get("failures") == "2"
    assert suite.get("errors") == "4" and suite.get("skipped") == "2"
    cases = {tc.get("name"): tc for tc in suite.iter("testcase")}
    fail = next(tc for n, tc in cases.items() if n.startswith("speed=12__gap=30"))
    assert fail.find("failure").get("message") == "lane_dev 1 (limit <= 0.5)"
    err = next(tc for n, tc in cases.items() if n.startswith("speed=18__gap=30"))
    assert err.find("error").get("type") == "timeout"
    assert "last words of the ecu" in err.find("error").text
    ok = next(tc for n, tc in cases.items() if n.startswith("speed=10__gap=30"))
    assert list(ok) == [ok.find("properties")]
    md = (out / "summary.md").read_text()
    assert "| speed \\ gap | 30 | 45 |" in md
    assert "| **10** | pass | pass |" in md and "| **12** | FAIL | FAIL |" in md
    assert "| **18** | TIMEOUT | TIMEOUT |" in md
    assert (out / "summary.png").stat().st_size > 1000 or "heat maps skipped" in md


def test_summary_grid_one_per_other_parameter_value_and_kpi_cells(tmp_path):
    doc = base_doc(
        parameters=grid(p("v", "host.speed_mps", [10.0, 20.0]),
                        p("d", "traffic[0].speed_profile[0].accel_mps2", [2.0, 6.0]),
                        p("g", "traffic[0].gap_m", [12.0, 40.0, 60.0])),
        summary={"rows": "d", "columns": "g", "value": "min_gap_m"},
    )  # fmt: skip
    sweep = load_sweep(write_sweep(tmp_path, doc))
    cases = expand(sweep, check=False)
    results = [{"case_id": c.case_id, "index": c.index, "params": c.params,
                "status": "passed" if c.params["g"] > 12 else "failed",
                "kpis": {"min_gap_m": c.params["g"] / 10}} for c in cases]  # fmt: skip
    gs = grids(sweep, results)
    assert [g["fixed"] for g in gs] == [{"v": 10.0}, {"v": 20.0}]
    assert gs[0]["rows"] == [2.0, 6.0] and gs[0]["columns"] == [12.0, 40.0, 60.0]
    assert gs[1]["cells"][1][2]["params"] == {"v": 20.0, "d": 6.0, "g": 60.0}
    md = grid_markdown(sweep, gs[0])
    assert md.splitlines()[2] == "| **2** | 1.2 (FAIL) | 4 | 6 |"
    # a missing cell (a case not finished) shows as '-'
    gs = grids(sweep, results[:-1])
    assert grid_markdown(sweep, gs[1]).splitlines()[-1] == "| **6** | 1.2 (FAIL) | 4 | - |"
    paths = write_all(sweep, cases, {r["case_id"]: r for r in results}, tmp_path, {})
    assert "png0" in paths or "heat maps skipped" in paths["summary"].read_text()


CTRL_C_DRIVER = """
import json, signal, subprocess, sys, time
from pathlib import Path
# as in a terminal's foreground job: a CI runner or a shell's background job may start us
# with SIGINT ignored, and Python then leaves it ignored
signal.signal(signal.SIGINT, signal.default_int_handler)
from hil_tests import sweep_run
from hil_tests.sweep import expand, load_sweep

sweep, out, pids = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
running = sweep_run.Running()

def runner(case, case_dir):
    case.write(case_dir)
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                            start_new_session=True)
    running.add(proc)
    with pids.open("a") as f:
        f.write(f"{proc.pid}\\n")
    proc.wait()
    running.discard(proc)
    if running.stopping.is_set():
        raise sweep_run.SweepInterrupted
    return sweep_run.case_result(case, case_dir, 0, 1.0)

def on_result(res):  # no case may finish: they are interrupted
    print("finished", res["case_id"], flush=True)

try:
    sweep_run.run_local(expand(load_sweep(sweep), check=False), out / "cases", workers=2,
                        on_result=on_result, runner=runner, running=running)
except sweep_run.SweepInterrupted:
    sys.exit(130)
sys.exit(0)
"""


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state != "Z"


def test_ctrl_c_stops_the_running_cases_and_writes_no_result(tmp_path):
    """A real Ctrl-C (SIGINT) to a sweep driver with two running cases: every running case's
    process group is ended, no interrupted case has a result.json (a resumed sweep runs it),
    the driver exits 130. Run in a process of its own: the signal goes to its main thread as
    a terminal's Ctrl-C does (not to a test runner's worker)."""
    import signal

    path = fake_sweep(tmp_path, speeds=(10.0, 12.0))
    out, pids = tmp_path / "out", tmp_path / "pids"
    script = tmp_path / "driver.py"
    script.write_text(CTRL_C_DRIVER)
    driver = subprocess.Popen(
        [sys.executable, str(script), str(path), str(out), str(pids)], cwd=REPO,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if pids.exists() and len(pids.read_text().split()) == 2:
                break
            assert driver.poll() is None, driver.communicate()[0]
            time.sleep(0.05)
        case_pids = [int(x) for x in pids.read_text().split()]
        assert len(case_pids) == 2 and all(_alive(p) for p in case_pids)
        t0 = time.monotonic()
        driver.send_signal(signal.SIGINT)
        output = driver.communicate(timeout=60)[0]
        assert driver.returncode == 130, output
        assert time.monotonic() - t0 < 30
        assert "finished" not in output, output
        assert not any(_alive(p) for p in case_pids)
        assert not list((out / "cases").glob("*/result.json"))
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
        for p in pids.read_text().split() if pids.exists() else []:
            try:
                os.killpg(int(p), signal.SIGKILL)
            except ProcessLookupError:
                pass


def sweep_run_cases(path):
    return expand(load_sweep(path), check=False)


def test_finished_result_needs_the_same_hash_and_a_status(tmp_path):
    (case,) = expand(load_sweep(write_sweep(tmp_path, base_doc())), check=False)
    d = tmp_path / "c"
    d.mkdir()
    assert finished_result(case, d) is None
    sweep_run.write_result(d, {"case_hash": case.case_hash, "status": "passed"})
    assert finished_result(case, d)["status"] == "passed"
    sweep_run.write_result(d, {"case_hash": case.case_hash, "status": "running"})
    assert finished_result(case, d) is None
    assert not (d / ".result.json.tmp").exists()


def test_case_result_from_reports(tmp_path):
    (case,) = expand(load_sweep(write_sweep(tmp_path, base_doc())), check=False)
    d = tmp_path / "c"
    d.mkdir()
    assert case_result(case, d, 1, 1.0)["status"] == "error"  # no report
    (d / "report.json").write_text(json.dumps({"judged": False, "failure": "the ECU exited"}))
    r = case_result(case, d, 1, 1.0)
    assert r["status"] == "error" and r["failure"] == "the ECU exited"
    (d / "report.json").write_text(
        json.dumps({**fake_report(False), "failure": "the scenario did not finish within 5 s"})
    )
    assert case_result(case, d, 1, 1.0)["status"] == "timeout"
    (d / "report.json").write_text(json.dumps({**fake_report(False), "interrupted": True}))
    assert case_result(case, d, 1, 1.0)["status"] == "error"
    (d / "report.json").write_text(json.dumps(fake_report(True)))
    assert case_result(case, d, 0, 1.0)["status"] == "passed"
    assert case_result(case, d, -15, 1.0)["status"] == "error"  # killed: not a verdict
    (d / "report.json").write_text(json.dumps(fake_report(False, ["a"], ["b"])))
    assert case_result(case, d, 1, 1.0)["status"] == "failed"


def test_progress_line_counts_and_eta():
    pr = sweep_run.Progress(10, 2, 2, stream=io.StringIO(), tty=True)
    pr.add_skipped({"status": "passed"})
    pr.add_skipped({"status": "failed"})
    pr.t0 -= 100
    pr.case_done({"case_id": "x", "status": "passed", "wall_s": 50})
    line = pr.line(now=pr.t0 + 100)
    assert "3/10" in line and "passed 2" in line and "failed 1" in line
    assert "ETA 11m40s" in line  # 100 s for one case run here, 7 left
    assert pr.stream.getvalue().startswith("\r")


def test_case_argv_runs_hil_run_lockstep_in_a_fresh_namespace(tmp_path):
    argv = sweep_run.case_argv(tmp_path / "scenario.yaml", tmp_path, 60.0)
    assert argv[:3] == ["unshare", "--net", "--map-root-user"]
    i = argv.index("run")
    assert argv[i - 1].endswith("hil")
    want = [str(tmp_path / "scenario.yaml"), "--lockstep", "--out", str(tmp_path),
            "--no-figures", "--quiet", "--timeout", "60"]  # fmt: skip
    assert argv[i + 1 :] == want


def test_cli_check_lists_cases_and_bad_file_exits_2(tmp_path):
    from hil_tests.cli import main

    assert main(["sweep", str(SWEEP_DIR / "cut_in_grid.yaml"), "--out", str(tmp_path),
                 "--check"]) == 0  # fmt: skip
    bad = write_sweep(tmp_path, {"name": "x"})
    assert main(["sweep", str(bad), "--out", str(tmp_path)]) == 2
    assert main(["sweep", str(bad), "--out", str(tmp_path), "--workers", "0"]) == 2
    assert main(["sweep", str(SWEEP_DIR / "cut_in_grid.yaml"), "--out", str(tmp_path),
                 "--address", "auto"]) == 2  # fmt: skip


# ---------------------------------------------------------------------------------------------
# real runs (slow): a 2-case sweep, and the same case through both backends
# ---------------------------------------------------------------------------------------------


def short_sweep(tmp_path: Path, n: int) -> Path:
    speeds = [18.0 - 0.25 * i for i in range(n)]
    doc = {"name": "short", "base": "cut_in", "set": {"duration_s": 3.0},
           "parameters": grid(p("cutter", "traffic[0].speed_mps", speeds))}  # fmt: skip
    return write_sweep(tmp_path, doc)


@pytest.mark.slow
def test_real_two_case_sweep_with_two_workers(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run(
        [str(Path(sys.executable).parent / "hil"), "sweep", str(short_sweep(tmp_path, 2)),
         "--out", str(out), "--workers", "2"],
        capture_output=True, text=True, timeout=600, cwd=REPO,
    )  # fmt: skip
    assert proc.returncode in (0, 1), proc.stdout + proc.stderr
    res = json.loads((out / "results.json").read_text())
    assert res["counts"]["error"] == res["counts"]["timeout"] == 0, res
    for c in res["cases"]:
        assert (Path(c["out_dir"]) / "candump.log").stat().st_size > 10_000
        assert c["kpis"]["duration_s"] == pytest.approx(3.0, abs=0.1)


@pytest.mark.slow
def test_ray_sweep_of_20_cases_and_same_bytes_as_local(tmp_path):
    """20 cases on a local Ray runtime; one of them run again by the local backend gives the
    same candump.log, byte for byte (lockstep logs start at a fixed epoch). CI installs the
    'cluster' extra and sets CAO_REQUIRE_RAY=1: there a missing Ray fails instead of skipping."""
    if os.environ.get("CAO_REQUIRE_RAY") != "1":
        pytest.importorskip("ray")
    path = short_sweep(tmp_path, 20)
    code, meta = run_sweep(path, tmp_path / "ray", backend="ray", cpus_per_case=1.0,
                           stream=io.StringIO(), figures=False)  # fmt: skip
    res = json.loads((tmp_path / "ray" / "results.json").read_text())
    assert code in (0, 1) and len(res["cases"]) == 20, res["counts"]
    assert res["counts"]["error"] == res["counts"]["timeout"] == 0, res
    case = res["cases"][7]["case_id"]
    one = tmp_path / "one.yaml"
    doc = yaml.safe_load(path.read_text())
    doc["parameters"]["grid"][0]["values"] = [res["cases"][7]["params"]["cutter"]]
    one.write_text(yaml.safe_dump(doc))
    code, _ = run_sweep(one, tmp_path / "local", workers=1, stream=io.StringIO(),
                        figures=False)  # fmt: skip
    a = (tmp_path / "ray" / "cases" / case / "candump.log").read_bytes()
    b = (tmp_path / "local" / "cases" / case / "candump.log").read_bytes()
    assert len(a) > 10_000 and a == b


def test_schema_docs_are_the_generated_ones():
    """docs/scenario_schema.md and docs/sweep_schema.md are generated from the dataclasses
    (python -m tools.gen_schema_docs): a field added to a schema without regenerating fails."""
    from tools.gen_schema_docs import OUTPUTS

    for name, make in OUTPUTS.items():
        text = make()
        assert (REPO / "docs" / name).read_text() == text, (
            f"docs/{name} is stale: run python -m tools.gen_schema_docs"
        )
    # the generated docs name every field of the schemas they document
    from hil_tests.sweep import ListParam

    sweep_doc = OUTPUTS["sweep_schema.md"]()
    assert all(f"| `{f}` |" in sweep_doc for f in ListParam.__dataclass_fields__)
    assert "gap_m = -(host_length + d + length_m)" in OUTPUTS["scenario_schema.md"]()
