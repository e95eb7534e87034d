"""MacAdam's optimal preview driver model (ecu.control.macadam): the law, signs, driver dynamics,
and
closed loop through the control facade on the ECU's 5-DOF model."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from ecu.calib.control_config import ControlConfig, load_control_config
from ecu.calib.loader import ConfigError, from_mapping, load_yaml
from ecu.calib.vehicle import load_vehicle
from ecu.control.bicycle_model import bicycle_lateral_model
from ecu.control.controller import Controller, VehicleState
from ecu.control.factory import make_controller
from ecu.control.interface import MpcReference
from ecu.control.macadam import MacadamPreviewDriver, preview_gain
from ecu.control.model import ModelParameters, S, rk4_step, steady_state
from ecu.planning.plan import Plan, PlanKind
from ecu.safety.monitor import CommandSource
from ecu.solvers.qp import QpStatus

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = load_vehicle(ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml")
CONFIG = dataclasses.replace(
    load_control_config(ROOT / "ecu/calib/data/ecu/control.yaml"), controller="macadam_preview"
)
P = ModelParameters.from_vehicle(VEHICLE)
NP = CONFIG.prediction_horizon
TS = CONFIG.sample_time_s


def driver(**changes) -> MacadamPreviewDriver:
    cfg = dataclasses.replace(
        CONFIG, macadam_preview=dataclasses.replace(CONFIG.macadam_preview, **changes)
    )
    ctrl = make_controller(cfg, P)
    assert isinstance(ctrl, MacadamPreviewDriver)
    return ctrl


def cruise(speed: float = 20.0) -> np.ndarray:
    return steady_state(speed, P)[0]


def reference(lateral_m: float | np.ndarray, speed: float = 20.0) -> MpcReference:
    lat = np.broadcast_to(np.asarray(lateral_m, dtype=float), (NP,)).copy()
    return MpcReference(lat, np.full(NP, speed))


def test_preview_gain_matches_the_matrix_exponential() -> None:
    cf, cr = P.cornering_stiffness_npr(0.0)
    a, b = bicycle_lateral_model(P, cf, cr, 20.0)
    eta = 0.25 * np.arange(1, 5)
    rows, gains = preview_gain(a, b, eta)
    for i, t in enumerate(eta):
        aug = np.zeros((5, 5))
        aug[:4, :4], aug[:4, 4:] = a, b
        e = scipy.linalg.expm(aug * t)
        np.testing.assert_allclose(rows[i], e[3, :4], rtol=1e-9, atol=1e-12)
        assert gains[i] == pytest.approx(e[3, 4], rel=1e-9)
    assert np.all(np.diff(gains) > 0)  # held left steering moves the car further left
    with pytest.raises(ValueError, match="equally spaced"):
        preview_gain(a, b, np.array([0.2, 0.5]))


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_target_to_the_left_gives_left_steer(side: float) -> None:
    d = driver(transport_delay_s=0.0, lag_time_constant_s=0.0)
    sol = d.step(cruise(), reference(side * 0.5), np.zeros(2))
    assert sol.ok
    assert np.sign(sol.inputs[0, 0]) == side
    assert np.sign(d.last_decision_rad) == side
    # single-point law: the model with that steering held is on the path T ahead
    t_idx = int(round(CONFIG.macadam_preview.preview_time_s / TS)) - 1
    assert sol.predicted_outputs[t_idx, 0] == pytest.approx(side * 0.5, abs=1e-9)


def test_zero_steer_on_a_straight_at_zero_error() -> None:
    d = driver()
    x = cruise()
    for _ in range(10):
        sol = d.step(x, reference(0.0), np.zeros(2))
        assert sol.inputs[0, 0] == 0.0
        assert sol.qp.status == QpStatus.SOLVED
    assert np.all(np.isfinite(sol.inputs[:, 1]))


def test_transport_delay_and_lag() -> None:
    d = driver(transport_delay_s=0.1, lag_time_constant_s=0.0)
    x = cruise()
    steer = [d.step(x, reference(1.0), np.array([0.0, 0.0])).inputs[0, 0] for _ in range(7)]
    assert steer[:5] == [0.0] * 5  # 0.1 s = 5 cycles of dead time
    assert steer[5] == pytest.approx(d.last_decision_rad)
    lag = driver(transport_delay_s=0.0, lag_time_constant_s=0.1)
    first = lag.step(x, reference(1.0), np.zeros(2)).inputs[0, 0]
    assert first == pytest.approx((1.0 - np.exp(-TS / 0.1)) * lag.last_decision_rad)


def test_multi_point_preview_weights_the_whole_window() -> None:
    # a path that returns to zero at T: single point sees nothing, the window sees the bump
    ramp = np.sin(np.pi * np.arange(1, NP + 1) / NP)
    one = driver(transport_delay_s=0.0, lag_time_constant_s=0.0)
    many = driver(transport_delay_s=0.0, lag_time_constant_s=0.0, preview_points=10)
    assert abs(one.step(cruise(), reference(ramp), np.zeros(2)).inputs[0, 0]) < 1e-9
    assert many.step(cruise(), reference(ramp), np.zeros(2)).inputs[0, 0] > 0.0


def test_bad_input_is_reported_not_raised() -> None:
    d = driver()
    sol = d.step(cruise(), reference(np.nan), np.zeros(2))
    assert sol.qp.status == QpStatus.INVALID_PROBLEM and not sol.ok
    assert np.all(np.isnan(sol.inputs))
    with pytest.raises(ValueError, match="references"):
        d.step(cruise(), MpcReference(np.zeros(3), np.zeros(3)), np.zeros(2))


def test_preview_beyond_the_reference_horizon_is_a_config_error() -> None:
    data = load_yaml(ROOT / "ecu/calib/data/ecu/control.yaml")
    data["macadam_preview"]["preview_time_s"] = 1.5  # Np * Ts = 1.0 s
    with pytest.raises(ConfigError, match=r"macadam_preview\.preview_time_s"):
        from_mapping(ControlConfig, data, "")


def _state(x: np.ndarray) -> VehicleState:
    return VehicleState(
        x_m=x[S.X], y_m=x[S.Y], yaw_rad=x[S.PSI], speed_long_mps=x[S.U], speed_lat_mps=x[S.V],
        yaw_rate_radps=x[S.R], wheel_speed_front_radps=x[S.OMEGA_F],
        wheel_speed_rear_radps=x[S.OMEGA_R], steer_wheel_angle_rad=0.0, gear=4,
        engine_speed_rpm=2000.0,
    )  # fmt: skip


def test_closed_loop_converges_on_a_lane_offset() -> None:
    """Through the control facade and its output monitor, on the 5-DOF model (RK4 at 1 ms):
    a path 1 m to the left is reached without leaving a band and held."""
    ctrl = Controller(CONFIG, VEHICLE)
    xs = np.arange(0.0, 400.0, 1.0)
    plan = Plan(
        0.0, PlanKind.LANE_KEEP, xs, np.ones(xs.size), xs, np.ones(xs.size), np.zeros(xs.size),
        np.zeros(xs.size), np.full(xs.size, 20.0),
    )  # fmt: skip
    x = cruise()
    y_list, sources = [], []
    for _ in range(int(8.0 / TS)):
        out = ctrl.step(_state(x), plan)
        w = np.array([out.steer_wheel_angle_rad, out.wheel_torque_nm])
        for _ in range(20):
            x = rk4_step(x, w, ctrl.params, 1e-3)
        y_list.append(x[S.Y])
        sources.append(out.source)
    ys = np.array(y_list)
    assert all(s == CommandSource.MPC for s in sources)
    assert np.max(ys) < 1.3  # a damped approach
    assert np.max(np.abs(ys[-50:] - 1.0)) < 0.05  # last second within 5 cm
    assert abs(x[S.U] - 20.0) < 0.3
