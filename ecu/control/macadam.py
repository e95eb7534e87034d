"""MacAdam's optimal preview driver model (refs. 6, 7 of Cao et al. 2018; paper §5.2 baseline).

MacAdam (1980, 1981: "Application of an optimal preview control for simulation of closed-loop
automobile driving") models the driver as choosing, at each instant t, the steering angle δ
that, *held constant over the preview interval* (t, t + T], minimises the previewed squared
lateral error of a linear vehicle model:

    x' = F x + g δ,   y = mᵀ x,
    y(t + η) = mᵀ e^{Fη} x(t) + d(η) δ,     d(η) = mᵀ ∫_0^η e^{Fσ} dσ g,
    J(δ) = Σ_i w_i [f(t + η_i) - y(t + η_i)]²      (f: the previewed path)
    δ° = Σ_i w_i d(η_i) [f(t + η_i) - mᵀ e^{Fη_i} x(t)] / Σ_i w_i d(η_i)²

With a single preview point (η_1 = T, MacAdam's single-point preview) this is
δ° = [f(t + T) - mᵀ e^{FT} x(t)] / d(T): the steering that puts the model on the path exactly
T ahead. ``preview_points`` = n > 1 samples the window at η_i = i T / n with equal weights
(his discrete preview interval). The driver's own dynamics follow: a transport delay τ (dead
time, whole control cycles) and a first-order neuromuscular lag T_L, discretised exactly
(δ_k = δ_{k-1} + (1 - e^{-Ts/T_L}) (δ°_{k-n_τ} - δ_{k-1})). The delay is not compensated
inside the law: the preview time covers it, as in the textbook model.

Implemented here as the textbook method, in the ECU's conventions: the linear model is the
2-DOF bicycle model of the linear-MPC baseline
(:func:`ecu.control.bicycle_model.bicycle_lateral_model`, states [v, r, ψ, Y] in the vehicle
frame of eq. 34 at t, so Y(t) = ψ(t) = 0; input the steering-wheel angle; cornering stiffness
of eq. 37 at zero slip; the current speed, floored), and f is the controller's reference: the
plan marched along at the plan speed and expressed in the same frame
(``MpcReference.lateral_m``, sampled every Ts up to Np Ts ≥ T). The speed is held by the linear
baseline's P loop (:class:`ecu.control.speed_loop.SpeedLoop`).

Pure numerical code: no I/O, no clock. The output is an
:class:`ecu.control.interface.MpcSolution` like the MPCs' (``qp`` reports SOLVED with zero
iterations; INVALID_PROBLEM when the law is undefined) and goes through the same output monitor.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from ecu.calib.control_config import ControlConfig
from ecu.control.bicycle_model import bicycle_lateral_model, zoh_expm
from ecu.control.interface import MpcReference, MpcSolution
from ecu.control.model import N_STATES, ModelParameters, S
from ecu.control.speed_loop import SpeedLoop
from ecu.solvers.qp import QpInfo, QpStatus

__all__ = ["MacadamPreviewDriver", "preview_gain"]


def preview_gain(
    a: np.ndarray, b: np.ndarray, preview_times_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Free-response rows and steering gains of the previewed lateral position Y.

    For each preview instant η_i returns ``mᵀ e^{Fη_i}`` (rows of shape (n, 4)) and
    ``d(η_i) = mᵀ ∫_0^η_i e^{Fσ} dσ g`` (shape (n,)), m selecting Y (state 3). The instants
    must be equally spaced from 0 (η_i = i η_1): one matrix exponential, then powers.
    """
    eta = np.asarray(preview_times_s, dtype=float)
    n = eta.size
    if n < 1 or not np.all(np.isfinite(eta)) or eta[0] <= 0:
        raise ValueError("preview instants must be finite and > 0")
    if n > 1 and np.max(np.abs(eta - eta[0] * np.arange(1, n + 1))) > 1e-9 * eta[-1]:
        raise ValueError("preview instants must be equally spaced from 0")
    aug = np.zeros((5, 5))
    aug[:4, :4] = a
    aug[:4, 4:] = b
    step = zoh_expm(aug * eta[0])
    power = np.eye(5)
    rows = np.empty((n, 4))
    gains = np.empty(n)
    for i in range(n):
        power = power @ step  # e^{M η_i}
        rows[i] = power[3, :4]
        gains[i] = power[3, 4]
    return rows, gains


