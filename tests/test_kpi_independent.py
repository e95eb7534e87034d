"""The judge's KPIs against a second, independent implementation (issue #15, "Done means").

``tests/kpi_reference.py`` was written from ``docs/kpis.md`` alone (no code shared with
``hil_tests/kpi.py``). Here both are run on the same logs and every KPI is compared:

* default suite: the recorded reference log (``hil_tests/reference``) and doctored copies of
  it (engagement gaps, a plant command timeout, a collision, counter restarts, E2E faults);
* slow: T3, T4, T5 and cut_in run in lockstep (``hil run``), then both judge the log.

Tolerances (``TOL`` below; each with its reason). Both sides see the same decoded values, so
most KPIs are exact arithmetic on them; where they interpolate at µs-offset times the bound
is what a different floating representation of the times (seconds since the epoch of the
lockstep logs: 2.4e-7 s resolution) can change. No bound covers an open convention any more:
the doc states every rule that the module's notes once marked as an ambiguity. Where a
doctored log can tell the doc's rule from another reading, the test also shows that the judge
takes the doc's (``kpi_reference.ALTERNATIVE_READINGS``).

Findings, now resolved: the doc did not say where jerk_lat's resampling grid ends (it now
does: M = round(span / Δ) + 1 points, the judge's grid; both agree to float rounding); the
judge gave the old lateral error no value at an ADAS_Plan frame a few µs after the last truth
sample, against §1.2 (fixed; the test below shows it); and the ambiguities that the module's
notes name, each now a rule of docs/kpis.md.

``KPI_TABLE_DIR=DIR`` appends every comparison table (markdown) to
``DIR/kpi_independent_tables.md``.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from kpi_reference import (  # noqa: E402
    US,
    crc8_h2f,
    decode,
    e2e_p2_crc,
    load_dbc,
    patch_frame,
    read_candump,
    reference_kpis,
    write_candump,
)

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "hil_tests" / "scenarios"
REFERENCE_LOG = REPO / "hil_tests" / "reference" / "t4_overtake_straight.log.gz"
VENV_BIN = Path(sys.executable).parent

EXACT = (0.0, 0.0, "a raw frame value, a count, a flag or a name list: must be identical")
TIME = (1e-6, 0.0, "µs stamps: 1e-6 s is one frame spacing, above float64 epoch resolution")
INTERP = (
    1e-5,
    0.0,
    "interpolated ~µs off a frame: a 2.4e-7 s time representation moves the weight by "
    "1.2e-5 of one 20 ms step's change; 1e-5 is < 1/1000 of the signal's DBC LSB",
)
RAWARITH = (1e-6, 0.0, "raw offsets minus lane/plan values: exact arithmetic (float rounding)")
GEOM = (
    1e-4,
    0.0,
    "own road geometry (Gauss-Legendre reference line, Newton projection) vs the judge's: "
    "0.1 mm is 1/50 of the 5 mm offset LSB, far above either's numerical error",
)

TOL: dict[str, tuple[float, float, str]] = {
    "duration_s": TIME,
    "collision": EXACT,
    "road_departure": EXACT,
    "plant_command_timeout": EXACT,
    "collision_time_s": TIME,
    "impact_speed_mps": EXACT,
    "lockstep_timeouts": EXACT,
    "max_speed_mps": INTERP,
    "min_speed_mps": INTERP,
    "final_speed_mps": INTERP,
    "ax_min_mps2": EXACT,
    "ax_max_mps2": EXACT,
    "max_abs_ay_mps2": EXACT,
    "max_abs_yaw_rate_dps": INTERP,
    "jerk_long_max_mps3": INTERP,
    "jerk_lat_max_mps3": (
        1e-9,
        0.0,
        "the doc's grid (M = round(span / Δ) + 1 points from the first sample) on the same "
        "TruthAy values: the same filter on the same numbers, apart from float rounding of "
        "the times (µs integers here, float seconds in the judge; ~1e-15 m/s³ seen)",
    ),
    "lane_deviation_max_m": RAWARITH,
    "lane_deviation_rms_m": RAWARITH,
    "plan_tracking_error_max_m": RAWARITH,
    "course_deviation_max_m": RAWARITH,
    "course_deviation_rms_m": RAWARITH,
    "cone_gates_hit": EXACT,
    "max_gate_excursion_m": RAWARITH,
    "min_clearance_m": GEOM,
    "min_gap_m": GEOM,
    "min_ttc_s": (1e-4, 1e-5, "GEOM over the closing speed: 1e-4 s plus 1e-5 relative"),
    "min_time_headway_s": (1e-4, 0.0, "GEOM over a speed > 1 m/s: well below 1e-4 s"),
    "road_edge_margin_min_m": GEOM,
    "max_abs_lateral_error_m": INTERP,
    "rms_lateral_error_m": INTERP,
    "monitor_interventions": EXACT,
    "planner_failures": EXACT,
    "aeb_activations": EXACT,
    "tactical_sequence": EXACT,
    "controller_states": EXACT,
    "e2e_errors": EXACT,
    "e2e_errors_by_message": EXACT,
    "log_line_errors": EXACT,
}
"""Every KPI of issue #15's list and the old lateral error, with its tolerance (absolute,
relative) and the reason."""

INFORMATIONAL: tuple[str, ...] = ()
"""KPIs shown in the tables but not asserted (none since the judge's old lateral error
follows §1.2's interpolation rule)."""


def _isnan(x) -> bool:
    return isinstance(x, float) and math.isnan(x)


def _num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def agree(key: str, judge, ref) -> bool:
    atol, rtol, _ = TOL[key]
    if _num(judge) and _num(ref):
        if _isnan(float(judge)) or _isnan(float(ref)):
            return _isnan(float(judge)) and _isnan(float(ref))
        return abs(float(judge) - float(ref)) <= atol + rtol * abs(float(ref))
    if isinstance(judge, dict) and isinstance(ref, dict):
        return {k: v for k, v in judge.items() if v} == {k: v for k, v in ref.items() if v}
    return type(judge) is type(ref) and judge == ref


def compare_kpis(
    judge: dict, ref: dict, keys=None, skip: dict[str, str] | None = None
) -> list[str]:
    """One message per disagreeing KPI, naming it and both values."""
    skip = skip or {}
    bad = []
    for key in keys or TOL:
        if key in skip:
            continue
        j, r = judge.get(key, "<missing>"), ref.get(key, "<missing>")
        if not agree(key, j, r):
            diff = ""
            if _num(j) and _num(r):
                diff = f" (|diff| {abs(float(j) - float(r)):.3g}, tolerance {TOL[key][0]:g}"
                diff += f" + {TOL[key][1]:g} rel)" if TOL[key][1] else ")"
            bad.append(f"{key}: judge {j!r} vs reference {r!r}{diff}")
    return bad


def _fmt(v) -> str:
    if isinstance(v, float):
        return "NaN" if math.isnan(v) else f"{v:.9g}"
    if isinstance(v, list):
        return "→".join(v) if v else "[]"
    return repr(v)


def table(title: str, judge: dict, ref: dict, skip: dict[str, str] | None = None) -> str:
    skip = skip or {}
    lines = [f"### {title}", "| KPI | judge | reference | |diff| | ok |", "|---|---|---|---|---|"]
    for key in list(TOL) + list(INFORMATIONAL):
        j, r = judge.get(key, "<missing>"), ref.get(key, "<missing>")
        d = ""
        if _num(j) and _num(r) and not (_isnan(float(j)) or _isnan(float(r))):
            d = f"{abs(float(j) - float(r)):.2g}"
        if key in skip:
            ok = f"skipped: {skip[key]}"
        elif key in INFORMATIONAL:
            ok = "info"
        else:
            ok = "yes" if agree(key, j, r) else "**NO**"
        lines.append(f"| {key} | {_fmt(j)} | {_fmt(r)} | {d} | {ok} |")
    return "\n".join(lines)


def _emit(text: str) -> None:
    print("\n" + text)
    out = os.environ.get("KPI_TABLE_DIR")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        with open(Path(out) / "kpi_independent_tables.md", "a", encoding="utf-8") as f:
            f.write(text + "\n\n")


def judge(log: Path, scenario: Path) -> dict:
    from hil_tests.runner import judge_log

    return judge_log(Path(log), scenario)


# ------------------------------------------------------------------------------------------
# The reference implementation's own pieces
# ------------------------------------------------------------------------------------------


def test_crc8_h2f_check_value_and_cantools_agree():
    assert crc8_h2f(b"123456789") == 0xDF  # AUTOSAR CRC8H2F check value
    from cantools.autosar.end_to_end import compute_profile2_crc

    rng = np.random.default_rng(15)
    for _ in range(200):
        data = bytes(rng.integers(0, 256, 8, dtype=np.uint8).tolist())
        did = int(rng.integers(0, 256))
        assert e2e_p2_crc(data, did) == compute_profile2_crc(data, did)


def test_patch_frame_round_trips():
    dbc = {m.name: m for m in load_dbc().values()}
    msg = dbc["SIM_TrafficTruth"]
    data = patch_frame(msg, bytes(8), {"VehicleIndex": 2, "TrafficOffset": -1.875})
    values, err = decode(msg, data)
    assert err is None and values["VehicleIndex"] == 2 and values["TrafficOffset"] == -1.875
    assert data[0] == e2e_p2_crc(data, 64)


# ------------------------------------------------------------------------------------------
# The comparison can fail
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def reference_pair():
    scenario = SCENARIOS / "t4_overtake_straight.yaml"
    return judge(REFERENCE_LOG, scenario), reference_kpis(REFERENCE_LOG, scenario)


@pytest.mark.parametrize(
    "key, perturbed",
    [
        ("min_gap_m", lambda v: v + 2e-4),
        ("jerk_lat_max_mps3", lambda v: v + 1e-6),
        ("max_speed_mps", lambda v: v + 0.02),
        ("ax_min_mps2", lambda v: v - 0.01),
        ("planner_failures", lambda v: v + 1),
        ("collision_time_s", lambda v: 3.0),
        ("tactical_sequence", lambda v: v[:-1]),
        ("e2e_errors_by_message", lambda v: {"ADAS_Status": 1}),
    ],
)
def test_the_comparison_reports_a_perturbed_kpi(reference_pair, key, perturbed):
    judge_k, ref_k = reference_pair
    assert compare_kpis(judge_k, ref_k, keys=[key]) == []
    bad = compare_kpis(judge_k, {**ref_k, key: perturbed(ref_k[key])}, keys=[key])
    assert len(bad) == 1 and bad[0].startswith(f"{key}: judge {judge_k[key]!r} vs reference")


def test_nan_agrees_only_with_nan():
    assert agree("min_ttc_s", math.nan, math.nan)
    assert not agree("min_ttc_s", math.nan, 1.0)
    assert not agree("min_ttc_s", 1.0, math.nan)
    assert not agree("collision", None, False)


# ------------------------------------------------------------------------------------------
# The recorded reference log
# ------------------------------------------------------------------------------------------


def _skips_for(ref: dict) -> dict[str, str]:
    """KPIs whose frames the log lacks (an older recording), with the reason."""
    meta = ref["_meta"]
    skip = {}
    if meta["plan_points_frames"] == 0:
        skip["plan_tracking_error_max_m"] = "the log has no ADAS_PlanPoint frames"
    if not meta["diag_page4_frames"]:
        skip["monitor_interventions"] = "the log has no ADAS_Diag page 4"
    return skip


def test_reference_log_agrees(reference_pair):
    judge_k, ref_k = reference_pair
    skip = _skips_for(ref_k)
    for key, why in skip.items():
        print(f"skipping {key}: {why}")
    if not ref_k["_meta"]["has_sim_clock"]:
        print("note: no SIM_Clock in the log: both use the SIM_Sync time base")
    _emit(table(f"reference log {REFERENCE_LOG.name}", judge_k, ref_k, skip))
    bad = compare_kpis(judge_k, ref_k, skip=skip)
    assert not bad, "judge and reference disagree:\n" + "\n".join(bad)


# ------------------------------------------------------------------------------------------
# Doctored copies of the reference log: the paths a clean run never takes
# ------------------------------------------------------------------------------------------


def _doctor(src: Path, dst: Path, edits) -> None:
    dbc = load_dbc()
    frames, _ = read_candump(src)
    t0 = frames[0][0]
    out = []
    for stamp, fid, data in frames:
        msg = dbc.get(fid)
        res = edits(msg.name if msg else None, (stamp - t0) / US, msg, data)
        if res is None:
            continue
        for d in res if isinstance(res, list) else [res]:
            out.append((stamp, fid, d))
    write_candump(dst, out)


def _field(msg, data, name):
    values, err = decode(msg, data)
    assert err is None
    return values[name]


def _doctored_edits(name, t, msg, data):
    """The paths a clean run never takes, in one copy of the reference log:

    * a 0.3 s disengagement at 5.0 s (re-engagement: lane settling, the plans' engagement
      rule) and a plant command timeout at 3.0-3.2 s (not engaged; it does not restart the
      engagement: §1.4, an engagement starts at an ADAS_Status frame, whatever the plant);
    * a collision from 12.0 s with its impact speed;
    * a planner-failure counter that rises by 2 and then restarts at 1; monitor interventions;
    * E2E faults: a corrupted RADAR_Header, a lost IMU_Data, a repeated EPS_Status frame, and
      a copy of a SIM_TruthAccel frame (1 µs later on the SIM_Clock base) with its counter
      repeated and TruthAx -9 m/s²: a failed frame is left out of the KPIs (§1.1, §2.8);
    * the obstacle only from 7.7 s (the lane change): the smallest gap is then the one at the
      last sample that has it in the host's path, where §1.6's "L_host" (the footprint's
      centre L + d sin r) and the CoG's L would be one sample apart.
    """
    if name == "ADAS_Status" and 5.0 <= t < 5.3:
        return patch_frame(msg, data, {"ControllerState": 0})
    if name == "SIM_Status":
        edits = {}
        if 3.0 <= t < 3.2:
            edits["CmdTimeout"] = 1
        if t >= 12.0:
            edits.update(Collision=1, ImpactSpeed=3.25 if t < 12.05 else 1.0)
        return patch_frame(msg, data, edits) if edits else data
    if name == "ADAS_Diag":
        page = _field(msg, data, "DiagPage")
        if page == 3 and t >= 6.0:
            v = 1 if t >= 9.0 else _field(msg, data, "PlannerFailures") + 2
            return patch_frame(msg, data, {"PlannerFailures": v})
        if page == 4 and t >= 7.0:
            v = _field(msg, data, "MonitorInterventions") + 5
            return patch_frame(msg, data, {"MonitorInterventions": v})
    if name == "SIM_TrafficTruth" and t < 7.7:
        return patch_frame(msg, data, {"TrafficValid": 0})
    if name == "RADAR_Header" and 3.0 <= t < 3.05:
        return bytes([data[0], data[1], data[2] ^ 0x01]) + data[3:]  # CRC no longer matches
    if name == "IMU_Data" and 4.0 <= t < 4.005:
        return []  # lost: its successor skips a counter value
    if name == "EPS_Status" and 6.0 <= t < 6.005:
        return [data, data]  # repeated: the same counter twice
    if name == "SIM_TruthAccel" and 8.0 <= t < 8.005:
        return [data, patch_frame(msg, data, {"TruthAx": -9.0})]  # its counter repeated
    return data


@pytest.fixture(scope="module")
def doctored(tmp_path_factory):
    scenario = SCENARIOS / "t4_overtake_straight.yaml"
    log = tmp_path_factory.mktemp("doctored") / "doctored.log"
    _doctor(REFERENCE_LOG, log, _doctored_edits)
    with open(log, "a", encoding="ascii") as f:
        f.write("this is not a candump line\n")
    ref_k = reference_kpis(log, scenario)
    cog_k = reference_kpis(log, scenario, readings={"in_path_offset": "cog"})
    return judge(log, scenario), ref_k, cog_k


def test_doctored_log_agrees(doctored):
    judge_k, ref_k, _ = doctored
    skip = _skips_for(ref_k)
    _emit(table("doctored reference log", judge_k, ref_k, skip))
    # the doctoring took effect
    assert ref_k["collision"] is True and ref_k["impact_speed_mps"] == 3.25
    assert ref_k["controller_states"] == ["OFF", "ACTIVE", "OFF", "ACTIVE"]
    assert ref_k["planner_failures"] == 3 and ref_k["log_line_errors"] == 1
    # the corrupted RADAR_Header counts twice: its CRC, then its successor's counter (two on
    # from the last frame that passed): §2.8
    assert ref_k["e2e_errors_by_message"] == {
        "EPS_Status": 1,
        "IMU_Data": 1,
        "RADAR_Header": 2,
        "SIM_TruthAccel": 1,
    }
    assert ref_k["ax_min_mps2"] > -9.0  # the failed copy is no host sample
    bad = compare_kpis(judge_k, ref_k, skip=skip)
    assert not bad, "judge and reference disagree:\n" + "\n".join(bad)


def test_in_path_uses_the_host_footprint_centre_offset(doctored):
    """§1.6 "|L_i - L_host|": L_host is the footprint's centre offset L + d sin r (the doc's
    rule and this module's), not the CoG's TruthOffset; the log tells the two apart."""
    judge_k, ref_k, cog_k = doctored
    keys = ["min_gap_m", "min_ttc_s"]
    assert compare_kpis(cog_k, ref_k, keys=keys), "the log does not tell the readings apart"
    assert not compare_kpis(judge_k, ref_k, keys=keys)
    assert compare_kpis(judge_k, cog_k, keys=keys)


def _older_bench(name, t, msg, data):
    # no SIM_Clock (time base: the SIM_Sync step), no ADAS_PlanPoint, no ADAS_Diag pages 4-6
    # (which the ADAS_Diag counter check then sees as skipped counters); 6 s are enough
    if name in ("SIM_Clock", "ADAS_PlanPoint") or t >= 6.0:
        return []
    if name == "ADAS_Diag" and _field(msg, data, "DiagPage") >= 4:
        return []
    return data


def test_log_of_an_older_bench_agrees(tmp_path):
    scenario = SCENARIOS / "t4_overtake_straight.yaml"
    log = tmp_path / "older.log"
    _doctor(REFERENCE_LOG, log, _older_bench)
    judge_k, ref_k = judge(log, scenario), reference_kpis(log, scenario)
    assert not ref_k["_meta"]["has_sim_clock"]
    assert ref_k["_meta"]["stamp_vs_simclock_max_dev_us"] > 0  # SIM_Sync places it otherwise
    skip = _skips_for(ref_k)
    assert set(skip) == {"plan_tracking_error_max_m", "monitor_interventions"}
    for key, why in skip.items():
        print(f"skipping {key}: {why}")
    _emit(
        table(
            "reference log as an older bench's (no SIM_Clock, PlanPoint, pages 4-6)",
            judge_k,
            ref_k,
            skip,
        )
    )
    bad = compare_kpis(judge_k, ref_k, skip=skip)
    assert not bad, "judge and reference disagree:\n" + "\n".join(bad)


def _late_plan_frame(src: Path, dst: Path) -> None:
    """A copy with one more ADAS_Plan frame 5 µs after the last truth frame (as a lockstep
    ECU answers the last step), its TargetOffset 1 m off the host."""
    dbc = {m.name: m for m in load_dbc().values()}
    frames, _ = read_candump(src)
    frames = [f for f in frames if f[0] - frames[0][0] < 3 * US]  # 3 s are enough
    plan, acc = dbc["ADAS_Plan"], dbc["SIM_TruthAccel"]
    last_plan = max(i for i, f in enumerate(frames) if f[1] == plan.frame_id)
    last_acc = max(i for i, f in enumerate(frames) if f[1] == acc.frame_id)
    offset = _field(acc, frames[last_acc][2], "TruthOffset")
    data = bytearray(frames[last_plan][2])
    data[1] = (data[1] & 0xF0) | ((data[1] + 1) & 0x0F)
    data = patch_frame(plan, bytes(data), {"TargetOffset": offset - 1.0})
    stamp = max(f[0] for f in frames) + 5
    write_candump(dst, frames + [(stamp, plan.frame_id, data)])


def test_old_lateral_error_counts_the_plan_frame_after_the_last_truth_sample(tmp_path):
    """§1.2's rule (G = 50 ms) gives TruthOffset at a frame 5 µs after the last truth sample:
    that sample's (held), as the judge's host track holds its other signals there."""
    scenario = SCENARIOS / "t4_overtake_straight.yaml"
    log = tmp_path / "late_plan.log"
    _late_plan_frame(REFERENCE_LOG, log)
    ref_k = reference_kpis(log, scenario)
    assert ref_k["max_abs_lateral_error_m"] == pytest.approx(1.0, abs=1e-9)
    judge_k = judge(log, scenario)
    assert judge_k["max_abs_lateral_error_m"] == pytest.approx(1.0, abs=1e-9)


# ------------------------------------------------------------------------------------------
# Lockstep runs of T3, T4, T5 and cut_in
# ------------------------------------------------------------------------------------------

LOCKSTEP = ["t3_lane_keep_bend90", "t4_overtake_straight", "t5_overtake_curved", "cut_in"]


@pytest.mark.slow
@pytest.mark.parametrize("name", LOCKSTEP)
def test_lockstep_run_agrees(name, tmp_path):
    out = tmp_path / name
    cmd = [str(VENV_BIN / "hil"), "run", name, "--out", str(out), "--no-figures", "--lockstep"]
    cmd.append("--quiet")
    proc = subprocess.Popen(
        cmd,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        _, stderr = proc.communicate(timeout=600)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the run's own session: hil and its children
        proc.communicate()
        pytest.fail(f"hil run {name} did not finish in 600 s")
    log = out / "candump.log"
    assert log.exists(), f"hil run {name} wrote no log (rc {proc.returncode}):\n{stderr}"
    scenario = SCENARIOS / f"{name}.yaml"
    judge_k, ref_k = judge(log, scenario), reference_kpis(log, scenario)
    assert ref_k["_meta"]["lockstep"] and ref_k["_meta"]["has_sim_clock"]
    assert ref_k["_meta"]["stamp_vs_simclock_max_dev_us"] == 0
    _emit(table(f"lockstep {name}", judge_k, ref_k))
    bad = compare_kpis(judge_k, ref_k)
    assert not bad, f"{name}: judge and reference disagree:\n" + "\n".join(bad)
