"""5-DOF prediction model (eqs. 35-45): Jacobians, discretisation, low speed, signs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from ecu.calib.vehicle import load_vehicle
from ecu.control.model import (
    ModelParameters,
    S,
    combined_slip_forces,
    derivatives,
    discretise,
    rosenbrock_euler_step,
    steady_state,
)

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = load_vehicle(ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml")
P = ModelParameters.from_vehicle(VEHICLE)
P_PAPER = ModelParameters.from_vehicle(VEHICLE, include_driving_resistance=False)
RW = P.wheel_radius_m

# (state, input) operating points: cruise with slip angles, combined slip while driving,
# hard braking with combined slip, low speed, high speed with large sideslip and braking.
OPERATING_POINTS = {
    "cornering_drive": (
        [20.0, 0.3, 0.1, 0.2, 20 / RW * 1.001, 20 / RW * 1.02, 3.0, 1.0],
        [0.5, 800.0],
    ),
    "combined_braking": (
        [15.0, -0.5, -0.4, -0.3, 15 / RW * 0.95, 15 / RW * 0.9, 3.0, 1.0],
        [-0.8, -1500.0],
    ),
    "low_speed": ([0.5, 0.05, 0.0, 0.02, 1.0, 2.0, 0.0, 0.0], [0.2, 300.0]),
    "high_slip_braking": (
        [30.0, 1.5, 0.4, 0.5, 30 / RW * 1.1, 30 / RW * 0.7, 3.0, 1.0],
        [2.0, -2500.0],
    ),
    "near_straight": ([25.0, 0.01, 1.0, 0.001, 25 / RW, 25 / RW * 1.003, -5.0, 2.0], [0.01, 200.0]),
}


def numeric_jacobians(x: np.ndarray, w: np.ndarray, p: ModelParameters, rel: float = 1e-6):
    def f(xx, ww):
        return derivatives(xx, ww, p, jacobians=False)[0]

    a = np.zeros((8, 8))
    b = np.zeros((8, 2))
    for j in range(8):
        h = rel * max(1.0, abs(x[j]))
        e = np.zeros(8)
        e[j] = h
        a[:, j] = (f(x + e, w) - f(x - e, w)) / (2 * h)
    for j in range(2):
        h = rel * max(1.0, abs(w[j]))
        e = np.zeros(2)
        e[j] = h
        b[:, j] = (f(x, w + e) - f(x, w - e)) / (2 * h)
    return a, b


def rel_error(analytic: np.ndarray, numeric: np.ndarray) -> float:
    """Max entry error relative to the matrix's largest entry (entry-wise scale)."""
    return float(np.max(np.abs(analytic - numeric)) / np.max(np.abs(numeric)))


@pytest.mark.parametrize("name", sorted(OPERATING_POINTS))
@pytest.mark.parametrize("params", [P, P_PAPER], ids=["with_resistance", "paper_eq35"])
def test_jacobians_match_central_differences(name: str, params: ModelParameters) -> None:
    x, w = (np.array(v, dtype=float) for v in OPERATING_POINTS[name])
    _, a, b = derivatives(x, w, params)
    an, bn = numeric_jacobians(x, w, params)
    assert rel_error(a, an) <= 1e-5
    assert rel_error(b, bn) <= 1e-5
    # every row separately too (small rows like the yaw-rate row must also be right)
    for i in range(8):
        scale = max(np.max(np.abs(an[i])), 1e-9)
        assert np.max(np.abs(a[i] - an[i])) / scale <= 1e-5, f"row {i}"


def test_batched_jacobians_equal_single_point_ones() -> None:
    xs = np.array([v[0] for v in OPERATING_POINTS.values()])
    ws = np.array([v[1] for v in OPERATING_POINTS.values()])
    f, a, b = derivatives(xs, ws, P)
    for i in range(xs.shape[0]):
        fi, ai, bi = derivatives(xs[i], ws[i], P)
        np.testing.assert_array_equal(f[i], fi)
        np.testing.assert_array_equal(a[i], ai)
        np.testing.assert_array_equal(b[i], bi)


