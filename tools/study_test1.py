"""Paper Test 1 (sec. 5.1, Figure 7): the path QP against three baseline path planners.

    python -m tools.study_test1 --out docs/studies/test1 [--runs 50] [--config FILE]
                                [--no-sensitivity]

Scenario (map ``ecu/calib/data/maps/t1_cubic.yaml``): cubic-centreline road, host at station 0 in
the
centre of the right lane (L = -2 m), a static obstacle 100 m ahead in the same lane, the goal
200 m ahead in the same lane. Methods: the product's path QP (:func:`plan_path_qp`), the
elastic band (ref. 41), the harmonic potential (ref. 50) and the RRT (ref. 51) of
:mod:`tools.baselines`. Every method must keep the vehicle inside the path QP's corridor.

Timing: wall time (``time.perf_counter``) of one complete planning call, from the scenario to
the final path, including the hazard map / potential construction of the potential methods and,
for the QP, building the planner and setting up OSQP ("cold"; the reused-workspace time of the
product's steady state is reported beside it). One untimed warm-up call per method first; the
garbage collector is collected before and disabled during each timed call (as ``timeit``
does); the methods take turns within each run so that machine load affects all alike. The RRT
uses seed ``base_seed + run``.

Curvature: every path is resampled the same way (:func:`tools.baselines.curvature_profile`, an
interpolating spline through the method's final points in world coordinates, uniform ≤ 0.5 m),
κ from the spline, dκ/ds by central differences.

Writes into ``--out``: fig7a_paths.png, fig7b_curvature_rate.png, fig7c_computation_time.png,
fig_curvature.png, results.json, results.md and parameters.yaml (the effective parameters;
pass it back with ``--config`` to reproduce a run).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml

from ecu.calib.loader import from_mapping, load_yaml, rng
from ecu.calib.planning_config import load_planning_config
from ecu.calib.road import load_road
from ecu.calib.vehicle import load_vehicle
from ecu.planning.path import PathPlanner, RoadObstacle
from tools.baselines import (
    ElasticBandConfig,
    ElasticBandPlanner,
    HarmonicPotentialConfig,
    HarmonicPotentialPlanner,
    PathMetrics,
    PlannedPath,
    PlanningScenario,
    RrtConfig,
    RrtPlanner,
    evaluate_path,
    plan_path_qp,
)
from tools.baselines.common import FreeSpace, rasterise
from tools.baselines.elastic_band import build_hazard_map
from tools.baselines.harmonic_potential import solve_field

ROOT = Path(__file__).resolve().parents[1]
T = TypeVar("T")

METHODS = ("qp", "elastic_band", "harmonic_potential", "rrt")
LABELS = {
    "qp": "Path QP (proposed)",
    "elastic_band": "Elastic band [41]",
    "harmonic_potential": "Harmonic potential [50]",
    "rrt": "RRT + spline [51]",
    "qp_reused": "Path QP, workspace reused",
}
COLOURS = {
    "qp": "#d62728",
    "elastic_band": "#1f77b4",
    "harmonic_potential": "#2ca02c",
    "rrt": "#9467bd",
    "qp_reused": "#ff9896",
}


# ------------------------------------------------------------------------------------------
# Study parameters (validated like every YAML of the project)
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ObstacleSpec:
    station_m: float = 100.0
    offset_m: float = -2.0
    length_m: float = field(default=5.0, metadata=rng(gt=0))
    width_m: float = field(default=1.9, metadata=rng(gt=0))


@dataclass(frozen=True)
class SensitivitySpec:
    """One-at-a-time parameter scans (the paper: potential methods are parameter-sensitive)."""

    harmonic_longitudinal_stretch: list[float] = field(
        default_factory=lambda: [1.0, 5.0, 10.0, 20.0, 40.0]
    )
    elastic_band_obstacle_gain: list[float] = field(
        default_factory=lambda: [0.0005, 0.005, 0.02, 0.1, 0.5]
    )
    elastic_band_obstacle_influence_m: list[float] = field(
        default_factory=lambda: [0.5, 1.0, 2.0, 4.0]
    )
    rrt_max_curvature_1pm: list[float] = field(default_factory=lambda: [0.005, 0.01, 0.02, 0.05])
    rrt_runs: int = field(default=20, metadata=rng(ge=1))
    qp_curvature_weight_factor: list[float] = field(
        default_factory=lambda: [0.01, 0.1, 1.0, 10.0, 100.0]
    )


@dataclass(frozen=True)
class Test1StudyConfig:
    """Scenario and method parameters of the study (paths relative to the repository)."""

    map_file: str = "ecu/calib/data/maps/t1_cubic.yaml"
    planning_file: str = "ecu/calib/data/ecu/planning.yaml"
    vehicle_file: str = "ecu/calib/data/vehicles/e_class_sedan.yaml"
    start_station_m: float = 0.0
    start_offset_m: float = -2.0
    goal_station_m: float = 200.0
    goal_offset_m: float = -2.0
    host_speed_mps: float = field(default=20.0, metadata=rng(gt=0))
    obstacles: list[ObstacleSpec] = field(default_factory=lambda: [ObstacleSpec()])
    runs: int = field(default=50, metadata=rng(ge=1))
    base_seed: int = 0
    curvature_step_m: float = field(default=0.5, metadata=rng(gt=0, le=5))
    elastic_band: ElasticBandConfig = field(default_factory=ElasticBandConfig)
    harmonic_potential: HarmonicPotentialConfig = field(default_factory=HarmonicPotentialConfig)
    rrt: RrtConfig = field(default_factory=RrtConfig)
    sensitivity: SensitivitySpec = field(default_factory=SensitivitySpec)


def load_study_config(path: str | Path | None) -> Test1StudyConfig:
    """Defaults, or a YAML file with the top-level key ``study_test1``."""
    if path is None:
        return Test1StudyConfig()
    data = load_yaml(path)
    if not isinstance(data, dict) or "study_test1" not in data:
        raise SystemExit(f"{path}: missing top-level section 'study_test1'")
    try:
        return from_mapping(Test1StudyConfig, data["study_test1"], "study_test1")
    except ValueError as exc:
        raise SystemExit(f"{path}: {exc}") from None


def build_scenario(cfg: Test1StudyConfig) -> PlanningScenario:
    vehicle = load_vehicle(ROOT / cfg.vehicle_file)
    return PlanningScenario(
        road=load_road(ROOT / cfg.map_file),
        path_config=load_planning_config(ROOT / cfg.planning_file).path,
        vehicle_width_m=vehicle.chassis.width_m,
        vehicle_length_m=vehicle.chassis.length_m,
        start_station_m=cfg.start_station_m,
        start_offset_m=cfg.start_offset_m,
        goal_station_m=cfg.goal_station_m,
        goal_offset_m=cfg.goal_offset_m,
        obstacles=tuple(
            RoadObstacle(o.station_m, o.offset_m, o.length_m, o.width_m, 0.0, i)
            for i, o in enumerate(cfg.obstacles)
        ),
        host_speed_mps=cfg.host_speed_mps,
    )


Planner = Callable[[PlanningScenario, int], PlannedPath]


def make_planners(cfg: Test1StudyConfig) -> dict[str, Planner]:
    eb = ElasticBandPlanner(cfg.elastic_band)
    hp = HarmonicPotentialPlanner(cfg.harmonic_potential)
    rrt = RrtPlanner(cfg.rrt)
    return {
        "qp": lambda sc, seed: plan_path_qp(sc),
        "elastic_band": eb.plan,
        "harmonic_potential": hp.plan,
        "rrt": rrt.plan,
    }


# ------------------------------------------------------------------------------------------
# Measurement
# ------------------------------------------------------------------------------------------
def timed(fn: Callable[..., T], *args: Any) -> tuple[T, float]:
    gc.collect()
    gc.disable()
    try:
        t0 = time.perf_counter()
        out = fn(*args)
        dt = time.perf_counter() - t0
    finally:
        gc.enable()
    return out, dt


def _time_stats_ms(times_s: list[float]) -> dict[str, float]:
    t = np.asarray(times_s) * 1e3
    return {
        "mean_ms": float(np.mean(t)),
        "median_ms": float(np.median(t)),
        "p95_ms": float(np.percentile(t, 95)),
        "min_ms": float(np.min(t)),
        "max_ms": float(np.max(t)),
    }


def _evaluate(sc: PlanningScenario, path: PlannedPath, step: float) -> PathMetrics | None:
    if path.station_m.size < 4:
        return None
    return evaluate_path(sc, path, step_m=step)


def run_study(cfg: Test1StudyConfig, runs: int, log: Callable[[str], None]) -> dict[str, Any]:
    sc = build_scenario(cfg)
    planners = make_planners(cfg)
    seeds = [cfg.base_seed + k for k in range(runs)]
    for plan in planners.values():  # warm-up (imports, caches), not timed
        plan(sc, cfg.base_seed + runs)
    load_before = os.getloadavg()
    times: dict[str, list[float]] = {m: [] for m in METHODS}
    paths: dict[str, list[PlannedPath]] = {m: [] for m in METHODS}
    for k, seed in enumerate(seeds):
        order = METHODS[k % len(METHODS) :] + METHODS[: k % len(METHODS)]
        for name in order:
            path, dt = timed(planners[name], sc, seed)
            times[name].append(dt)
            paths[name].append(path)
        if (k + 1) % 10 == 0:
            log(f"  run {k + 1}/{runs}")
    # the product's steady state: one PathPlanner (OSQP workspace) reused for every call
    reused = PathPlanner(
        sc.road,
        dataclasses.replace(sc.path_config, horizon_m=sc.length_m),
        vehicle_width_m=sc.vehicle_width_m,
        vehicle_length_m=sc.vehicle_length_m,
    )
    plan_path_qp(sc, reused)
    times_reused = [timed(plan_path_qp, sc, reused)[1] for _ in seeds]
    load_after = os.getloadavg()
    metrics = {m: [_evaluate(sc, p, cfg.curvature_step_m) for p in paths[m]] for m in METHODS}
    lane = np.linspace(sc.start_station_m, sc.goal_station_m, 401)
    lane_path = PlannedPath("lane_centre", lane, np.full(lane.size, sc.goal_offset_m), True, "")
    lane_metrics = evaluate_path(sc, lane_path, step_m=cfg.curvature_step_m)
    summary = {m: summarise(m, times[m], paths[m], metrics[m]) for m in METHODS}
    phases = phase_times(cfg, sc, repeats=min(runs, 10))
    summary_reused = {"time": _time_stats_ms(times_reused), "times_s": times_reused}
    return {
        "scenario": sc,
        "paths": paths,
        "metrics": metrics,
        "times": times,
        "summary": summary,
        "qp_reused": summary_reused,
        "lane_centre": lane_metrics,
        "load_average": {"before": list(load_before), "after": list(load_after)},
        "phases": phases,
    }


def phase_times(cfg: Test1StudyConfig, sc: PlanningScenario, repeats: int) -> dict[str, float]:
    """Median time of the map / potential construction alone (the rest is the search)."""
    fs = FreeSpace.from_scenario(sc)
    hp = cfg.harmonic_potential

    def harmonic_field() -> Any:
        grid = rasterise(
            fs, sc.start_station_m, sc.goal_station_m, hp.cell_station_m, hp.cell_offset_m
        )
        return solve_field(grid, sc.start_offset_m, hp.longitudinal_stretch)

    eb = [timed(build_hazard_map, sc, fs, cfg.elastic_band)[1] for _ in range(repeats)]
    hf = [timed(harmonic_field)[1] for _ in range(repeats)]
    return {
        "elastic_band_hazard_map_ms": float(np.median(eb) * 1e3),
        "harmonic_map_and_laplace_solve_ms": float(np.median(hf) * 1e3),
    }


def summarise(
    name: str, times: list[float], paths: list[PlannedPath], metrics: list[PathMetrics | None]
) -> dict[str, Any]:
    ok = [m for m in metrics if m is not None and m.success]
    failures = [
        (p.status if m is None else m.reason)
        for p, m in zip(paths, metrics, strict=True)
        if m is None or not m.success
    ]
    first = paths[0]
    deterministic = all(
        p.station_m.shape == first.station_m.shape
        and np.array_equal(p.station_m, first.station_m)
        and np.array_equal(p.offset_m, first.offset_m)
        for p in paths
    )
    out: dict[str, Any] = {
        "label": LABELS[name],
        "runs": len(paths),
        "successes": len(ok),
        "success_rate": len(ok) / len(paths),
        "failures": sorted(set(failures)),
        "deterministic": deterministic,
        "time": _time_stats_ms(times),
        "times_s": times,
        "iterations_median": float(np.median([p.iterations for p in paths])),
        "iterations_max": int(max(p.iterations for p in paths)),
    }
    if not ok:
        return out
    adk = np.concatenate([np.abs(m.curvature_rate_1pm2) for m in ok])
    kmax = np.array([m.max_abs_curvature_1pm for m in ok])
    length = np.array([m.length_m for m in ok])
    clear = np.array([m.min_obstacle_clearance_m for m in ok])
    out.update(
        {
            "max_abs_curvature_1pm": {"median": float(np.median(kmax)), "max": float(kmax.max())},
            "abs_curvature_rate_1pm2": {
                "mean": float(np.mean(adk)),
                "median": float(np.median(adk)),
                "p95": float(np.percentile(adk, 95)),
                "max": float(np.max(adk)),
            },
            "length_m": {
                "median": float(np.median(length)),
                "min": float(length.min()),
                "max": float(length.max()),
            },
            "min_obstacle_clearance_m": {
                "min": float(clear.min()),
                "median": float(np.median(clear)),
            },
            "max_corridor_violation_m": float(max(m.corridor_violation_m for m in ok)),
        }
    )
    return out


def run_sensitivity(cfg: Test1StudyConfig, log: Callable[[str], None]) -> list[dict[str, Any]]:
    sc = build_scenario(cfg)
    sens = cfg.sensitivity
    rows: list[dict[str, Any]] = []

    def record(method: str, parameter: str, value: float, plan: Planner, seeds: list[int]):
        ok, times, kmax, dk = 0, [], [], []
        reasons: set[str] = set()
        for seed in seeds:
            path, dt = timed(plan, sc, seed)
            times.append(dt)
            m = _evaluate(sc, path, cfg.curvature_step_m)
            if m is not None and m.success:
                ok += 1
                kmax.append(m.max_abs_curvature_1pm)
                dk.append(m.mean_abs_curvature_rate_1pm2)
            else:
                reasons.add(path.status if m is None else m.reason)
        rows.append(
            {
                "method": method,
                "parameter": parameter,
                "value": value,
                "runs": len(seeds),
                "success_rate": ok / len(seeds),
                "median_time_ms": float(np.median(times) * 1e3),
                "max_abs_curvature_1pm": float(np.median(kmax)) if kmax else None,
                "mean_abs_curvature_rate_1pm2": float(np.median(dk)) if dk else None,
                "failures": sorted(reasons),
            }
        )

    for a in sens.harmonic_longitudinal_stretch:
        hp = HarmonicPotentialPlanner(
            dataclasses.replace(cfg.harmonic_potential, longitudinal_stretch=a)
        )
        record("harmonic_potential", "longitudinal_stretch", a, hp.plan, [0])
    for k in sens.elastic_band_obstacle_gain:
        eb = ElasticBandPlanner(dataclasses.replace(cfg.elastic_band, obstacle_gain=k))
        record("elastic_band", "obstacle_gain", k, eb.plan, [0])
    for rho in sens.elastic_band_obstacle_influence_m:
        eb = ElasticBandPlanner(dataclasses.replace(cfg.elastic_band, obstacle_influence_m=rho))
        record("elastic_band", "obstacle_influence_m", rho, eb.plan, [0])
    rrt_seeds = [cfg.base_seed + k for k in range(sens.rrt_runs)]
    for kappa in sens.rrt_max_curvature_1pm:
        rp = RrtPlanner(dataclasses.replace(cfg.rrt, max_curvature_1pm=kappa))
        record("rrt", "max_curvature_1pm", kappa, rp.plan, rrt_seeds)
    base_w = sc.path_config.weights
    for f in sens.qp_curvature_weight_factor:
        w = dataclasses.replace(base_w, curvature=base_w.curvature * f)
        sc_f = dataclasses.replace(sc, path_config=dataclasses.replace(sc.path_config, weights=w))
        rows_before = len(rows)
        record("qp", "curvature_weight_factor", f, lambda _sc, _seed, s=sc_f: plan_path_qp(s), [0])
        rows[rows_before]["note"] = f"lambda_3 = {w.curvature:g}"
    log(f"  sensitivity: {len(rows)} settings")
    return rows


# ------------------------------------------------------------------------------------------
# Verdicts on the paper's claims
# ------------------------------------------------------------------------------------------
def assess_claims(res: dict[str, Any], sensitivity: list[dict[str, Any]]) -> list[dict[str, str]]:
    S = res["summary"]
    mean = {m: S[m]["time"]["mean_ms"] for m in METHODS}
    med = {m: S[m]["time"]["median_ms"] for m in METHODS}
    claims = []

    def add(claim: str, measured: str, verdict: str) -> None:
        claims.append({"claim": claim, "measured": measured, "verdict": verdict})

    fastest = min(METHODS, key=lambda m: mean[m])
    qp_ok = mean["qp"] < 10.0
    add(
        "The path QP is the fastest method, average below 10 ms",
        f"QP mean {mean['qp']:.2f} ms (median {med['qp']:.2f} ms); fastest by mean: "
        f"{LABELS[fastest]} ({mean[fastest]:.2f} ms)",
        "holds" if qp_ok and fastest == "qp" else ("partly" if qp_ok else "does not hold"),
    )
    h = mean["harmonic_potential"] / 1e3
    add(
        "Harmonic potential takes about 0.6 s on average",
        f"mean {h * 1e3:.1f} ms (median {med['harmonic_potential']:.1f} ms), "
        f"{0.6 / h:.0f}x below the paper's 0.6 s",
        "holds" if 0.3 <= h <= 1.2 else "does not hold",
    )
    e = mean["elastic_band"] / 1e3
    add(
        "Elastic band takes more than 1 s on average",
        f"mean {e * 1e3:.1f} ms (median {med['elastic_band']:.1f} ms)",
        "holds" if e > 1.0 else "does not hold",
    )
    r = S["rrt"]["time"]
    spread = r["max_ms"] / max(r["min_ms"], 1e-9)
    inside = r["min_ms"] >= 10.0 and r["max_ms"] <= 2000.0
    add(
        "RRT time varies widely, from 10 ms to 2 s",
        f"{r['min_ms']:.1f} to {r['max_ms']:.1f} ms (median {r['median_ms']:.1f} ms, "
        f"max/min {spread:.0f}x)",
        "holds"
        if inside and spread >= 10.0
        else ("partly" if spread >= 10.0 or inside else "does not hold"),
    )
    order = sorted(("qp", "harmonic_potential", "elastic_band"), key=lambda m: mean[m])
    add(
        "Ordering of average cost: QP < harmonic potential < elastic band",
        " < ".join(f"{LABELS[m]} {mean[m]:.1f} ms" for m in order),
        "holds" if order == ["qp", "harmonic_potential", "elastic_band"] else "does not hold",
    )
    ok = [m for m in METHODS if S[m]["successes"]]
    kmax = {m: S[m]["max_abs_curvature_1pm"]["median"] for m in ok}
    dk = {m: S[m]["abs_curvature_rate_1pm2"]["mean"] for m in ok}
    rank_k = sorted(ok, key=lambda m: kmax[m])
    rank_dk = sorted(ok, key=lambda m: dk[m])
    lane_k = res["lane_centre"].max_abs_curvature_1pm
    if "qp" in ok:
        qp_first = kmax["qp"] <= 1.1 * min(kmax.values())
        add(
            "The QP path is smooth, with a natural shape",
            f"max abs(κ) {kmax['qp']:.4f} 1/m (lane centre without obstacle {lane_k:.4f}); "
            f"rank by max abs(κ) {rank_k.index('qp') + 1}/{len(ok)}, by mean abs(dκ/ds) "
            f"{rank_dk.index('qp') + 1}/{len(ok)} ({dk['qp']:.2e} 1/m^2; lowest "
            f"{LABELS[rank_dk[0]]} {dk[rank_dk[0]]:.2e})",
            "holds" if qp_first and rank_dk.index("qp") <= 1 else "partly",
        )
    if "harmonic_potential" in ok:
        add(
            "The harmonic potential has the lowest curvature change abs(dκ/ds)",
            "by mean abs(dκ/ds): " + ", ".join(f"{LABELS[m]} {dk[m]:.2e}" for m in rank_dk),
            "holds" if rank_dk[0] == "harmonic_potential" else "does not hold",
        )
    fails = {
        m: sum(1 for row in sensitivity if row["method"] == m and row["success_rate"] < 1.0)
        for m in METHODS
    }
    totals = {m: sum(1 for row in sensitivity if row["method"] == m) for m in METHODS}
    if sensitivity:
        pot_fail = fails["elastic_band"] + fails["harmonic_potential"]
        add(
            "Potential methods are sensitive to their parameters and can fail; the QP is not",
            ", ".join(f"{LABELS[m]}: {fails[m]}/{totals[m]} settings fail" for m in METHODS),
            "holds" if pot_fail > 0 and fails["qp"] == 0 else "does not hold",
        )
    return claims


# ------------------------------------------------------------------------------------------
# Figures
# ------------------------------------------------------------------------------------------
def _road_lines(sc: PlanningScenario, s: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, str]]:
    road = sc.road
    lanes = road.lanes
    out = []
    for k in range(lanes.count + 1):
        L = lanes.right_edge_offset_m + k * lanes.width_m
        x, y = road.to_world(s, np.full(s.size, L))
        out.append((x, y, "edge" if k in (0, lanes.count) else "lane"))
    return out


def _obstacle_polygons(sc: PlanningScenario) -> list[np.ndarray]:
    from tools.baselines.common import footprint_corners

    road = sc.road
    polys = []
    for ob in sc.obstacles:
        x, y = road.to_world(ob.station_m, ob.offset_m)
        polys.append(
            footprint_corners(
                np.array([x]),
                np.array([y]),
                np.array([road.heading(ob.station_m)]),
                ob.length_m,
                ob.width_m,
            )[0]
        )
    return polys


def plot_figures(res: dict[str, Any], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    sc: PlanningScenario = res["scenario"]
    metrics = res["metrics"]
    S = res["summary"]
    files = []
    s_road = np.linspace(sc.start_station_m - 5.0, sc.goal_station_m + 5.0, 600)

    def first_ok(m: str) -> PathMetrics | None:
        return next((x for x in metrics[m] if x is not None and x.success), None)

    # ---- Figure 7(a): paths on the road ---------------------------------------------------
    fig, axes = plt.subplots(3, 1, figsize=(11, 9.5), gridspec_kw={"height_ratios": [0.8, 1.2, 1]})
    zoom_s = (
        (sc.obstacles[0].station_m - 45.0, sc.obstacles[0].station_m + 45.0)
        if (sc.obstacles)
        else (sc.start_station_m, sc.goal_station_m)
    )
    for ax, zoom in ((axes[0], False), (axes[1], True)):
        for x, y, kind in _road_lines(sc, s_road):
            ax.plot(x, y, "k-" if kind == "edge" else "k--", lw=1.2 if kind == "edge" else 0.8)
        for poly in _obstacle_polygons(sc):
            ax.add_patch(Polygon(poly, closed=True, fc="0.4", ec="k", label="obstacle"))
        for m in METHODS:
            if m == "rrt":
                for k, mm in enumerate(metrics[m]):
                    if mm is not None and mm.success and k > 0:
                        ax.plot(mm.x_m, mm.y_m, color=COLOURS[m], lw=0.4, alpha=0.25)
            mm = first_ok(m)
            if mm is not None:
                label = LABELS[m] + (" (run 1 bold, others thin)" if m == "rrt" else "")
                ax.plot(mm.x_m, mm.y_m, color=COLOURS[m], lw=1.6, label=label)
        xs, ys = sc.road.to_world(sc.start_station_m, sc.start_offset_m)
        xg, yg = sc.road.to_world(sc.goal_station_m, sc.goal_offset_m)
        ax.plot([xs], [ys], "ko", ms=5)
        ax.plot([xg], [yg], "k*", ms=10)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        if zoom:
            sz = np.linspace(*zoom_s, 50)
            xz, yz = sc.road.to_world(sz, np.zeros(sz.size))
            ax.set_xlim(float(np.min(xz)) - 2.0, float(np.max(xz)) + 2.0)
            ax.set_ylim(float(np.min(yz)) - 6.0, float(np.max(yz)) + 6.0)
            ax.set_title(f"zoom: stations {zoom_s[0]:.0f}-{zoom_s[1]:.0f} m (equal axes)")
        else:
            ax.set_title("Figure 7(a): paths on the road (x-y, equal axes)")
            handles, labels = ax.get_legend_handles_labels()
            uniq = dict(zip(labels, handles, strict=True))
            ax.legend(uniq.values(), uniq.keys(), loc="upper left", fontsize=8)
    ax = axes[2]
    st = np.linspace(sc.start_station_m, sc.goal_station_m, 2001)
    lo, hi = sc.corridor(st)
    lanes = sc.road.lanes
    ax.fill_between(st, lo, hi, color="0.92", label="QP corridor (half width + margins)")
    for k in range(lanes.count + 1):
        L = lanes.right_edge_offset_m + k * lanes.width_m
        ax.axhline(L, color="k", ls="-" if k in (0, lanes.count) else "--", lw=0.8)
    for ob in sc.obstacles:
        ax.add_patch(
            Polygon(
                np.array(
                    [
                        [ob.station_m - 0.5 * ob.length_m, ob.offset_m - 0.5 * ob.width_m],
                        [ob.station_m + 0.5 * ob.length_m, ob.offset_m - 0.5 * ob.width_m],
                        [ob.station_m + 0.5 * ob.length_m, ob.offset_m + 0.5 * ob.width_m],
                        [ob.station_m - 0.5 * ob.length_m, ob.offset_m + 0.5 * ob.width_m],
                    ]
                ),
                fc="0.4",
                ec="k",
            )
        )
    for m in METHODS:
        if m == "rrt":
            for k, mm in enumerate(metrics[m]):
                if mm is not None and mm.success and k > 0:
                    ax.plot(mm.station_m, mm.offset_m, color=COLOURS[m], lw=0.4, alpha=0.25)
        mm = first_ok(m)
        if mm is not None:
            ax.plot(mm.station_m, mm.offset_m, color=COLOURS[m], lw=1.6, label=LABELS[m])
    ax.set_xlabel("station s [m]")
    ax.set_ylabel("offset L [m] (left +)")
    ax.set_title("the same paths in road coordinates")
    ax.legend(loc="lower left", fontsize=8, ncol=3)
    fig.tight_layout()
    files.append("fig7a_paths.png")
    fig.savefig(out / files[-1], dpi=100)
    plt.close(fig)

    # ---- Figure 7(b): curvature change per distance ------------------------------------------
    floor = 1e-8
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    data, names = [], []
    for m in METHODS:
        ok = [x for x in metrics[m] if x is not None and x.success]
        if ok:
            data.append(
                np.maximum(np.concatenate([np.abs(x.curvature_rate_1pm2) for x in ok]), floor)
            )
            names.append(LABELS[m].replace(" [", "\n["))
    ax.boxplot(data, tick_labels=names, whis=(5, 95), sym=".", flierprops={"ms": 2})
    ax.set_yscale("log")
    ax.set_ylabel("|dκ/ds| [1/m²] (log; floored at 1e-8)")
    ax.set_title("Figure 7(b): curvature change along the path (resampled every ≤0.5 m)")
    ax.set_xlabel("box: quartiles and median; whiskers: 5th-95th percentile; dots: beyond")
    ax.grid(True, which="both", axis="y", alpha=0.3)
    fig.tight_layout()
    files.append("fig7b_curvature_rate.png")
    fig.savefig(out / files[-1], dpi=100)
    plt.close(fig)

    # ---- Figure 7(c): computation time ------------------------------------------------------
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    data = [np.asarray(S[m]["times_s"]) * 1e3 for m in METHODS]
    data.append(np.asarray(res["qp_reused"]["times_s"]) * 1e3)
    names = [LABELS[m].replace(" [", "\n[") for m in METHODS] + ["Path QP\n(workspace reused)"]
    ax.boxplot(data, tick_labels=names, whis=(0, 100))
    ax.set_yscale("log")
    ax.set_ylabel("wall time per planning call [ms] (log)")
    ax.set_title(f"Figure 7(c): computation time, {len(S['qp']['times_s'])} runs each")
    ax.set_xlabel("box: quartiles and median; whiskers: min-max")
    ax.grid(True, which="both", axis="y", alpha=0.3)
    fig.tight_layout()
    files.append("fig7c_computation_time.png")
    fig.savefig(out / files[-1], dpi=100)
    plt.close(fig)

    # ---- curvature along the path -----------------------------------------------------------
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    lane = res["lane_centre"]
    ax[0].plot(lane.arc_m, lane.curvature_1pm, "k:", lw=1, label="lane centre (no obstacle)")
    for m in METHODS:
        mm = first_ok(m)
        if mm is not None:
            ax[0].plot(mm.arc_m, mm.curvature_1pm, color=COLOURS[m], lw=1.1, label=LABELS[m])
            ax[1].semilogy(
                mm.arc_m,
                np.maximum(np.abs(mm.curvature_rate_1pm2), floor),
                color=COLOURS[m],
                lw=0.8,
            )
    ax[0].set_ylabel("κ [1/m]")
    ax[0].legend(fontsize=8)
    ax[0].set_title("curvature along each path (RRT: run 1)")
    ax[1].set_ylabel("|dκ/ds| [1/m²]")
    ax[1].set_xlabel("arc length [m]")
    fig.tight_layout()
    files.append("fig_curvature.png")
    fig.savefig(out / files[-1], dpi=100)
    plt.close(fig)
    return files


# ------------------------------------------------------------------------------------------
# Reports
# ------------------------------------------------------------------------------------------
def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return [_jsonable(v) for v in x.tolist()]
    if isinstance(x, np.floating | float):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _environment() -> dict[str, Any]:
    import osqp
    import scipy

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "osqp": getattr(osqp, "__version__", "?"),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
    }


def build_json(
    cfg: Test1StudyConfig,
    res: dict[str, Any],
    sensitivity: list[dict[str, Any]],
    claims: list[dict[str, str]],
    files: list[str],
) -> dict[str, Any]:
    sc: PlanningScenario = res["scenario"]
    lane = res["lane_centre"]
    return _jsonable(
        {
            "study": "paper Test 1 (sec. 5.1, Figure 7): path planners compared",
            "scenario": {
                "map": cfg.map_file,
                "start": [sc.start_station_m, sc.start_offset_m],
                "goal": [sc.goal_station_m, sc.goal_offset_m],
                "obstacles": [dataclasses.asdict(o) for o in cfg.obstacles],
                "vehicle_width_m": sc.vehicle_width_m,
                "vehicle_length_m": sc.vehicle_length_m,
                "corridor_margins_m": {
                    "edge": sc.path_config.edge_margin_m,
                    "obstacle_lateral": sc.path_config.obstacle_lateral_margin_m,
                    "obstacle_longitudinal": sc.path_config.obstacle_longitudinal_margin_m,
                },
                "lane_centre_max_abs_curvature_1pm": lane.max_abs_curvature_1pm,
            },
            "environment": _environment() | {"load_average": res["load_average"]},
            "parameters": dataclasses.asdict(cfg),
            "path_qp_config": dataclasses.asdict(sc.path_config),
            "phase_times_ms": res["phases"],
            "methods": res["summary"],
            "qp_reused_workspace": res["qp_reused"],
            "sensitivity": sensitivity,
            "claims": claims,
            "figures": files,
        }
    )


def _fmt(v: float | None, spec: str) -> str:
    return "-" if v is None or not math.isfinite(v) else format(v, spec)


def build_markdown(
    cfg: Test1StudyConfig,
    res: dict[str, Any],
    sensitivity: list[dict[str, Any]],
    claims: list[dict[str, str]],
    files: list[str],
) -> str:
    S = res["summary"]
    sc: PlanningScenario = res["scenario"]
    runs = S["qp"]["runs"]
    env = _environment()
    la = res["load_average"]
    lines = [
        "# Test 1: comparative study of path planners (paper sec. 5.1, Figure 7)",
        "",
        "Generated by `python -m tools.study_test1` (do not edit by hand; parameters in "
        "`parameters.yaml`).",
        "",
        f"Scenario: `{cfg.map_file}` (cubic centreline, {sc.road.lanes.count} lanes of "
        f"{sc.road.lanes.width_m:g} m); start (s, L) = ({sc.start_station_m:g}, "
        f"{sc.start_offset_m:g}) m, goal ({sc.goal_station_m:g}, {sc.goal_offset_m:g}) m, "
        + "; ".join(
            f"static obstacle {o.length_m:g} x {o.width_m:g} m at ({o.station_m:g}, "
            f"{o.offset_m:g}) m"
            for o in cfg.obstacles
        )
        + f". Vehicle {sc.vehicle_length_m:g} x {sc.vehicle_width_m:g} m. Every method must keep "
        "the vehicle's reference point inside the path QP's corridor (road edges - half width - "
        f"{sc.path_config.edge_margin_m:g} m; obstacle side + half width + "
        f"{sc.path_config.obstacle_lateral_margin_m:g} m over the stations where the vehicles "
        f"overlap longitudinally, +{sc.path_config.obstacle_longitudinal_margin_m:g} m), and "
        "its 5 x 1.85 m box must not touch the obstacle or leave the road.",
        "",
        f"Machine: {env['cpu_count']} cores shared with other work, Python {env['python']}, "
        f"numpy {env['numpy']}, scipy {env['scipy']}, osqp {env['osqp']}; load average "
        f"{la['before'][0]:.2f} before / {la['after'][0]:.2f} after the timed runs. Times are "
        "noisy: read the medians.",
        "",
        f"## Results ({runs} runs per method)",
        "",
        "| method | success | time mean / median / p95 [ms] | max abs(κ) [1/m] | "
        "abs(dκ/ds) mean / p95 [1/m²] | length [m] | min clearance to obstacle [m] |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in METHODS:
        r = S[m]
        t = r["time"]
        if r["successes"]:
            k = r["max_abs_curvature_1pm"]
            d = r["abs_curvature_rate_1pm2"]
            ln = r["length_m"]
            c = r["min_obstacle_clearance_m"]
            var = not r["deterministic"]
            kcol = f"{k['median']:.4f}" + (f" (worst {k['max']:.4f})" if var else "")
            lcol = f"{ln['median']:.2f}" + (f" ({ln['min']:.2f}-{ln['max']:.2f})" if var else "")
            ccol = f"{c['min']:.2f}" + (f" (median {c['median']:.2f})" if var else "")
            dcol = f"{d['mean']:.2e} / {d['p95']:.2e}"
        else:
            kcol = lcol = ccol = dcol = "-"
        lines.append(
            f"| {LABELS[m]} | {r['successes']}/{r['runs']} | {t['mean_ms']:.2f} / "
            f"{t['median_ms']:.2f} / {t['p95_ms']:.2f} | {kcol} | {dcol} | {lcol} | {ccol} |"
        )
    rt = res["qp_reused"]["time"]
    lines += [
        f"| {LABELS['qp_reused']} (timing only, same path) | - | {rt['mean_ms']:.2f} / "
        f"{rt['median_ms']:.2f} / {rt['p95_ms']:.2f} | | | | |",
        "",
        f"Lane centre without any obstacle: max abs(κ) "
        f"{res['lane_centre'].max_abs_curvature_1pm:.4f} 1/m (the road's own curvature). RRT "
        "columns: median over runs (worst case or range in brackets), abs(dκ/ds) pooled "
        "over all points of all successful runs; the other methods are deterministic (every run "
        "gives the identical path"
        + ("" if all(S[m]["deterministic"] for m in METHODS if m != "rrt") else ": NOT the case!")
        + "). Clearance: smallest distance between the vehicle box along the path and the "
        "obstacle box.",
        "",
    ]
    fails = [m for m in METHODS if S[m]["failures"]]
    for m in fails:
        lines.append(f"Failures of {LABELS[m]}: " + "; ".join(S[m]["failures"]))
    if fails:
        lines.append("")
    lines += notes(res) + [
        "![Figure 7(a)](fig7a_paths.png)",
        "",
        "![Figure 7(b)](fig7b_curvature_rate.png) ![Figure 7(c)](fig7c_computation_time.png)",
        "",
        "![curvature](fig_curvature.png)",
        "",
        "## The paper's claims with these numbers",
        "",
        "| claim (paper sec. 5.1) | measured here | verdict |",
        "|---|---|---|",
    ]
    for c in claims:
        lines.append(f"| {c['claim']} | {c['measured']} | **{c['verdict']}** |")
    lines += ["", closing_statement(res, claims), ""]
    if sensitivity:
        lines += [
            "## Parameter sensitivity (one parameter at a time, the others at their defaults)",
            "",
            "| method | parameter | value | success | median time [ms] | max abs(κ) | "
            "mean abs(dκ/ds) | failure |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for row in sensitivity:
            lines.append(
                f"| {LABELS[row['method']]} | {row['parameter']} | {row['value']:g}"
                f"{' (' + row['note'] + ')' if row.get('note') else ''} | "
                f"{row['success_rate'] * row['runs']:.0f}/{row['runs']} | "
                f"{row['median_time_ms']:.1f} | {_fmt(row['max_abs_curvature_1pm'], '.4f')} | "
                f"{_fmt(row['mean_abs_curvature_rate_1pm2'], '.2e')} | "
                f"{'; '.join(row['failures']) or '-'} |"
            )
        lines.append("")
    lines += [
        "## Methods and parameters",
        "",
        "- Path QP: the product's `ecu.planning.path.PathPlanner` with "
        "`ecu/calib/data/ecu/planning.yaml` "
        f"(n = {sc.path_config.n_intervals} intervals over the {sc.length_m:g} m to the goal), "
        "start pinned with the road's heading, goal pinned through the last bounds. Timed cold: "
        "a new planner and OSQP setup in every call; the reused-workspace row is the ECU's "
        "steady state (OSQP matrices updated in place, warm-started from the previous, here "
        "identical, solution).",
        f"- Elastic band (`tools/baselines/elastic_band.py`): {_params(cfg.elastic_band)}.",
        f"- Harmonic potential (`tools/baselines/harmonic_potential.py`): "
        f"{_params(cfg.harmonic_potential)}.",
        f"- RRT (`tools/baselines/rrt.py`): {_params(cfg.rrt)}; seeds {cfg.base_seed}.."
        f"{cfg.base_seed + runs - 1}.",
        "",
        "The three references are not at hand: the baselines are the textbook methods with the "
        "adaptations the paper names; each module's docstring says what the paper's "
        '"improved" variants may contain that they lack. Timing: one complete planning call '
        "(scenario to final path, including map and potential construction), one untimed "
        "warm-up per method, garbage collector off during the call, methods interleaved within "
        "each run.",
    ]
    return "\n".join(lines) + "\n"


def notes(res: dict[str, Any]) -> list[str]:
    """Data-driven remarks: where each path's curvature peaks, map-construction share."""
    S, ph = res["summary"], res["phases"]
    out = []
    for m in METHODS:
        mm = next((x for x in res["metrics"][m] if x is not None and x.success), None)
        if mm is None:
            continue
        i = int(np.argmax(np.abs(mm.curvature_1pm)))
        j = int(np.argmax(np.abs(mm.curvature_rate_1pm2)))
        out.append(
            f"- {LABELS[m]}: peak abs(κ) {abs(mm.curvature_1pm[i]):.4f} 1/m at arc "
            f"{mm.arc_m[i]:.1f} m (station {mm.station_m[i]:.1f} m), peak abs(dκ/ds) "
            f"{abs(mm.curvature_rate_1pm2[j]):.2e} 1/m² at arc {mm.arc_m[j]:.1f} m; offset "
            f"from {np.min(mm.offset_m):.2f} to {np.max(mm.offset_m):.2f} m."
        )
    eb = S["elastic_band"]["time"]["median_ms"]
    hp = S["harmonic_potential"]["time"]["median_ms"]
    out.append(
        "- Map construction alone (median): elastic-band hazard map (raster, two distance "
        f"transforms, bicubic fit) {ph['elastic_band_hazard_map_ms']:.1f} ms of {eb:.1f} ms; "
        "harmonic raster + Laplace assembly and solve "
        f"{ph['harmonic_map_and_laplace_solve_ms']:.1f} ms of {hp:.1f} ms."
    )
    return ["Notes (first successful run of each method):", "", *out, ""]


