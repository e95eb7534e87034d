"""Controller facade in closed loop on the 5-DOF model (no bus), plus reference and signs.

The plant is the nonlinear 5-DOF model of ecu.control.model integrated with RK4 at 1 ms (20 steps
per 20 ms control cycle), the commands held over the cycle; the standstill test uses
linearly-implicit 2 ms substeps instead (RK4 is unstable on the stiff wheel modes there).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from ecu.calib.control_config import load_control_config
from ecu.calib.vehicle import load_vehicle
from ecu.control.controller import Controller, ReferenceGenerator, VehicleState
from ecu.control.interface import MpcSolution
from ecu.control.model import S, rk4_step, rosenbrock_euler_step, steady_state
from ecu.planning.plan import Plan, PlanKind
from ecu.safety.monitor import CommandSource
from ecu.solvers.qp import QpInfo, QpStatus

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = load_vehicle(ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml")
CONFIG = load_control_config(ROOT / "ecu/calib/data/ecu/control.yaml")
TS = CONFIG.sample_time_s


def make_plan(
    y_of_x, speed, x_end: float = 800.0, ds: float = 1.0, rotate: float = 0.0, offset=(0.0, 0.0)
) -> Plan:
    """Plan along x (optionally rotated/translated in the world)."""
    xs = np.arange(0.0, x_end, ds)
    ys = y_of_x(xs)
    heading = np.arctan(np.gradient(ys, xs))
    curvature = np.gradient(heading, xs) * np.cos(heading) ** 3
    speeds = speed(xs) if callable(speed) else np.full(xs.size, float(speed))
    c, s = math.cos(rotate), math.sin(rotate)
    xw, yw = offset[0] + c * xs - s * ys, offset[1] + s * xs + c * ys
    return Plan(0.0, PlanKind.LANE_CHANGE, xs, ys, xw, yw, heading + rotate, curvature, speeds)


def lane_change(x: np.ndarray, start: float = 60.0, length: float = 60.0, width: float = 3.5):
    """Smooth (cosine) 3.5 m lane change."""
    s = np.clip((x - start) / length, 0.0, 1.0)
    return 0.5 * width * (1.0 - np.cos(np.pi * s))


def state_of(x: np.ndarray, gear: int = 4) -> VehicleState:
    return VehicleState(
        x_m=x[S.X],
        y_m=x[S.Y],
        yaw_rad=x[S.PSI],
        speed_long_mps=x[S.U],
        speed_lat_mps=x[S.V],
        yaw_rate_radps=x[S.R],
        wheel_speed_front_radps=x[S.OMEGA_F],
        wheel_speed_rear_radps=x[S.OMEGA_R],
        steer_wheel_angle_rad=0.0,
        gear=gear,
        engine_speed_rpm=2000.0,
    )


def run(
    ctrl: Controller, plan: Plan, x0: np.ndarray, seconds: float, *, stiff: bool = False, hook=None
):
    x = x0.copy()
    log = {k: [] for k in ("x", "y", "u", "steer", "torque", "source", "status", "t")}
    for k in range(int(round(seconds / TS))):
        if hook is not None:
            hook(k, ctrl)
        out = ctrl.step(state_of(x), plan)
        w = np.array([out.steer_wheel_angle_rad, out.wheel_torque_nm])
        if stiff:  # L-stable substeps: at walking pace the wheel modes reach -7000 1/s
            for _ in range(10):
                x = rosenbrock_euler_step(x, w, ctrl.params, 2e-3)
        else:
            for _ in range(20):
                x = rk4_step(x, w, ctrl.params, 1e-3)
        for key, val in (
            ("x", x[S.X]),
            ("y", x[S.Y]),
            ("u", x[S.U]),
            ("steer", w[0]),
            ("torque", w[1]),
            ("source", out.source),
            ("status", out.qp_status),
            ("t", (k + 1) * TS),
        ):
            log[key].append(val)
    return {k: np.array(v) for k, v in log.items()}


def controller(**changes) -> Controller:
    return Controller(dataclasses.replace(CONFIG, **changes), VEHICLE)


def test_lane_change_at_20_mps_tracked_within_10_cm() -> None:
    ctrl = controller()
    plan = make_plan(lane_change, 20.0)
    x0, _ = steady_state(20.0, ctrl.params)
    log = run(ctrl, plan, x0, 9.0)
    err = log["y"] - lane_change(log["x"])
    assert log["x"][-1] > 60.0 + 60.0 + 20.0  # the manoeuvre is complete
    assert np.max(np.abs(err)) <= 0.10
    assert abs(err[-1]) < 0.02
    assert np.all(log["source"] == CommandSource.MPC)
    assert np.all(log["status"] == QpStatus.SOLVED)
    assert np.max(np.abs(log["u"] - 20.0)) < 0.2


def test_speed_step_20_to_25_without_overshoot() -> None:
    ctrl = controller()
    plan = make_plan(lambda x: np.zeros_like(x), 25.0)
    x0, _ = steady_state(20.0, ctrl.params)
    log = run(ctrl, plan, x0, 8.0)
    assert np.max(log["u"]) <= 25.0 + 0.5
    assert abs(log["u"][-1] - 25.0) < 0.05
    t_settle = log["t"][np.argmax(np.abs(log["u"] - 25.0) < 0.25)]
    assert t_settle < 5.0
    assert np.max(np.abs(log["y"])) < 0.02  # straight stays straight


def test_linear_2dof_baseline_runs_behind_the_same_interface() -> None:
    ctrl = controller(controller="linear_mpc_2dof")
    plan = make_plan(lane_change, 20.0)
    x0, _ = steady_state(20.0, ctrl.params)
    log = run(ctrl, plan, x0, 9.0)
    err = log["y"] - lane_change(log["x"])
    assert np.max(np.abs(err)) <= 0.3
    assert np.all(log["source"] == CommandSource.MPC)
    assert np.max(np.abs(log["u"] - 20.0)) < 0.3


@pytest.mark.parametrize("name", ["ltv_mpc", "linear_mpc_2dof"])
def test_facade_signs(name: str) -> None:
    ctrl = controller(controller=name)
    x0, _ = steady_state(20.0, ctrl.params)
    straight = make_plan(lambda x: np.zeros_like(x), 20.0)
    assert abs(ctrl.step(state_of(x0), straight).steer_wheel_angle_rad) < 1e-4
    x_left = x0.copy()
    x_left[S.Y] = 0.5  # vehicle 0.5 m left of the path
    ctrl = controller(controller=name)
    assert ctrl.step(state_of(x_left), straight).steer_wheel_angle_rad < -1e-3
    ctrl = controller(controller=name)
    assert ctrl.step(state_of(x0), make_plan(lambda x: 0 * x, 24.0)).wheel_torque_nm > 0
    ctrl = controller(controller=name)
    slower = ctrl.step(state_of(x0), make_plan(lambda x: 0 * x, 15.0))
    assert slower.wheel_torque_nm < 0 and slower.brake_torque_nm > 0 and slower.throttle == 0


def fail_cycles(first: int, last: int):
    """Hook making the MPC 'fail' (QP not solved) between two cycles."""

    def hook(k: int, ctrl: Controller) -> None:
        if not hasattr(ctrl, "_real_step"):
            ctrl._real_step = ctrl.mpc.step
        if first <= k < last:

            def failing(state, ref, u_prev):
                ctrl._real_step(state, ref, u_prev)  # keep its internal state realistic
                nan = np.full((CONFIG.control_horizon, 2), np.nan)
                return MpcSolution(nan, nan, QpInfo(status=QpStatus.MAX_ITER_REACHED))

            ctrl.mpc.step = failing
        else:
            ctrl.mpc.step = ctrl._real_step

    return hook


def test_qp_failures_fall_back_and_recover_in_closed_loop() -> None:
    ctrl = controller()
    plan = make_plan(lane_change, 20.0)
    x0, _ = steady_state(20.0, ctrl.params)
    n_shift = CONFIG.fallback.max_shifted_steps
    first, last = 150, 150 + n_shift + 40  # fails through the middle of the lane change
    log = run(ctrl, plan, x0, 9.0, hook=fail_cycles(first, last))
    src = log["source"]
    assert np.all(src[:first] == CommandSource.MPC)
    assert np.all(src[first : first + n_shift] == CommandSource.SHIFTED_SOLUTION)
    assert np.all(src[first + n_shift : last] == CommandSource.FALLBACK_CONTROLLER)
    assert np.all(src[last:] == CommandSource.MPC)
    err = log["y"] - lane_change(log["x"])
    assert np.max(np.abs(err)) < 0.5  # the stabilising controller keeps it on the path
    assert abs(err[-1]) < 0.05


def test_missing_plan_or_bad_state_hold_and_brake() -> None:
    ctrl = controller()
    x0, _ = steady_state(20.0, ctrl.params)
    out = ctrl.step(state_of(x0), None)
    assert out.source == CommandSource.HOLD and out.qp_status == QpStatus.NOT_SOLVED
    for _ in range(30):
        out = ctrl.step(state_of(x0), None)
    assert out.wheel_torque_nm < 0 and out.brake_torque_nm > 0
    bad = x0.copy()
    bad[S.U] = np.nan
    ctrl = controller()
    out = ctrl.step(state_of(bad), make_plan(lane_change, 20.0))
    assert out.source == CommandSource.HOLD
    assert math.isfinite(out.steer_wheel_angle_rad) and math.isfinite(out.throttle)


def test_pull_away_from_standstill_and_stop() -> None:
    """Low speed: no singularity from standstill to 5 m/s and back to a stop."""
    ctrl = controller()
    plan = make_plan(
        lambda x: np.zeros_like(x),
        lambda x: np.where(x < 40.0, 5.0, np.maximum(5.0 - 0.5 * (x - 40.0), 0.0)),
    )
    x0 = np.zeros(8)
    log = run(ctrl, plan, x0, 20.0, stiff=True)
    assert np.all(np.isfinite(log["u"]))
    assert np.max(log["u"]) == pytest.approx(5.0, abs=0.3)
    assert log["u"][-1] < 0.3 and log["x"][-1] < 52.0
    assert np.all(log["u"] > -0.05)
    assert np.mean(log["source"] == CommandSource.MPC) > 0.95


def test_reference_generator_marches_and_transforms() -> None:
    gen = ReferenceGenerator(50, TS, 0.1)
    for rot, off in ((0.0, (0.0, 0.0)), (1.0, (30.0, -7.0))):
        plan = make_plan(lambda x: np.full_like(x, -1.0), 20.0, rotate=rot, offset=off)
        # vehicle at plan x = 10, 1 m left of the path, aligned with it
        c, s = math.cos(rot), math.sin(rot)
        xv, yv = off[0] + c * 10.0, off[1] + s * 10.0
        ref = gen.generate(plan, xv, yv, rot)
        np.testing.assert_allclose(ref.mpc.lateral_m, -1.0, atol=1e-9)
        np.testing.assert_allclose(ref.x_local_m, 20.0 * TS * np.arange(1, 51), atol=1e-9)
        np.testing.assert_allclose(ref.mpc.speed_mps, 20.0)
        assert ref.lateral_error_m == pytest.approx(1.0)
    # variable speed: the march uses the plan's speed (t = integral ds / v)
    plan = make_plan(lambda x: 0 * x, lambda x: 10.0 + 0.1 * x)
    ref = gen.generate(plan, 0.0, 0.0, 0.0)
    s_end = ref.station_m[-1]  # v = 10 + 0.1 s  ->  s(t) = 100 (exp(0.1 t) - 1)
    assert s_end == pytest.approx(100.0 * (math.exp(0.1 * 1.0) - 1.0), rel=1e-3)
    # past the end of the plan the path is extended straight at the final speed
    short = make_plan(lambda x: 0 * x, 10.0, x_end=5.0)
    ref = gen.generate(short, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(ref.x_local_m[-1], 10.0, atol=1e-9)


def test_reference_generator_tolerates_repeated_points_and_rejects_bad_plans() -> None:
    gen = ReferenceGenerator(50, TS, 0.1)
    plan = make_plan(lambda x: 0 * x, 10.0)
    xs = np.concatenate((plan.x_m[:5], plan.x_m[4:]))  # point 4 repeated (a stop, say)
    ys = np.zeros_like(xs)
    rep = Plan(0.0, PlanKind.STOP, xs, ys, xs, ys, ys, ys, np.full(xs.size, 10.0))
    np.testing.assert_allclose(
        gen.generate(rep, 0.0, 0.0, 0.0).x_local_m, gen.generate(plan, 0.0, 0.0, 0.0).x_local_m
    )
    bad = dataclasses.replace(rep, x_m=np.full(xs.size, np.nan))
    with pytest.raises(ValueError, match="non-finite"):
        gen.generate(bad, 0.0, 0.0, 0.0)
    # the facade does not raise on it: the chain goes on (no MPC solution yet -> HOLD)
    ctrl = controller()
    x0, _ = steady_state(10.0, ctrl.params)
    assert ctrl.step(state_of(x0), bad).source == CommandSource.HOLD
