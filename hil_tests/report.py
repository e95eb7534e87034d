"""Report files of a HIL run: ``report.md`` and figures in the manner of the paper's
Figures 9-11 (path on the road, tactical state, compute time, speed, throttle and brake torque,
steering-wheel angle and yaw rate, longitudinal and lateral acceleration), all from the log."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ecu.road import load_road
from ecu.tactical import TacticalState
from hil_tests.kpi import read_run_log
from hil_tests.platform_monitor import stalls_of_run
from plant_sim.scenario import Scenario


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if math.isfinite(v) else str(v)
    if isinstance(v, dict):
        return ", ".join(f"{k} {_fmt(x)}" for k, x in v.items())
    if isinstance(v, list):
        return " → ".join(map(str, v))
    return str(v)


def write_markdown(report: dict, path: Path) -> None:
    lines = [
        f"# HIL run: {report['scenario']} ({report['mode']})",
        "",
        f"{report.get('description', '')}",
        "",
        f"**{'PASSED' if report['passed'] else 'FAILED'}**, simulated {report['duration_s']:.2f} s "
        f"in {report['wall_time_s']:.1f} s of wall time; log `{report['log']}`.",
        "",
    ]
    disturbed = report.get("bench_disturbances") or []
    if disturbed:
        stalls = ", ".join(f"{d['stall_ms']:.0f} ms at {d['t_s']:.1f} s" for d in disturbed)
        timeout_ms = 1e3 * report["input_timeout_min_s"]
        verdict = (
            "It passed all the same."
            if report["passed"]
            else "This failure does not judge the ECU: run it again."
        )
        lines += [
            f"**Disturbed bench:** the machine did not run a CPU for as long as the ECU's "
            f"shortest input timeout ({timeout_ms:.0f} ms): {stalls} (platform witnesses). "
            f"{verdict}",
            "",
        ]
    lines += [
        "| check | value | limit | result |",
        "|---|---|---|---|",
    ]
    for c in report["checks"]:
        mark = "pass" if c["passed"] else "**FAIL**"
        lines.append(f"| {c['name']} | {_fmt(c['value'])} | {_fmt(c['limit'])} | {mark} |")
    lines += ["", "| KPI | value |", "|---|---|"]
    for k in (
        "max_speed_mps", "min_speed_mps", "final_speed_mps", "ax_min_mps2", "ax_max_mps2",
        "max_abs_ay_mps2", "max_abs_yaw_rate_dps", "max_abs_lateral_error_m",
        "rms_lateral_error_m", "min_gap_m", "tactical_sequence", "controller_states",
        "e2e_errors", "deadline_misses", "deadline_misses_ecu", "deadline_misses_platform",
        "cycle_compute_ms", "qp_solve_ms", "frames", "lockstep_timeouts", "platform_monitor",
    ):  # fmt: skip
        if k in report:
            lines.append(f"| {k} | {_fmt(report[k])} |")
    misses = report.get("deadline_miss_attribution") or []
    if misses:
        lines += ["", "| deadline miss at [s] | misses | window [ms] | machine stalled [ms] | "
                  "attributed to |", "|---|---|---|---|---|"]  # fmt: skip
        for w in misses:
            who = "platform" if w["platform"] else "**ECU**"
            lines.append(
                f"| {w['t_s']:.2f} | {w['misses']} | {w['window_ms']} | "
                f"{w['stall_overlap_ms']} | {who} |"
            )
    for fig in report.get("figures", []):
        lines += ["", f"![{Path(fig).stem}]({Path(fig).name})"]
    path.write_text("\n".join(lines) + "\n")


def write_figures(log: Path, sc: Scenario, out_dir: Path) -> list[str]:
    """Write ``path.png`` and ``signals.png``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = read_run_log(log)
    road = load_road(sc.map_path)
    pose, mot, acc = run.get("SIM_TruthPose"), run.get("SIM_TruthMotion"), run.get("SIM_TruthAccel")
    st, plan = run.get("ADAS_Status"), run.get("ADAS_Plan")
    tq, steer = run.get("ADAS_TorqueCmd"), run.get("ADAS_SteerCmd")
    t0 = mot.t[0] if len(mot) else 0.0
    paths = []

    # (a) the road, the host and the other vehicles
    fig, ax = plt.subplots(figsize=(10, 4.5))
    s = np.linspace(0.0, road.length_m, 800)
    for off, style in (
        (road.left_edge_offset_m, "k-"),
        (road.right_edge_offset_m, "k-"),
        *((road.lanes.lane_left_edge_offset_m(i), "k--") for i in range(road.lanes.count - 1)),
    ):
        x, y = road.to_world(s, np.full_like(s, off))
        ax.plot(x, y, style, lw=0.8)
    if len(pose):
        ax.plot(pose["TruthX"], pose["TruthY"], "b-", lw=1.6, label="host")
    for idx, tr in sorted(run.traffic.items()):
        x, y = road.to_world(tr["station"], tr["offset"])
        name = sc.traffic[idx].name if idx < len(sc.traffic) else f"vehicle {idx}"
        ax.plot(x, y, "-", lw=1.2, label=name)
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best")
    ax.set_title(f"{sc.name}: global paths")
    fig.tight_layout()
    p = out_dir / "path.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(str(p))

    # (b)-(g) time histories
    fig, axes = plt.subplots(3, 2, figsize=(12, 10), sharex=True)
    a = axes.ravel()
    if len(st):
        a[0].step(st.t - t0, st["TacticalState"], where="post")
        a[0].set_yticks([m.value for m in TacticalState], [m.name for m in TacticalState])
        a[0].set_title("tactical state")
        ax2 = a[1]
        ax2.plot(st.t - t0, 1e3 * st["CycleComputeTime"], label="cycle compute")
        ax2.plot(st.t - t0, 1e3 * st["QpSolveTime"], label="control QP solve")
        stalls = stalls_of_run(log)
        if stalls:
            # a CPU of the machine not run (the platform witnesses), as long as the bar is tall
            iv = np.asarray(stalls)
            ax2.vlines(iv[:, 0] - t0, 0.0, 1e3 * iv[:, 2], color="tab:red", lw=1.5,
                       label="machine stalled (witness), ms")  # fmt: skip
        miss = np.flatnonzero(np.diff(st["DeadlineMissCount"]) > 0) + 1
        if miss.size:
            ax2.plot(st.t[miss] - t0, 1e3 * st["CycleComputeTime"][miss], "kx",
                     label="deadline miss")  # fmt: skip
        ax2.set_ylabel("ms")
        ax2.set_title("computation per cycle")
        ax2.legend()
        if not np.any(st["CycleComputeTime"] > 0):
            ax2.text(0.5, 0.5, "lockstep run: the ECU reports no wall-clock timing\n"
                     "(run with --realtime for compute times)", transform=ax2.transAxes,
                     ha="center", va="center")  # fmt: skip
    if len(mot):
        a[2].plot(mot.t - t0, mot["TruthVx"], label="speed u (truth)")
    if len(plan):
        a[2].plot(plan.t - t0, plan["TargetSpeed"], "--", label="planned speed")
    a[2].set_ylabel("m/s")
    a[2].set_title("speed")
    a[2].legend()
    if len(tq):
        a[3].plot(tq.t - t0, tq["DriveTorqueReq"], label="drive torque request")
        a[3].plot(tq.t - t0, tq["BrakeTorqueReq"], label="brake torque request")
        a3b = a[3].twinx()
        a3b.plot(tq.t - t0, 100 * tq["ThrottleReq"], "g:", label="throttle")
        a3b.set_ylabel("throttle [%]")
    a[3].set_ylabel("N m")
    a[3].set_title("throttle and brake torque")
    a[3].legend(loc="upper left")
    if len(steer):
        a[4].plot(steer.t - t0, np.degrees(steer["SteerWheelAngleReq"]), label="steering wheel")
    if len(mot):
        a[4].plot(mot.t - t0, np.degrees(mot["TruthYawRate"]), label="yaw rate [deg/s]")
    a[4].set_ylabel("deg, deg/s")
    a[4].set_title("steering-wheel angle and yaw rate")
    a[4].legend()
    if len(acc):
        a[5].plot(acc.t - t0, acc["TruthAx"], label="ax")
        a[5].plot(acc.t - t0, acc["TruthAy"], label="ay")
    a[5].set_ylabel("m/s²")
    a[5].set_title("longitudinal and lateral acceleration")
    a[5].legend()
    for x in a[4:]:
        x.set_xlabel("time [s]")
    for x in a:
        x.grid(True, alpha=0.3)
    fig.suptitle(f"{sc.name}")
    fig.tight_layout()
    p = out_dir / "signals.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(str(p))
    return paths
