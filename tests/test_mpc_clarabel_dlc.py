"""The LTV-MPC against an independent solver over a closed-loop double lane change (#16).

500 cycles (10 s) of the control layer (:class:`ecu.control.controller.Controller`) with the
shipped default calibration and the run's one set of limits (the monitor's ISO 11270 jerk
limit, 5 m/s^3) on the nonlinear 5-DOF model (RK4, 1 ms), following the optimised path of
the ISO 3888-1 course (``ecu/calib/data/maps/iso3888_1_dlc.yaml``, the planner's
``course_path``) at a constant 16 m/s (the course speed the speed plan chooses is 15-20 m/s).
Every cycle the QP the MPC handed to OSQP is solved again with Clarabel (interior point,
tolerances 1e-10): the first input must agree within 0.1 deg of steering-wheel angle and 5 N m
of wheel torque (issue #16), the monitor must never clip, and OSQP must stay inside its
iteration budget.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ecu.calib.ecu_config import load_ecu_config
from ecu.calib.limits import Limits
from ecu.calib.road import load_road
from ecu.calib.vehicle import load_vehicle
from ecu.control.controller import Controller, VehicleState
from ecu.control.model import S, rk4_step, steady_state
from ecu.planning.plan import Plan, PlanKind
from ecu.planning.planner import Planner
from ecu.runtime.config import resolve_config
from ecu.safety.monitor import CLIPPING_FLAGS, LimitFlag
from tests.test_mpc import clarabel_solve

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = load_vehicle(ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml")
CORE = resolve_config(load_ecu_config(ROOT / "ecu/calib/data/ecu/ecu.yaml"), lockstep=True)
DRIVING = CORE.ecu.driving
LIMITS = Limits.derive(
    VEHICLE,
    CORE.control,
    CORE.planning,
    CORE.lateral_accel_max_mps2 * DRIVING.planner_lateral_margin,
    DRIVING.planner_lateral_jerk_margin,
)
SPEED = 16.0
CYCLES = 500
STEER_TOL_RAD = np.radians(0.1)
TORQUE_TOL_NM = 5.0


def course_plan() -> Plan:
    road = load_road(ROOT / "ecu/calib/data/maps/iso3888_1_dlc.yaml")
    cp = Planner(road, CORE.planning, VEHICLE).course_path()
    n = cp.stations_m.size
    return Plan(
        0.0, PlanKind.LANE_KEEP, cp.stations_m, cp.offset_m, cp.x_m, cp.y_m, cp.heading_rad,
        cp.curvature_1pm, np.full(n, SPEED),
    )  # fmt: skip


def test_first_input_agrees_with_clarabel_over_a_closed_loop_dlc():
    plan = course_plan()
    ctrl = Controller(CORE.control, VEHICLE, LIMITS)
    x, _ = steady_state(SPEED, ctrl.params)
    x[S.X], x[S.Y], x[S.PSI] = plan.x_m[0], plan.y_m[0], plan.heading_rad[0]
    steer_err, torque_err, iters, clipped = [], [], [], 0
    for _ in range(CYCLES):
        st = VehicleState(x[S.X], x[S.Y], x[S.PSI], x[S.U], x[S.V], x[S.R], x[S.OMEGA_F],
                          x[S.OMEGA_R], 0.0, 4, 2000.0)  # fmt: skip
        out = ctrl.step(st, plan)
        assert out.mpc is not None and out.mpc.qp.ok, out.qp_status
        prob = ctrl.mpc.qp.last_problem()
        assert prob is not None
        u_ref = (clarabel_solve(prob) * prob.scale).reshape(-1, 2)
        steer_err.append(abs(out.mpc.inputs[0, 0] - u_ref[0, 0]))
        torque_err.append(abs(out.mpc.inputs[0, 1] - u_ref[0, 1]))
        iters.append(out.qp_iterations)
        clipped += bool(LimitFlag(out.limit_flags) & CLIPPING_FLAGS)
        w = np.array([out.steer_wheel_angle_rad, out.wheel_torque_nm])
        for _ in range(20):
            x = rk4_step(x, w, ctrl.params, 1e-3)
    assert abs(x[S.Y] - plan.y_m[-1]) < 10.0  # it drove through (sanity of the set-up)
    assert max(steer_err) <= STEER_TOL_RAD, np.degrees(max(steer_err))
    assert max(torque_err) <= TORQUE_TOL_NM, max(torque_err)
    assert clipped == 0
    assert max(iters) < CORE.control.osqp.max_iter
