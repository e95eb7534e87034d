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
from ecu.calib.limits import Limits
from ecu.calib.osqp_settings import OsqpSettings
from ecu.solvers.qp import Blocks, Qp, QpInfo, QpStatus

__all__ = [
    "INPUT_SCALE",
    "CondensedMpcQp",
    "InputLimits",
    "QpProblem",
    "condense",
    "feasible_limits",
    "input_bounds",
    "project",
    "trajectory_limits",
]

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


@dataclass(frozen=True)
class InputLimits:
    """Per-step bounds of one solve (eqs. 51-52 with values that change every cycle, e.g.
    the steering rate of the lateral-jerk envelope at the current speed), SI, each (Nc, nu):
    ``lo <= u_j <= hi`` and ``dlo <= u_j - u_{j-1} <= dhi`` (``u_{-1}``: the previous input)."""

    lo: np.ndarray
    hi: np.ndarray
    dlo: np.ndarray
    dhi: np.ndarray


def feasible_limits(limits: InputLimits, input_prev: np.ndarray) -> InputLimits:
    """The same constraints made feasible from ``input_prev`` and tight (plain floats: ~50 x
    faster than numpy on 2-vectors).

    Forward, each step's box is widened just enough that a sequence from ``input_prev`` can
    meet every bound: a previous input outside the box (the speed rose and the lateral
    envelope narrowed) is brought back at the largest allowed increment, as the output monitor
    does, instead of an infeasible QP. Backward, each box is then narrowed to the inputs from
    which the later boxes can still be reached (the same feasible set), so that the step-by-step
    :func:`project` always finds a point."""
    lo, hi = limits.lo.tolist(), limits.hi.tolist()
    dlo, dhi = limits.dlo.tolist(), limits.dhi.tolist()
    prev = np.asarray(input_prev, dtype=float).tolist()
    n = len(lo)
    for i in range(len(prev)):
        r_lo = r_hi = prev[i]
        for j in range(n):
            r_lo += dlo[j][i]
            r_hi += dhi[j][i]
            lj = lo[j][i] = min(lo[j][i], r_hi)
            hj = hi[j][i] = max(hi[j][i], r_lo)
            r_lo, r_hi = max(lj, r_lo), min(hj, r_hi)
        for j in range(n - 2, -1, -1):
            lo[j][i] = max(lo[j][i], lo[j + 1][i] - dhi[j + 1][i])
            hi[j][i] = min(hi[j][i], hi[j + 1][i] - dlo[j + 1][i])
    return InputLimits(np.array(lo), np.array(hi), limits.dlo, limits.dhi)


def project(u: np.ndarray, limits: InputLimits, input_prev: np.ndarray) -> np.ndarray:
    """``u`` (Nc, nu) made to meet ``limits`` exactly, step by step (each input clamped into
    its box and into the increment window of the one before). For :func:`feasible_limits`'
    output a point that meets them up to the solver's tolerance moves by that tolerance."""
    out = np.asarray(u, dtype=float).tolist()
    lo, hi = limits.lo.tolist(), limits.hi.tolist()
    dlo, dhi = limits.dlo.tolist(), limits.dhi.tolist()
    prev0 = np.asarray(input_prev, dtype=float).tolist()
    for i in range(len(prev0)):
        prev = prev0[i]
        for j in range(len(out)):
            a, b = prev + dlo[j][i], prev + dhi[j][i]
            w_lo, w_hi = max(lo[j][i], a), min(hi[j][i], b)
            if w_lo > w_hi:  # a box out of reach (or rounding): the increment bound wins
                w_lo = w_hi = min(max(0.5 * (w_lo + w_hi), a), b)
            prev = out[j][i] = min(max(out[j][i], w_lo), w_hi)
    return np.array(out)


