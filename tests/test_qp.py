"""The QP wrapper (ecu/solvers/qp.py): named blocks, in-place updates, status mapping, warm start,
iteration budget."""

from __future__ import annotations

import dataclasses

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from ecu.calib.bundled import load_default_control_config
from ecu.calib.osqp_settings import OsqpSettings
from ecu.solvers.qp import Blocks, Qp, QpStatus, UpperTriangularPattern

SETTINGS = dataclasses.replace(
    load_default_control_config().osqp, eps_abs=1e-8, eps_rel=1e-8, max_iter=4000
)
"""The shipped MPC settings, converged tighter (the tests compare with exact solutions)."""
N = 6


def box_problem(settings: OsqpSettings = SETTINGS) -> Qp:
    """min 1/2 |x - c|^2 over x in R^N with rows: "box" lo <= x <= hi, "sum" (1'x), "diff"
    (x_{i+1} - x_i, N - 1 rows)."""
    rows = Blocks()
    rows.add("box", N)
    rows.add("sum", 1)
    rows.add("diff", N - 1)
    cols = Blocks()
    cols.add("x", N)
    P = sp.identity(N, format="csc")
    diff = sp.eye(N - 1, N, k=1) - sp.eye(N - 1, N)
    A = sp.vstack([sp.identity(N), sp.csc_matrix(np.ones((1, N))), diff], format="csc")
    A.sort_indices()
    qp = Qp(P, A, settings, rows=rows, cols=cols)
    qp.set_bounds("box", -10.0, 10.0)
    qp.set_bounds("sum", -np.inf, np.inf)
    qp.set_bounds("diff", -np.inf, np.inf)
    return qp


def fresh_solve(P, q, A, lo, hi, settings: OsqpSettings = SETTINGS):
    solver = osqp.OSQP()
    solver.setup(sp.csc_matrix(P), q, sp.csc_matrix(A), lo, hi, **settings.as_kwargs())
    return solver.solve(raise_error=False)


# ---- blocks --------------------------------------------------------------------------------
def test_blocks_are_consecutive_named_slices():
    b = Blocks()
    assert b.add("a", 3) == slice(0, 3)
    assert b.add("b", 1) == slice(3, 4)
    assert b["a"] == slice(0, 3) and b.size == 4 and list(b) == ["a", "b"]
    assert b.sizes() == (("a", 3), ("b", 1)) and "b" in b and len(b) == 2


def test_block_name_errors_are_explicit():
    b = Blocks()
    b.add("steer_rate", 2)
    with pytest.raises(ValueError, match="twice"):
        b.add("steer_rate", 1)
    with pytest.raises(ValueError, match="positive"):
        b.add("empty", 0)
    with pytest.raises(KeyError, match="no block 'steer'; blocks: steer_rate"):
        b["steer"]
    qp = box_problem()
    with pytest.raises(KeyError, match="no block 'boxes'"):
        qp.set_bounds("boxes", 0.0, 1.0)
    with pytest.raises(IndexError):
        qp.fix("sum", 1.0, at=1)  # the block has one row


def test_blocks_must_cover_the_problem():
    rows = Blocks()
    rows.add("only", 2)
    with pytest.raises(ValueError, match="blocks cover"):
        Qp(sp.identity(2, format="csc"), sp.csc_matrix(np.ones((3, 2))), SETTINGS, rows=rows)
    with pytest.raises(ValueError, match="upper triangle"):
        Qp(sp.csc_matrix(np.ones((2, 2))), sp.identity(2, format="csc"), SETTINGS)


def test_set_bounds_and_fix_write_the_named_rows_only():
    qp = box_problem()
    qp.fix("diff", 0.5, at=slice(1, 3))
    qp.set_bounds("box", -1.0, 2.0, at=0)
    r = qp.rows["diff"]
    assert np.array_equal(qp.l[r], [-np.inf, 0.5, 0.5, -np.inf, -np.inf])
    assert np.array_equal(qp.u[r], [np.inf, 0.5, 0.5, np.inf, np.inf])
    assert qp.l[0] == -1.0 and qp.u[0] == 2.0 and qp.l[1] == -10.0


