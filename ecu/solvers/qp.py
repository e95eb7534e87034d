"""The one QP wrapper of the ECU: every QP (path, speed, MPC, ACC) is an instance of :class:`Qp`.

OSQP form ``min 1/2 x'Px + q'x  s.t.  l <= Ax <= u``. A :class:`Qp` is set up once from a fixed
sparsity pattern (P: upper triangle, A) with the shared :class:`OsqpSettings`; after that only
values change, in place:

* ``q``, ``l``, ``u`` are the wrapper's working vectors: write into them (by named block,
  :meth:`Qp.set_bounds` / :meth:`Qp.fix`, or by slice) and :meth:`Qp.solve` hands all three to
  OSQP (no refactorisation, unless the constraint types change);
* :meth:`Qp.set_P` / :meth:`Qp.set_A` stage new values of P and A with the same pattern (CSC data
  order); they are handed over with the next solve (OSQP refactorises then).

Constraint rows and variables are declared as named :class:`Blocks` (``rows.add("steer_rate",
n)``), so that call sites address ``qp.rows["steer_rate"]`` instead of row-offset arithmetic.
Each solve makes exactly one ``update`` call, at most one ``warm_start`` call and one ``solve``
call on the OSQP workspace, in this order: the iterates are those of a hand-written workspace.

The outcome is one :class:`QpStatus` (OSQP's ``status_val`` plus our own checks) in a
:class:`QpInfo` report with OSQP's own timing figures; :class:`QpSolution` adds the primal and
dual solution. Structure after Autoware's ``qp_solver/`` interface (solver apart from the
controller) and Apollo's piecewise-jerk problem (the problem classes provide P, q, A, l, u).
Pure numerical code: no I/O, no clock.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import osqp
import scipy.sparse as sp

from ecu.calib.osqp_settings import OsqpSettings

__all__ = [
    "Blocks",
    "Qp",
    "QpInfo",
    "QpSolution",
    "QpStatus",
    "UpperTriangularPattern",
]


class QpStatus(IntEnum):
    """QP outcome. Values 1-11 mirror OSQP's ``status_val``; >= 20 are our own checks."""

    NOT_SOLVED = 0
    SOLVED = 1
    SOLVED_INACCURATE = 2
    PRIMAL_INFEASIBLE = 3
    PRIMAL_INFEASIBLE_INACCURATE = 4
    DUAL_INFEASIBLE = 5
    DUAL_INFEASIBLE_INACCURATE = 6
    MAX_ITER_REACHED = 7
    TIME_LIMIT_REACHED = 8
    NON_CONVEX = 9
    INTERRUPTED = 10
    UNSOLVED = 11
    INVALID_PROBLEM = 20
    """Non-finite data or a lower bound above its upper bound: rejected before solving."""
    NON_FINITE_SOLUTION = 21
    SOLVER_ERROR = 22

    @classmethod
    def from_osqp(cls, status_val: int) -> QpStatus:
        try:
            return cls(int(status_val))
        except ValueError:
            return cls.SOLVER_ERROR


ITERATE_STATUSES = (QpStatus.SOLVED, QpStatus.MAX_ITER_REACHED, QpStatus.SOLVED_INACCURATE)
"""Outcomes whose iterate is a candidate solution (the last two only under a budget policy)."""


@dataclass(frozen=True)
class QpInfo:
    """Solver report of one QP (times are OSQP's own measurements, seconds)."""

    status: QpStatus = QpStatus.NOT_SOLVED
    iterations: int = 0
    objective: float = float("nan")
    primal_residual: float = float("nan")
    dual_residual: float = float("nan")
    solve_time_s: float = 0.0
    update_time_s: float = 0.0
    run_time_s: float = 0.0

    inexact: bool = False
    """The iteration budget ran out and the iterate was accepted (see OsqpSettings)."""

    @property
    def ok(self) -> bool:
        return self.status == QpStatus.SOLVED

    @property
    def usable(self) -> bool:
        """Solved, or an accepted iterate of an exhausted iteration budget."""
        return self.ok or self.inexact


