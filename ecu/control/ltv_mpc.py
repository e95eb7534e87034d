"""LTV-MPC on the nonlinear 5-DOF model (Cao et al. 2018, §3.3, eqs. 46-52).

Every cycle the 5-DOF model (:mod:`ecu.control.model`) is linearised around the previous
solution shifted by one step (eq. 46), all Np points at once, discretised with the
linearly-implicit Euler step, condensed (eq. 47) and solved as the QP of
:class:`ecu.control.condensed_mpc.CondensedMpcQp`. Outputs: lateral position in the local
driver frame of eq. 34 and longitudinal speed; inputs: steering-wheel angle, wheel torque.

Pure numerical code: no I/O, no clock. OSQP's own timing figures are returned.
"""

from __future__ import annotations

import numpy as np

from ecu.calib.control_config import ControlConfig
from ecu.calib.limits import Limits
from ecu.control.condensed_mpc import (
    INPUT_SCALE,
    CondensedMpcQp,
    condense,
    input_bounds,
    trajectory_limits,
)
from ecu.control.interface import MpcReference, MpcSolution
from ecu.control.model import N_INPUTS, N_STATES, ModelParameters, S, discretise

__all__ = ["LtvMpc"]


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

    def __init__(
        self, config: ControlConfig, params: ModelParameters, limits: Limits | None = None
    ) -> None:
        c = config.ltv_mpc
        self.config = config
        self.limits = limits
        """The run's limits (:mod:`ecu.calib.limits`): the QP's steering and torque bounds at
        the current speed are the output monitor's, less its margin. None: Table A1's."""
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
            **input_bounds(config),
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
        if self._traj_world is None or self._inputs is None or self._age >= npred:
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
        limits = trajectory_limits(
            self.config, self.limits, float(state[S.U]), self.control_horizon
        )
        u_blocks, info = self.qp.solve(sens, affine, ref, input_prev, limits=limits)
        self._age += 1
        if not info.usable:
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
