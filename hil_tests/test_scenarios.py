"""HIL scenario suite: ``plant-sim`` and ``ecu`` as separate processes on the embedded bus,
every run judged from its candump log (``hil run``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dbc.log.reader import iter_log
from hil_tests.checks import check_margins
from hil_tests.harness import hil_run, known_failures_only, slow_host
from hil_tests.kpi import read_run_log
from hil_tests.runner import (
    judge_log,
    list_scenarios,
    scenario_monitor_limits,
    scenario_path,
    scenario_sections,
)
from plant_sim.scenario import load_scenario

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[1]


def bound_margins(name: str, report: dict, log: Path) -> list:
    """The bound-margin report of a judged run: each check's measured value and its bound,
    printed (``pytest -s`` shows them); and each check is shown live on this run: with its
    bound moved to just beyond the measured value it fails (:func:`check_margins`). A check
    that still passes then cannot fail on what the ECU produced: the test fails. How far a
    bound lies from the value is printed for a human to judge: a bound beyond anything the
    ECU can produce (the ACC brakes at most 2.9 m/s^2) passes this and is still worthless."""
    path = scenario_path(name)
    _, checks = scenario_sections(path, load_scenario(path))
    needs_monitor = checks.steer_within_monitor or checks.max_status_frames_per_cycle is not None
    rows = check_margins(
        read_run_log(log), report["checks"], report, checks,
        realtime=report.get("mode") == "realtime",
        monitor=scenario_monitor_limits(load_scenario(path), path) if needs_monitor else None,
    )  # fmt: skip
    print(f"\n{name}: bound margins")
    for m in rows:
        live = {True: "live", False: "DEAD", None: "-"}[m.live]
        margin = ""
        if isinstance(m.value, int | float) and isinstance(m.limit, dict):
            gaps = [abs(m.value - x) for x in m.limit.values() if isinstance(x, int | float)]
            margin = f"margin {min(gaps):.4g}" if gaps else ""
        print(
            f"  {m.name:48s} {m.value!s:>24.24s}  {m.limit!s:32.32s} {margin:16s} {live} {m.note}"
        )
    dead = [m for m in rows if m.live is False]
    assert not dead, f"{name}: checks that cannot fail on this run: {dead}"
    return rows


def test_bound_margins_on_the_recorded_log():
    """The margin report itself (fast: the recorded T4 log, no HIL run)."""
    log = REPO / "hil_tests" / "reference" / "t4_overtake_straight.log.gz"
    report = judge_log(log, "t4_overtake_straight", realtime=False)
    rows = {m.name: m for m in bound_margins("t4_overtake_straight", report, log)}
    assert rows["ax_min_mps2"].live and rows["ax_min_mps2"].value == pytest.approx(-2.9)
    assert rows["lane_deviation_max_m"].live and rows["controller_states"].live
    assert rows["collision"].live is None  # a flag: the mutation test breaks it


def test_t4_overtaking_lockstep_end_to_end(tmp_path):
    """The main job (README): T4 end to end, with report and figures."""
    rc, report, out = hil_run("t4_overtake_straight", tmp_path)
    assert report, out
    # exit 1 for failed checks must be the verdict, not a crash after the report
    assert "Traceback" not in out and ("hil: PASSED" in out or "hil: FAILED" in out), out[-3000:]
    known = known_failures_only(rc, report)
    bound_margins("t4_overtake_straight", report, tmp_path / "candump.log")
    for key in (
        "scenario", "passed", "checks", "duration_s", "collision", "min_gap_m", "max_speed_mps",
        "ax_min_mps2", "ax_max_mps2", "max_abs_ay_mps2", "max_abs_yaw_rate_dps",
        "max_abs_lateral_error_m", "rms_lateral_error_m", "road_departure", "tactical_sequence",
        "e2e_errors", "deadline_misses", "cycle_compute_ms", "qp_solve_ms",
    ):  # fmt: skip
        assert key in report, key
    assert set(report["cycle_compute_ms"]) == {"p50", "p99", "max"}
    assert report["tactical_sequence"] == [
        "FOLLOW", "LANE_CHANGE", "LANE_KEEP_PASS", "RETURN_BACK", "LANE_KEEP",
    ]  # fmt: skip
    for fig in ("path.png", "signals.png"):
        assert (tmp_path / fig).stat().st_size > 10_000
    assert (tmp_path / "report.md").read_text().startswith("# HIL run: t4_overtake_straight")
    # the same judgement from the log file alone, through canlog
    kpi = subprocess.run(
        [str(BIN / "canlog"), "kpi", str(tmp_path / "candump.log"), "--scenario",
         "t4_overtake_straight", "--json"],
        capture_output=True, text=True, timeout=300, cwd=REPO,
    )  # fmt: skip
    assert kpi.returncode in (0, 1), kpi.stdout[-2000:] + kpi.stderr[-2000:]
    again = json.loads(kpi.stdout)
    if known:  # everything above holds; the run itself fails what open issues are to fix
        assert kpi.returncode == 1
        pytest.xfail("; ".join(known))
    assert again["tactical_sequence"] == report["tactical_sequence"]
    assert again["max_abs_ay_mps2"] == report["max_abs_ay_mps2"]


def _params():
    for n in list_scenarios():
        # T4 has its own end-to-end test; the fault scenarios run in hil_tests/test_faults.py
        if n == "t4_overtake_straight" or n.startswith("fault_"):
            continue
        yield pytest.param(n)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(_params()))
def test_scenario_passes_in_lockstep(name, tmp_path):
    rc, report, out = hil_run(name, tmp_path, "--no-figures")
    assert report, out
    known = known_failures_only(rc, report)
    bound_margins(name, report, tmp_path / "candump.log")
    if known:
        pytest.xfail("; ".join(known))


@pytest.mark.slow
def test_lockstep_runs_are_bit_identical(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    hil_run("t4_overtake_straight", a, "--no-figures")
    hil_run("t4_overtake_straight", b, "--no-figures")
    la, lb = (a / "candump.log").read_bytes(), (b / "candump.log").read_bytes()
    assert len(la) > 100_000
    assert la == lb


@pytest.mark.slow
def test_t4_realtime_no_deadline_misses_and_command_jitter(tmp_path):
    """Zero deadline misses of the ECU's own. A miss inside a stall of the whole machine (the
    VM not run by its host: the bench's platform witness, an independent process at the ECU's
    priority, was not run either, for about as long) is reported as the platform's; on this
    VM stalls of 20-160 ms come about once a minute, idle or not (docs/timing.md)."""
    rc, report, out = hil_run("t4_overtake_straight", tmp_path, "--realtime")
    assert report, out
    # the compute panel marks the misses and the witnessed stalls
    assert (tmp_path / "signals.png").stat().st_size > 10_000
    witnesses = report["platform_monitor"]  # one per CPU
    assert len(witnesses) == len(os.sched_getaffinity(0)), witnesses
    assert all(w["wakes"] > 5000 for w in witnesses.values()), witnesses
    print(
        f"deadline misses: {report['deadline_misses']} in all, "
        f"{report['deadline_misses_platform']} inside machine stalls "
        f"({report['platform_monitor']}); attribution {report['deadline_miss_attribution']}"
    )
    p50 = slow_host(report)
    if report["deadline_misses_ecu"] and p50 is not None:
        assert not report["collision"] and not report["road_departure"]
        pytest.xfail(
            f"this host runs the ECU cycle at p50 {p50:.1f} ms: "
            f"{report['deadline_misses_ecu']} deadline misses of its own (issue #22)"
        )
    assert report["deadline_misses_ecu"] == 0, report["deadline_miss_attribution"]
    assert not report["collision"]
    assert report["tactical_sequence"][:4] == [
        "FOLLOW", "LANE_CHANGE", "LANE_KEEP_PASS", "RETURN_BACK",
    ]  # fmt: skip
    # Not asserted here: the scenario's full check list, made for lockstep (in realtime the
    # plant's gear shifts land between commands: ax peaks ~2.1 against the 2.0 bound). The
    # lockstep suite asserts every check; this test asserts what only realtime can show.
    assert report["max_abs_lateral_error_m"] < 0.3
    assert not report["road_departure"]
    # command frames from the log: 20 ms period, jitter judged on the receive time stamps
    with (tmp_path / "candump.log").open() as fh:
        t = np.array([f.timestamp for f in iter_log(fh, []) if f.frame_id == 0x0A0])
    period_ms = np.diff(t) * 1e3
    assert period_ms.size > 500
    assert abs(np.median(period_ms) - 20.0) < 0.2
    jitter = np.abs(period_ms - 20.0)
    assert np.percentile(jitter, 99) < 5.0, f"p99 jitter {np.percentile(jitter, 99):.2f} ms"
