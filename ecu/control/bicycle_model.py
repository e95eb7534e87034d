"""Linear 2-DOF bicycle prediction model at constant speed (the §5.2 baselines: the linear MPC
and MacAdam's preview driver), and its exact zero-order-hold discretisation."""

from __future__ import annotations

import math

import numpy as np

from ecu.control.model import ModelParameters

__all__ = ["bicycle_lateral_model", "zoh_expm"]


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
