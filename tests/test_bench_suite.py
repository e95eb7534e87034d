"""The performance suite (benchmarks/suite.py): a ``--quick`` smoke run checked against the
report's schema, and its pure helpers. No timing thresholds: only the shape and the internal
consistency of the figures (p50 <= p99 <= max, counts, every DBC message covered)."""

from __future__ import annotations

import importlib.util
import json
import math
import sys

import pytest

from tests.conftest import REPO, run

SUITE_PATH = REPO / "benchmarks" / "suite.py"


def _load_suite():
    spec = importlib.util.spec_from_file_location("perf_suite", SUITE_PATH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["perf_suite"] = mod
    spec.loader.exec_module(mod)
    return mod


suite = _load_suite()


def _is_summary(s: dict, n_min: int = 1) -> None:
    assert set(s) >= {"p50", "p99", "max", "mean", "n"}, s
    assert s["n"] >= n_min
    assert all(math.isfinite(s[k]) and s[k] >= 0.0 for k in ("p50", "p99", "max", "mean"))
    assert s["p50"] <= s["p99"] <= s["max"]


# ------------------------------------------------------------------------------ helpers
def test_summary_of_known_samples():
    s = suite.summary(list(range(1, 101)), scale=2.0)
    assert s["n"] == 100
    assert s["p50"] == pytest.approx(101.0)
    assert s["max"] == pytest.approx(200.0)
    assert s["mean"] == pytest.approx(101.0)
    assert s["p99"] == pytest.approx(np_percentile_99(range(1, 101)) * 2.0)


def np_percentile_99(values) -> float:
    import numpy as np

    return float(np.percentile(list(values), 99))


def test_summary_rejects_no_samples():
    with pytest.raises(ValueError, match="no samples"):
        suite.summary([])


def test_first_json_skips_text_and_ignores_trailing_table():
    out = 'a text line {not json}\n{\n "a": {"b": 1}\n}\n\ntable {"x": 2}\n'
    assert suite.first_json(out) == {"a": {"b": 1}}
    with pytest.raises(ValueError, match="no JSON"):
        suite.first_json("nothing here\n")


def test_full_load_bound_of_a_500_kbit_bus():
    # 8-byte standard frame: 111 bits with interframe space, before stuffing
    assert suite.full_load_frames_per_s() == pytest.approx(500e3 / 111.0)


def _ecu_section(cycle_max: float, plan_p99: float) -> dict:
    s = {"p50": 1.0, "p99": 2.0, "max": cycle_max, "mean": 1.2, "n": 10}
    p = {"p50": 1.0, "p99": plan_p99, "max": plan_p99 + 1.0, "mean": 1.5, "n": 4}
    return {
        "status": "ok",
        "result": {
            "scenarios": {
                "t4_overtake_straight": {"cycle_total_ms": s, "planner_compute_ms": p},
                "t5_overtake_curved": {"cycle_total_ms": s, "planner_compute_ms": p},
            }
        },
    }


def test_paper_comparison_checks_each_bar_on_the_stated_statistic():
    rows = suite.paper_comparison({"ecu_cycle": _ecu_section(cycle_max=12.0, plan_p99=9.0)})
    by_item = {r["item"]: r for r in rows}
    t4_cycle = by_item["T4 overtaking, straight: control-task cycle"]
    t5_cycle = by_item["T5 overtaking, curved: control-task cycle"]
    assert t4_cycle["theirs"] == "< 10 ms per cycle"
    assert t4_cycle["verdict"] == "above"  # max 12 ms against < 10 ms
    assert t5_cycle["verdict"] == "below"  # max 12 ms against < 25 ms
    assert by_item["T4 overtaking, straight: path + speed plan"]["verdict"] == "below"


def test_paper_comparison_leaves_out_failed_sections():
    failed = {"status": "error", "error": "boom"}
    assert suite.paper_comparison({"ecu_cycle": failed, "planning": failed}) == []


# ------------------------------------------------------------------------------ smoke run
@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("perf")
    res = run(
        [sys.executable, str(SUITE_PATH), "--quick", "--out", str(out), "--stem", "smoke",
         "--note", "smoke test"],
        timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    doc = json.loads((out / "smoke.json").read_text())
    md = (out / "smoke.md").read_text()
    return doc, md, res.stdout


def test_quick_report_header_and_machine(quick_report):
    doc, _, _ = quick_report
    assert doc["schema"] == suite.SCHEMA
    assert doc["quick"] is True
    assert doc["note"] == "smoke test"
    assert "--quick" in doc["command"]
    m = doc["machine"]
    assert isinstance(m["cpu_model"], str) and m["cpu_model"]
    assert m["logical_cpus"] >= 1 and 1 <= m["usable_cpus"] <= m["logical_cpus"]
    assert m["kernel"] and m["python"].count(".") == 2
    for dist in ("numpy", "scipy", "osqp", "cantools", "python-can"):
        assert m["versions"][dist], dist
    assert len(m["load_average_start"]) == 3 and len(doc["load_average_end"]) == 3
    assert set(doc["sections"]) == set(suite.SECTIONS)
    for name, sec in doc["sections"].items():
        assert sec["status"] == "ok", (name, sec.get("error"))
        assert sec["wall_s"] > 0 and sec["load_1min_before"] >= 0


def test_quick_report_ecu_cycle_breakdown(quick_report):
    doc, _, _ = quick_report
    scenarios = doc["sections"]["ecu_cycle"]["result"]["scenarios"]
    assert list(scenarios) == ["t4_overtake_straight"]  # --quick: the committed reference
    sc = scenarios["t4_overtake_straight"]
    assert sc["runs"] == 1 and sc["cycles"] >= 100
    assert set(sc["stages_ms"]) == set(suite.ECU_STAGES)
    for stage in suite.ECU_STAGES:
        _is_summary(sc["stages_ms"][stage], n_min=sc["cycles"])
    _is_summary(sc["cycle_total_ms"], n_min=sc["cycles"])
    _is_summary(sc["planner_compute_ms"])
    _is_summary(sc["mpc_qp_solve_ms"])
    # every stage is part of the cycle: the cycle's order statistics bound the stage's
    for stage in suite.ECU_STAGES:
        for q in ("p50", "max"):
            assert sc["stages_ms"][stage][q] <= sc["cycle_total_ms"][q] + 1e-9, (stage, q)


def test_quick_report_codec_covers_every_dbc_message(quick_report, database):
    doc, _, _ = quick_report
    codec = doc["sections"]["codec"]["result"]
    assert set(codec["messages"]) == set(database.specs)
    for name, v in [*codec["messages"].items(), ("all", codec["all_messages"])]:
        _is_summary(v["encode_us_per_frame"], n_min=codec["batches_per_message"])
        _is_summary(v["decode_us_per_frame"], n_min=codec["batches_per_message"])
        assert v["encode_frames_per_s"] == pytest.approx(1e6 / v["encode_us_per_frame"]["p50"])
        assert v["decode_frames_per_s"] > 0, name


def test_quick_report_logger_bus_plant_control_planning(quick_report):
    doc, _, _ = quick_report
    s = {k: v["result"] for k, v in doc["sections"].items()}
    lg = s["logger"]
    assert lg["frames_per_run"] == suite.QUICK.logger_frames
    for k in ("synthetic_feed", "python_can_virtual_bus"):
        _is_summary(lg[k]["us_per_frame"], n_min=suite.QUICK.logger_runs)
        assert lg[k]["frames_per_s_p50"] >= lg[k]["frames_per_s_at_p99_time"] > 0
    bus = s["bus"]
    assert bus["all_ok"] is True and bus["lost_frames"] == 0
    assert [r["received"] for r in bus["runs"]] == [suite.QUICK.bus_frames] * suite.QUICK.bus_runs
    plant = s["plant"]
    assert plant["runs"] == suite.QUICK.plant_runs
    assert plant["real_time_factor"]["min"] <= plant["real_time_factor"]["median"]
    ctl = s["control"]
    assert ctl["cycles"] == suite.QUICK.control_cycles
    assert ctl["timings"]["step"]["median_ms"] <= ctl["timings"]["step"]["max_ms"]
    pl = s["planning"]
    assert set(pl) == {"path_qp", "speed", "planner"}
    assert "test1_t1_cubic_n100" in pl["path_qp"]
    assert s["canlog"]["lines"] == suite.QUICK.canlog_lines


def test_quick_report_markdown_puts_the_paper_beside_ours(quick_report):
    doc, md, stdout = quick_report
    assert md == stdout[: len(md)]  # the report is also printed
    assert "## The paper's figures beside ours" in md
    assert doc["machine"]["cpu_model"] in md
    items = [r["item"] for r in doc["paper_comparison"]]
    assert "T4 overtaking, straight: control-task cycle" in items
    assert "MPC cycle, Np = 50 (OSQP)" in items
    assert "Test 1 path QP (200 m, obstacle), n = 100" in items
    for item in items:
        assert f"| {item} |" in md
    for name in suite.SECTIONS:
        assert f"\n## {name}\n" in md


def test_a_failing_section_is_reported_and_fails_the_run(tmp_path):
    res = run(
        [sys.executable, str(SUITE_PATH), "--quick", "--out", str(tmp_path),
         "--sections", "ecu_cycle", "--scenarios", "no_such_scenario"],
        timeout=120,
    )  # fmt: skip
    assert res.returncode == 1
    assert "failed sections: ecu_cycle" in res.stderr
    doc = json.loads((tmp_path / "suite.json").read_text())
    assert set(doc["sections"]) == {"ecu_cycle"}
    sec = doc["sections"]["ecu_cycle"]
    assert sec["status"] == "error" and "no scenario replayed" in sec["error"]
    assert doc["paper_comparison"] == []
    md = (tmp_path / "suite.md").read_text()
    assert "## ecu_cycle\n\nerror" in md and "no scenario replayed" in md


def test_unknown_section_is_refused(tmp_path):
    res = run([sys.executable, str(SUITE_PATH), "--sections", "nope", "--out", str(tmp_path)])
    assert res.returncode == 2
    assert "unknown section(s): nope" in res.stderr
