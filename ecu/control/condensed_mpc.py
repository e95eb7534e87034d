"""The condensed output-tracking MPC QP of the MPCs and the ACC (Cao et al. 2018, eqs. 47-52).

:func:`condense` builds the prediction ``Z = a + S U`` (eq. 47); :class:`CondensedMpcQp` is the
QP on the absolute inputs U: cost eq. 48 (output errors, plus absolute-input and per-step
increment weights), input bounds eq. 51 and increment bounds eq. 52, on one
:class:`ecu.solvers.qp.Qp` set up once with a fixed sparsity pattern (P: full upper triangle,
A: identity + bidiagonal difference operator, constant) and updated in place every cycle.
Decision variables are scaled (rad and kN m for the trajectory MPCs, DESIGN.md §8).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ecu.calib.control_config import ControlConfig
from ecu.calib.osqp_settings import OsqpSettings
from ecu.solvers.qp import Blocks, Qp, QpInfo, QpStatus

__all__ = ["INPUT_SCALE", "CondensedMpcQp", "QpProblem", "condense", "input_bounds"]

#: Decision-variable scale per input: steering in rad, wheel torque in kN m.
INPUT_SCALE = np.array([1.0, 1000.0])


@dataclass(frozen=True)
class QpProblem:
    """The last QP in OSQP form ``min 1/2 x'Px + q'x, l <= Ax <= u`` (scaled variables)."""

    P: np.ndarray
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray  # noqa: E741 - OSQP's name
    u: np.ndarray
    scale: np.ndarray


def condense(
    ad: np.ndarray, bd: np.ndarray, defect: np.ndarray, dx0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Condense ``dx[i+1] = Ad[i] dx[i] + Bd[i] du[i] + d[i]`` over N steps (eq. 47).

    Returns ``(Sx, free)`` with ``dx[i+1] = free[i] + Sx[i] @ du.ravel()``, shapes
    ``(N, n, N*m)`` and ``(N, n)``.
    """
    n_steps, n, _ = ad.shape
    m = bd.shape[2]
    sx = np.zeros((n_steps, n, n_steps * m))
    free = np.empty((n_steps, n))
    s = np.zeros((n, n_steps * m))
    f = np.asarray(dx0, dtype=float)
    for i in range(n_steps):
        if i:
            s[:, : i * m] = ad[i] @ s[:, : i * m]
        s[:, i * m : (i + 1) * m] = bd[i]
        f = ad[i] @ f + defect[i]
        sx[i] = s
        free[i] = f
    return sx, free


def input_bounds(config: ControlConfig) -> dict[str, np.ndarray]:
    """Eqs. 51-52 bounds of the trajectory MPCs' inputs (steering-wheel angle, wheel torque)."""
    b = config.bounds
    return {
        "input_min": np.array([-b.steer_max_rad, b.wheel_torque_min_nm]),
        "input_max": np.array([b.steer_max_rad, b.wheel_torque_max_nm]),
        "increment_min": np.array([-b.steer_increment_max_rad, b.wheel_torque_increment_min_nm]),
        "increment_max": np.array([b.steer_increment_max_rad, b.wheel_torque_increment_max_nm]),
    }