def _params(cfg: Any) -> str:
    return ", ".join(f"{k} = {v}" for k, v in dataclasses.asdict(cfg).items())


def closing_statement(res: dict[str, Any], claims: list[dict[str, str]]) -> str:
    S = res["summary"]
    held = [c["claim"] for c in claims if c["verdict"] == "holds"]
    not_held = [c["claim"] for c in claims if c["verdict"] != "holds"]
    mean = {m: S[m]["time"]["mean_ms"] for m in METHODS}
    ratio = {m: mean[m] / mean["qp"] for m in METHODS}
    text = [
        "**Closing statement.** With our implementations on this machine, "
        f"{len(held)} of {len(claims)} claims hold as stated. "
        + (("Held: " + "; ".join(held) + ". ") if held else "")
        + (("Not (or only partly) held: " + "; ".join(not_held) + ". ") if not_held else ""),
        "Relative to the cold QP call, the mean cost is "
        + ", ".join(f"{LABELS[m]} {ratio[m]:.1f}x" for m in METHODS if m != "qp")
        + ". The paper does not say how its baselines were implemented (language, grid sizes, "
        "iteration counts); ours are vectorised numpy/scipy (sparse direct Laplace solve, "
        "banded Newton, batched RRT sampling), so their absolute times are not comparable with "
        "the paper's 0.6 s and > 1 s; only the comparison with the QP on the same machine is.",
    ]
    return " ".join(text)