class MacadamPreviewDriver:
    """MacAdam's optimal preview driver model (module docstring), a trajectory controller
    with the interface of the MPCs (:class:`ecu.control.interface.TrajectoryController`)."""

    def __init__(self, config: ControlConfig, params: ModelParameters) -> None:
        c = config.macadam_preview
        self.cfg = c
        self.ts = config.sample_time_s
        self.prediction_horizon = config.prediction_horizon
        self.control_horizon = config.control_horizon
        if c.preview_time_s > self.prediction_horizon * self.ts * (1 + 1e-9):
            raise ValueError("preview_time_s exceeds the reference horizon Np * Ts")
        self.params = params
        b = config.bounds
        self.speed_loop = SpeedLoop.from_config(
            params, self.cfg, (b.wheel_torque_min_nm, b.wheel_torque_max_nm)
        )
        self._steer_max = b.steer_max_rad
        self._cf, self._cr = params.cornering_stiffness_npr(0.0)
        n = c.preview_points
        self.preview_times_s = c.preview_time_s * np.arange(1, n + 1) / n
        self.delay_steps = int(round(c.transport_delay_s / self.ts))
        self.lag_alpha = (
            1.0 - math.exp(-self.ts / c.lag_time_constant_s) if c.lag_time_constant_s > 0 else 1.0
        )
        self._ref_times = self.ts * np.arange(1, self.prediction_horizon + 1)
        self._decisions: deque[float] | None = None
        self.last_decision_rad = math.nan
        """The driver's undelayed, unlagged optimal steering δ° of the last step."""

    def reset(self) -> None:
        self._decisions = None
        self.last_decision_rad = math.nan

    def optimal_steer(
        self, lateral_speed_mps: float, yaw_rate_radps: float, speed_mps: float, path_m: np.ndarray
    ) -> float:
        """δ° [rad, steering wheel] for the previewed path ``path_m`` (its lateral positions at
        the preview instants, vehicle frame)."""
        u = max(float(speed_mps), self.cfg.speed_floor_mps)
        a, b = bicycle_lateral_model(self.params, self._cf, self._cr, u)
        rows, gains = preview_gain(a, b, self.preview_times_s)
        x0 = np.array([lateral_speed_mps, yaw_rate_radps, 0.0, 0.0])
        err = np.asarray(path_m, dtype=float) - rows @ x0
        den = float(gains @ gains)
        if not (den > 1e-12 and np.all(np.isfinite(err))):
            raise ValueError("preview law undefined (zero steering gain or non-finite path)")
        return float(gains @ err) / den

    def step(
        self, state: np.ndarray, reference: MpcReference, input_prev: np.ndarray
    ) -> MpcSolution:
        """One control cycle. ``state`` is the 8-vector of :mod:`ecu.control.model` (world pose),
        ``input_prev`` the command applied in the previous cycle (the lag's state)."""
        state = np.asarray(state, dtype=float)
        npred, nc = self.prediction_horizon, self.control_horizon
        if state.shape != (N_STATES,) or reference.lateral_m.shape != (npred,):
            raise ValueError(
                f"expected state ({N_STATES},) and references ({npred},), got {state.shape} "
                f"and {reference.lateral_m.shape}"
            )
        steer_prev = float(np.clip(input_prev[0], -self._steer_max, self._steer_max))
        u = float(state[S.U])
        f = np.interp(self.preview_times_s, self._ref_times, reference.lateral_m)
        try:
            decision = self.optimal_steer(state[S.V], state[S.R], u, f)
        except ValueError:
            nan = np.full((nc, 2), np.nan)
            return MpcSolution(nan, np.full((npred, 2), np.nan), QpInfo(QpStatus.INVALID_PROBLEM))
        self.last_decision_rad = decision
        if self._decisions is None:
            self._decisions = deque([steer_prev] * self.delay_steps, maxlen=self.delay_steps + 1)
        self._decisions.append(decision)
        delayed = self._decisions.popleft()  # the decision of delay_steps cycles ago
        steer = steer_prev + self.lag_alpha * (delayed - steer_prev)
        steer = float(np.clip(steer, -self._steer_max, self._steer_max))
        torque = self.speed_loop.torque(u, float(reference.speed_mps[0]))
        inputs = np.column_stack((np.full(nc, steer), np.full(nc, torque)))
        # the model's lateral position over the horizon with the applied steering held
        a, b = bicycle_lateral_model(
            self.params, self._cf, self._cr, max(u, self.cfg.speed_floor_mps)
        )
        rows, gains = preview_gain(a, b, self._ref_times)
        y_pred = rows @ np.array([state[S.V], state[S.R], 0.0, 0.0]) + gains * steer
        outputs = np.column_stack((y_pred, np.full(npred, u)))
        return MpcSolution(inputs, outputs, QpInfo(status=QpStatus.SOLVED), 0)
