"""Report files of a HIL run: ``report.md`` and figures in the manner of the paper's
Figures 9-11 (path on the road, tactical state, compute time, speed, throttle and brake torque,
steering-wheel angle and yaw rate, longitudinal and lateral acceleration), all from the log."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dbc.enums import TacticalState
from ecu.calib.road import load_road
from hil_tests.fmt import format_value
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
    from hil_tests.checks import KPI_NAMES
    from hil_tests.fmt import format_limit

    lockstep = report.get("mode") == "lockstep"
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

    def window_text(w: dict | None) -> str:
        """A check's window (``during``) for humans; empty for the whole run."""
        if not w:
            return ""
        parts = []
        if "tactical" in w:
            parts.append("tactical state any of {" + ", ".join(w["tactical"]) + "}")
        if "station_m" in w:
            a, b = w["station_m"]
            parts.append(f"station {a:g} … {b:g} m")
        if "time_s" in w:
            a, b = w["time_s"]
            parts.append(f"t {a:g} … {b:g} s")
        return "; ".join(parts)

    def limit_text(c: dict) -> str:
        name, limit = c["name"].split("[", 1)[0] if c.get("window") else c["name"], c["limit"]
        if name in ("controller_states", "final_controller_state") and isinstance(limit, list):
            text = "any of {" + ", ".join(map(str, limit)) + "}"  # a set, not a sequence
        else:
            text = format_limit(name, limit)
        return text + (" (or no value)" if c.get("allow_missing") else "")

    lines += [
        "| check | during | value | limit | result |",
        "|---|---|---|---|---|",
    ]
    for c in report["checks"]:
        mark = "pass" if c["passed"] else "**FAIL**"
        if "known_failure" in c:
            k = c["known_failure"]
            mark += f" (known, issue #{k['issue']}: {k['cause']})"
        kpi = c["name"].split("[", 1)[0] if c.get("window") else c["name"]
        value = format_value(kpi, c["value"], lockstep=lockstep)
        lines.append(
            f"| {c['name']} | {window_text(c.get('window'))} | {value} | {limit_text(c)} | {mark} |"
        )
    lines += ["", "| KPI | value |", "|---|---|"]
    shown = dict.fromkeys(k.split(".", 1)[0] for k in KPI_NAMES)
    for k in (
        *shown, "collision", "road_departure", "plant_command_timeout", "tactical_sequence",
        "controller_states", "platform_monitor",
    ):  # fmt: skip
        if k in report:
            lines.append(f"| {k} | {format_value(k, report[k], lockstep=lockstep)} |")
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


def touch_m(road, geometry) -> float:
    """Lane deviation at which the host's body touches a lane line of its lane."""
    return 0.5 * (road.lanes.width_m - geometry.host_width_m)


def write_figures(log: Path, sc: Scenario, out_dir: Path) -> list[str]:
    """Write ``path.png`` (the run on the road) and ``signals.png`` (its time histories) from
    the log; returns their paths."""
    from hil_tests.runner import geometry_of

    run = read_run_log(log)
    road = load_road(sc.map_path)
    geometry = geometry_of(sc)
    paths = []
    for name, fig, dpi in (
        ("path.png", _path_figure(run, road, sc, geometry), 110),
        ("signals.png", _signals_figure(run, road, sc, geometry, log), 100),
    ):
        p = Path(out_dir) / name
        fig.savefig(p, dpi=dpi)
        paths.append(str(p))
    return paths