@settings(max_examples=60, deadline=None)
@given(
    kappa=st.floats(-0.6, 0.6),
    alpha=st.floats(-0.5, 0.5),
    fz=st.floats(2000.0, 12000.0),
)
def test_tyre_partials_match_differences(kappa: float, alpha: float, fz: float) -> None:
    # away from the non-smooth points kappa = 0 (|kappa|) where one-sided slopes differ
    if abs(kappa) < 1e-4:
        kappa = 1e-4 if kappa >= 0 else -1e-4
    t = combined_slip_forces(np.array([kappa]), np.array([alpha]), np.array([fz]), P)
    h = 1e-7

    def forces(k, a, z):
        r = combined_slip_forces(np.array([k]), np.array([a]), np.array([z]), P)
        return np.array([r.fx[0], r.fy[0]])

    dk = (forces(kappa + h, alpha, fz) - forces(kappa - h, alpha, fz)) / (2 * h)
    da = (forces(kappa, alpha + h, fz) - forces(kappa, alpha - h, fz)) / (2 * h)
    scale = abs(P.mu * fz * 20.0)  # ~ largest slope
    assert abs(t.dfx_dkappa[0] - dk[0]) <= 1e-5 * scale
    assert abs(t.dfy_dkappa[0] - dk[1]) <= 1e-5 * scale
    assert abs(t.dfx_dalpha[0] - da[0]) <= 1e-5 * scale
    assert abs(t.dfy_dalpha[0] - da[1]) <= 1e-5 * scale


def test_pure_slip_reduces_to_eq37() -> None:
    fz = np.array([8000.0])
    for kappa in (0.02, 0.1, -0.05):
        t = combined_slip_forces(np.array([kappa]), np.array([0.0]), fz, P)
        expect = P.mu * fz * np.sin(P.Cx * np.arctan(P.Bx * kappa / P.mu))
        np.testing.assert_allclose(t.fx, expect, rtol=1e-9)
        assert abs(t.fy[0]) < 1e-6
    for alpha in (0.01, 0.08, -0.03):
        t = combined_slip_forces(np.array([0.0]), np.array([alpha]), fz, P)
        expect = P.mu * fz * np.sin(P.Cy * np.arctan(P.By * alpha / P.mu))
        np.testing.assert_allclose(t.fy, expect, rtol=1e-9)
        assert abs(t.fx[0]) < 1e-6


def test_combined_slip_reduces_forces_below_pure_slip() -> None:
    fz = np.array([8000.0])
    pure_x = combined_slip_forces(np.array([0.08]), np.array([0.0]), fz, P).fx[0]
    pure_y = combined_slip_forces(np.array([0.0]), np.array([0.06]), fz, P).fy[0]
    comb = combined_slip_forces(np.array([0.08]), np.array([0.06]), fz, P)
    assert 0 < comb.fx[0] < pure_x
    assert pure_y < comb.fy[0] < 0  # By < 0: positive paper slip angle -> negative force
    # friction ellipse: the combined force never exceeds mu Fz
    assert np.hypot(comb.fx[0], comb.fy[0]) <= P.mu * fz[0] * (1 + 1e-9)


def test_sign_conventions() -> None:
    x, w = steady_state(20.0, P)
    left = w.copy()
    left[0] = 0.3  # steering left (ISO: positive)
    f, _, _ = derivatives(x, left, P)
    assert f[S.R] > 0 and f[S.V] > 0  # yaws and moves to the left
    more = w.copy()
    more[1] += 500.0
    assert derivatives(x, more, P)[0][S.OMEGA_R] > 0
    brake = w.copy()
    brake[1] = -1000.0
    fb = derivatives(x, brake, P)[0]
    assert fb[S.OMEGA_F] < 0 and fb[S.OMEGA_R] < 0


def test_torque_split_eq36() -> None:
    x, _ = steady_state(20.0, P)
    _, _, b_drive = derivatives(x, np.array([0.0, 500.0]), P)
    _, _, b_brake = derivatives(x, np.array([0.0, -500.0]), P)
    jf, jr = P.wheel_inertia_front_kgm2, P.wheel_inertia_rear_kgm2
    assert b_drive[S.OMEGA_F, 1] == 0.0
    assert b_drive[S.OMEGA_R, 1] == pytest.approx(1.0 / jr)
    assert b_brake[S.OMEGA_F, 1] == pytest.approx(P.brake_front_share / jf)
    assert b_brake[S.OMEGA_R, 1] == pytest.approx((1 - P.brake_front_share) / jr)


def test_steady_state_is_an_equilibrium() -> None:
    for v in (5.0, 20.0, 35.0):
        x, w = steady_state(v, P)
        f, _, _ = derivatives(x, w, P)
        np.testing.assert_allclose(f[: S.X], 0.0, atol=1e-9)
        assert f[S.X] == pytest.approx(v)


