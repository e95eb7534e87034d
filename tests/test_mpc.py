"""Trajectory MPCs (eqs. 46-52): signs, bounds, cross-check against Clarabel, determinism."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp

from ecu.calib.control_config import load_control_config
from ecu.calib.vehicle import load_vehicle
from ecu.control.condensed_mpc import CondensedMpcQp
from ecu.control.factory import make_controller
from ecu.control.interface import MpcReference
from ecu.control.linear_mpc import Linear2DofMpc
from ecu.control.ltv_mpc import LtvMpc
from ecu.control.model import ModelParameters, S, steady_state
from ecu.solvers.qp import QpStatus

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = load_vehicle(ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml")
CONFIG = load_control_config(ROOT / "ecu/calib/data/ecu/control.yaml")
P = ModelParameters.from_vehicle(VEHICLE)
NP = CONFIG.prediction_horizon
CONTROLLERS = ["ltv_mpc", "linear_mpc_2dof"]


def make(name, **changes):
    cfg = dataclasses.replace(CONFIG, controller=name, **changes)
    return make_controller(cfg, P)


def cruise(speed: float = 20.0):
    x, w = steady_state(speed, P, x_m=100.0, y_m=-20.0, yaw_rad=0.7)
    return x, w


def ref(lateral: float, speed: float) -> MpcReference:
    return MpcReference(np.full(NP, lateral), np.full(NP, speed))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_straight_path_at_zero_offset_gives_zero_steering(name: str) -> None:
    mpc = make(name)
    x, w = cruise()
    for _ in range(3):  # also after warm starts
        sol = mpc.step(x, ref(0.0, 20.0), w)
        assert sol.ok
        assert abs(sol.inputs[0, 0]) < 1e-4
        assert np.max(np.abs(sol.inputs[:, 0])) < 1e-3


@pytest.mark.parametrize("name", CONTROLLERS)
def test_vehicle_left_of_path_steers_right(name: str) -> None:
    """The path is 1 m to the right of the vehicle (lateral reference -1 m in eq. 34's
    frame): the first steering command is negative (ISO: positive = left)."""
    mpc = make(name)
    x, w = cruise()
    sol = mpc.step(x, ref(-1.0, 20.0), w)
    assert sol.ok and sol.inputs[0, 0] < -1e-3
    mpc.reset()
    sol = mpc.step(x, ref(+1.0, 20.0), w)
    assert sol.ok and sol.inputs[0, 0] > 1e-3


@pytest.mark.parametrize("name", CONTROLLERS)
def test_speed_error_sign_gives_torque_sign(name: str) -> None:
    x, w = cruise()
    below = make(name).step(x, ref(0.0, 23.0), w)  # vehicle slower than the reference
    above = make(name).step(x, ref(0.0, 17.0), w)
    assert below.ok and above.ok
    assert below.inputs[0, 1] > w[1] and below.inputs[0, 1] > 0
    # slowing down: the torque sequence goes negative (braking) within the rate bound
    assert above.inputs[0, 1] < w[1]
    assert np.min(above.inputs[:, 1]) < 0


@pytest.mark.parametrize("name", CONTROLLERS)
def test_bounds_and_increment_bounds_hold(name: str) -> None:
    mpc = make(name)
    x, w = cruise()
    b = CONFIG.bounds
    tol_steer, tol_torque = 2e-3, 5.0  # OSQP eps 1e-4 on scaled variables
    sol = mpc.step(x, ref(-8.0, 35.0), w)
    assert sol.ok
    u = np.vstack((w, sol.inputs))
    assert np.all(np.abs(u[:, 0]) <= b.steer_max_rad + tol_steer)
    assert np.all(u[:, 1] <= b.wheel_torque_max_nm + tol_torque)
    assert np.all(u[:, 1] >= b.wheel_torque_min_nm - tol_torque)
    d = np.diff(u, axis=0)
    assert np.all(np.abs(d[:, 0]) <= b.steer_increment_max_rad + tol_steer)
    if name == "ltv_mpc":  # the 2-DOF torque is its P loop, limited by the monitor
        assert np.all(d[:, 1] <= b.wheel_torque_increment_max_nm + tol_torque)
        assert np.all(d[:, 1] >= b.wheel_torque_increment_min_nm - tol_torque)
        # the big speed error saturates the first torque increment
        assert d[0, 1] == pytest.approx(b.wheel_torque_increment_max_nm, abs=tol_torque)


def clarabel_solve(problem) -> np.ndarray:
    p = sp.csc_matrix(np.triu(problem.P))
    a = sp.csc_matrix(problem.A)
    big = 1e19
    rows_u = problem.u < big
    rows_l = problem.l > -big
    a_stack = sp.vstack([a[rows_u], -a[rows_l]], format="csc")
    b = np.concatenate((problem.u[rows_u], -problem.l[rows_l]))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = 1e-10
    settings.tol_feas = 1e-10
    solver = clarabel.DefaultSolver(
        p, problem.q, a_stack, b, [clarabel.NonnegativeConeT(b.size)], settings
    )
    sol = solver.solve()
    assert str(sol.status) == "Solved"
    return np.asarray(sol.x)


@pytest.mark.parametrize("lateral,speed", [(-1.0, 22.0), (2.5, 17.0), (-6.0, 30.0)])
def test_osqp_solution_agrees_with_clarabel(lateral: float, speed: float) -> None:
    """Same QP, independent interior-point solver. Stated tolerance for the default OSQP
    settings (eps 1e-4): 1e-2 rad steering-wheel angle (0.6 deg) and 10 N m wheel torque,
    for every input of the horizon; and 1e-4 of the objective."""
    mpc = LtvMpc(CONFIG, P)
    x, w = cruise()
    sol = mpc.step(x, ref(lateral, speed), w)
    assert sol.ok
    prob = mpc.qp.last_problem()
    assert prob is not None
    xs = clarabel_solve(prob)
    u_ref = (xs * prob.scale).reshape(-1, 2)
    assert np.max(np.abs(sol.inputs[:, 0] - u_ref[:, 0])) <= 1e-2
    assert np.max(np.abs(sol.inputs[:, 1] - u_ref[:, 1])) <= 10.0
    x_osqp = sol.inputs.reshape(-1) / prob.scale
    obj = lambda z: 0.5 * z @ prob.P @ z + prob.q @ z  # noqa: E731
    assert abs(obj(x_osqp) - obj(xs)) <= 1e-4 * max(1.0, abs(obj(xs)))


def test_osqp_tight_settings_agree_with_clarabel_closely() -> None:
    tight = dataclasses.replace(CONFIG.osqp, eps_abs=1e-8, eps_rel=1e-8, max_iter=50000)
    mpc = LtvMpc(dataclasses.replace(CONFIG, osqp=tight), P)
    x, w = cruise()
    sol = mpc.step(x, ref(-1.5, 24.0), w)
    assert sol.ok
    prob = mpc.qp.last_problem()
    assert prob is not None
    u_ref = (clarabel_solve(prob) * prob.scale).reshape(-1, 2)
    assert np.max(np.abs(sol.inputs[:, 0] - u_ref[:, 0])) <= 1e-5
    assert np.max(np.abs(sol.inputs[:, 1] - u_ref[:, 1])) <= 1e-2


def test_results_are_deterministic() -> None:
    runs = []
    for _ in range(2):
        mpc = LtvMpc(CONFIG, P)
        x, w = cruise()
        out = []
        for k in range(5):
            sol = mpc.step(x, ref(-0.3 * k, 20.0 + k), w)
            out.append(sol.inputs.copy())
            w = sol.inputs[0]
            assert sol.predicted_states is not None
            x = sol.predicted_states[1].copy()
            x[[S.X, S.Y, S.PSI]] = [100.0 + 0.4 * (k + 1), -20.0, 0.7]
        runs.append(np.array(out))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_fixed_sparsity_and_in_place_updates() -> None:
    mpc = LtvMpc(CONFIG, P)
    qp = mpc.qp
    n = qp.n_variables
    assert n == 2 * CONFIG.control_horizon
    x, w = cruise()
    solver_before = qp.qp._solver
    a_before = qp._A.nnz
    for lat in (0.0, -1.0, 0.5):
        assert mpc.step(x, ref(lat, 21.0), w).ok
    assert qp.qp._solver is solver_before  # never rebuilt
    assert qp._A.nnz == a_before == n + (2 * n - 2)  # identity + bidiagonal, no drops
    assert qp._p_rows.size == n * (n + 1) // 2  # full upper triangle kept explicitly


def test_invalid_reference_is_rejected_before_solving() -> None:
    mpc = LtvMpc(CONFIG, P)
    x, w = cruise()
    bad = MpcReference(np.full(NP, np.nan), np.full(NP, 20.0))
    sol = mpc.step(x, bad, w)
    assert sol.qp.status == QpStatus.INVALID_PROBLEM and not sol.ok
    assert np.all(np.isnan(sol.inputs))
    # and recovers on the next good cycle
    assert mpc.step(x, ref(0.0, 20.0), w).ok


def test_qp_failure_is_reported_not_raised() -> None:
    starved = dataclasses.replace(CONFIG.osqp, max_iter=1, eps_abs=1e-12, eps_rel=1e-12)
    mpc = LtvMpc(dataclasses.replace(CONFIG, osqp=starved), P)
    x, w = cruise()
    sol = mpc.step(x, ref(-2.0, 25.0), w)
    assert sol.qp.status == QpStatus.MAX_ITER_REACHED
    assert not sol.ok and np.all(np.isnan(sol.inputs))


def test_shorter_control_horizon_holds_inputs() -> None:
    mpc = make(
        "ltv_mpc",
        control_horizon=10,
        fallback=dataclasses.replace(CONFIG.fallback, max_shifted_steps=9),
    )
    x, w = cruise()
    sol = mpc.step(x, ref(-1.0, 22.0), w)
    assert sol.ok and sol.inputs.shape == (10, 2)
    assert sol.inputs[0, 0] < 0 and sol.inputs[0, 1] > w[1]
    np.testing.assert_array_equal(
        mpc.qp.expand(sol.inputs)[10:], np.tile(sol.inputs[-1], (NP - 10, 1))
    )


def test_ltv_prediction_matches_nonlinear_rollout() -> None:
    """The linear prediction of the solved inputs is close to the nonlinear model rollout."""
    from ecu.control.model import rosenbrock_euler_step

    mpc = LtvMpc(CONFIG, P)
    x, w = cruise()
    for _ in range(5):  # closed loop for a few cycles: the shifted guesses are consistent
        sol = mpc.step(x, ref(-1.0, 21.0), w)
        w = sol.inputs[0]
        x = rosenbrock_euler_step(x, w, P, CONFIG.sample_time_s)
    sol = mpc.step(x, ref(-1.0, 21.0), w)
    x_loc = x.copy()
    x_loc[[S.X, S.Y, S.PSI]] = 0.0
    steps = [x_loc]
    for u in mpc.qp.expand(sol.inputs):
        steps.append(rosenbrock_euler_step(steps[-1], u, P, CONFIG.sample_time_s))
    traj = np.array(steps)
    np.testing.assert_allclose(sol.predicted_outputs[:, 0], traj[1:, S.Y], atol=0.01)
    np.testing.assert_allclose(sol.predicted_outputs[:, 1], traj[1:, S.U], atol=0.01)


def test_qp_builder_rejects_bad_configuration() -> None:
    kw: dict[str, Any] = dict(
        n_inputs=1,
        n_outputs=1,
        prediction_horizon=5,
        control_horizon=5,
        input_scale=np.ones(1),
        input_min=np.array([1.0]),
        input_max=np.array([-1.0]),
        increment_min=-np.ones(1),
        increment_max=np.ones(1),
        output_weight=np.ones(1),
        input_weight=np.zeros(1),
        increment_weight=np.ones(1),
        settings=CONFIG.osqp,
    )
    with pytest.raises(ValueError, match="lower bound"):
        CondensedMpcQp(**kw)
    kw.update(input_min=np.array([-1.0]), input_max=np.array([1.0]), control_horizon=6)
    with pytest.raises(ValueError, match="control horizon"):
        CondensedMpcQp(**kw)


def test_linear_2dof_model_is_the_bicycle() -> None:
    mpc = Linear2DofMpc(CONFIG, P)
    a, b = mpc.lateral_model(20.0)
    cf, cr = P.cornering_stiffness_npr()
    assert a[0, 0] == pytest.approx(-(cf + cr) / (P.mass_kg * 20.0))
    assert b[0, 0] == pytest.approx(cf / (P.mass_kg * P.steering_ratio))
    assert a[3, 2] == pytest.approx(20.0)
    # stable at speed (neutral steer calibration: all real parts <= 0)
    assert np.max(np.linalg.eigvals(a[:2, :2]).real) < 0
