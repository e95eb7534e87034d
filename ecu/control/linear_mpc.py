"""Linear 2-DOF bicycle MPC at constant speed + P speed loop (Cao et al. 2018, §5.2 baseline).

The lateral prediction is the linear bicycle model of :mod:`ecu.control.bicycle_model`,
discretised exactly (zero-order hold) at the current speed, in the QP of
:class:`ecu.control.condensed_mpc.CondensedMpcQp`; the speed is held by
:class:`ecu.control.speed_loop.SpeedLoop`.
"""

from __future__ import annotations

import numpy as np

from ecu.calib.control_config import ControlConfig
from ecu.calib.limits import Limits
from ecu.control.bicycle_model import bicycle_lateral_model, zoh_expm
from ecu.control.condensed_mpc import (
    INPUT_SCALE,
    CondensedMpcQp,
    InputLimits,
    condense,
    input_bounds,
    trajectory_limits,
)
from ecu.control.interface import MpcReference, MpcSolution
from ecu.control.model import N_STATES, ModelParameters, S
from ecu.control.speed_loop import SpeedLoop

__all__ = ["Linear2DofMpc"]


class Linear2DofMpc:
    """Linear 2-DOF bicycle MPC at constant speed (lateral) + P speed loop (§5.2 baseline).

    Lateral states ``[v, r, psi, Y]`` in the local frame, linear tyres with the cornering
    stiffness of eq. 37 at zero slip, small-angle kinematics ``Y' = u psi + v``, exact
    zero-order-hold discretisation at the current speed (floored). The wheel torque is
    ``r_w (m a + F_res(u))`` with ``a = K (u_ref - u)`` clipped, held over the horizon.
    """

    def __init__(
        self, config: ControlConfig, params: ModelParameters, limits: Limits | None = None
    ) -> None:
        c = config.linear_mpc_2dof
        self.cfg = c
        self.config = config
        self.limits = limits
        self.ts = config.sample_time_s
        self.prediction_horizon = config.prediction_horizon
        self.control_horizon = config.control_horizon
        self.params = params
        bounds = input_bounds(config)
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
        lim = trajectory_limits(self.config, self.limits, float(state[S.U]), self.control_horizon)
        steer_lim = InputLimits(lim.lo[:, :1], lim.hi[:, :1], lim.dlo[:, :1], lim.dhi[:, :1])
        steer, info = self.qp.solve(
            sens, free[:, 3], reference.lateral_m, input_prev[:1], limits=steer_lim
        )
        # separate P speed loop
        u = float(state[S.U])
        torque = self.speed_loop.torque(u, float(reference.speed_mps[0]))
        inputs = np.column_stack((steer[:, 0], np.full(self.control_horizon, torque)))
        if not info.usable:
            return MpcSolution(inputs, np.full((npred, 2), np.nan), info, npred)
        y_pred = free[:, 3] + sens @ self.qp.expand(steer)[:, 0]
        outputs = np.column_stack((y_pred, np.full(npred, u)))
        return MpcSolution(inputs, outputs, info, npred)