def test_low_speed_has_no_singularity() -> None:
    for u in (0.0, 1e-9, 0.05, 0.5):
        x = np.array([u, 0.0, 0.0, 0.0, u / RW, u / RW, 0.0, 0.0])
        for w in ([0.0, 0.0], [2.5, 800.0], [-2.5, -500.0]):
            f, a, b = derivatives(x, np.array(w), P)
            assert np.all(np.isfinite(f)) and np.all(np.isfinite(a)) and np.all(np.isfinite(b))
            x1 = rosenbrock_euler_step(x, np.array(w), P, 0.02)
            assert np.all(np.isfinite(x1))
    # standing still with no torque stays still
    x0 = np.zeros(8)
    x = x0.copy()
    for _ in range(50):
        x = rosenbrock_euler_step(x, np.zeros(2), P, 0.02)
    np.testing.assert_allclose(x, x0, atol=1e-12)
    # pulling away from standstill accelerates smoothly, finitely
    x = x0.copy()
    for _ in range(100):
        x = rosenbrock_euler_step(x, np.array([0.0, 1000.0]), P, 0.02)
    assert 1.5 < x[S.U] < 3.0 and np.all(np.isfinite(x))


def radau_reference(x0: np.ndarray, inputs: np.ndarray, ts: float) -> np.ndarray:
    out = [x0]
    x = x0
    for w in inputs:
        sol = solve_ivp(
            lambda _t, z, w=w: derivatives(z, w, P, jacobians=False)[0],
            (0.0, ts),
            x,
            method="Radau",
            rtol=1e-9,
            atol=1e-9,
            jac=lambda _t, z, w=w: derivatives(z, w, P)[1],
        )
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


@pytest.mark.parametrize("speed", [5.0, 20.0])
def test_linearly_implicit_step_is_accurate_over_one_second(speed: float) -> None:
    """DESIGN.md §8: within 5 cm and 0.02 m/s of a fine Radau integration over 1 s."""
    ts = 0.02
    t = ts * np.arange(50)
    inputs = np.column_stack((0.6 * np.sin(np.pi * t), np.where(t < 0.5, 1200.0, -2000.0)))
    x0, _ = steady_state(speed, P)
    ref = radau_reference(x0, inputs, ts)
    x = x0
    traj = [x0]
    for w in inputs:
        x = rosenbrock_euler_step(x, w, P, ts)
        traj.append(x)
    traj = np.array(traj)
    pos_err = np.hypot(traj[:, S.X] - ref[:, S.X], traj[:, S.Y] - ref[:, S.Y])
    assert np.max(pos_err) <= 0.05
    assert np.max(np.abs(traj[:, S.U] - ref[:, S.U])) <= 0.02
    assert np.max(np.abs(ref[:, S.Y])) > 0.1  # the manoeuvre really moved the car sideways


def test_explicit_euler_diverges_implicit_is_stable() -> None:
    """The wheel-spin modes are stiff: |1 + Ts lambda| > 1 for explicit Euler at 20 ms,
    while the linearly-implicit step's Ad = (I - Ts A)^-1 is contractive on them."""
    ts = 0.02
    for speed in (5.0, 30.0):
        x, w = steady_state(speed, P)
        _, a, _ = derivatives(x, w, P)
        lam = np.linalg.eigvals(a)
        assert np.min(lam.real) * ts < -4.0  # stiff
        rho_explicit = np.max(np.abs(np.linalg.eigvals(np.eye(8) + ts * a)))
        assert rho_explicit > 3.0
        # 50 explicit steps of the linearised model blow a unit deviation up
        m = np.linalg.matrix_power(np.eye(8) + ts * a, 50)
        assert np.linalg.norm(m, 2) > 1e20
        _, ad, _ = discretise(x, w, P, ts)
        lam_d = np.linalg.eigvals(ad)
        assert np.max(np.abs(lam_d)) <= 1.0 + 1e-9


def test_discretise_gives_rosenbrock_matrices() -> None:
    x, w = (np.array(v, dtype=float) for v in OPERATING_POINTS["cornering_drive"])
    ts = 0.02
    f, a, b = derivatives(x, w, P)
    x1, ad, bd = discretise(x, w, P, ts)
    inv = np.linalg.inv(np.eye(8) - ts * a)
    np.testing.assert_allclose(ad, inv, rtol=1e-12)
    np.testing.assert_allclose(bd, ts * inv @ b, rtol=1e-12)
    np.testing.assert_allclose(x1, x + ts * inv @ f, rtol=1e-12)


def test_bad_shapes_raise() -> None:
    with pytest.raises(ValueError, match="expected states"):
        derivatives(np.zeros(7), np.zeros(2), P)