# ---- results -------------------------------------------------------------------------------
def test_solution_and_named_variables():
    qp = box_problem()
    c = np.array([1.0, -2.0, 3.0, 20.0, 0.0, -20.0])
    qp.set_q("x", -c)
    sol = qp.solve()
    assert sol.status == QpStatus.SOLVED and sol.ok and sol.usable
    assert sol.status_text == "solved"
    np.testing.assert_allclose(qp.variables(sol.x, "x"), np.clip(c, -10, 10), atol=1e-6)
    assert sol.iterations > 0 and sol.solve_time_s > 0 and sol.run_time_s >= sol.solve_time_s
    assert qp.row_values(sol.y, "box")[3] > 0  # upper bound active: positive dual
    # the solution is the caller's: the next solve does not overwrite it
    x_first = sol.x.copy()
    qp.set_q("x", np.zeros(N))
    qp.solve()
    assert np.array_equal(sol.x, x_first)


def test_in_place_updates_equal_a_fresh_solve():
    """q, l, u and the values of P and A changed in place give the solution of a problem set
    up from scratch with the new data."""
    qp = box_problem()
    qp.set_q("x", -np.arange(N, dtype=float))
    qp.solve()
    rng = np.random.default_rng(3)
    q = rng.standard_normal(N)
    p_diag = 1.0 + rng.random(N)
    qp.q[:] = q
    qp.set_bounds("box", -1.0, 1.0)
    qp.set_bounds("sum", -np.inf, 0.5)
    qp.fix("diff", 0.1, at=0)
    qp.set_P(p_diag)
    a = qp.A_matrix()
    a_vals = a.data.copy()
    a_vals[:N] *= 2.0  # scale the first column's entries
    qp.set_A(a_vals[:N], at=np.arange(N))
    assert np.array_equal(qp.A_values, a_vals)
    sol = qp.solve()
    ref = fresh_solve(sp.diags(p_diag), q, qp.A_matrix(), qp.l.copy(), qp.u.copy())
    assert sol.status == QpStatus.SOLVED and int(ref.info.status_val) == 1
    np.testing.assert_allclose(sol.x, ref.x, atol=1e-6)
    np.testing.assert_allclose(qp.P_matrix().diagonal(), p_diag)


def test_same_data_same_iterates_as_a_hand_written_workspace():
    """One update, warm start and solve per call: bit-identical to OSQP driven by hand."""
    P = sp.identity(N, format="csc")
    A = sp.identity(N, format="csc")
    hand = osqp.OSQP()
    hand.setup(P, np.zeros(N), A, np.full(N, -1.0), np.full(N, 1.0), **SETTINGS.as_kwargs())
    qp = Qp(P, A, SETTINGS, l=np.full(N, -1.0), u=np.full(N, 1.0))
    for k in range(4):
        q = np.linspace(-3.0, 3.0, N) * (k + 1)
        hand.update(q=q, l=np.full(N, -1.0), u=np.full(N, 1.0 + k))
        warm = np.full(N, 0.1 * k)
        hand.warm_start(x=warm)
        ref = hand.solve(raise_error=False)
        qp.q[:] = q
        qp.set_bounds("all", -1.0, 1.0 + k)
        sol = qp.solve(warm.copy())
        assert np.array_equal(sol.x, ref.x) and sol.iterations == ref.info.iter


# ---- status --------------------------------------------------------------------------------
def test_primal_infeasible_is_reported():
    qp = box_problem()
    qp.set_bounds("box", 1.0, 2.0)
    qp.set_bounds("sum", -np.inf, 0.0)  # sum of values >= 1 cannot be <= 0
    sol = qp.solve()
    assert sol.status == QpStatus.PRIMAL_INFEASIBLE and not sol.ok and not sol.usable
    assert "infeasible" in sol.status_text


def test_iteration_budget_gives_max_iter_and_is_deterministic():
    tight = dataclasses.replace(SETTINGS, max_iter=3, eps_abs=1e-12, eps_rel=1e-12)
    qp = box_problem(tight)
    qp.set_q("x", -np.array([1.0, -2.0, 3.0, 20.0, 0.0, -20.0]))
    qp.set_bounds("sum", -np.inf, 1.0)
    sol = qp.solve(np.zeros(N), np.zeros(qp.n_constraints))
    assert sol.status == QpStatus.MAX_ITER_REACHED and sol.iterations == 3
    assert not sol.ok and not sol.info.inexact  # no acceptance policy configured
    qp.set_max_iter(4000)
    assert qp.solve().status == QpStatus.SOLVED
    with pytest.raises(ValueError):
        qp.set_max_iter(0)


