"""Planning-layer benchmark: road projection, path QP, speed planning variants, the full
planner, and whether planning may share a process with the 20 ms control task (GIL).

Run:  .venv/bin/python benchmarks/bench_planning.py [--quick]

Prints a text summary and then one JSON document (``--json-only`` for just the JSON).
Figures are wall-clock on a shared machine: read the medians.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import threading
import time
from pathlib import Path

import numpy as np

from ecu.calib.planning_config import load_planning_config
from ecu.calib.road import load_road
from ecu.calib.vehicle import load_vehicle
from ecu.planning.lane_change import plan_lane_change
from ecu.planning.path import PathPlanner, RoadObstacle
from ecu.planning.planner import PlannerSetup, PlanningRequest
from ecu.planning.speed import SpeedPlanner
from ecu.runtime.planner_worker import PlannerWorker

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_stats import median, percentile  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MAPS = ROOT / "ecu" / "calib" / "data" / "maps"
PLANNING = ROOT / "ecu" / "calib" / "data" / "ecu" / "planning.yaml"
VEHICLE = ROOT / "ecu" / "calib" / "data" / "vehicles" / "e_class_sedan.yaml"


def stats(samples_s: list[float], scale: float = 1e3) -> dict[str, float]:
    a = np.asarray(samples_s) * scale
    return {
        "n": int(a.size),
        "median": median(a),
        "p99": percentile(a, 99),
        "max": float(np.max(a)),
        "mean": float(np.mean(a)),
    }


def timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


# ------------------------------------------------------------------------------------------
def bench_road(repeats: int) -> dict:
    road = load_road(MAPS / "clothoid_loop.yaml")
    rng = np.random.default_rng(0)
    s = rng.uniform(0, road.length_m, repeats)
    L = rng.uniform(-3, 3, repeats)
    x, y = road.to_world(s, L)
    pts = list(zip(x.tolist(), y.tolist(), s.tolist(), strict=True))
    res = {}
    # the plant's use: hint = last station, moved by 2 cm (1 kHz at 20 m/s)
    t = []
    for xi, yi, si in pts:
        t0 = time.perf_counter()
        road.to_road(xi, yi, si - 0.02)
        t.append(time.perf_counter() - t0)
    res["to_road_scalar_hint_us"] = stats(t, 1e6)
    t = []
    for xi, yi, _ in pts[: max(200, repeats // 10)]:
        t0 = time.perf_counter()
        road.to_road(xi, yi)
        t.append(time.perf_counter() - t0)
    res["to_road_scalar_global_us"] = stats(t, 1e6)
    corners_x, corners_y = x[:4], y[:4]
    res["to_road_4_points_hint_us"] = stats(
        timed(lambda: road.to_road(corners_x, corners_y, s[:4]), repeats // 4), 1e6
    )
    res["to_world_scalar_us"] = stats(
        timed(lambda: road.to_world(float(s[0]), float(L[0])), repeats), 1e6
    )
    grid = np.linspace(100.0, 250.0, 101)
    res["pose_101_points_us"] = stats(timed(lambda: road.pose(grid), repeats // 4), 1e6)
    err_s, err_L = road.to_road(x, y, s + 1.0)
    res["round_trip_max_error_m"] = float(max(np.max(np.abs(err_s - s)), np.max(np.abs(err_L - L))))
    return res


# ------------------------------------------------------------------------------------------
def bench_path(cfg_all, n_values: list[int], rounds: int) -> dict:
    vehicle = load_vehicle(VEHICLE)
    res = {}
    for map_name, kind in (
        ("t3_bend90", "lane_keep"),
        ("t4_straight", "lane_change"),
        ("t1_cubic", "test1"),
        ("clothoid_loop", "lane_keep_fixed_spacing"),
    ):
        road = load_road(MAPS / f"{map_name}.yaml")
        for n in n_values:
            cfg = dataclasses.replace(cfg_all.path, n_intervals=n)
            if kind == "test1":
                cfg = dataclasses.replace(cfg, horizon_m=200.0)
            if kind == "lane_keep_fixed_spacing":  # 1.5 m spacing: the horizon grows with n
                cfg = dataclasses.replace(cfg, horizon_m=1.5 * n)
            pp = PathPlanner(
                road,
                cfg,
                vehicle_width_m=vehicle.chassis.width_m,
                vehicle_length_m=vehicle.chassis.length_m,
            )
            wall, osqp_t, iters, fallbacks = [], [], [], 0
            for _ in range(rounds):
                prev = None
                starts = np.zeros(10) if kind == "test1" else np.arange(0.0, 140.0, 2.0)
                if kind == "lane_keep_fixed_spacing":
                    starts = np.arange(300.0, 440.0, 2.0)  # into the 150 deg hairpin
                for s0 in starts:
                    s = pp.stations(s0)
                    if kind.startswith("lane_keep"):
                        Ld = np.full(s.size, road.lane_centre_offset_m(0))
                        lanes, obs, w = (0, 0), (), None
                    elif kind == "lane_change":
                        prof = plan_lane_change(
                            road.lanes,
                            host_station_m=0.0,
                            host_offset_m=-1.875,
                            host_speed_mps=20.0,
                            target_lane=1,
                            config=cfg_all.lane_change,
                            gap_m=25.0,
                            obstacle_speed_mps=15.0,
                        )
                        Ld = prof.reference_offset_m(s)
                        lanes, obs, w = prof.lanes, (), cfg_all.path.lane_change_weights
                    else:
                        Ld = np.full(s.size, -2.0)
                        lanes, obs, w = (0, 1), (RoadObstacle(100.0, -2.0, 5.0, 1.9),), None
                    lo, hi = pp.corridor(s, lanes, Ld, obs, s0, 20.0)
                    if prev is None:
                        L0, th, k = float(Ld[0]), 0.0, None
                    else:
                        L0 = float(np.interp(s0, prev.stations_m, prev.offset_m))
                        th = float(
                            np.interp(s0, prev.stations_m, prev.heading_rad) - road.heading(s0)
                        )
                        k = float(np.interp(s0, prev.stations_m, prev.curvature_1pm))
                    t0 = time.perf_counter()
                    r = pp.plan(
                        s,
                        Ld,
                        lo,
                        hi,
                        start_offset_m=L0,
                        start_heading_rel_rad=th,
                        start_curvature_1pm=k,
                        weights=w,
                        host_speed_mps=20.0,
                    )
                    wall.append(time.perf_counter() - t0)
                    osqp_t.append(r.solve_time_s)
                    iters.append(r.iterations)
                    fallbacks += r.fallback
                    prev = r if kind != "test1" else None
            res[f"{kind}_{map_name}_n{n}"] = {
                "wall_ms": stats(wall[1:]),
                "osqp_run_time_ms": stats(osqp_t[1:]),
                "iterations_median": median(iters),
                "iterations_max": int(np.max(iters)),
                "fallbacks": int(fallbacks),
            }
    return res


# ------------------------------------------------------------------------------------------
def bench_speed(cfg_all, point_counts: list[int], rounds: int) -> dict:
    res = {}
    g = load_vehicle(VEHICLE).gravity_mps2
    for map_name, v0 in (("t3_bend90", 20.0), ("bend_low_mu", 20.0)):
        road = load_road(MAPS / f"{map_name}.yaml")
        for npts in point_counts:
            for method in ("envelope", "envelope_qp", "socp_clarabel"):
                sp_ = SpeedPlanner(cfg_all.speed, g, method=method)
                wall, costs, status = [], [], {}
                speeds = []
                for rep in range(rounds):
                    for s0 in np.arange(0.0, 120.0, 4.0):
                        ell = np.linspace(0.0, 150.0, npts)
                        s = s0 + ell
                        k = road.curvature(s)
                        t0 = time.perf_counter()
                        r = sp_.plan(
                            ell,
                            k,
                            road.friction(s),
                            road.speed_limit_mps(s),
                            start_speed_mps=min(v0, 15.0 + 0.05 * s0),
                        )
                        wall.append(time.perf_counter() - t0)
                        status[r.status] = status.get(r.status, 0) + 1
                        if rep == 0:
                            speeds.append(r.speed_mps)
                            costs.append(_speed_cost(cfg_all.speed, ell, r))
                res[f"{map_name}_{npts}pts_{method}"] = {
                    "wall_ms": stats(wall),
                    "status": status,
                    "cost_mean": float(np.mean(costs)),
                    "_speeds": speeds,
                }
        for npts in point_counts:
            ref = res[f"{map_name}_{npts}pts_socp_clarabel"]
            for method in ("envelope", "envelope_qp"):
                cur = res[f"{map_name}_{npts}pts_{method}"]
                cur["max_speed_diff_to_socp_mps"] = float(
                    max(
                        np.max(np.abs(a - b))
                        for a, b in zip(cur["_speeds"], ref["_speeds"], strict=True)
                    )
                )
                cur["cost_gap_to_socp"] = float(cur["cost_mean"] / ref["cost_mean"] - 1.0)
    for v in res.values():
        v.pop("_speeds", None)
    return res


def _speed_cost(cfg, ell, r) -> float:
    """The eq.-24 objective evaluated on a profile (same for every variant)."""
    from ecu.planning.spline import natural_spline_matrices

    b = r.speed_mps**2
    ds = float(ell[1] - ell[0])
    H = natural_spline_matrices(ell.size, ds).H
    track = (
        cfg.weights.speed_tracking
        * ds
        * np.sum((b - r.envelope_mps**2) ** 2)
        / (4 * cfg.reference_speed_mps**2)
    )
    jerk = cfg.weights.jerk * ds * cfg.reference_speed_mps * np.sum((H @ b / 2) ** 2)
    return float(track + jerk)


# ------------------------------------------------------------------------------------------
def bench_planner(setup: PlannerSetup, steps: int) -> dict:
    """Full Planner.plan (path + speed, n = config) in a kinematic lane-keeping loop on T3."""
    planner = setup.build()
    road = planner.road
    s, L, v, rel = 0.0, -1.875, 20.0, 0.0
    wall, fb = [], 0
    for _ in range(steps):
        req = PlanningRequest(
            stamp_s=0.0,
            station_m=s,
            offset_m=L,
            speed_mps=v,
            heading_rel_rad=rel,
            speed_cap_mps=25.0,
        )
        t0 = time.perf_counter()
        p = planner.plan(req)
        wall.append(time.perf_counter() - t0)
        fb += p.fallback
        d = v * 0.1
        s = float(np.interp(d, p.arc_length_m, p.station_m))
        L = float(np.interp(d, p.arc_length_m, p.offset_m))
        v = float(np.interp(d, p.arc_length_m, p.speed_mps))
        rel = float(np.interp(d, p.arc_length_m, p.heading_rad) - road.heading(s))
        if s > road.length_m - 10.0:
            s, L, v, rel = 0.0, -1.875, 20.0, 0.0
            planner.reset()
    return {"plan_wall_ms": stats(wall[1:]), "fallbacks": fb}


# ------------------------------------------------------------------------------------------
def bench_gil(setup: PlannerSetup, solves: int) -> dict:
    """Does OSQP's solve release the GIL? A thread runs long OSQP solves (tight tolerance,
    cold start); the main thread counts pure-Python loop iterations while a solve is running
    and while none is. With the GIL held in the C solve, the main thread cannot run at all
    during a solve."""
    cfg = setup.config
    tight = dataclasses.replace(cfg.path.osqp, max_iter=3000, eps_abs=1e-12, eps_rel=1e-12)
    cfg = dataclasses.replace(cfg, path=dataclasses.replace(cfg.path, n_intervals=400, osqp=tight))
    planner = dataclasses.replace(setup, config=cfg).build()
    planner.plan(PlanningRequest(stamp_s=0.0, station_m=60.0, offset_m=-1.875, speed_mps=18.0))
    solver = next(iter(planner.path._qps.values())).qp.workspace
    in_solve, done = threading.Event(), threading.Event()
    dur: list[float] = []

    def worker() -> None:
        for _ in range(solves):
            solver.warm_start(x=np.zeros(solver.n), y=np.zeros(solver.m))
            in_solve.set()
            t0 = time.perf_counter()
            solver.solve(raise_error=False)
            dur.append(time.perf_counter() - t0)
            in_solve.clear()
            time.sleep(0.05)
        done.set()

    th = threading.Thread(target=worker, daemon=True)
    n_in = n_out = 0
    t_in = t_out = 0.0
    th.start()
    last = time.perf_counter()
    while not done.is_set():
        for _ in range(100):
            pass
        now = time.perf_counter()
        if in_solve.is_set():
            n_in += 1
            t_in += now - last
        else:
            n_out += 1
            t_out += now - last
        last = now
    th.join()
    rate_in = n_in / max(t_in, 1e-9)
    rate_out = n_out / max(t_out, 1e-9)
    ratio = rate_in / rate_out if rate_out > 0 else float("nan")
    return {
        "solve_ms": stats(dur),
        "main_thread_rate_during_solve": rate_in,
        "main_thread_rate_otherwise": rate_out,
        "rate_ratio": ratio,
        "conclusion": (
            "OSQP releases the GIL while solving"
            if ratio > 0.5
            else "OSQP holds the GIL while solving"
        ),
    }


def bench_control_jitter(setup: PlannerSetup, mode: str, cycles: int) -> dict:
    """A 20 ms control task (~1 ms of element-wise numpy + Python work, no BLAS threads) on
    absolute deadlines while the planner worker plans back to back. Reports each cycle's
    start lateness, its work time, and overruns (a cycle starting more than a period late
    re-anchors the schedule, as the ECU loop does)."""
    x0 = np.linspace(0.0, 1.0, 20000)
    late, work = [], []
    overruns = 0
    reqs = [
        PlanningRequest(stamp_s=0.0, station_m=float(s), offset_m=-1.875, speed_mps=18.0)
        for s in np.arange(0.0, 120.0, 2.0)
    ]
    worker = PlannerWorker(setup, mode=mode) if mode != "none" else None
    period = 0.02
    t_next = time.perf_counter() + period
    try:
        for k in range(cycles):
            now = time.perf_counter()
            if now < t_next:
                time.sleep(t_next - now)
            start = time.perf_counter()
            late.append(start - t_next)
            if start - t_next > period:
                overruns += 1
                t_next = start
            x = x0
            acc = 0.0
            for _ in range(15):
                x = np.sin(x) * 0.5 + 0.1
                acc += float(x[k % x.size])
                for j in range(200):
                    acc += j * 1e-9
            work.append(time.perf_counter() - start)
            if worker is not None:
                worker.latest()
                worker.submit(reqs[k % len(reqs)])  # the worker is never idle
            t_next += period
        planned = worker.stats.planned if worker else 0
    finally:
        if worker is not None:
            worker.close()
    return {
        "lateness_ms": stats(late),
        "work_ms": stats(work),
        "overruns": overruns,
        "plans": planned,
    }


# ------------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--json-only", action="store_true")
    names = ("road", "path_qp", "speed", "planner", "gil", "control_jitter")
    ap.add_argument("--sections", default=",".join(names), help="comma-separated subset")
    ap.add_argument("--path-n", default="100,200,400", help="path QP interval counts")
    ap.add_argument("--speed-points", default="100,300", help="speed planning point counts")
    args = ap.parse_args(argv)
    q = args.quick
    path_n = [int(v) for v in args.path_n.split(",") if v.strip()]
    speed_points = [int(v) for v in args.speed_points.split(",") if v.strip()]
    cfg = load_planning_config(PLANNING)
    setup = PlannerSetup.from_files(MAPS / "t3_bend90.yaml", PLANNING, VEHICLE)
    jobs = {
        "road": lambda: bench_road(2000 if q else 20000),
        "path_qp": lambda: bench_path(cfg, path_n, 1 if q else 3),
        "speed": lambda: bench_speed(cfg, speed_points, 1 if q else 3),
        "planner": lambda: bench_planner(setup, 100 if q else 400),
        "gil": lambda: bench_gil(setup, 3),
        "control_jitter": lambda: {
            m: bench_control_jitter(setup, m, 100 if q else 500)
            for m in ("none", "thread", "process")
        },
    }
    wanted = [s.strip() for s in args.sections.split(",") if s.strip()]
    unknown = sorted(set(wanted) - set(names))
    if unknown:
        ap.error(f"unknown section(s): {', '.join(unknown)}")
    out = {name: jobs[name]() for name in names if name in wanted}
    if not args.json_only:
        _print_text(out)
    print(json.dumps(out, indent=1))
    return 0


def _fmt(w: dict) -> str:
    return f"median {w['median']:7.2f}  p99 {w['p99']:7.2f}  max {w['max']:7.2f}"


def _print_text(out: dict) -> None:
    p = print
    r = out.get("road", {})
    if r:
        p("== road (clothoid_loop, us) ==")
        for k, v in r.items():
            if isinstance(v, dict):
                p(f"  {k:30s} {_fmt(v)}")
        p(f"  round-trip max error {r['round_trip_max_error_m']:.2e} m")
    if "path_qp" in out:
        p("== path QP (wall ms, receding horizon) ==")
    for k, v in out.get("path_qp", {}).items():
        osqp_med = v["osqp_run_time_ms"]["median"]
        its = f"{v['iterations_median']:.0f}/{v['iterations_max']}"
        p(f"  {k:34s} {_fmt(v['wall_ms'])}  osqp {osqp_med:5.2f}  iters {its}  fb {v['fallbacks']}")
    if "speed" in out:
        p("== speed planning (wall ms) ==")
    for k, v in out.get("speed", {}).items():
        extra = ""
        if "cost_gap_to_socp" in v:
            gap, dv = 100 * v["cost_gap_to_socp"], v["max_speed_diff_to_socp_mps"]
            extra = f"  cost gap {gap:+7.1f} %  max |dv| {dv:.3f} m/s"
        p(f"  {k:36s} {_fmt(v['wall_ms'])}{extra}  {v['status']}")
    if "planner" in out:
        pl = out["planner"]
        p(f"== full Planner.plan (T3 loop) {_fmt(pl['plan_wall_ms'])} ms, fb {pl['fallbacks']}")
    if "gil" in out:
        g = out["gil"]
        p(
            f"== GIL: main-thread Python rate during {g['solve_ms']['median']:.0f} ms OSQP solves"
            f" in another thread = {g['rate_ratio']:.2f} x the rate otherwise -> {g['conclusion']}"
        )
    for m, v in out.get("control_jitter", {}).items():
        p(f"  control task, planner={m:8s} lateness {_fmt(v['lateness_ms'])} ms")
        tail = f"overruns {v['overruns']}; plans {v['plans']}"
        p(f"  {'':31s} work     {_fmt(v['work_ms'])} ms; {tail}")


if __name__ == "__main__":
    sys.exit(main())