_HOST_COLOUR = "tab:blue"
_TRAFFIC_COLOURS = ("tab:red", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive")
_CONE_COLOUR = "darkorange"
BOX_PERIOD_S = 1.0
"""path.png draws every vehicle's body box this often."""
MAX_BOX_LABELS = 25
"""At most this many time labels per vehicle (every n-th box when the run is longer)."""
CONE_SPACING_M = 3.0
"""Cones along a gate's cone lines are drawn about this far apart (and at both ends)."""


def _rising(t: np.ndarray, flag: np.ndarray) -> np.ndarray:
    """Indices at which ``flag`` becomes true (the first sample counts if it is true)."""
    on = np.asarray(flag) > 0
    return np.flatnonzero(on & ~np.concatenate(([False], on[:-1])))


def _road_box(s, L, rel, ahead_m: float, length_m: float, width_m: float) -> np.ndarray:
    """Corners (4, 2) in road coordinates (s, L) of a body box centred ``ahead_m`` ahead of the
    reference point (s, L) along the heading ``rel`` relative to the road."""
    c, sn = math.cos(rel), math.sin(rel)
    dx = ahead_m + 0.5 * length_m * np.array([1.0, -1.0, -1.0, 1.0])
    dy = 0.5 * width_m * np.array([1.0, 1.0, -1.0, -1.0])
    return np.column_stack((s + c * dx - sn * dy, L + sn * dx + c * dy))


def _interp_finite(t: np.ndarray, tp: np.ndarray, fp: np.ndarray, tol_s: float = 0.05):
    """``fp`` at ``t`` (linear) from its finite samples; NaN more than ``tol_s`` outside their
    time range (the frames of one plant step are stamped microseconds apart)."""
    ok = np.isfinite(tp) & np.isfinite(fp)
    if not ok.any():
        return np.full(np.shape(t), math.nan)
    out = np.interp(t, tp[ok], fp[ok])
    return np.where((t >= tp[ok][0] - tol_s) & (t <= tp[ok][-1] + tol_s), out, math.nan)


def _traffic_name(sc: Scenario, idx: int) -> str:
    return sc.traffic[idx].name if idx < len(sc.traffic) else f"vehicle {idx}"


def _traffic_relative_heading(tr) -> np.ndarray:
    """A traffic vehicle's heading relative to the road, from its path (atan2(dL/dt, v))."""
    if len(tr) < 2:
        return np.zeros(len(tr))
    t, keep = np.unique(tr.t, return_index=True)
    dl = np.gradient(tr["offset"][keep], t)
    v = tr["speed"][keep]
    rel = np.where(v > 0.1, np.arctan2(dl, np.maximum(v, 0.1)), 0.0)
    return np.interp(tr.t, t, rel)


def _events(run, t0: float, host) -> list[dict]:
    """The plant's collisions and road departures: time, host position, impact speed."""
    st = run.get("SIM_Status")
    out: list[dict] = []
    if not len(st):
        return out
    impact = st.values.get("ImpactSpeed")
    for kind, sig in (("collision", "Collision"), ("road departure", "RoadDeparture")):
        for i in _rising(st.t, st[sig]):
            tc = float(st.t[i])
            if kind == "collision" and impact is not None:
                # the impact speed is set in the frame of the contact, or the next ones
                later = impact[i : i + 5]
                v = float(np.max(later)) if later.size else math.nan
            else:
                v = math.nan
            out.append({
                "kind": kind,
                "t": tc - t0,
                "s": float(_interp_finite(np.array([tc]), host.t, host.station)[0]),
                "L": float(_interp_finite(np.array([tc]), host.t, host.offset)[0]),
                "x": float(_interp_finite(np.array([tc]), host.t, host.x)[0]),
                "y": float(_interp_finite(np.array([tc]), host.t, host.y)[0]),
                "impact_mps": v,
            })  # fmt: skip
    return out


def _event_text(e: dict) -> str:
    text = f"{e['kind']} at {e['t']:.2f} s"
    if e["kind"] == "collision" and math.isfinite(e["impact_mps"]):
        text += f"\nimpact speed {e['impact_mps']:.2f} m/s"
    return text


def _path_figure(run, road, sc: Scenario, geometry):
    """path.png: (top) the run in road coordinates, station s against lateral offset L, the
    lateral scale stretched so that lane changes and lane keeping show on any road: road edges,
    lane lines, cones, every vehicle's path and its body box every :data:`BOX_PERIOD_S` with the
    time, the plant's collisions and road departures; (bottom) the global view at equal
    aspect."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    from hil_tests.kpi import engagement, held_signal, host_track, run_time_origin

    h = host_track(run)
    t0 = run_time_origin(run)
    t0 = 0.0 if math.isnan(t0) else t0
    fig = Figure(figsize=(13, 9.5), layout="constrained")
    ax, axg = fig.subplots(2, 1, height_ratios=[3, 1.7])
    ax.set_label("road")
    axg.set_label("global")

    # the stations the run covers
    stations = [h.station[np.isfinite(h.station)]]
    stations += [tr["station"] for tr in run.traffic.values()]
    allst = np.concatenate(stations) if stations else np.zeros(0)
    course = road.reference_path(geometry.host_width_m)
    if allst.size:
        s_lo, s_hi = float(np.min(allst)) - 10.0, float(np.max(allst)) + 10.0
    else:
        s_lo, s_hi = 0.0, road.length_m
    if course is not None:
        s_lo, s_hi = min(s_lo, course.start_station_m - 5), max(s_hi, course.end_station_m + 5)

    # ---- (top) road coordinates
    left, right = road.left_edge_offset_m, road.right_edge_offset_m
    ax.axhspan(right, left, color="0.93", zorder=0)
    ax.axhline(left, color="k", lw=1.3, label="road edges")
    ax.axhline(right, color="k", lw=1.3)
    for i in range(road.lanes.count - 1):
        ax.axhline(
            road.lanes.lane_left_edge_offset_m(i), color="0.45", ls=(0, (6, 5)), lw=1.0,
            label="lane line" if i == 0 else None,
        )  # fmt: skip
    cones = _cones(course)
    if cones.size:
        ax.plot(cones[:, 0], cones[:, 1], "^", color=_CONE_COLOUR, mec="k", mew=0.4, ms=6,
                ls="none", label="cones", zorder=4)  # fmt: skip
        sc_ = np.linspace(course.start_station_m, course.end_station_m, 400)
        ax.plot(sc_, course.offset_m(sc_), ":", color=_CONE_COLOUR, lw=1.0,
                label="course (gate centres)")  # fmt: skip
    ok = np.isfinite(h.station) & np.isfinite(h.offset)
    ax.plot(h.station[ok], h.offset[ok], color=_HOST_COLOUR, lw=1.6, label="host (CoG)", zorder=3)
    plan = run.get("ADAS_Plan")
    if len(plan) and len(h):
        engaged, _ = engagement(run, plan.t)
        valid = held_signal(run, "ADAS_Status", "PlanValid", plan.t) > 0
        sp = _interp_finite(plan.t, h.t, h.station)
        m = engaged & valid & np.isfinite(sp)
        if m.any():
            lp = np.where(m, plan["TargetOffset"], math.nan)
            ax.plot(np.where(m, sp, math.nan), lp, "-", color="tab:cyan", lw=4.0, alpha=0.45,
                    label="ECU plan (TargetOffset)", zorder=2.5)  # fmt: skip
    for idx, tr in sorted(run.traffic.items()):
        colour = _TRAFFIC_COLOURS[idx % len(_TRAFFIC_COLOURS)]
        ax.plot(tr["station"], tr["offset"], color=colour, lw=1.2, label=_traffic_name(sc, idx))

    # body boxes every second, labelled with the time
    duration = float(h.t[-1] - t0) if len(h) else 0.0
    tk = np.arange(0.0, duration + 1e-6, BOX_PERIOD_S)
    label_every = max(1, int(math.ceil(tk.size / MAX_BOX_LABELS)))
    font = 7
    if len(h) and tk.size:
        rel_h = np.asarray(h.yaw - road.heading(np.where(ok, h.station, 0.0)), float)
        rel_h = (rel_h + math.pi) % (2 * math.pi) - math.pi
        sk = _interp_finite(t0 + tk, h.t, h.station)
        lk = _interp_finite(t0 + tk, h.t, h.offset)
        rk = _interp_finite(t0 + tk, h.t, rel_h)
        for k, (s, L, r) in enumerate(zip(sk, lk, rk, strict=True)):
            if not (math.isfinite(s) and math.isfinite(L)):
                continue
            box = _road_box(s, L, r if math.isfinite(r) else 0.0, geometry.host_box_ahead_of_cog_m,
                            geometry.host_length_m, geometry.host_width_m)  # fmt: skip
            ax.add_patch(Polygon(box, closed=True, fc=_HOST_COLOUR, ec=_HOST_COLOUR, alpha=0.25,
                                 lw=1.0, zorder=2))  # fmt: skip
            if k % label_every == 0:
                ax.text(s, float(np.max(box[:, 1])) + 0.12, f"{tk[k]:.0f} s", ha="center",
                        va="bottom", fontsize=font, color=_HOST_COLOUR)  # fmt: skip
    for idx, tr in sorted(run.traffic.items()):
        colour = _TRAFFIC_COLOURS[idx % len(_TRAFFIC_COLOURS)]
        length = geometry.traffic_lengths_m[idx] if idx < len(geometry.traffic_lengths_m) else None
        width = geometry.traffic_widths_m[idx] if idx < len(geometry.traffic_widths_m) else None
        if length is None or width is None or not len(tr):
            continue
        rel_t = _traffic_relative_heading(tr)
        sk = _interp_finite(t0 + tk, tr.t, tr["station"])
        lk = _interp_finite(t0 + tk, tr.t, tr["offset"])
        rk = _interp_finite(t0 + tk, tr.t, rel_t)
        for k, (s, L, r) in enumerate(zip(sk, lk, rk, strict=True)):
            if not (math.isfinite(s) and math.isfinite(L)):
                continue
            box = _road_box(s, L, r if math.isfinite(r) else 0.0, 0.0, length, width)
            ax.add_patch(Polygon(box, closed=True, fc=colour, ec=colour, alpha=0.2, lw=1.0,
                                 zorder=2))  # fmt: skip
            if k % label_every == 0:
                ax.text(s, float(np.min(box[:, 1])) - 0.12, f"{tk[k]:.0f} s", ha="center",
                        va="top", fontsize=font, color=colour)  # fmt: skip
    events = _events(run, t0, h)
    for e in events:
        if not (math.isfinite(e["s"]) and math.isfinite(e["L"])):
            continue
        marker, colour = ("*", "red") if e["kind"] == "collision" else ("X", "magenta")
        ax.plot(e["s"], e["L"], marker, color=colour, mec="k", ms=17, ls="none", zorder=6,
                label=e["kind"])  # fmt: skip
        ax.annotate(_event_text(e), (e["s"], e["L"]), xytext=(12, 12), textcoords="offset points",
                    fontsize=8, color=colour, fontweight="bold",
                    bbox={"fc": "white", "ec": colour, "alpha": 0.85})  # fmt: skip
    lat = [h.offset[ok]] + [tr["offset"] for tr in run.traffic.values()]
    lat_all = np.concatenate(lat) if lat else np.zeros(0)
    lo = min(right, float(np.min(lat_all)) if lat_all.size else right) - 1.0
    hi = max(left, float(np.max(lat_all)) if lat_all.size else left) + 1.0
    ax.set_xlim(s_lo, s_hi)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("station s along the road [m]")
    ax.set_ylabel("lateral offset L [m] (left +)")
    ax.set_title(
        f"{sc.name}: in road coordinates (lateral scale stretched); body boxes every "
        f"{BOX_PERIOD_S:g} s, labelled with the time"
    )
    ax.legend(loc="upper left", fontsize=8, ncol=4, framealpha=0.9)
    ax.grid(True, alpha=0.3)

    # ---- (bottom) the global view
    s = np.linspace(s_lo, s_hi, 1200)
    for i, off in enumerate((left, right)):
        x, y = road.to_world(s, np.full_like(s, off))
        axg.plot(x, y, "k-", lw=0.9, label="road edges" if i == 0 else None)
    for i in range(road.lanes.count - 1):
        x, y = road.to_world(s, np.full_like(s, road.lanes.lane_left_edge_offset_m(i)))
        axg.plot(x, y, "--", color="0.45", lw=0.8)
    if cones.size:
        x, y = road.to_world(cones[:, 0], cones[:, 1])
        axg.plot(x, y, "^", color=_CONE_COLOUR, ms=3, ls="none", label="cones")
    okx = np.isfinite(h.x) & np.isfinite(h.y)
    axg.plot(h.x[okx], h.y[okx], color=_HOST_COLOUR, lw=1.6, label="host")
    if tk.size and okx.any():
        xk, yk = _interp_finite(t0 + tk, h.t, h.x), _interp_finite(t0 + tk, h.t, h.y)
        axg.plot(xk, yk, "o", color=_HOST_COLOUR, ms=3, ls="none")
    for idx, tr in sorted(run.traffic.items()):
        colour = _TRAFFIC_COLOURS[idx % len(_TRAFFIC_COLOURS)]
        x, y = road.to_world(tr["station"], tr["offset"])
        axg.plot(x, y, "-", color=colour, lw=1.2, label=_traffic_name(sc, idx))
    for e in events:
        if math.isfinite(e["x"]):
            marker, colour = ("*", "red") if e["kind"] == "collision" else ("X", "magenta")
            axg.plot(e["x"], e["y"], marker, color=colour, mec="k", ms=14, ls="none",
                     label=e["kind"])  # fmt: skip
    axg.set_xlabel("X [m]")
    axg.set_ylabel("Y [m]")
    axg.set_aspect("equal", adjustable="datalim")
    axg.set_title(f"global view (equal aspect), dots every {BOX_PERIOD_S:g} s")
    axg.legend(loc="best", fontsize=8)
    axg.grid(True, alpha=0.3)
    return fig


def _cones(course) -> np.ndarray:
    """(n, 2) stations and offsets of the cones on the gates' cone lines (none: (0, 2))."""
    if course is None:
        return np.zeros((0, 2))
    pts = []
    for g in course.gates:
        n = max(2, int(round((g.s_end_m - g.s_start_m) / CONE_SPACING_M)) + 1)
        st = np.linspace(g.s_start_m, g.s_end_m, n)
        for off in (g.left_m, g.right_m):
            pts.append(np.column_stack((st, np.full(n, off))))
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _tactical_transitions(run, t0: float) -> list[tuple[float, str]]:
    """(time from t0, new state) at each change of the tactical state while engaged, the
    first engaged state included."""
    from hil_tests.kpi import engagement

    st = run.get("ADAS_Status")
    if not len(st):
        return []
    engaged, _ = engagement(run, st.t)
    out: list[tuple[float, str]] = []
    last = None
    for t, x, on in zip(st.t, st["TacticalState"], engaged, strict=True):
        if not on:
            last = None
            continue
        if x != last:
            out.append((float(t - t0), TacticalState(int(x)).name))
            last = x
    return out


HEADWAY_AXIS_MAX_S = 10.0
"""The gap panel's time axis (TTC, headway) ends here: longer times are no threat."""


def _signals_figure(run, road, sc: Scenario, geometry, log: Path):
    """signals.png: the tactical state and its transitions (dotted lines on every panel),
    compute time, speed, torque and throttle, steering-wheel angle and yaw rate, the
    accelerations, gap / TTC / time headway and the lane deviation, against time from the
    first truth frame."""
    from matplotlib.figure import Figure

    from hil_tests import kpi

    t0 = kpi.run_time_origin(run)
    t0 = 0.0 if math.isnan(t0) else t0
    mot, acc = run.get("SIM_TruthMotion"), run.get("SIM_TruthAccel")
    st, plan = run.get("ADAS_Status"), run.get("ADAS_Plan")
    tq, steer = run.get("ADAS_TorqueCmd"), run.get("ADAS_SteerCmd")
    fig = Figure(figsize=(13, 13.5), layout="constrained")
    axes = fig.subplots(4, 2, sharex=True)
    a = axes.ravel()
    for x, label in zip(
        a, ("tactical", "compute", "speed", "torque", "steering", "accel", "gap", "lane"),
        strict=True,
    ):  # fmt: skip
        x.set_label(label)
    if len(st):
        a[0].step(st.t - t0, st["TacticalState"], where="post")
        a[0].set_yticks([m.value for m in TacticalState], [m.name for m in TacticalState])
    a[0].set_title("tactical state (dotted lines: its transitions)")
    ax2 = a[1]
    if len(st):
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
        ax2.legend(loc="upper right", fontsize=8)
        if not np.any(st["CycleComputeTime"] > 0):
            ax2.text(0.5, 0.5, "lockstep run: the ECU reports no wall-clock timing\n"
                     "(run with --realtime for compute times)", transform=ax2.transAxes,
                     ha="center", va="center")  # fmt: skip
    ax2.set_ylabel("ms")
    ax2.set_title("computation per cycle")
    if len(mot):
        a[2].plot(mot.t - t0, mot["TruthVx"], label="speed u (truth)")
    if len(plan):
        a[2].plot(plan.t - t0, plan["TargetSpeed"], "--", label="planned speed")
    a[2].set_ylabel("m/s")
    a[2].set_title("speed")
    a[2].legend(fontsize=8)
    if len(tq):
        a[3].plot(tq.t - t0, tq["DriveTorqueReq"], label="drive torque request")
        a[3].plot(tq.t - t0, tq["BrakeTorqueReq"], label="brake torque request")
        a3b = a[3].twinx()
        a3b.plot(tq.t - t0, 100 * tq["ThrottleReq"], "g:", label="throttle")
        a3b.set_ylabel("throttle [%]")
    a[3].set_ylabel("N m")
    a[3].set_title("throttle and brake torque")
    a[3].legend(loc="upper left", fontsize=8)
    if len(steer):
        a[4].plot(steer.t - t0, np.degrees(steer["SteerWheelAngleReq"]), label="steering wheel")
    if len(mot):
        a[4].plot(mot.t - t0, np.degrees(mot["TruthYawRate"]), label="yaw rate [deg/s]")
    a[4].set_ylabel("deg, deg/s")
    a[4].set_title("steering-wheel angle and yaw rate")
    a[4].legend(fontsize=8)
    if len(acc):
        a[5].plot(acc.t - t0, acc["TruthAx"], label="ax")
        a[5].plot(acc.t - t0, acc["TruthAy"], label="ay")
    a[5].set_ylabel("m/s²")
    a[5].set_title("longitudinal and lateral acceleration")
    a[5].legend(fontsize=8)
    _gap_panel(a[6], run, road, geometry, t0)
    _lane_panel(a[7], run, road, geometry, t0)
    transitions = _tactical_transitions(run, t0)
    for x in a:
        for tt, _ in transitions:
            x.axvline(tt, color="0.35", ls=":", lw=1.0, zorder=1)
        x.grid(True, alpha=0.3)
    top = a[0].get_ylim()[1]
    for tt, name in transitions:
        a[0].text(tt, top, f" {name}", rotation=90, va="top", ha="right", fontsize=7)
    for e in _events(run, t0, kpi.host_track(run)):
        for x in a:
            x.axvline(e["t"], color="red" if e["kind"] == "collision" else "magenta", lw=1.3)
        a[6].text(e["t"], a[6].get_ylim()[1], f" {_event_text(e)}", color="red", fontsize=7,
                  va="top", ha="left")  # fmt: skip
    for x in a[6:]:
        x.set_xlabel("time [s]")
    fig.suptitle(f"{sc.name}")
    return fig


def _gap_panel(ax, run, road, geometry, t0: float) -> None:
    """Gap to the vehicle ahead (and the smallest box clearance to any vehicle) [m]; TTC and
    time headway [s] on the right axis (:mod:`hil_tests.kpi`'s series)."""
    from hil_tests import kpi

    ax.set_title("gap, clearance [m]; TTC, time headway [s] (right)")
    ax.set_ylabel("m")
    if not run.traffic:
        ax.text(0.5, 0.5, "no other vehicle in this run", transform=ax.transAxes,
                ha="center", va="center")  # fmt: skip
        return
    t, gap = kpi.gap_series(run, geometry, road)
    ax.plot(t - t0, gap, color="tab:blue", label="gap ahead (in path)")
    t, clear = kpi.clearance_series(run, geometry, road)
    ax.plot(t - t0, clear, color="tab:cyan", ls="--", lw=1.0, label="clearance (any vehicle)")
    ax.set_ylim(bottom=min(0.0, float(np.nanmin(gap)) if np.isfinite(gap).any() else 0.0))
    tb = ax.twinx()
    tb.set_label("gap-time")
    t, ttc = kpi.ttc_series(run, geometry, road)
    tb.plot(t - t0, ttc, color="tab:red", lw=1.2, label="TTC")
    t, thw = kpi.time_headway_series(run, geometry, road)
    tb.plot(t - t0, thw, color="tab:green", lw=1.2, label="time headway")
    tb.set_ylim(0.0, HEADWAY_AXIS_MAX_S)
    tb.set_ylabel(f"s (axis ends at {HEADWAY_AXIS_MAX_S:g} s)")
    lines = ax.get_legend_handles_labels()
    more = tb.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc="upper right", fontsize=8)


