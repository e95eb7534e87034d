"""ACC MPC iteration budget: accuracy and solve time of OSQP capped at N iterations.

Records every ACC QP of the ECU on a recorded input stream (default: the replay reference,
paper Test 4), with the warm start the ECU gave it, then re-solves each one offline with OSQP
capped at several iteration budgets (same settings, same warm start) and compares the first
command ``a_0`` with the exact solution (Clarabel, interior point). This is the measurement
behind ``acc.osqp.max_iter`` / ``accept_max_iter_residual`` in ``ecu/calib/data/ecu/control.yaml``.

    python benchmarks/bench_acc_budget.py [--budgets 50 100 150 200 4000]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import clarabel  # noqa: E402
import numpy as np  # noqa: E402
import osqp  # noqa: E402
import scipy.sparse as sp  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_ecu  # noqa: E402
from bench_stats import median, percentile  # noqa: E402

from ecu.calib.osqp_settings import OsqpSettings  # noqa: E402
from ecu.control import acc as acc_module  # noqa: E402
from ecu.control.condensed_mpc import CondensedMpcQp  # noqa: E402


def record_problems() -> tuple[list[tuple], OsqpSettings]:
    """Run the ECU on the reference stream; return (P, q, A, l, u, warm x, warm y) per ACC QP."""
    problems: list[tuple] = []
    settings: list[OsqpSettings] = []
    solve = CondensedMpcQp.solve

    def recording_solve(self, *args, **kwargs):
        warm = self.shifted_warm_start() if getattr(self, "_bench_acc", False) else None
        result = solve(self, *args, **kwargs)
        if getattr(self, "_bench_acc", False) and kwargs.get("warm_start") is None:
            p = self.last_problem()
            problems.append((p.P.copy(), p.q.copy(), p.A, p.l.copy(), p.u.copy(), warm))
        return result

    init = acc_module.AccMpc._model_for

    def tagging_model_for(self, tau):
        model = init(self, tau)
        model.qp._bench_acc = True
        settings.append(self.cfg.osqp)
        return model

    CondensedMpcQp.solve = recording_solve
    acc_module.AccMpc._model_for = tagging_model_for
    try:
        meta = json.loads((bench_ecu.REFERENCE_DIR / f"{bench_ecu.SCENARIO}.json").read_text())
        bench_ecu.run_detailed(bench_ecu.REFERENCE_DIR / f"{bench_ecu.SCENARIO}.log.gz", meta)
    finally:
        CondensedMpcQp.solve = solve
        acc_module.AccMpc._model_for = init
    return problems, settings[0]


def exact_first_command(P, q, A, l, u) -> float:
    a_c = sp.vstack([A, -A]).tocsc()
    b = np.concatenate([u, -l])
    st = clarabel.DefaultSettings()
    st.verbose = False
    cone = [clarabel.NonnegativeConeT(b.size)]
    sol = clarabel.DefaultSolver(sp.csc_matrix(np.triu(P)), q, a_c, b, cone, st).solve()
    return float(np.asarray(sol.x)[0])


def budget_run(problems: list[tuple], settings: OsqpSettings, budget: int) -> dict:
    kwargs = replace(settings, max_iter=budget).as_kwargs()
    solver: osqp.OSQP | None = None
    p_now = None
    a0, times, iters, residuals = [], [], [], []
    for P, q, A, l, u, warm in problems:
        if p_now is None or not np.array_equal(P, p_now):
            solver = osqp.OSQP()
            solver.setup(sp.csc_matrix(np.triu(P)), q, A, l, u, **kwargs)
            p_now = P
        assert solver is not None
        solver.update(q=q, l=l, u=u)
        if warm is not None:
            solver.warm_start(x=warm[0], y=warm[1])
        t0 = time.perf_counter()
        res = solver.solve(raise_error=False)
        times.append(time.perf_counter() - t0)
        a0.append(float(np.asarray(res.x)[0]))
        iters.append(int(res.info.iter))
        residuals.append(float(res.info.prim_res))
    return {
        "a0": np.array(a0),
        "solve_ms": np.array(times) * 1e3,
        "iterations": np.array(iters),
        "primal_residual": np.array(residuals),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--budgets", type=int, nargs="+", default=[50, 100, 150, 200, 300, 4000])
    args = p.parse_args(argv)
    problems, settings = record_problems()
    exact = np.array([exact_first_command(*pr[:5]) for pr in problems])
    rows: dict[int, dict[str, Any]] = {}
    for budget in args.budgets:
        r = budget_run(problems, settings, budget)
        err = np.abs(r["a0"] - exact)
        rows[budget] = {
            "a0_error_mps2": {
                "p50": median(err),
                "p99": percentile(err, 99),
                "max": float(err.max()),
            },
            "solve_ms": {
                "p50": median(r["solve_ms"]),
                "p99": percentile(r["solve_ms"], 99),
                "max": float(r["solve_ms"].max()),
            },
            "budget_exhausted": int(np.sum(r["iterations"] >= budget)),
            "max_primal_residual_when_exhausted": float(
                np.max(r["primal_residual"][r["iterations"] >= budget], initial=0.0)
            ),
        }
    result = {"qps": len(problems), "configured_max_iter": settings.max_iter, "budgets": rows}
    print(json.dumps(result, indent=2))
    print(f"\n{len(problems)} ACC QPs; |a0 - exact| and OSQP solve time per budget:")
    for budget, row in rows.items():
        e, t = row["a0_error_mps2"], row["solve_ms"]
        print(
            f"  {budget:5d} it: err p50 {e['p50']:.1e} p99 {e['p99']:.1e} max {e['max']:.3f}"
            f" m/s^2 | solve p50 {t['p50']:.2f} p99 {t['p99']:.2f} max {t['max']:.2f} ms"
            f" | exhausted {row['budget_exhausted']}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