def trajectory_limits(
    config: ControlConfig, limits: Limits | None, speed_mps: float, n_steps: int
) -> InputLimits:
    """This cycle's bounds of the trajectory MPCs' inputs (steering-wheel angle, wheel
    torque): Table A1's (eqs. 51-52) and, inside them, the run's limits less their margin
    (:mod:`ecu.calib.limits`) at the current speed: the lateral-acceleration envelope and the
    steering increment of the lateral-jerk envelope (ISO 11270) and the torque range and
    rates the output monitor enforces. ``limits`` None: Table A1's bounds alone."""
    b = input_bounds(config)
    lo, hi = b["input_min"].copy(), b["input_max"].copy()
    dlo, dhi = b["increment_min"].copy(), b["increment_max"].copy()
    if limits is not None:
        env = limits.mpc_steer_envelope_rad(speed_mps)
        step = limits.mpc_steer_step_rad(speed_mps)
        t_lo, t_hi = limits.mpc_torque_range_nm()
        t_down, t_up = limits.mpc_torque_step_nm()
        lo = np.maximum(lo, [-env, t_lo])
        hi = np.minimum(hi, [env, t_hi])
        dlo = np.maximum(dlo, [-step, -t_down])
        dhi = np.minimum(dhi, [step, t_up])
    t = (n_steps, 1)
    return InputLimits(np.tile(lo, t), np.tile(hi, t), np.tile(dlo, t), np.tile(dhi, t))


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

    def static_limits(self) -> InputLimits:
        """The bounds given at construction, per step (SI)."""
        t = (self.nc, 1)
        return InputLimits(
            np.tile(self.input_min, t),
            np.tile(self.input_max, t),
            np.tile(self._dmin_s[: self.nu] * self.scale, t),
            np.tile(self._dmax_s[: self.nu] * self.scale, t),
        )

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
        limits: InputLimits | None = None,
    ) -> tuple[np.ndarray, QpInfo]:
        """Solve for U, shape (Nc, nu) in SI units.

        ``sensitivity`` (Np*ny, Np*nu) and ``affine`` (Np*ny,) predict the outputs
        ``Z = affine + sensitivity @ U_full`` for absolute SI inputs; ``reference`` is
        (Np*ny,); ``input_prev`` the input applied in the previous cycle (the monitor's output,
        which may differ from the last solution). ``limits``: this cycle's per-step bounds
        (default: the constructor's), widened by :func:`feasible_limits` so that the QP is
        always feasible. The solution is projected onto them (:func:`project`): the solver's
        tolerance never reaches the bounds' owner (the output monitor). ``warm_start`` (Nc, nu)
        SI, default: the previous solution shifted by one step; either is projected onto this
        cycle's bounds first (a warm start stays feasible when the monitor changed the previous
        input). ``update_hessian=False`` keeps the factorised P of the previous solve (valid
        only when the sensitivity is unchanged, e.g. an LTI model): no refactorisation.
        """
        nu, qp = self.nu, self._qp
        s_c = self.block(np.asarray(sensitivity, dtype=float)) * self._scale_tiled
        u_prev = np.asarray(input_prev, dtype=float)
        lim = feasible_limits(limits if limits is not None else self.static_limits(), u_prev)
        u_prev_s = u_prev / self.scale
        err0 = np.asarray(affine, dtype=float) - np.asarray(reference, dtype=float)
        qs = s_c * self._q_out[:, None]
        if not update_hessian and not self._hessian_set:
            update_hessian = True
        # P (Np*nu)^2 products, the costliest line here: only when it is handed to the solver
        p = 2.0 * (s_c.T @ qs) + self._p_const if update_hessian else self._p_last
        qp.q[:] = 2.0 * (qs.T @ err0) + self._q_prev_map @ u_prev_s
        sc = self.scale
        qp.set_bounds("input", (lim.lo / sc).reshape(-1), (lim.hi / sc).reshape(-1))
        d_lo, d_hi = (lim.dlo / sc).reshape(-1), (lim.dhi / sc).reshape(-1)
        d_lo[:nu] += u_prev_s
        d_hi[:nu] += u_prev_s
        qp.set_bounds("increment", d_lo, d_hi)
        self._p_cur, self._solved_once = p, True
        # a kept P was checked when it was handed over
        if update_hessian and not np.all(np.isfinite(p)):
            return np.full((self.nc, nu), np.nan), QpInfo(status=QpStatus.INVALID_PROBLEM)
        if update_hessian:
            qp.set_P(np.take(p, self._p_flat))
        warm_x = warm_y = None
        if warm_start is not None:
            warm_x = np.asarray(warm_start, dtype=float).reshape(self.nc, nu)
        elif (shifted := self.shifted_warm_start()) is not None:
            warm_x = shifted[0].reshape(self.nc, nu) * sc
            warm_y = shifted[1]
        if warm_x is not None and np.all(np.isfinite(warm_x)):
            warm_x = (project(warm_x, lim, u_prev) / sc).reshape(-1)
        elif warm_x is not None:
            warm_x = None
        sol = qp.solve(warm_x, warm_y, validate=True)
        info = sol.info
        if info.status == QpStatus.INVALID_PROBLEM:
            return np.full((self.nc, nu), np.nan), info
        if update_hessian:
            self._hessian_set = True
            self._p_last = p
        if info.status != QpStatus.SOLVED and not info.inexact:
            # the budget ran out (or the solve failed): the next warm start is the last good
            # solution shifted once more, so that it stays aligned with time
            shifted = self.shifted_warm_start()
            if shifted is None:
                self.reset()
            else:
                self._x_prev, self._y_prev = shifted
            return np.full((self.nc, nu), np.nan), info
        u = project(sol.x.reshape(self.nc, nu) * sc, lim, u_prev)
        self._x_prev = (u / sc).reshape(-1)
        self._y_prev = sol.y
        return u, info