def _lane_panel(ax, run, road, geometry, t0: float) -> None:
    """Offset of the CoG from the centre of the lane the tactical layer targets, with the
    offsets at which the body touches that lane's lines."""
    from hil_tests import kpi

    t, dev = kpi.lane_deviation_series(run, road)
    # judged in the lane-keeping states only: the lane changes and returns (where the target
    # lane switches and the deviation jumps by a lane width) are drawn faint
    judged = kpi.in_window(t, kpi.tactical_window(run, ["LANE_KEEP", "FOLLOW", "LANE_KEEP_PASS"]))
    ax.plot(t - t0, np.where(judged, np.nan, dev), color="tab:blue", lw=0.8, alpha=0.3,
            label="lane change / return (not judged)")  # fmt: skip
    ax.plot(t - t0, np.where(judged, dev, np.nan), color="tab:blue",
            label="lane deviation (CoG from target lane centre)")  # fmt: skip
    if np.any(judged & np.isfinite(dev)):
        lim = max(1.2 * float(np.nanmax(np.abs(dev[judged]))), 1.1 * touch_m(road, geometry))
        ax.set_ylim(-lim, lim)
    touch = touch_m(road, geometry)
    ax.axhline(touch, color="0.3", ls="--", lw=0.9, label=f"body on a lane line (±{touch:.2f} m)")
    ax.axhline(-touch, color="0.3", ls="--", lw=0.9)
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_ylabel("m (left +)")
    ax.set_title("lane deviation")
    ax.legend(loc="best", fontsize=8)