class CondensedMpcQp:
    """Output-tracking MPC QP condensed on absolute inputs.

    Cost (eq. 48, scaled units)::

        sum_i |z_i - r_i|^2_Q + sum_j |u_j|^2_R + sum_j |u_j - u_{j-1}|^2_Rd

    subject to ``u_min <= u_j <= u_max`` (eq. 51, row block ``"input"``) and ``du_min <= u_j
    - u_{j-1} <= du_max`` (eq. 52, row block ``"increment"``), ``u_{-1}`` being the previously
    applied input. Inputs after the control horizon Nc are held at ``u_{Nc-1}``.
    """

    def __init__(
        self,
        *,
        n_inputs: int,
        n_outputs: int,
        prediction_horizon: int,
        control_horizon: int,
        input_scale: np.ndarray,
        input_min: np.ndarray,
        input_max: np.ndarray,
        increment_min: np.ndarray,
        increment_max: np.ndarray,
        output_weight: np.ndarray,
        input_weight: np.ndarray,
        increment_weight: np.ndarray,
        settings: OsqpSettings,
    ) -> None:
        nu, ny, npred, nc = n_inputs, n_outputs, prediction_horizon, control_horizon
        if not 1 <= nc <= npred:
            raise ValueError(f"control horizon {nc} must be in 1..{npred}")
        vecs = {
            "input_scale": input_scale,
            "input_min": input_min,
            "input_max": input_max,
            "increment_min": increment_min,
            "increment_max": increment_max,
            "input_weight": input_weight,
            "increment_weight": increment_weight,
        }
        for name, vec in vecs.items():
            if np.shape(vec) != (nu,) or not np.all(np.isfinite(vec)):
                raise ValueError(f"{name} must be {nu} finite values, got {vec!r}")
        if np.shape(output_weight) != (ny,) or np.any(np.asarray(output_weight) < 0):
            raise ValueError(f"output_weight must be {ny} non-negative values")
        if np.any(np.asarray(input_min) >= np.asarray(input_max)) or np.any(
            np.asarray(increment_min) >= np.asarray(increment_max)
        ):
            raise ValueError("every lower bound must be below its upper bound")
        self.nu, self.ny, self.np_, self.nc = nu, ny, npred, nc
        self.n = nv = nc * nu
        self.scale = np.asarray(input_scale, dtype=float)
        self._scale_tiled = np.tile(self.scale, nc)
        self.input_min = np.asarray(input_min, dtype=float)
        self.input_max = np.asarray(input_max, dtype=float)
        self._umin_s = np.tile(self.input_min / self.scale, nc)
        self._umax_s = np.tile(self.input_max / self.scale, nc)
        self._dmin_s = np.tile(np.asarray(increment_min) / self.scale, nc)
        self._dmax_s = np.tile(np.asarray(increment_max) / self.scale, nc)
        self._q_out = np.tile(np.asarray(output_weight, dtype=float), npred)
        # Move blocking (inputs after Nc held): U_full = M U, shape (Np*nu, Nc*nu).
        blk = np.zeros((npred, nc))
        blk[np.arange(npred), np.minimum(np.arange(npred), nc - 1)] = 1.0
        self._blocking = None if nc == npred else np.kron(blk, np.eye(nu))
        # Difference operator D (U_j - U_{j-1}), first row relative to u_prev.
        d = sp.eye(nv, format="csc") - sp.eye(nv, k=-nu, format="csc")
        rd = np.tile(np.asarray(increment_weight, dtype=float), nc)
        ru = np.tile(np.asarray(input_weight, dtype=float), nc)
        dd = d.toarray()
        self._p_const = 2.0 * (dd.T @ (rd[:, None] * dd) + np.diag(ru))
        self._q_prev_map = -2.0 * (dd.T * rd)[:, :nu]  # q += map @ u_prev_scaled
        # Constraint matrix A = [I; D]: constant, built once with an explicit pattern.
        self._A = sp.vstack([sp.eye(nv, format="csc"), d], format="csc")
        self._A.sort_indices()
        rows = Blocks()
        rows.add("input", nv)  # eq. 51
        rows.add("increment", nv)  # eq. 52, its first nu rows relative to u_prev
        # P pattern: full upper triangle in CSC order (explicit entries even if zero).
        p_cols = np.repeat(np.arange(nv), np.arange(1, nv + 1))
        p_rows = np.concatenate([np.arange(j + 1) for j in range(nv)])
        self._p_rows, self._p_cols = p_rows, p_cols
        self._p_flat = p_rows * nv + p_cols  # P's CSC data = dense P.ravel()[flat]
        indptr = np.concatenate(([0], np.cumsum(np.arange(1, nv + 1))))
        p0 = np.eye(nv) + 1e-2  # PD with every pattern entry non-zero
        p_init = sp.csc_matrix((p0[p_rows, p_cols], p_rows, indptr), shape=(nv, nv))
        self._qp = Qp(
            p_init,
            self._A.copy(),
            settings,
            l=np.concatenate((self._umin_s, self._dmin_s)),
            u=np.concatenate((self._umax_s, self._dmax_s)),
            rows=rows,
        )
        self._x_prev: np.ndarray | None = None
        self._y_prev: np.ndarray | None = None
        self._solved_once = False
        self._hessian_set = False
        self._p_last = p0
        self._p_cur = p0

    @property
    def n_variables(self) -> int:
        return self.n

    @property
    def qp(self) -> Qp:
        """The QP wrapper (one OSQP workspace, never rebuilt)."""
        return self._qp

    def reset(self) -> None:
        """Forget the warm start (next solve starts cold)."""
        self._x_prev = None
        self._y_prev = None

    def shifted_warm_start(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The last primal and dual solution (scaled) shifted by one step, the last block
        held: the default warm start of the next solve; None after a reset."""
        if self._x_prev is None or self._y_prev is None:
            return None
        nu, x = self.nu, self._x_prev
        y_in = self._qp.row_values(self._y_prev, "input")
        y_inc = self._qp.row_values(self._y_prev, "increment")
        x_ws = np.concatenate((x[nu:], x[-nu:]))
        y_ws = np.concatenate((y_in[nu:], y_in[-nu:], y_inc[nu:], y_inc[-nu:]))
        return x_ws, y_ws

    def shifted_solution(self) -> np.ndarray | None:
        """The last solution shifted by one step, (Nc, nu) SI; None after a reset."""
        ws = self.shifted_warm_start()
        return None if ws is None else (ws[0] * self._scale_tiled).reshape(self.nc, self.nu)

    def block(self, sensitivity: np.ndarray) -> np.ndarray:
        """Map a sensitivity over all Np inputs to the Nc decision blocks."""
        if self._blocking is None:
            return sensitivity
        return sensitivity @ self._blocking

    def expand(self, u_blocks: np.ndarray) -> np.ndarray:
        """Inputs over the whole prediction horizon, shape (Np, nu), from (Nc, nu)."""
        idx = np.minimum(np.arange(self.np_), self.nc - 1)
        return u_blocks[idx]

    def last_problem(self) -> QpProblem | None:
        """The last QP handed to OSQP (for cross-checks with an independent solver)."""
        if not self._solved_once:
            return None
        qp = self._qp
        return QpProblem(
            P=self._p_cur, q=qp.q.copy(), A=self._A, l=qp.l.copy(), u=qp.u.copy(),
            scale=self._scale_tiled,
        )  # fmt: skip

    def solve(
        self,
        sensitivity: np.ndarray,
        affine: np.ndarray,
        reference: np.ndarray,
        input_prev: np.ndarray,
        warm_start: np.ndarray | None = None,
        *,
        update_hessian: bool = True,
    ) -> tuple[np.ndarray, QpInfo]:
        """Solve for U, shape (Nc, nu) in SI units.

        ``sensitivity`` (Np*ny, Np*nu) and ``affine`` (Np*ny,) predict the outputs
        ``Z = affine + sensitivity @ U_full`` for absolute SI inputs; ``reference`` is
        (Np*ny,); ``input_prev`` the input applied in the previous cycle (clamped into the
        bounds first so the QP is always feasible). ``warm_start`` (Nc, nu) SI, default: the
        previous solution shifted by one step. ``update_hessian=False`` keeps the factorised
        P of the previous solve (valid only when the sensitivity is unchanged, e.g. an LTI
        model): no refactorisation.
        """
        nu, qp = self.nu, self._qp
        s_c = self.block(np.asarray(sensitivity, dtype=float)) * self._scale_tiled
        u_prev = np.clip(np.asarray(input_prev, dtype=float), self.input_min, self.input_max)
        u_prev_s = u_prev / self.scale
        err0 = np.asarray(affine, dtype=float) - np.asarray(reference, dtype=float)
        qs = s_c * self._q_out[:, None]
        if not update_hessian and not self._hessian_set:
            update_hessian = True
        # P (Np*nu)^2 products, the costliest line here: only when it is handed to the solver
        p = 2.0 * (s_c.T @ qs) + self._p_const if update_hessian else self._p_last
        qp.q[:] = 2.0 * (qs.T @ err0) + self._q_prev_map @ u_prev_s
        qp.set_bounds(
            "increment", self._dmin_s[:nu] + u_prev_s, self._dmax_s[:nu] + u_prev_s, at=slice(0, nu)
        )
        self._p_cur, self._solved_once = p, True
        # a kept P was checked when it was handed over
        if update_hessian and not np.all(np.isfinite(p)):
            return np.full((self.nc, nu), np.nan), QpInfo(status=QpStatus.INVALID_PROBLEM)
        if update_hessian:
            qp.set_P(np.take(p, self._p_flat))
        warm_x = warm_y = None
        if warm_start is not None:
            warm_x = (np.asarray(warm_start, dtype=float).reshape(-1)) / self._scale_tiled
        elif (shifted := self.shifted_warm_start()) is not None:
            warm_x, warm_y = shifted
        sol = qp.solve(warm_x, warm_y, validate=True)
        info = sol.info
        if info.status == QpStatus.INVALID_PROBLEM:
            return np.full((self.nc, nu), np.nan), info
        if update_hessian:
            self._hessian_set = True
            self._p_last = p
        if info.status != QpStatus.SOLVED and not info.inexact:
            self.reset()
            return np.full((self.nc, nu), np.nan), info
        self._x_prev = sol.x
        self._y_prev = sol.y
        return (sol.x * self._scale_tiled).reshape(self.nc, nu), info