# ------------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="output directory")
    ap.add_argument("--runs", type=int, default=None, help="runs per method (default 50)")
    ap.add_argument("--config", type=Path, default=None, help="YAML with key study_test1")
    ap.add_argument("--no-sensitivity", action="store_true", help="skip the parameter scans")
    args = ap.parse_args(argv)
    cfg = load_study_config(args.config)
    runs = cfg.runs if args.runs is None else args.runs
    if runs < 1:
        ap.error("--runs must be >= 1")
    if args.runs is not None:
        cfg = dataclasses.replace(cfg, runs=runs)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    log(f"Test 1: {runs} runs x {len(METHODS)} methods")
    res = run_study(cfg, runs, log)
    sensitivity = [] if args.no_sensitivity else run_sensitivity(cfg, log)
    claims = assess_claims(res, sensitivity)
    files = plot_figures(res, out)
    doc = build_json(cfg, res, sensitivity, claims, files)
    (out / "results.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    (out / "results.md").write_text(
        build_markdown(cfg, res, sensitivity, claims, files), encoding="utf-8"
    )
    params = {"study_test1": _jsonable(dataclasses.asdict(cfg))}
    (out / "parameters.yaml").write_text(
        "# Effective parameters of this study run (python -m tools.study_test1 --config <this>)\n"
        + yaml.safe_dump(params, sort_keys=False),
        encoding="utf-8",
    )
    summary = {
        m: {
            "success": f"{res['summary'][m]['successes']}/{runs}",
            **{k: round(v, 3) for k, v in res["summary"][m]["time"].items()},
        }
        for m in METHODS
    }
    print(json.dumps(summary, indent=1))
    for c in claims:
        print(f"- {c['verdict']:>13}: {c['claim']} ({c['measured']})")
    log(f"wrote {', '.join(files)}, results.json, results.md, parameters.yaml to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