@dataclass(frozen=True)
class QpSolution:
    """One solve: primal ``x`` and dual ``y`` (owned copies; NaN when there is no iterate),
    the report, and OSQP's own status text (``""`` when OSQP did not run)."""

    x: np.ndarray
    y: np.ndarray
    info: QpInfo
    status_text: str = ""

    @property
    def status(self) -> QpStatus:
        return self.info.status

    @property
    def iterations(self) -> int:
        return self.info.iterations

    @property
    def solve_time_s(self) -> float:
        return self.info.solve_time_s

    @property
    def run_time_s(self) -> float:
        return self.info.run_time_s

    @property
    def ok(self) -> bool:
        return self.info.ok

    @property
    def usable(self) -> bool:
        return self.info.usable


class Blocks:
    """Named consecutive blocks of constraint rows (or of variables), in declaration order."""

    def __init__(self) -> None:
        self._slices: dict[str, slice] = {}
        self.size = 0

    def add(self, name: str, n: int) -> slice:
        """Append a block of ``n`` >= 1 rows; returns its slice."""
        if name in self._slices:
            raise ValueError(f"block {name!r} declared twice")
        if int(n) != n or n < 1:
            raise ValueError(f"block {name!r} needs a positive whole size, got {n!r}")
        sl = slice(self.size, self.size + int(n))
        self._slices[name] = sl
        self.size += int(n)
        return sl

    def __getitem__(self, name: str) -> slice:
        try:
            return self._slices[name]
        except KeyError:
            raise KeyError(f"no block {name!r}; blocks: {', '.join(self._slices)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._slices

    def __iter__(self) -> Iterator[str]:
        return iter(self._slices)

    def __len__(self) -> int:
        return len(self._slices)

    def sizes(self) -> tuple[tuple[str, int], ...]:
        """(name, size) per block, in order."""
        return tuple((k, s.stop - s.start) for k, s in self._slices.items())


class UpperTriangularPattern:
    """A fixed upper-triangular CSC pattern given by its entries (row, col) in any order.

    :meth:`data` turns values listed in that entry order into CSC data order (for
    :meth:`Qp.set_P`); :meth:`matrix` builds the matrix for the set-up.
    """

    def __init__(self, shape: tuple[int, int], rows: np.ndarray, cols: np.ndarray) -> None:
        rows, cols = np.asarray(rows), np.asarray(cols)
        if np.any(rows > cols):
            raise ValueError("an upper-triangular pattern has no entry below the diagonal")
        order = np.lexsort((rows, cols))
        self.rows, self.cols = rows[order], cols[order]
        if np.any((np.diff(self.cols) == 0) & (np.diff(self.rows) == 0)):
            raise ValueError("duplicate entries in a fixed pattern")
        self.inverse = np.empty_like(order)
        self.inverse[order] = np.arange(order.size)
        indptr = np.zeros(shape[1] + 1, dtype=np.int64)
        np.add.at(indptr, self.cols + 1, 1)
        self.indptr = np.cumsum(indptr)
        self.shape = shape

    def data(self, values_in_entry_order: np.ndarray) -> np.ndarray:
        out = np.empty(values_in_entry_order.size)
        out[self.inverse] = values_in_entry_order
        return out

    def matrix(self, data: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((data.copy(), self.rows.copy(), self.indptr.copy()), shape=self.shape)


def _csc(m: sp.spmatrix | np.ndarray, name: str) -> sp.csc_matrix:
    out = sp.csc_matrix(m)
    if not out.has_sorted_indices:
        raise ValueError(f"{name} must have sorted indices (call sort_indices() first)")
    return out


_Index = int | slice | None


class Qp:
    """One OSQP workspace with a fixed sparsity pattern, named row and variable blocks and
    in-place updates (module docstring).

    ``P`` is the upper triangle (CSC, sorted indices, every entry that will ever be non-zero
    stored explicitly); ``A`` likewise. ``q``, ``l``, ``u`` (default zeros) are the set-up
    vectors and, from then on, the working vectors: float64 arrays passed in are used, not
    copied. ``rows`` / ``cols`` name the blocks of A's rows / of x (default: one block each,
    ``"all"``); their sizes must add up to A's shape.
    """

    def __init__(
        self,
        P: sp.spmatrix,
        A: sp.spmatrix,
        settings: OsqpSettings,
        *,
        q: np.ndarray | None = None,
        l: np.ndarray | None = None,  # noqa: E741 - OSQP's name
        u: np.ndarray | None = None,
        rows: Blocks | None = None,
        cols: Blocks | None = None,
    ) -> None:
        p_mat, a_mat = _csc(P, "P"), _csc(A, "A")
        m, n = a_mat.shape
        if p_mat.shape != (n, n):
            raise ValueError(f"P is {p_mat.shape}, A has {n} columns")
        if sp.tril(p_mat, k=-1).nnz:
            raise ValueError("P must be given as its upper triangle")
        self.rows = rows if rows is not None else _one_block(m)
        self.cols = cols if cols is not None else _one_block(n)
        if self.rows.size != m or self.cols.size != n:
            raise ValueError(
                f"blocks cover {self.rows.size} rows x {self.cols.size} variables, A is {m} x {n}"
            )
        self.n_variables, self.n_constraints = n, m
        self.q = _vector(q, n, "q")
        self.l = _vector(l, m, "l")
        self.u = _vector(u, m, "u")
        self._p_pattern = (p_mat.indices.copy(), p_mat.indptr.copy())
        self._a_pattern = (a_mat.indices.copy(), a_mat.indptr.copy())
        self.P_values = np.array(p_mat.data, dtype=float)
        """P's values in CSC data order (what :meth:`set_P` overwrites)."""
        self.A_values = np.array(a_mat.data, dtype=float)
        """A's values in CSC data order (what :meth:`set_A` overwrites)."""
        self._p_changed = self._a_changed = False
        self.settings = settings
        self.accept_max_iter_residual = float(settings.accept_max_iter_residual)
        self.max_iter = int(settings.max_iter)
        self._nan_x = np.full(n, np.nan)
        self._nan_y = np.full(m, np.nan)
        self._solver = osqp.OSQP()
        self._solver.setup(p_mat, self.q, a_mat, self.l, self.u, **settings.as_kwargs())

    @property
    def workspace(self) -> osqp.OSQP:
        """The OSQP workspace itself (benchmarks and diagnostics; the ECU goes through
        :meth:`solve`)."""
        return self._solver

    def P_matrix(self) -> sp.csc_matrix:
        """P (upper triangle) with the current values (a copy)."""
        n = self.n_variables
        return sp.csc_matrix((self.P_values.copy(), *self._p_pattern), shape=(n, n))

    def A_matrix(self) -> sp.csc_matrix:
        """A with the current values (a copy)."""
        shape = (self.n_constraints, self.n_variables)
        return sp.csc_matrix((self.A_values.copy(), *self._a_pattern), shape=shape)

    # ---- data ---------------------------------------------------------------------------
    def _block(self, blocks: Blocks, name: str, at: _Index) -> slice | int:
        sl = blocks[name]
        if at is None:
            return sl
        idx = range(sl.start, sl.stop)[at]  # IndexError outside the block
        if isinstance(idx, int):
            return idx
        if idx.step != 1:
            raise ValueError("only contiguous sub-blocks")
        return slice(idx.start, idx.stop)

    def set_bounds(
        self, name: str, lower: np.ndarray | float, upper: np.ndarray | float, *, at: _Index = None
    ) -> None:
        """``lower <= (A x)[block] <= upper`` for the row block ``name`` (or its rows ``at``)."""
        sl = self._block(self.rows, name, at)
        self.l[sl] = lower
        self.u[sl] = upper

    def fix(self, name: str, value: np.ndarray | float, *, at: _Index = None) -> None:
        """Equality rows: ``(A x)[block] = value``."""
        sl = self._block(self.rows, name, at)
        self.l[sl] = self.u[sl] = value

    def set_q(self, name: str, value: np.ndarray | float) -> None:
        """The linear cost of the variable block ``name``."""
        self.q[self.cols[name]] = value

    def row_values(self, vec: np.ndarray, name: str) -> np.ndarray:
        """The part of a row-sized vector (e.g. the dual ``y``) in row block ``name``."""
        return vec[self.rows[name]]

    def variables(self, x: np.ndarray, name: str) -> np.ndarray:
        """The part of a solution ``x`` in variable block ``name``."""
        return x[self.cols[name]]

    def set_P(self, values: np.ndarray) -> None:
        """New values of P (upper triangle, CSC data order); handed over with the next solve."""
        np.copyto(self.P_values, values)
        self._p_changed = True

    def set_A(self, values: np.ndarray, *, at: np.ndarray | slice | None = None) -> None:
        """New values of A (CSC data order; ``at``: only these entries); handed over with the
        next solve."""
        if at is None:
            np.copyto(self.A_values, values)
        else:
            self.A_values[at] = values
        self._a_changed = True

    def set_max_iter(self, max_iter: int) -> None:
        """The iteration budget from the next solve on (deterministic, unlike a time limit)."""
        if max_iter < 1:
            raise ValueError("the iteration budget must be >= 1")
        if max_iter != self.max_iter:
            self._solver.update_settings(max_iter=int(max_iter))
            self.max_iter = int(max_iter)

    def is_valid(self) -> bool:
        """Finite q and staged matrix values, no lower bound above its upper bound."""
        if self._p_changed and not np.all(np.isfinite(self.P_values)):
            return False
        if self._a_changed and not np.all(np.isfinite(self.A_values)):
            return False
        return bool(np.all(np.isfinite(self.q))) and not bool(np.any(self.l > self.u))

    # ---- solve --------------------------------------------------------------------------
    def solve(
        self,
        warm_x: np.ndarray | None = None,
        warm_y: np.ndarray | None = None,
        *,
        validate: bool = False,
    ) -> QpSolution:
        """Hand q, l, u (and staged P/A values) to OSQP, warm start, solve.

        ``warm_x`` / ``warm_y``: the starting primal / dual iterate (either may be None: OSQP
        then keeps its own). ``validate``: reject invalid data (:meth:`is_valid`) with
        INVALID_PROBLEM before touching the workspace (staged matrix values are dropped).
        A solver exception is reported as SOLVER_ERROR, a non-finite iterate of an iterate
        status as NON_FINITE_SOLUTION; ``info.inexact`` marks an iterate accepted under the
        iteration-budget policy (``accept_max_iter_residual``).
        """
        if validate and not self.is_valid():
            self._p_changed = self._a_changed = False
            return self._failed(QpStatus.INVALID_PROBLEM)
        mats: dict[str, np.ndarray] = {}
        if self._p_changed:
            mats["Px"] = self.P_values
        if self._a_changed:
            mats["Ax"] = self.A_values
        self._p_changed = self._a_changed = False
        try:
            self._solver.update(q=self.q, l=self.l, u=self.u, **mats)
            if warm_x is not None or warm_y is not None:
                self._solver.warm_start(x=warm_x, y=warm_y)
            res = self._solver.solve(raise_error=False)
        except Exception:  # noqa: BLE001 - any solver failure is reported, never raised
            return self._failed(QpStatus.SOLVER_ERROR)
        info = res.info
        status = QpStatus.from_osqp(info.status_val)
        x = np.array(res.x, dtype=float)
        if status in ITERATE_STATUSES and not np.all(np.isfinite(x)):
            status = QpStatus.NON_FINITE_SOLUTION
        inexact = (
            status in ITERATE_STATUSES[1:]
            and self.accept_max_iter_residual > 0.0
            and float(info.prim_res) <= self.accept_max_iter_residual
        )
        report = QpInfo(
            status=status,
            iterations=int(info.iter),
            objective=float(info.obj_val),
            primal_residual=float(info.prim_res),
            dual_residual=float(info.dual_res),
            solve_time_s=float(info.solve_time),
            update_time_s=float(info.update_time),
            run_time_s=float(info.run_time),
            inexact=inexact,
        )
        return QpSolution(x, np.array(res.y, dtype=float), report, str(info.status))

    def _failed(self, status: QpStatus) -> QpSolution:
        return QpSolution(self._nan_x.copy(), self._nan_y.copy(), QpInfo(status=status))


def _one_block(n: int) -> Blocks:
    b = Blocks()
    b.add("all", n)
    return b


def _vector(v: np.ndarray | None, n: int, name: str) -> np.ndarray:
    if v is None:
        return np.zeros(n)
    out = np.asarray(v, dtype=float)
    if out.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {out.shape}")
    return out
