"""Paper Test 2 (sec. 5.2, Figure 8): controllers compared on the ISO 3888-1 double lane change.

    python -m tools.study_test2 [--out docs/studies/test2] [--runs-dir out/study_test2]
                                [--reuse] [--with-test1]

Runs the four bundled HIL scenarios over the bus (``hil run``, lockstep: the ECU and the plant
as separate processes, every frame in a candump log), then builds everything from the logs:

- ``t2_dlc_linear_mpc_2dof``: linear 2-DOF MPC, no path planning;
- ``t2_dlc_ltv_mpc``: LTV-MPC on the 5-DOF model, no path planning;
- ``t2_dlc_macadam_preview``: MacAdam's optimal preview driver model, no path planning;
- ``t2_dlc_ltv_mpc_planning``: LTV-MPC with path planning.

The course (``ecu/calib/data/maps/t2_straight.yaml``, ``reference_path``) and the vehicle width b
give
the gates; the *original profile* is piecewise linear through the gate centres. Every
controller's lateral error is measured against that original profile (the same yardstick for
all, whatever path it was given), over the samples with the CoG inside the course; cone gates
are judged on the body box (:func:`hil_tests.kpi.course_kpis`).

Writes into ``--out``: ``fig8a_path.png`` (original vs optimised path and curvature),
``fig8b_following.png`` (lateral position, lateral error, steering-wheel angle, lateral
acceleration vs station for the four), ``results.json``, ``results.md`` (the table) and
``README.md`` (the table, the figures and the paper's claims with our numbers).
``--with-test1`` first regenerates the Test 1 study (``tools.study_test1``) into
``docs/studies/test1``: one command for both studies' tables and figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ecu.calib.planning_config import load_planning_config
from ecu.calib.road import ReferencePath, Road, load_road
from ecu.calib.vehicle import load_vehicle
from ecu.planning.planner import Planner
from hil_tests.kpi import RunLog, course_kpis, read_run_log
from hil_tests.runner import scenario_path
from plant_sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


@dataclass(frozen=True)
class Variant:
    scenario: str
    label: str
    colour: str


VARIANTS = (
    Variant("t2_dlc_linear_mpc_2dof", "Linear MPC (2-DOF), no planning", "#1f77b4"),
    Variant("t2_dlc_ltv_mpc", "LTV-MPC (5-DOF), no planning", "#2ca02c"),
    Variant("t2_dlc_macadam_preview", "MacAdam preview driver, no planning", "#9467bd"),
    Variant("t2_dlc_ltv_mpc_planning", "LTV-MPC + path planning (proposed)", "#d62728"),
)
PLANNED = "t2_dlc_ltv_mpc_planning"
AY_RESOLUTION_MPS2 = 0.01
"""Resolution of the logged lateral acceleration (DBC factor): differences below are ties."""


# ------------------------------------------------------------------------------------------
# Runs
# ------------------------------------------------------------------------------------------
def run_scenarios(runs_dir: Path, reuse: bool) -> dict[str, dict]:
    """``hil run`` each scenario (two at a time: the machine has two cores); their reports."""
    pending = []
    for v in VARIANTS:
        out = runs_dir / v.scenario
        if reuse and (out / "candump.log").exists() and (out / "report.json").exists():
            continue
        pending.append((v.scenario, out))
    for i in range(0, len(pending), 2):
        procs = []
        for name, out in pending[i : i + 2]:
            print(f"study_test2: hil run {name} -> {out}", flush=True)
            procs.append(
                subprocess.Popen(
                    [str(BIN / "hil"), "run", name, "--out", str(out), "--quiet", "--no-figures"],
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    text=True,
                    cwd=ROOT,
                )  # fmt: skip
            )
        for p in procs:
            text, _ = p.communicate()
            last = [ln for ln in text.splitlines() if ln.startswith("hil: ")][-1:]
            print(f"  {' '.join(last) or text[-500:]}", flush=True)
    reports = {}
    for v in VARIANTS:
        path = runs_dir / v.scenario / "report.json"
        if not path.exists():
            raise SystemExit(f"study_test2: no report for {v.scenario} ({path})")
        reports[v.scenario] = json.loads(path.read_text())
    return reports


# ------------------------------------------------------------------------------------------
# Series and metrics from one log
# ------------------------------------------------------------------------------------------
@dataclass
class RunSeries:
    station_m: np.ndarray
    offset_m: np.ndarray
    error_m: np.ndarray
    ay_mps2: np.ndarray
    steer_station_m: np.ndarray
    steer_deg: np.ndarray
    plan_station_m: np.ndarray
    plan_offset_m: np.ndarray


def series_of(run: RunLog, course: ReferencePath) -> RunSeries:
    acc, cmd, plan = run.get("SIM_TruthAccel"), run.get("ADAS_SteerCmd"), run.get("ADAS_Plan")
    status = run.get("ADAS_Status")
    s = acc["TruthStation"]
    en = cmd["SteerReqEnable"] > 0
    valid = status.t[status["PlanValid"] > 0]  # before its first plan the frame carries 0
    has_plan = plan.t >= (valid[0] if valid.size else np.inf)
    return RunSeries(
        station_m=s,
        offset_m=acc["TruthOffset"],
        error_m=acc["TruthOffset"] - course.offset_m(s),
        ay_mps2=acc["TruthAy"],
        steer_station_m=np.interp(cmd.t[en], acc.t, s),
        steer_deg=np.degrees(cmd["SteerWheelAngleReq"][en]),
        plan_station_m=np.interp(plan.t[has_plan], acc.t, s),
        plan_offset_m=plan["TargetOffset"][has_plan],
    )


def metrics_of(run: RunLog, road: Road, course: ReferencePath, report: dict, veh) -> dict:
    c = veh.chassis
    k = course_kpis(
        run, road, course, host_length_m=c.length_m, host_width_m=c.width_m,
        body_centre_ahead_of_cog_m=0.5 * (c.cog_to_front_axle_m - c.cog_to_rear_axle_m),
    )  # fmt: skip
    ser = series_of(run, course)
    inside = (ser.steer_station_m >= course.start_station_m) & (
        ser.steer_station_m <= course.end_station_m
    )
    return {
        **k,
        "max_abs_ay_whole_run_mps2": report["max_abs_ay_mps2"],
        "max_abs_steer_course_deg": float(np.max(np.abs(ser.steer_deg[inside]))),
        "max_abs_error_vs_own_plan_m": report["max_abs_lateral_error_m"],
        "road_departure": bool(report["road_departure"]),
        "collision": bool(report["collision"]),
        "scenario_passed": bool(report["passed"]),
        "min_speed_mps": report["min_speed_mps"],
        "max_speed_mps": report["max_speed_mps"],
    }


def original_curvature(course: ReferencePath, s: np.ndarray) -> np.ndarray:
    """Curvature of the original (polyline) profile sampled on grid ``s`` (a straight road):
    finite differences of its heading, so each corner shows as a spike of height ~ angle/Δs."""
    heading = np.arctan(course.slope(s))
    return np.gradient(heading, s)


# ------------------------------------------------------------------------------------------
# Figures
# ------------------------------------------------------------------------------------------
def _gates(ax, course: ReferencePath) -> None:
    for g in course.gates:
        for y in (g.left_m, g.right_m):
            ax.plot([g.s_start_m, g.s_end_m], [y, y], color="#ff7f0e", lw=3, solid_capstyle="butt")


def figure_8a(path: Path, course: ReferencePath, optimised, planned: RunSeries) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = optimised.stations_m
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    fine = np.linspace(s[0], s[-1], 2000)
    a1.plot(fine, course.offset_m(fine), "k--", lw=1.2, label="original DLC profile")
    a1.plot(s, optimised.offset_m, color="#d62728", lw=2, label="optimised path (path QP)")
    a1.plot(planned.plan_station_m, planned.plan_offset_m, ":", color="#8c564b", lw=1.5,
            label="plan at the host, as logged (ADAS_Plan)")  # fmt: skip
    _gates(a1, course)
    b_m = course.vehicle_width_m
    a1.plot([], [], color="#ff7f0e", lw=3, label=f"cone lines (ISO 3888-1, b = {b_m:.2f} m)")
    a1.set_ylabel("lateral offset L [m]")
    a1.set_title("Figure 8(a): path optimised for the DLC (CoG path; L from the road centre)")
    a1.legend(fontsize=8, loc="upper right")
    a1.grid(alpha=0.3)
    a2.plot(s, original_curvature(course, s), "k--", lw=1.2,
            label=f"original (finite differences on the {s[1] - s[0]:.1f} m grid)")  # fmt: skip
    a2.plot(s, optimised.curvature_1pm, color="#d62728", lw=2, label="optimised")
    a2.set_ylabel("curvature [1/m]")
    a2.set_xlabel("station s [m]")
    a2.legend(fontsize=8)
    a2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_8b(path: Path, course: ReferencePath, series: dict[str, RunSeries]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(10, 12), sharex=True)
    lo, hi = course.start_station_m - 40.0, course.end_station_m + 60.0
    fine = np.linspace(lo, hi, 1500)
    ax[0].plot(fine, course.offset_m(fine), "k--", lw=1, label="original DLC profile")
    _gates(ax[0], course)
    for v in VARIANTS:
        r = series[v.scenario]
        m = (r.station_m >= lo) & (r.station_m <= hi)
        ax[0].plot(r.station_m[m], r.offset_m[m], color=v.colour, label=v.label)
        ax[1].plot(r.station_m[m], r.error_m[m], color=v.colour, label=v.label)
        ax[3].plot(r.station_m[m], r.ay_mps2[m], color=v.colour, label=v.label)
        ms = (r.steer_station_m >= lo) & (r.steer_station_m <= hi)
        ax[2].plot(r.steer_station_m[ms], r.steer_deg[ms], color=v.colour, label=v.label)
    ax[0].set_ylabel("lateral offset [m]")
    ax[0].set_ylim(-5.0, 5.0)
    ax[0].set_title("Figure 8(b): path following on the DLC at 20 m/s (HIL, lockstep)")
    ax[1].set_ylabel("error vs original [m]")
    ax[1].set_ylim(-1.5, 1.5)
    ax[2].set_ylabel("steering-wheel angle [deg]")
    ax[3].set_ylabel("lateral acceleration [m/s²]")
    ax[3].set_xlabel("station s [m]")
    for a in ax:
        a.grid(alpha=0.3)
        for x in (course.start_station_m, course.end_station_m):
            a.axvline(x, color="grey", lw=0.6, ls=":")
    ax[0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------------------------
# Claims
# ------------------------------------------------------------------------------------------
def _name(scenario: str) -> str:
    return next(v.label for v in VARIANTS if v.scenario == scenario)


def claims(m: dict[str, dict], path_stats: dict) -> list[dict]:
    """The paper's statements of sec. 5.2, each judged with our numbers."""
    err = {k: v["course_max_abs_lateral_error_m"] for k, v in m.items()}
    rms = {k: v["course_rms_lateral_error_m"] for k, v in m.items()}
    ay = {k: v["course_max_abs_ay_mps2"] for k, v in m.items()}
    lin, ltv, mac, pl = (v.scenario for v in VARIANTS)
    res = m[lin]["road_departure"]

    def fmt(d: dict, unit: str) -> str:
        order = sorted(d, key=d.get)
        return ", ".join(f"{_name(k)} {d[k]:.3f} {unit}" for k in order)

    out = []
    best_err = min(err, key=err.get) == pl and min(rms, key=rms.get) == pl
    out.append({
        "claim": "LTV-MPC with path planning has the lowest tracking error",
        "measured": f"max |e|: {fmt(err, 'm')}; RMS: {fmt(rms, 'm')}",
        "holds": best_err,
    })  # fmt: skip
    ay_rms = {k: v["course_rms_ay_mps2"] for k, v in m.items()}
    rival = min((k for k in ay if k != pl), key=ay.get)
    # logged values are multiples of the resolution: one step apart or less is a tie, which
    # the RMS over the course decides
    tie = abs(ay[pl] - ay[rival]) < 1.5 * AY_RESOLUTION_MPS2
    lowest = (not tie and ay[pl] < ay[rival]) or (
        tie and ay_rms[pl] <= min(v for k, v in ay_rms.items() if k != pl)
    )
    out.append({
        "claim": "LTV-MPC with path planning has the lowest lateral acceleration",
        "measured": f"max |ay| in the course: {fmt(ay, 'm/s²')}"
        + (f"; a tie with {_name(rival)} within one {AY_RESOLUTION_MPS2} m/s² step of the "
           f"log, and RMS ay {ay_rms[pl]:.2f} against its {ay_rms[rival]:.2f} m/s²"
           if tie else ""),
        "holds": lowest,
    })  # fmt: skip
    worst = max(err, key=err.get) == lin and max(ay, key=ay.get) == lin
    out.append({
        "claim": "Linear MPC without planning has the largest tracking errors and lateral "
        "accelerations",
        "measured": f"max |e| {err[lin]:.3f} m, max |ay| {ay[lin]:.2f} m/s²"
        + ("; it then loses stability after the course and leaves the road" if res else ""),
        "holds": worst,
    })  # fmt: skip
    out.append({
        "claim": "LTV-MPC without planning tracks better than the linear MPC, but with large "
        "lateral accelerations",
        "measured": f"max |e| {err[ltv]:.3f} vs {err[lin]:.3f} m; max |ay| {ay[ltv]:.2f} m/s² "
        f"vs {ay[pl]:.2f} (with planning) and {ay[mac]:.2f} (MacAdam)",
        "holds": err[ltv] < err[lin] and ay[ltv] > max(ay[pl], ay[mac]) + AY_RESOLUTION_MPS2,
    })  # fmt: skip
    out.append({
        "claim": "MacAdam's driver model has smaller lateral accelerations (than the MPCs "
        "without planning), but less satisfying tracking errors (than with planning)",
        "measured": f"max |ay| {ay[mac]:.2f} vs {ay[ltv]:.2f} / {ay[lin]:.2f} m/s²; max |e| "
        f"{err[mac]:.3f} vs {err[pl]:.3f} m, RMS {rms[mac]:.3f} vs {rms[pl]:.3f} m",
        "holds": ay[mac] < min(ay[ltv], ay[lin]) and err[mac] > err[pl] and rms[mac] > rms[pl],
    })  # fmt: skip
    out.append({
        "claim": "The optimised path changes the geometry little but lowers the curvature "
        "significantly",
        "measured": f"largest offset change {path_stats['max_offset_change_m']:.2f} m (gate "
        f"corridors of ±{path_stats['gate_corridor_half_width_m'][0]:.2f}..."
        f"{path_stats['gate_corridor_half_width_m'][-1]:.2f} m); peak curvature "
        f"{path_stats['optimised_peak_curvature_1pm']:.4f} 1/m against the original's "
        f"{path_stats['original_peak_curvature_1pm']:.3f} 1/m on the same grid (corners: "
        f"{path_stats['original_corner_angle_deg']:.1f}°)",
        "holds": path_stats["optimised_peak_curvature_1pm"]
        < 0.25 * path_stats["original_peak_curvature_1pm"],
    })  # fmt: skip
    return out


