"""Trajectory-following MPCs of the control layer (Cao et al. 2018, §3.3, eqs. 46-52).

One QP machinery, two prediction models:

* :class:`CondensedMpcQp` is the single QP builder: an output-tracking MPC condensed on the
  absolute inputs U (eq. 47, ``Z = a + S U``), cost eq. 48 (output errors, plus absolute-input
  and per-step increment weights), input bounds eq. 51 and increment bounds eq. 52. It owns
  one OSQP instance, set up once with a fixed sparsity pattern (P: full upper triangle, A:
  identity + bidiagonal difference operator, constant) and updated in place every cycle.
  Decision variables are scaled to rad and kN m (DESIGN.md §8).
* :class:`LtvMpc` linearises the 5-DOF model (:mod:`ecu.control.model`) around the previous solution
  shifted by one step (eq. 46), all Np points at once, discretises them with the
  linearly-implicit Euler step, condenses and solves. Outputs: lateral position in the local
  driver frame of eq. 34 and longitudinal speed; inputs: steering-wheel angle, wheel torque.
* :class:`Linear2DofMpc` is the comparison controller of §5.2: a linear bicycle model at
  constant speed (lateral only) in the same QP builder, plus a separate P speed loop.
* :func:`make_controller` selects by configuration; the third §5.2 baseline, MacAdam's
  preview driver model, lives in :mod:`ecu.control.macadam` (same interface, no QP).

Pure numerical code: no I/O, no clock. OSQP's own timing figures are returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Protocol

import numpy as np
import osqp
import scipy.sparse as sp

from ecu.calib.control_config import ControlConfig, OsqpSettings
from ecu.control.model import N_INPUTS, N_STATES, ModelParameters, S, discretise

#: Decision-variable scale per input: steering in rad, wheel torque in kN m.
INPUT_SCALE = np.array([1.0, 1000.0])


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


_ITERATE_STATUSES = (QpStatus.SOLVED, QpStatus.MAX_ITER_REACHED, QpStatus.SOLVED_INACCURATE)
"""Outcomes whose iterate is a candidate solution (the last two only under the budget policy)."""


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
class QpProblem:
    """The last QP in OSQP form ``min 1/2 x'Px + q'x, l <= Ax <= u`` (scaled variables)."""

    P: np.ndarray
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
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


class CondensedMpcQp:
    """Output-tracking MPC QP condensed on absolute inputs, solved by one OSQP instance.

    Cost (eq. 48, scaled units)::

        sum_i |z_i - r_i|^2_Q + sum_j |u_j|^2_R + sum_j |u_j - u_{j-1}|^2_Rd

    subject to ``u_min <= u_j <= u_max`` (eq. 51) and ``du_min <= u_j - u_{j-1} <= du_max``
    (eq. 52), ``u_{-1}`` being the previously applied input. Inputs after the control horizon
    Nc are held at ``u_{Nc-1}``.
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
        # P pattern: full upper triangle in CSC order (explicit entries even if zero).
        cols = np.repeat(np.arange(nv), np.arange(1, nv + 1))
        rows = np.concatenate([np.arange(j + 1) for j in range(nv)])
        self._p_rows, self._p_cols = rows, cols
        indptr = np.concatenate(([0], np.cumsum(np.arange(1, nv + 1))))
        p0 = np.eye(nv) + 1e-2  # PD with every pattern entry non-zero
        self._p_pattern = (rows.astype(np.int64), indptr.astype(np.int64))
        p_init = sp.csc_matrix((p0[rows, cols], rows, indptr), shape=(nv, nv))
        self._l = np.concatenate((self._umin_s, self._dmin_s))
        self._u = np.concatenate((self._umax_s, self._dmax_s))
        self._solver = osqp.OSQP()
        self._solver.setup(
            p_init,
            np.zeros(nv),
            self._A.copy(),
            self._l.copy(),
            self._u.copy(),
            **settings.as_kwargs(),
        )
        self._accept_residual = float(settings.accept_max_iter_residual)
        self._x_prev: np.ndarray | None = None
        self._y_prev: np.ndarray | None = None
        self._last: QpProblem | None = None
        self._hessian_set = False
        self._p_last = p0

    @property
    def n_variables(self) -> int:
        return self.n

    def reset(self) -> None:
        """Forget the warm start (next solve starts cold)."""
        self._x_prev = None
        self._y_prev = None

    def shifted_warm_start(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The last primal and dual solution (scaled) shifted by one step, the last block
        held: the default warm start of the next solve; None after a reset."""
        if self._x_prev is None:
            return None
        nu, nv, x, y = self.nu, self.n, self._x_prev, self._y_prev
        x_ws = np.concatenate((x[nu:], x[-nu:]))
        y_ws = np.concatenate((y[nu:nv], y[nv - nu : nv], y[nv + nu :], y[-nu:]))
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
        return self._last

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
        nu, nv = self.nu, self.n
        s_c = self.block(np.asarray(sensitivity, dtype=float)) * self._scale_tiled
        u_prev = np.clip(np.asarray(input_prev, dtype=float), self.input_min, self.input_max)
        u_prev_s = u_prev / self.scale
        err0 = np.asarray(affine, dtype=float) - np.asarray(reference, dtype=float)
        qs = s_c * self._q_out[:, None]
        if not update_hessian and not self._hessian_set:
            update_hessian = True
        # P (Np*nu)^2 products, the costliest line here: only when it is handed to the solver
        p = 2.0 * (s_c.T @ qs) + self._p_const if update_hessian else self._p_last
        q = 2.0 * (qs.T @ err0) + self._q_prev_map @ u_prev_s
        l = self._l.copy()
        u = self._u.copy()
        l[nv : nv + nu] = self._dmin_s[:nu] + u_prev_s
        u[nv : nv + nu] = self._dmax_s[:nu] + u_prev_s
        self._last = QpProblem(P=p, q=q, A=self._A, l=l, u=u, scale=self._scale_tiled)
        # a kept P was checked when it was handed over
        p_ok = not update_hessian or np.all(np.isfinite(p))
        if not (p_ok and np.all(np.isfinite(q))) or np.any(l > u):
            return np.full((self.nc, nu), np.nan), QpInfo(status=QpStatus.INVALID_PROBLEM)
        if update_hessian:
            px = np.ascontiguousarray(p[self._p_rows, self._p_cols])
            self._solver.update(q=q.copy(), l=l, u=u, Px=px)
            self._hessian_set = True
            self._p_last = p
        else:
            self._solver.update(q=q.copy(), l=l, u=u)
        if warm_start is not None:
            x_ws = (np.asarray(warm_start, dtype=float).reshape(-1)) / self._scale_tiled
            self._solver.warm_start(x=x_ws)
        elif (shifted := self.shifted_warm_start()) is not None:
            self._solver.warm_start(x=shifted[0], y=shifted[1])
        try:
            res = self._solver.solve(raise_error=False)
        except Exception:  # noqa: BLE001 - any solver failure is reported, never raised
            self.reset()
            return np.full((self.nc, nu), np.nan), QpInfo(status=QpStatus.SOLVER_ERROR)
        status = QpStatus.from_osqp(res.info.status_val)
        x = np.array(res.x, dtype=float)
        if status in _ITERATE_STATUSES and not np.all(np.isfinite(x)):
            status = QpStatus.NON_FINITE_SOLUTION
        inexact = (
            status in _ITERATE_STATUSES[1:]
            and self._accept_residual > 0.0
            and float(res.info.prim_res) <= self._accept_residual
        )
        info = QpInfo(
            status=status,
            iterations=int(res.info.iter),
            objective=float(res.info.obj_val),
            primal_residual=float(res.info.prim_res),
            dual_residual=float(res.info.dual_res),
            solve_time_s=float(res.info.solve_time),
            update_time_s=float(res.info.update_time),
            run_time_s=float(res.info.run_time),
            inexact=inexact,
        )
        if status != QpStatus.SOLVED and not inexact:
            self.reset()
            return np.full((self.nc, nu), np.nan), info
        self._x_prev = x
        self._y_prev = np.array(res.y, dtype=float)
        return (x * self._scale_tiled).reshape(self.nc, nu), info


@dataclass(frozen=True)
class MpcReference:
    """Np-step references: lateral position in the local frame of eq. 34 [m], speed [m/s]."""

    lateral_m: np.ndarray
    speed_mps: np.ndarray

    def __post_init__(self) -> None:
        if self.lateral_m.shape != self.speed_mps.shape or self.lateral_m.ndim != 1:
            raise ValueError("lateral_m and speed_mps must be 1-D arrays of equal length")


@dataclass(frozen=True)
class MpcSolution:
    """Result of one MPC cycle.

    ``inputs`` (Nc, 2): steering-wheel angle [rad] and wheel torque [N m] for the next Nc
    cycles (NaN if the QP failed); ``predicted_outputs`` (Np, 2): lateral position [m] and
    speed [m/s] predicted for those inputs, in the local frame of the cycle.
    """

    inputs: np.ndarray
    predicted_outputs: np.ndarray
    qp: QpInfo
    linearisation_points: int = 0
    predicted_states: np.ndarray | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.qp.ok


class TrajectoryController(Protocol):
    """What the control facade needs from a trajectory-following MPC."""

    prediction_horizon: int
    control_horizon: int

    def step(
        self, state: np.ndarray, reference: MpcReference, input_prev: np.ndarray
    ) -> MpcSolution: ...

    def reset(self) -> None: ...


def _world_to_local(
    xw: np.ndarray, yw: np.ndarray, psi_w: np.ndarray, pose: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 34: world points into the driver frame at pose (x_v, y_v, psi_v)."""
    xv, yv, psv = pose
    c, s = np.cos(psv), np.sin(psv)
    dx, dy = xw - xv, yw - yv
    return c * dx + s * dy, -s * dx + c * dy, psi_w - psv


def _local_to_world(
    xl: np.ndarray, yl: np.ndarray, psi_l: np.ndarray, pose: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xv, yv, psv = pose
    c, s = np.cos(psv), np.sin(psv)
    return xv + c * xl - s * yl, yv + s * xl + c * yl, psi_l + psv


def _bounds_arrays(config: ControlConfig) -> dict[str, np.ndarray]:
    b = config.bounds
    return {
        "input_min": np.array([-b.steer_max_rad, b.wheel_torque_min_nm]),
        "input_max": np.array([b.steer_max_rad, b.wheel_torque_max_nm]),
        "increment_min": np.array([-b.steer_increment_max_rad, b.wheel_torque_increment_min_nm]),
        "increment_max": np.array([b.steer_increment_max_rad, b.wheel_torque_increment_max_nm]),
    }


class LtvMpc:
    """LTV-MPC on the nonlinear 5-DOF model (§3.3).

    Every cycle: linearise the model at the Np points of the previous predicted trajectory
    shifted by one step (the first point replaced by the measured state), discretise with
    the linearly-implicit Euler step, condense the deviation dynamics (including the defects
    between consecutive points, so an inconsistent guess is still a correct affine model),
    and solve the QP. The solution's linear prediction is kept as the next guess.
    """

    #: output indices into the state vector: lateral position (eq. 34 frame), speed
    OUTPUTS = (S.Y, S.U)

    def __init__(self, config: ControlConfig, params: ModelParameters) -> None:
        c = config.ltv_mpc
        self.ts = config.sample_time_s
        self.prediction_horizon = config.prediction_horizon
        self.control_horizon = config.control_horizon
        self.params = params
        self.qp = CondensedMpcQp(
            n_inputs=N_INPUTS,
            n_outputs=2,
            prediction_horizon=self.prediction_horizon,
            control_horizon=self.control_horizon,
            input_scale=INPUT_SCALE,
            output_weight=np.array([c.lateral_position_weight, c.speed_weight]),
            input_weight=np.array([c.steer_weight, c.torque_weight]),
            increment_weight=np.array([c.steer_increment_weight, c.torque_increment_weight]),
            settings=config.osqp,
            **_bounds_arrays(config),
        )
        self._traj_world: np.ndarray | None = None  # (Np+1, 8), poses in world
        self._inputs: np.ndarray | None = None  # (Np, 2)
        self._age = 0

    def reset(self) -> None:
        self._traj_world = None
        self._inputs = None
        self._age = 0
        self.qp.reset()

    def _initial_guess(self, x_loc: np.ndarray, input_prev: np.ndarray):
        """Cold start: the current motion held (speeds, yaw rate and wheel speeds constant,
        the pose integrated along the resulting arc) with the previous input held.

        Any guess is a valid linearisation trajectory (eq. 46 carries its defects); this one
        is vectorised. A step-by-step nonlinear roll-out costs ~10 ms at Np = 50 and made the
        first solve after start-up the slowest cycle of a run."""
        npred = self.prediction_horizon
        t = self.ts * np.arange(npred + 1)
        traj = np.tile(np.asarray(x_loc, dtype=float), (npred + 1, 1))
        u, v, r = x_loc[S.U], x_loc[S.V], x_loc[S.R]
        psi = x_loc[S.PSI] + r * t
        traj[:, S.PSI] = psi
        # exact integral of the body-frame velocity along the arc (midpoint rule per step)
        psi_mid = 0.5 * (psi[1:] + psi[:-1])
        dx = (u * np.cos(psi_mid) - v * np.sin(psi_mid)) * self.ts
        dy = (u * np.sin(psi_mid) + v * np.cos(psi_mid)) * self.ts
        traj[1:, S.X] = x_loc[S.X] + np.cumsum(dx)
        traj[1:, S.Y] = x_loc[S.Y] + np.cumsum(dy)
        w = np.asarray(input_prev, dtype=float)
        return traj, np.tile(w, (npred, 1))

    def linearisation_trajectory(
        self, state: np.ndarray, input_prev: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Guess trajectory (Np+1, 8) in the local frame and inputs (Np, 2)."""
        pose = (float(state[S.X]), float(state[S.Y]), float(state[S.PSI]))
        x_loc = np.array(state, dtype=float)
        x_loc[[S.X, S.Y, S.PSI]] = 0.0
        npred = self.prediction_horizon
        if self._traj_world is None or self._age >= npred:
            return self._initial_guess(x_loc, input_prev)
        k = self._age
        idx = np.minimum(np.arange(k, k + npred + 1), npred)
        traj = self._traj_world[idx].copy()
        traj[:, S.X], traj[:, S.Y], traj[:, S.PSI] = _world_to_local(
            traj[:, S.X], traj[:, S.Y], traj[:, S.PSI], pose
        )
        traj[0] = x_loc
        inputs = self._inputs[np.minimum(np.arange(k, k + npred), npred - 1)]
        return traj, inputs

    def step(
        self, state: np.ndarray, reference: MpcReference, input_prev: np.ndarray
    ) -> MpcSolution:
        """One MPC cycle. ``state`` is the 8-vector with the world pose (X, Y, psi)."""
        state = np.asarray(state, dtype=float)
        npred, ny = self.prediction_horizon, 2
        if state.shape != (N_STATES,) or reference.lateral_m.shape != (npred,):
            raise ValueError(
                f"expected state ({N_STATES},) and references ({npred},), got {state.shape} "
                f"and {reference.lateral_m.shape}"
            )
        pose = (float(state[S.X]), float(state[S.Y]), float(state[S.PSI]))
        traj, u_lin = self.linearisation_trajectory(state, input_prev)
        # eq. 46 at all Np points at once
        x_next, ad, bd = discretise(traj[:-1], u_lin, self.params, self.ts)
        traj[-1] = x_next[-1]
        defect = x_next - traj[1:]
        sx, free = condense(ad, bd, defect, np.zeros(N_STATES))
        out = list(self.OUTPUTS)
        sens = sx[:, out, :].reshape(npred * ny, npred * N_INPUTS)
        z_lin = (traj[1:, out] + free[:, out]).reshape(-1)
        affine = z_lin - sens @ u_lin.reshape(-1)
        ref = np.column_stack((reference.lateral_m, reference.speed_mps)).reshape(-1)
        u_blocks, info = self.qp.solve(sens, affine, ref, input_prev)
        self._age += 1
        if not info.ok:
            return MpcSolution(
                inputs=u_blocks,
                predicted_outputs=np.full((npred, ny), np.nan),
                qp=info,
                linearisation_points=npred,
            )
        u_full = self.qp.expand(u_blocks)
        du = (u_full - u_lin).reshape(-1)
        pred = traj.copy()
        pred[1:] += free + sx @ du
        pred_world = pred.copy()
        pred_world[:, S.X], pred_world[:, S.Y], pred_world[:, S.PSI] = _local_to_world(
            pred[:, S.X], pred[:, S.Y], pred[:, S.PSI], pose
        )
        self._traj_world = pred_world
        self._inputs = u_full
        self._age = 1
        return MpcSolution(
            inputs=u_blocks,
            predicted_outputs=pred[1:, out],
            qp=info,
            linearisation_points=npred,
            predicted_states=pred,
        )


def zoh_expm(m: np.ndarray, order: int = 10) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small dense matrices;
    scipy's Pade ``expm`` costs milliseconds per call on 5x5 in this setting)."""
    norm = float(np.max(np.sum(np.abs(m), axis=1)))
    squarings = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    a = m / (2.0**squarings)
    term = np.eye(m.shape[0])
    out = term.copy()
    for k in range(1, order + 1):
        term = term @ a / k
        out += term
    for _ in range(squarings):
        out = out @ out
    return out


def bicycle_lateral_model(
    params: ModelParameters, cf_npr: float, cr_npr: float, speed_mps: float
) -> tuple[np.ndarray, np.ndarray]:
    """Linear 2-DOF bicycle model at constant speed ``speed_mps`` (> 0), local frame.

    States ``[v, r, psi, Y]``, input the steering-wheel angle (road-wheel angle = input / G),
    axle cornering stiffnesses ``cf_npr``, ``cr_npr`` [N/rad], small-angle kinematics
    ``Y' = u psi + v``. Returns (A 4x4, B 4x1).
    """
    p, u = params, float(speed_mps)
    cf, cr, m, iz, a, b, g = (
        cf_npr, cr_npr, p.mass_kg, p.yaw_inertia_kgm2, p.a_m, p.b_m, p.steering_ratio,
    )  # fmt: skip
    A = np.array(
        [
            [-(cf + cr) / (m * u), (b * cr - a * cf) / (m * u) - u, 0.0, 0.0],
            [(b * cr - a * cf) / (iz * u), -(a * a * cf + b * b * cr) / (iz * u), 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [1.0, 0.0, u, 0.0],
        ]
    )
    B = np.array([[cf / (m * g)], [a * cf / (iz * g)], [0.0], [0.0]])
    return A, B


@dataclass(frozen=True)
class SpeedLoop:
    """The baselines' P speed loop: wheel torque ``r_w (m a + F_res(u))`` for
    ``a = K (u_ref - u)`` clipped to the acceleration limits, then to the torque bounds."""

    params: ModelParameters
    gain_per_s: float
    accel_min_mps2: float
    accel_max_mps2: float
    torque_bounds_nm: tuple[float, float]

    @classmethod
    def from_config(cls, params: ModelParameters, cfg, torque_bounds_nm) -> SpeedLoop:
        """``cfg``: a baseline's section (``speed_gain_per_s``, ``accel_min/max_mps2``)."""
        return cls(
            params,
            cfg.speed_gain_per_s,
            cfg.accel_min_mps2,
            cfg.accel_max_mps2,
            (float(torque_bounds_nm[0]), float(torque_bounds_nm[1])),
        )

    def torque(self, speed_mps: float, speed_ref_mps: float) -> float:
        p = self.params
        accel = float(
            np.clip(
                self.gain_per_s * (speed_ref_mps - speed_mps),
                self.accel_min_mps2,
                self.accel_max_mps2,
            )
        )
        torque = p.wheel_radius_m * (p.mass_kg * accel + float(p.driving_resistance_n(speed_mps)))
        return float(np.clip(torque, *self.torque_bounds_nm))


class Linear2DofMpc:
    """Linear 2-DOF bicycle MPC at constant speed (lateral) + P speed loop (§5.2 baseline).

    Lateral states ``[v, r, psi, Y]`` in the local frame, linear tyres with the cornering
    stiffness of eq. 37 at zero slip, small-angle kinematics ``Y' = u psi + v``, exact
    zero-order-hold discretisation at the current speed (floored). The wheel torque is
    ``r_w (m a + F_res(u))`` with ``a = K (u_ref - u)`` clipped, held over the horizon.
    """

    def __init__(self, config: ControlConfig, params: ModelParameters) -> None:
        c = config.linear_mpc_2dof
        self.cfg = c
        self.ts = config.sample_time_s
        self.prediction_horizon = config.prediction_horizon
        self.control_horizon = config.control_horizon
        self.params = params
        bounds = _bounds_arrays(config)
        self.speed_loop = SpeedLoop.from_config(
            params, self.cfg, (bounds["input_min"][1], bounds["input_max"][1])
        )
        self.qp = CondensedMpcQp(
            n_inputs=1,
            n_outputs=1,
            prediction_horizon=self.prediction_horizon,
            control_horizon=self.control_horizon,
            input_scale=INPUT_SCALE[:1],
            output_weight=np.array([c.lateral_position_weight]),
            input_weight=np.array([c.steer_weight]),
            increment_weight=np.array([c.steer_increment_weight]),
            settings=config.osqp,
            **{k: v[:1] for k, v in bounds.items()},
        )
        self._cf, self._cr = params.cornering_stiffness_npr(0.0)

    def reset(self) -> None:
        self.qp.reset()

    def lateral_model(self, speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
        """Continuous bicycle model (A 4x4, B 4x1) at ``speed_mps`` (floored)."""
        u = max(float(speed_mps), self.cfg.speed_floor_mps)
        return bicycle_lateral_model(self.params, self._cf, self._cr, u)

    def step(
        self, state: np.ndarray, reference: MpcReference, input_prev: np.ndarray
    ) -> MpcSolution:
        state = np.asarray(state, dtype=float)
        npred = self.prediction_horizon
        if state.shape != (N_STATES,) or reference.lateral_m.shape != (npred,):
            raise ValueError("expected state (8,) and references (Np,)")
        A, B = self.lateral_model(state[S.U])
        aug = np.zeros((5, 5))
        aug[:4, :4] = A
        aug[:4, 4:] = B
        e = zoh_expm(aug * self.ts)
        ad, bd = e[:4, :4], e[:4, 4:]
        sx, free = condense(
            np.broadcast_to(ad, (npred, 4, 4)),
            np.broadcast_to(bd, (npred, 4, 1)),
            np.zeros((npred, 4)),
            np.array([state[S.V], state[S.R], 0.0, 0.0]),
        )
        sens = sx[:, 3, :]
        steer, info = self.qp.solve(sens, free[:, 3], reference.lateral_m, input_prev[:1])
        # separate P speed loop
        u = float(state[S.U])
        torque = self.speed_loop.torque(u, float(reference.speed_mps[0]))
        inputs = np.column_stack((steer[:, 0], np.full(self.control_horizon, torque)))
        if not info.ok:
            return MpcSolution(inputs, np.full((npred, 2), np.nan), info, npred)
        y_pred = free[:, 3] + sens @ self.qp.expand(steer)[:, 0]
        outputs = np.column_stack((y_pred, np.full(npred, u)))
        return MpcSolution(inputs, outputs, info, npred)


def make_controller(config: ControlConfig, params: ModelParameters) -> TrajectoryController:
    """The trajectory controller selected by ``config.controller``."""
    if config.controller == "ltv_mpc":
        return LtvMpc(config, params)
    if config.controller == "linear_mpc_2dof":
        return Linear2DofMpc(config, params)
    if config.controller == "macadam_preview":
        from ecu.control.macadam import MacadamPreviewDriver  # imports this module

        return MacadamPreviewDriver(config, params)
    raise ValueError(f"unknown controller {config.controller!r}")
