"""Per-cycle timing of the control layer along a lane-change run (Np = 50).

Closed loop on the 5-DOF model (RK4 at 1 ms, outside the timed region): a series of 3.5 m
lane changes left and right at 20 m/s. Timed per cycle (``time.perf_counter_ns``):

* ``reference``: plan -> Np-step references (ReferenceGenerator.generate)
* ``linearisation``: the 5-DOF model's Jacobians + Rosenbrock discretisation at all Np points
* ``condensing``: the prediction matrices (eq. 47)
* ``qp``: QP assembly + OSQP update (refactorisation) + solve, wall time;
  ``osqp_update`` / ``osqp_solve`` are OSQP's own figures
* ``step``: the whole ``Controller.step`` (reference, MPC, monitor, actuation)

The components are timed by thin wrappers around the functions the controller calls (about a
microsecond each). Prints a JSON document, then a text table, to stdout.

    .venv/bin/python benchmarks/bench_control.py [--cycles 1500] [--controller ltv_mpc]
"""

from __future__ import annotations

import os

# One BLAS thread: on a busy 2-core machine OpenBLAS's thread pool turns the small batched
# inversions of the linearisation into multi-millisecond outliers. The ECU process should
# run the same way (set before numpy is imported).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import ecu.control.linear_mpc as linear_mpc_module  # noqa: E402
import ecu.control.ltv_mpc as ltv_mpc_module  # noqa: E402
from ecu.calib.control_config import load_control_config  # noqa: E402
from ecu.calib.vehicle import load_vehicle  # noqa: E402
from ecu.control.condensed_mpc import CondensedMpcQp  # noqa: E402
from ecu.control.controller import Controller, ReferenceGenerator, VehicleState  # noqa: E402
from ecu.control.model import S, rk4_step, steady_state  # noqa: E402
from ecu.planning.plan import Plan, PlanKind  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_stats import median, percentile  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def lane_change_series(speed: float, length_m: float) -> Plan:
    """Alternating 3.5 m cosine lane changes (60 m long, 40 m straight between them)."""
    xs = np.arange(0.0, length_m, 1.0)
    period = 200.0
    phase = np.mod(xs - 40.0, period)
    up = np.clip(phase / 60.0, 0.0, 1.0)
    down = np.clip((phase - 100.0) / 60.0, 0.0, 1.0)
    ys = 1.75 * (1.0 - np.cos(np.pi * up)) - 1.75 * (1.0 - np.cos(np.pi * down))
    ys[xs < 40.0] = 0.0
    heading = np.arctan(np.gradient(ys, xs))
    return Plan(
        0.0,
        PlanKind.LANE_CHANGE,
        xs,
        ys,
        xs,
        ys,
        heading,
        np.gradient(heading, xs),
        np.full(xs.size, speed),
    )


class Timer:
    def __init__(self) -> None:
        self.samples: dict[str, list[float]] = {}
        self._cycle: dict[str, float] = {}

    def wrap(self, name: str, fn):
        def timed(*args, **kwargs):
            t0 = time.perf_counter_ns()
            try:
                return fn(*args, **kwargs)
            finally:
                self._cycle[name] = (
                    self._cycle.get(name, 0.0) + (time.perf_counter_ns() - t0) * 1e-9
                )

        return timed

    def add(self, name: str, seconds: float) -> None:
        self._cycle[name] = self._cycle.get(name, 0.0) + seconds

    def end_cycle(self) -> None:
        for k, v in self._cycle.items():
            self.samples.setdefault(k, []).append(v)
        self._cycle = {}


def stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values) * 1e3
    return {
        "median_ms": median(a),
        "p99_ms": percentile(a, 99),
        "max_ms": float(np.max(a)),
        "mean_ms": float(np.mean(a)),
        "n": int(a.size),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=1500)
    ap.add_argument("--controller", default="ltv_mpc", choices=["ltv_mpc", "linear_mpc_2dof"])
    ap.add_argument("--warmup", type=int, default=20, help="cycles excluded from the stats")
    args = ap.parse_args(argv)

    vehicle = load_vehicle(ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml")
    config = dataclasses.replace(
        load_control_config(ROOT / "ecu/calib/data/ecu/control.yaml"), controller=args.controller
    )
    timer = Timer()
    # thin timing wrappers around what the controller calls
    ltv_mpc_module.discretise = timer.wrap("linearisation", ltv_mpc_module.discretise)
    condensing = timer.wrap("condensing", ltv_mpc_module.condense)
    ltv_mpc_module.condense = linear_mpc_module.condense = condensing
    CondensedMpcQp.solve = timer.wrap("qp", CondensedMpcQp.solve)  # type: ignore[method-assign]
    ReferenceGenerator.generate = timer.wrap("reference", ReferenceGenerator.generate)

    ctrl = Controller(config, vehicle)
    speed = 20.0
    plan = lane_change_series(speed, speed * config.sample_time_s * args.cycles + 300.0)
    x, _ = steady_state(speed, ctrl.params)
    iters, sources, statuses, lat_err = [], [], [], []
    for k in range(args.cycles + args.warmup):
        st = VehicleState(
            x[S.X],
            x[S.Y],
            x[S.PSI],
            x[S.U],
            x[S.V],
            x[S.R],
            x[S.OMEGA_F],
            x[S.OMEGA_R],
            0.0,
            4,
            2000.0,
        )
        t0 = time.perf_counter_ns()
        out = ctrl.step(st, plan)
        step_s = (time.perf_counter_ns() - t0) * 1e-9
        timer.add("step", step_s)
        if out.mpc is not None:
            timer.add("osqp_update", out.mpc.qp.update_time_s)
            timer.add("osqp_solve", out.mpc.qp.solve_time_s)
        if k >= args.warmup:
            timer.end_cycle()
            iters.append(out.qp_iterations)
            sources.append(int(out.source))
            statuses.append(int(out.qp_status))
            lat_err.append(out.lateral_error_m)
        else:
            timer._cycle = {}
        w = np.array([out.steer_wheel_angle_rad, out.wheel_torque_nm])
        for _ in range(20):
            x = rk4_step(x, w, ctrl.params, 1e-3)

    order = ["reference", "linearisation", "condensing", "qp", "osqp_update", "osqp_solve", "step"]
    report = {
        "benchmark": "control_step",
        "controller": args.controller,
        "prediction_horizon": config.prediction_horizon,
        "control_horizon": config.control_horizon,
        "cycles": args.cycles,
        "python": sys.version.split()[0],
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "machine": platform.machine(),
        "timings": {k: stats(timer.samples[k]) for k in order if k in timer.samples},
        "qp_iterations": {
            "median": median(iters),
            "p99": percentile(iters, 99),
            "max": int(np.max(iters)),
        },
        "qp_solved_fraction": float(np.mean(np.asarray(statuses) == 1)),
        "mpc_source_fraction": float(np.mean(np.asarray(sources) == 0)),
        "max_abs_lateral_error_m": float(np.nanmax(np.abs(lat_err))),
        "goal": {"step_median_ms": 2.0, "step_p99_ms": 4.0},
    }
    print(json.dumps(report, indent=2))
    print()
    print(
        f"control step, {args.controller}, Np={config.prediction_horizon}, "
        f"{args.cycles} cycles along alternating 3.5 m lane changes at {speed:g} m/s"
    )
    print(f"{'component':<16}{'median ms':>12}{'p99 ms':>10}{'max ms':>10}")
    for k, s in report["timings"].items():
        print(f"{k:<16}{s['median_ms']:>12.3f}{s['p99_ms']:>10.3f}{s['max_ms']:>10.3f}")
    print(
        f"QP iterations median {report['qp_iterations']['median']:g}, max "
        f"{report['qp_iterations']['max']}; solved {100 * report['qp_solved_fraction']:.1f} %; "
        f"max |lateral error| {report['max_abs_lateral_error_m']:.3f} m"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