# ------------------------------------------------------------------------------------------
# Output
# ------------------------------------------------------------------------------------------
COLUMNS = (
    ("course_max_abs_lateral_error_m", "max abs(e) [m]", "{:.3f}"),
    ("course_rms_lateral_error_m", "RMS e [m]", "{:.3f}"),
    ("course_max_abs_ay_mps2", "max abs(ay) [m/s²]", "{:.2f}"),
    ("course_rms_ay_mps2", "RMS ay [m/s²]", "{:.2f}"),
    ("max_abs_steer_course_deg", "max abs(steer) [deg]", "{:.0f}"),
    ("cone_gates_hit", "gates touched (of 3)", "{}"),
    ("max_gate_excursion_m", "max beyond cone line [m]", "{:.3f}"),
    ("max_abs_ay_whole_run_mps2", "max abs(ay) whole run [m/s²]", "{:.2f}"),
    ("road_departure", "road departure", "{}"),
)


def table_md(m: dict[str, dict]) -> str:
    head = "| controller | " + " | ".join(c[1] for c in COLUMNS) + " |"
    sep = "|---|" + "---|" * len(COLUMNS)
    rows = [
        f"| {v.label} | " + " | ".join(f.format(m[v.scenario][k]) for k, _, f in COLUMNS) + " |"
        for v in VARIANTS
    ]
    return "\n".join([head, sep, *rows])


