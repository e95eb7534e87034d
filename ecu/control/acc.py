"""ACC MPC of the following mode (Cao et al. 2018, §2.3, eqs. 29-33).

States (eq. 29): headway error ``dd = d_des - (s_p - s_h)`` with ``d_des = L_v + d_0 + v_h
tau_d`` (positive: too close) and relative speed ``dv = v_p - v_h``. Dynamics (eq. 30)::

    dd' = -dv + tau_d a_h,      dv' = a_p - a_h

discretised exactly for piecewise-constant accelerations (zero-order hold). Cost (eq. 32):
``sum w1 dd^2 + w2 dv^2 + w3 a_h^2``, plus (deviation, weight may be 0) ``w_j (a_j -
a_{j-1})^2`` for comfort. Constraints (eq. 33): ISO 15622 acceleration bounds and a per-step
jerk bound; the previous command is clamped into the bounds, so the QP is always feasible.
The lead's acceleration (optional, default 0) is a known disturbance; its speed prediction
stops at zero.

Speed limits are arbitrated outside the QP, as production ACCs do: the command is the
minimum of the MPC's and a cruise law ``k (v_set - v_h)`` (jerk-limited), and a stopped host
does not decelerate further (brake hold). Speed bounds inside the QP (cumulative-sum rows
over the horizon) made OSQP hit its iteration limit whenever they were active for many
steps, so they were left out.

The model is LTI, so the QP's Hessian is constant: the QP builder of
:mod:`ecu.control.condensed_mpc` is set up once and only q, l, u change per cycle (no
refactorisation). Should the QP not be solved, a documented fallback law ``a = clip(-k_d dd +
k_v dv)`` is returned and flagged. The solve has a fixed iteration budget (``osqp.max_iter``,
deterministic, unlike a time limit): with active bounds OSQP needs up to ~500 iterations (~6
ms) here, so the budget's last iterate is used when its primal residual is small
(``osqp.accept_max_iter_residual``) and clamped into the bounds; the warm start carries the
convergence on to the next cycle.

``d_0`` (``standstill_gap_m``) is a deviation: with the paper's ``d_des = L_v + v tau_d``
two vehicles of length L_v would stop bumper to bumper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ecu.calib.control_config import AccConfig
from ecu.control.condensed_mpc import CondensedMpcQp
from ecu.solvers.qp import QpInfo


@dataclass(frozen=True)
class AccOutput:
    """One ACC cycle.

    ``speed_profile_mps`` (np+1,) starts at the current host speed; it is the speed reference
    of the following mode. ``accel_profile_mps2`` (np,) the planned accelerations.
    """

    accel_cmd_mps2: float
    accel_profile_mps2: np.ndarray
    speed_profile_mps: np.ndarray
    headway_error_profile_m: np.ndarray
    desired_distance_m: float
    qp: QpInfo
    fallback: bool


@dataclass
class _HeadwayModel:
    """Condensed prediction and QP for one time headway (the Hessian depends on it)."""

    tau: float
    phi: np.ndarray
    sens: np.ndarray
    dist: np.ndarray
    qp: CondensedMpcQp


class AccMpc:
    """Following-mode MPC (module docstring)."""

    def __init__(self, config: AccConfig, vehicle_length_m: float) -> None:
        c = config
        self.cfg = c
        self.ts = ts = c.sample_time_s
        self.np_ = npred = c.prediction_horizon
        self.nc = c.control_horizon
        self.length_m = float(vehicle_length_m)
        # host speed v_{i+1} = v0 + Ts sum_{j<=i} a_j  (rows i = 0..np-1)
        self._cum = ts * np.tril(np.ones((npred, npred)))
        self._models: dict[float, _HeadwayModel] = {}
        self._model = self._model_for(c.time_headway_s)
        self.accel_prev = 0.0

    @property
    def qp(self) -> CondensedMpcQp:
        """The QP of the current time headway."""
        return self._model.qp

    def _model_for(self, tau: float) -> _HeadwayModel:
        """The prediction and QP of headway ``tau``, built on first use and kept: the tactical
        layer switches between its headways (follow / prepare to overtake), and each switch
        would otherwise refactorise the QP (~2-4 ms)."""
        key = float(tau)
        model = self._models.get(key)
        if model is None:
            c = self.cfg
            phi, sens, dist = self._build_prediction(key)
            qp = CondensedMpcQp(
                n_inputs=1,
                n_outputs=2,
                prediction_horizon=self.np_,
                control_horizon=self.nc,
                input_scale=np.array([1.0]),
                input_min=np.array([c.accel_min_mps2]),
                input_max=np.array([c.accel_max_mps2]),
                increment_min=np.array([c.jerk_min_mps3 * self.ts]),
                increment_max=np.array([c.jerk_max_mps3 * self.ts]),
                output_weight=np.array([c.headway_error_weight, c.relative_speed_weight]),
                input_weight=np.array([c.accel_weight]),
                increment_weight=np.array([c.jerk_weight]),
                settings=c.osqp,
            )
            model = self._models[key] = _HeadwayModel(key, phi, sens, dist, qp)
        return model

    def prepare(self, headways_s: tuple[float, ...]) -> None:
        """Build and factorise the QPs of these headways now (start-up, not in a cycle)."""
        for tau in headways_s:
            m = self._model_for(tau)
            zeros = np.zeros(2 * self.np_)
            m.qp.solve(m.sens, zeros, zeros, np.zeros(1), update_hessian=False)
            m.qp.reset()

    def _build_prediction(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Condensed LTI prediction ``x_{i+1} = Ad^{i+1} x0 + sum_j Ad^{i-j} (Bd a_j + Ed ap_j)``
        (vectorised over i, j) for time headway ``tau``: (phi, sensitivity, disturbance)."""
        ts, npred = self.ts, self.np_
        ad = np.array([[1.0, -ts], [0.0, 1.0]])
        bd = np.array([tau * ts + 0.5 * ts * ts, -ts])
        ed = np.array([-0.5 * ts * ts, ts])
        powers = np.empty((npred + 1, 2, 2))
        powers[0] = np.eye(2)
        for i in range(1, npred + 1):
            powers[i] = ad @ powers[i - 1]
        lag = np.arange(npred)[:, None] - np.arange(npred)[None, :]
        causal = (lag >= 0)[:, None, :]
        pw = powers[np.clip(lag, 0, npred)]  # (np, np, 2, 2)
        gam = np.einsum("ijab,b->iaj", pw, bd) * causal
        dist = np.einsum("ijab,b->iaj", pw, ed) * causal
        return powers[1:], gam.reshape(2 * npred, npred), dist.reshape(2 * npred, npred)

    def reset(self, accel_mps2: float = 0.0) -> None:
        for m in self._models.values():
            m.qp.reset()
        self.accel_prev = float(accel_mps2)

    def desired_distance(self, host_speed_mps: float) -> float:
        """Eq. 29 d_des (plus the standstill gap d_0)."""
        return self.length_m + self.cfg.standstill_gap_m + self.cfg.time_headway_s * host_speed_mps

    def step(
        self,
        host_speed_mps: float,
        lead_distance_m: float,
        lead_speed_mps: float,
        *,
        lead_accel_mps2: float = 0.0,
        set_speed_mps: float = float("inf"),
    ) -> AccOutput:
        """One cycle. ``lead_distance_m`` is ``s_p - s_h`` of eq. 29 (reference point to
        reference point along the path, i.e. bumper gap + L_v for CoG-centred vehicles)."""
        c, ts, n = self.cfg, self.ts, self.np_
        previous = self._model
        if c.time_headway_s != previous.tau:  # cfg replaced by the caller (tactical headway)
            self._model = self._model_for(c.time_headway_s)
        m = self._model
        vals = (host_speed_mps, lead_distance_m, lead_speed_mps, lead_accel_mps2)
        if not all(np.isfinite(vals)):
            raise ValueError(f"ACC inputs must be finite, got {vals}")
        vh = max(float(host_speed_mps), 0.0)
        a_prev = float(np.clip(self.accel_prev, c.accel_min_mps2, c.accel_max_mps2))
        if vh <= 0.0 and a_prev < 0.0:
            a_prev = 0.0  # a stopped vehicle does not decelerate
        d_des = self.desired_distance(vh)
        x0 = np.array([d_des - lead_distance_m, lead_speed_mps - vh])
        # lead speed prediction stopping at zero -> per-step lead acceleration
        t = ts * np.arange(n + 1)
        vp = np.maximum(lead_speed_mps + lead_accel_mps2 * t, 0.0)
        ap = np.diff(vp) / ts
        affine = (m.phi @ x0).reshape(-1) + m.dist @ ap
        # on a headway switch, the other QP's solution is the warm start
        warm = previous.qp.shifted_solution() if m is not previous else None
        u_blocks, info = m.qp.solve(
            m.sens,
            affine,
            np.zeros(2 * n),
            np.array([a_prev]),
            warm_start=warm,
            update_hessian=False,  # LTI: P is set on the first solve only, then kept factorised
        )
        if info.usable:
            # an accepted iterate of an exhausted iteration budget (info.inexact) may violate
            # the bounds by up to its primal residual: clamp it into them
            accel = np.clip(self.qp.expand(u_blocks)[:, 0], c.accel_min_mps2, c.accel_max_mps2)
            accel[0] = np.clip(
                accel[0], a_prev + c.jerk_min_mps3 * ts, a_prev + c.jerk_max_mps3 * ts
            )
            fallback = False
        else:
            a_fb = np.clip(
                -c.fallback_gap_gain_per_s2 * x0[0] + c.fallback_speed_gain_per_s * x0[1],
                max(c.accel_min_mps2, a_prev + c.jerk_min_mps3 * ts),
                min(c.accel_max_mps2, a_prev + c.jerk_max_mps3 * ts),
            )
            accel = np.full(n, a_fb)
            fallback = True
        # speed arbitration: never above the set speed, never decelerate at standstill
        accel = accel.copy()
        if np.isfinite(set_speed_mps):
            a_lo = max(c.accel_min_mps2, a_prev + c.jerk_min_mps3 * ts)
            a_hi = min(c.accel_max_mps2, a_prev + c.jerk_max_mps3 * ts)
            a_cruise = float(np.clip(c.set_speed_gain_per_s * (set_speed_mps - vh), a_lo, a_hi))
            accel[0] = min(accel[0], a_cruise)
        if vh <= 0.0 and accel[0] < 0.0:
            accel[0] = 0.0
        speed = np.concatenate(([vh], vh + self._cum @ accel))
        speed = np.clip(speed, 0.0, max(set_speed_mps, vh))
        headway = affine + m.sens @ accel
        self.accel_prev = float(accel[0])
        return AccOutput(
            accel_cmd_mps2=float(accel[0]),
            accel_profile_mps2=accel,
            speed_profile_mps=speed,
            headway_error_profile_m=headway.reshape(n, 2)[:, 0],
            desired_distance_m=d_des,
            qp=info,
            fallback=fallback,
        )