def test_budget_policy_accepts_a_close_iterate():
    lenient = dataclasses.replace(
        SETTINGS, max_iter=5, eps_abs=1e-12, eps_rel=1e-12, accept_max_iter_residual=1e3
    )
    qp = box_problem(lenient)
    qp.set_q("x", -np.ones(N))
    qp.set_bounds("sum", -np.inf, 1.0)
    sol = qp.solve()
    assert sol.status == QpStatus.MAX_ITER_REACHED
    assert sol.info.inexact and sol.usable and not sol.ok


def test_invalid_data_is_rejected_before_the_solver_runs():
    qp = box_problem()
    qp.set_q("x", -np.ones(N))
    first = qp.solve()
    qp.set_bounds("box", 1.0, 0.0, at=2)  # lower above upper
    bad = qp.solve(validate=True)
    assert bad.status == QpStatus.INVALID_PROBLEM and np.all(np.isnan(bad.x))
    qp.set_bounds("box", -10.0, 10.0, at=2)
    qp.q[0] = np.nan
    assert qp.solve(validate=True).status == QpStatus.INVALID_PROBLEM
    qp.q[0] = -1.0
    qp.set_P(np.full(N, np.nan))  # staged values are checked, then dropped
    assert qp.solve(validate=True).status == QpStatus.INVALID_PROBLEM
    again = qp.solve(validate=True)
    assert again.ok
    np.testing.assert_allclose(again.x, first.x, atol=1e-6)


def test_status_from_osqp_values():
    assert QpStatus.from_osqp(int(osqp.SolverStatus.OSQP_SOLVED)) == QpStatus.SOLVED
    assert (
        QpStatus.from_osqp(int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED))
        == QpStatus.MAX_ITER_REACHED
    )
    assert (
        QpStatus.from_osqp(int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE))
        == QpStatus.PRIMAL_INFEASIBLE
    )
    assert (
        QpStatus.from_osqp(int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))
        == QpStatus.SOLVED_INACCURATE
    )
    assert QpStatus.from_osqp(-99) == QpStatus.SOLVER_ERROR


# ---- warm start ----------------------------------------------------------------------------
def test_warm_start_at_the_solution_saves_iterations():
    """From the exact solution of a neighbouring problem OSQP needs fewer iterations than from
    zero (both start points given explicitly)."""
    qp = box_problem()
    c = np.array([1.0, -2.0, 3.0, 20.0, 0.0, -20.0])
    qp.set_q("x", -c)
    qp.set_bounds("sum", -np.inf, 1.0)
    base = qp.solve(np.zeros(N), np.zeros(qp.n_constraints))
    qp.set_q("x", -(c + 1e-3))
    cold = qp.solve(np.zeros(N), np.zeros(qp.n_constraints))
    warm = qp.solve(base.x, base.y)
    assert cold.ok and warm.ok
    assert warm.iterations < cold.iterations
    np.testing.assert_allclose(warm.x, cold.x, atol=1e-5)


# ---- pattern -------------------------------------------------------------------------------
def test_upper_triangular_pattern_orders_entries():
    pat = UpperTriangularPattern((3, 3), np.array([2, 0, 0, 1]), np.array([2, 0, 2, 1]))
    m = pat.matrix(pat.data(np.array([4.0, 1.0, 3.0, 2.0]))).toarray()
    assert np.array_equal(m, [[1.0, 0.0, 3.0], [0.0, 2.0, 0.0], [0.0, 0.0, 4.0]])
    with pytest.raises(ValueError, match="below the diagonal"):
        UpperTriangularPattern((2, 2), np.array([1]), np.array([0]))
    with pytest.raises(ValueError, match="duplicate"):
        UpperTriangularPattern((2, 2), np.array([0, 0]), np.array([1, 1]))