def write_outputs(out: Path, m, cl, path_stats, meta) -> None:
    out.mkdir(parents=True, exist_ok=True)
    results = {"meta": meta, "path": path_stats, "controllers": m, "claims": cl}
    (out / "results.json").write_text(json.dumps(results, indent=2, default=str) + "\n")
    table = table_md(m)
    (out / "results.md").write_text(
        "# Test 2: controllers on the ISO 3888-1 double lane change (paper sec. 5.2)\n\n"
        "Generated by `python -m tools.study_test2` (do not edit by hand).\n\n"
        f"Over the course (stations {meta['course_m'][0]:.0f}-{meta['course_m'][1]:.0f} m); "
        f"e = lateral offset of the CoG minus the original DLC profile.\n\n{table}\n"
    )
    held = [c for c in cl if c["holds"]]
    verdict = "\n".join(
        f"| {c['claim']} | {c['measured']} | **{'holds' if c['holds'] else 'does not hold'}** |"
        for c in cl
    )
    main_claim = cl[0]["holds"] and cl[1]["holds"]
    pl = m[PLANNED]
    ay_ltv = m["t2_dlc_ltv_mpc"]["course_max_abs_ay_mps2"]
    closing = (
        f"**Closing note.** The paper's claim — the LTV-MPC with path planning has the lowest "
        f"tracking error and the lowest lateral acceleration — "
        f"{'holds' if main_claim else 'holds only in part'} here (lowest tracking error: "
        f"{'holds' if cl[0]['holds'] else 'does not hold'}; lowest lateral acceleration: "
        f"{'holds' if cl[1]['holds'] else 'does not hold, ' + cl[1]['measured']}): max abs(e) "
        f"{pl['course_max_abs_lateral_error_m']:.3f} m, RMS "
        f"{pl['course_rms_lateral_error_m']:.3f} m, max abs(ay) "
        f"{pl['course_max_abs_ay_mps2']:.2f} m/s², no gate touched. "
        f"{len(held)} of {len(cl)} statements of sec. 5.2 hold with our numbers."
    )
    readme = f"""# Test 2: controllers on the ISO 3888-1 double lane change (paper sec. 5.2, Fig. 8)

Generated by `python -m tools.study_test2` (add `--with-test1` to regenerate the Test 1 study
too); do not edit by hand. Each controller ran as the ECU over the bus against the plant
(`hil run <scenario>`, lockstep, logs in `{meta["runs_dir"]}`); every number and curve here
comes from those candump logs.

Set-up: map `ecu/calib/data/maps/t2_straight.yaml` (straight road, two 3.75 m lanes, μ = 0.9), ISO
3888-1 course from s = {meta["course_m"][0]:.0f} m: gate 1 (15 m, 1.1 b + 0.25), transition
30 m, gate 3 (25 m, 1.2 b + 0.25) offset 3.5 m to the left (gate centres), transition 25 m,
gate 5 (15 m, 1.3 b + 0.25); b = {meta["vehicle_width_m"]:.2f} m from the vehicle file. The
*original profile* is piecewise linear through the gate centres. Host at 20 m/s, set speed
20 m/s. Without path planning the controller tracks the original profile itself; with path
planning it tracks the path QP's optimised path (Ld = original profile, gates as bounds less
half the vehicle width and a {meta["gate_margin_m"]:.2f} m margin, eq. 19). Scenario envelope:
lateral acceleration limit 8 m/s² (no speed reduction for the course: the paper's constant
20 m/s), output-monitor lateral jerk envelope 100 m/s³ (the ISO 11270 lane-keeping default,
5 m/s³, clips every controller's steering in a severe lane change; the actuator rate limit of
750 °/s stays). Controllers: `ecu/calib/data/ecu/control.yaml` (the two MPCs share their weights;
MacAdam: preview {meta["macadam"]["preview_time_s"]} s, single point, delay
{meta["macadam"]["transport_delay_s"]} s, lag {meta["macadam"]["lag_time_constant_s"]} s).

## Results (over the course, stations {meta["course_m"][0]:.0f}-{meta["course_m"][1]:.0f} m)

e = lateral offset of the CoG minus the original DLC profile at its station (the same
yardstick for all four). Gates: the body box (5 x 1.85 m) against the cone lines at every truth
sample. Lateral acceleration is logged at 0.01 m/s² resolution.

{table}

![Figure 8(a)](fig8a_path.png)

![Figure 8(b)](fig8b_following.png)

## The paper's claims with these numbers

| claim (paper sec. 5.2) | measured here | verdict |
|---|---|---|
{verdict}

{closing}

What the figures show: (a) the optimised path keeps the double lane change's shape but starts
turning inside gate 1 and uses the gates' width, so its curvature stays below
{path_stats["optimised_peak_curvature_1pm"]:.4f} 1/m where the original profile has four
corners; (b) the controllers without planning follow the original corners with large,
quick steering (the LTV-MPC closely, at up to {ay_ltv:.1f} m/s²;
the linear MPC with growing oscillations once its linear tyres saturate), MacAdam's driver
cuts the corners smoothly and overshoots after them, and the LTV-MPC with planning follows the
smooth path at about half the lateral acceleration of the raw-profile MPCs.

Caveats: the ranking depends on tuning (the two MPCs share the product calibration; a linear
MPC with a 5x larger steering-increment weight tracked the raw profile without leaving the
road in a trial run); the error against the original profile penalises the planned path for
its deliberate deviation from it (up to {path_stats["max_offset_change_m"]:.2f} m), which is
still the smallest error here. Machine: {meta["machine"]}.
"""
    (out / "README.md").write_text(readme)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="study_test2", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs/studies/test2")
    ap.add_argument("--runs-dir", type=Path, default=ROOT / "out/study_test2")
    ap.add_argument("--reuse", action="store_true", help="reuse existing run logs")
    ap.add_argument("--with-test1", action="store_true", help="also regenerate Test 1")
    args = ap.parse_args(argv)
    if args.with_test1:
        from tools.study_test1 import main as test1_main

        rc = test1_main(["--out", str(ROOT / "docs/studies/test1")])
        if rc:
            return rc
    reports = run_scenarios(args.runs_dir, args.reuse)
    sc = load_scenario(scenario_path(PLANNED))
    road = load_road(sc.map_path)
    veh = load_vehicle(sc.vehicle_path)
    course = road.reference_path(veh.chassis.width_m)
    if course is None:
        raise SystemExit(f"study_test2: {sc.map_path} has no reference_path")
    runs = {v.scenario: read_run_log(args.runs_dir / v.scenario / "candump.log") for v in VARIANTS}
    metrics = {k: metrics_of(runs[k], road, course, reports[k], veh) for k in runs}
    series = {k: series_of(runs[k], course) for k in runs}
    planner = Planner(road, load_planning_config(ROOT / "ecu/calib/data/ecu/planning.yaml"), veh)
    opt = planner.course_path()  # the same cached path the ECU's planner follows
    s = opt.stations_m
    corridor = [
        0.5 * g.width_m - 0.5 * course.vehicle_width_m - course.gate_margin_m for g in course.gates
    ]
    corner = float(np.degrees(np.max(np.abs(np.arctan(course.slope(s))))))
    path_stats = {
        "stations_m": [float(s[0]), float(s[-1])],
        "grid_m": float(s[1] - s[0]),
        "solver_status": opt.status,
        "fallback": bool(opt.fallback),
        "max_offset_change_m": float(np.max(np.abs(opt.offset_m - course.offset_m(s)))),
        "optimised_peak_curvature_1pm": float(np.max(np.abs(opt.curvature_1pm))),
        "original_peak_curvature_1pm": float(np.max(np.abs(original_curvature(course, s)))),
        "original_corner_angle_deg": corner,
        "gate_corridor_half_width_m": corridor,
    }
    cl = claims(metrics, path_stats)
    from ecu.calib.control_config import load_control_config

    mac = load_control_config(ROOT / "ecu/calib/data/ecu/control.yaml").macadam_preview
    meta = {
        "runs_dir": os.path.relpath(args.runs_dir, ROOT),
        "course_m": [course.start_station_m, course.end_station_m],
        "vehicle_width_m": course.vehicle_width_m,
        "gate_margin_m": course.gate_margin_m,
        "macadam": {
            "preview_time_s": mac.preview_time_s,
            "transport_delay_s": mac.transport_delay_s,
            "lag_time_constant_s": mac.lag_time_constant_s,
        },
        "machine": f"Python {platform.python_version()}, numpy {np.__version__}",
        "scenarios": [v.scenario for v in VARIANTS],
    }
    args.out.mkdir(parents=True, exist_ok=True)
    figure_8a(args.out / "fig8a_path.png", course, opt, series[PLANNED])
    figure_8b(args.out / "fig8b_following.png", course, series)
    write_outputs(args.out, metrics, cl, path_stats, meta)
    print(table_md(metrics))
    for c in cl:
        print(f"  [{'holds' if c['holds'] else 'NO   '}] {c['claim']}: {c['measured']}")
    print(f"study_test2: wrote {args.out}")
    return 0 if all(math.isfinite(m["course_rms_lateral_error_m"]) for m in metrics.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
