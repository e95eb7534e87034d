"""One set of limits from planner to monitor (issue #16, ``ecu/calib/limits.py``).

Properties (hypothesis):

* the MPC's bounds made feasible and the projection onto them (``feasible_limits``,
  ``project``) always give a sequence inside every bound;
* for random states, references and previous inputs, the LTV-MPC's first input is inside the
  output monitor's limits: the monitor does not change it (no clipping flag);
* for random roads and start speeds, the speed plan keeps ``v^2 |kappa| <= a_y``, the lateral
  jerk ``v^3 |dkappa/ds| <= j`` (the speed planner's own definition) and its acceleration
  bounds, and its last point meets the look-ahead's end cap;
* the course look-ahead's envelope is below the course's caps and can be met by braking.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ecu.calib.ecu_config import load_ecu_config
from ecu.calib.limits import Limits
from ecu.calib.vehicle import load_vehicle
from ecu.control.condensed_mpc import InputLimits, feasible_limits, project, trajectory_limits
from ecu.control.interface import MpcReference
from ecu.control.ltv_mpc import LtvMpc
from ecu.control.model import ModelParameters, S
from ecu.planning.course import CourseLookahead
from ecu.planning.speed import SpeedPlanner, curvature_rate_cap_b, jerk_base_m
from ecu.runtime.config import resolve_config
from ecu.safety.monitor import CLIPPING_FLAGS, LimitFlag, OutputMonitor

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = load_vehicle(ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml")
# the run's configuration as the ECU resolves it (the shipped default calibration, no
# overrides: ISO 11270's 5 m/s^3), and its limits as the core derives them
CORE = resolve_config(load_ecu_config(ROOT / "ecu/calib/data/ecu/ecu.yaml"), lockstep=True)
CONTROL = CORE.control
PLANNING = CORE.planning
DRIVING = CORE.ecu.driving
AY_PLAN = CORE.lateral_accel_max_mps2 * DRIVING.planner_lateral_margin
LIMITS = Limits.derive(VEHICLE, CONTROL, PLANNING, AY_PLAN, DRIVING.planner_lateral_jerk_margin)
PARAMS = ModelParameters.from_vehicle(
    VEHICLE,
    speed_floor_mps=CONTROL.ltv_mpc.model.speed_floor_mps,
    slip_norm_epsilon=CONTROL.ltv_mpc.model.slip_norm_epsilon,
    combined_slip_cap=CONTROL.ltv_mpc.model.combined_slip_cap,
    include_driving_resistance=CONTROL.ltv_mpc.model.include_driving_resistance,
)
NP = CONTROL.prediction_horizon


def test_limits_are_the_monitors_and_the_planners_stay_inside():
    lim = LIMITS
    assert lim.lateral_jerk_max_mps3 == CONTROL.monitor.lateral_jerk_max_mps3
    assert lim.steer_wheel_rate_max_radps == pytest.approx(
        math.radians(CONTROL.monitor.steer_wheel_rate_max_degps)
    )
    assert 0.0 < lim.margin < 0.5
    for v in (1.0, 10.0, 22.0, 35.0):
        assert lim.mpc_steer_step_rad(v) < lim.steer_step_rad(v)
        assert lim.mpc_steer_envelope_rad(v) < lim.steer_envelope_rad(v)
    # at 22 m/s the ISO 11270 jerk limit is the binding one (the 0.64 deg per cycle)
    assert math.degrees(lim.steer_step_rad(22.0)) == pytest.approx(0.64, abs=0.02)
    assert lim.planned_lateral_jerk_max_mps3 < lim.inside * lim.lateral_jerk_max_mps3 + 1e-12
    assert lim.planned_lateral_accel_max_mps2 < lim.lateral_accel_max_mps2


# ------------------------------------------------------------------ feasibility, projection
@st.composite
def limit_sets(draw):
    n = draw(st.integers(1, 12))
    nu = draw(st.integers(1, 2))
    half = draw(st.lists(st.floats(0.01, 3.0), min_size=n * nu, max_size=n * nu))
    centre = draw(st.lists(st.floats(-2.0, 2.0), min_size=n * nu, max_size=n * nu))
    c, h = np.reshape(centre, (n, nu)), np.reshape(half, (n, nu))
    dlo = -np.reshape(draw(st.lists(st.floats(0.001, 1.0), min_size=nu, max_size=nu)), (1, nu))
    dhi = np.reshape(draw(st.lists(st.floats(0.001, 1.0), min_size=nu, max_size=nu)), (1, nu))
    lim = InputLimits(c - h, c + h, np.repeat(dlo, n, 0), np.repeat(dhi, n, 0))
    prev = np.array(draw(st.lists(st.floats(-6.0, 6.0), min_size=nu, max_size=nu)))
    u = np.reshape(draw(st.lists(st.floats(-8.0, 8.0), min_size=n * nu, max_size=n * nu)), (n, nu))
    return lim, prev, u


def _inside(u: np.ndarray, lim: InputLimits, prev: np.ndarray, tol: float = 1e-9) -> bool:
    du = np.diff(np.vstack((prev, u)), axis=0)
    return bool(
        np.all(u >= lim.lo - tol)
        and np.all(u <= lim.hi + tol)
        and np.all(du >= lim.dlo - tol)
        and np.all(du <= lim.dhi + tol)
    )


@given(limit_sets())
@settings(max_examples=300, deadline=None)
def test_projection_onto_feasible_limits_meets_every_bound(case):
    lim, prev, u = case
    feas = feasible_limits(lim, prev)
    assert np.all(feas.lo <= feas.hi + 1e-12)
    out = project(u, feas, prev)
    assert _inside(out, feas, prev)
    # a sequence that meets the original bounds still meets the made-feasible ones
    if _inside(u, lim, prev):
        assert _inside(u, feas, prev)
    # a point already inside stays where it is
    assert np.allclose(project(out, feas, prev), out)


# ------------------------------------------------------------------ MPC inside the monitor
def _monitor() -> OutputMonitor:
    return OutputMonitor.from_limits(LIMITS, CONTROL.fallback, VEHICLE)


@st.composite
def mpc_cases(draw):
    u = draw(st.floats(3.0, 38.0))
    x = np.zeros(8)
    x[S.U] = u
    x[S.V] = draw(st.floats(-0.5, 0.5))
    x[S.R] = draw(st.floats(-0.3, 0.3))
    x[S.PSI] = draw(st.floats(-0.2, 0.2))
    x[S.OMEGA_F] = x[S.OMEGA_R] = u / VEHICLE.wheels.effective_radius_m
    # a smooth lateral reference: an offset reached over a random distance, and a speed step
    offset = draw(st.floats(-4.0, 4.0))
    dist = draw(st.floats(5.0, 80.0))
    t = CONTROL.sample_time_s * np.arange(1, NP + 1)
    ramp = np.clip(u * t / dist, 0.0, 1.0)
    lateral = offset * (3 * ramp**2 - 2 * ramp**3)
    speed = np.full(NP, u + draw(st.floats(-5.0, 5.0)))
    env = LIMITS.steer_envelope_rad(u)
    steer_prev = draw(st.floats(-1.0, 1.0)) * env
    torque_prev = draw(st.floats(LIMITS.wheel_torque_min_nm, LIMITS.wheel_torque_max_nm))
    return x, MpcReference(lateral, speed), np.array([steer_prev, torque_prev])


@given(mpc_cases())
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_mpc_first_input_is_inside_the_monitors_limits(case):
    """The MPC's bounds are the monitor's (less the margin) at the current speed: whatever
    the state, reference and previous input (inside the monitor's envelope), the monitor lets
    the first input through unchanged."""
    x, ref, prev = case
    mpc = LtvMpc(CONTROL, PARAMS, LIMITS)
    sol = mpc.step(x, ref, prev)
    if not sol.qp.ok:  # the budget ran out: the monitor's chain takes over (not this property)
        return
    mon = _monitor()
    mon.reset(float(prev[0]), float(prev[1]))
    s, t, flags = mon.limit(float(sol.inputs[0, 0]), float(sol.inputs[0, 1]), float(x[S.U]))
    assert not (LimitFlag(flags) & CLIPPING_FLAGS), (flags, sol.inputs[0], prev)
    assert (s, t) == (float(sol.inputs[0, 0]), float(sol.inputs[0, 1]))


def test_without_the_limits_the_mpc_is_clipped():
    """The property above can fail: the MPC with Table A1's bounds only (15 deg per step)
    asks for steering steps the monitor's ISO 11270 jerk limit clips at 22 m/s."""
    x = np.zeros(8)
    x[S.U] = 22.0
    x[S.OMEGA_F] = x[S.OMEGA_R] = 22.0 / VEHICLE.wheels.effective_radius_m
    ref = MpcReference(np.full(NP, 3.5), np.full(NP, 22.0))
    prev = np.array([0.0, 0.0])
    mon = _monitor()
    mon.reset(0.0, 0.0)
    sol = LtvMpc(CONTROL, PARAMS, None).step(x, ref, prev)
    _, _, flags = mon.limit(float(sol.inputs[0, 0]), float(sol.inputs[0, 1]), 22.0)
    assert LimitFlag(flags) & LimitFlag.LATERAL_JERK
    sol = LtvMpc(CONTROL, PARAMS, LIMITS).step(x, ref, prev)
    _, _, flags = mon.limit(float(sol.inputs[0, 0]), float(sol.inputs[0, 1]), 22.0)
    assert not (LimitFlag(flags) & CLIPPING_FLAGS)


def test_trajectory_limits_at_speed():
    lim = trajectory_limits(CONTROL, LIMITS, 22.0, 3)
    assert np.allclose(lim.dhi[:, 0], LIMITS.mpc_steer_step_rad(22.0))
    assert np.allclose(lim.hi[:, 0], LIMITS.mpc_steer_envelope_rad(22.0))
    down, up = LIMITS.mpc_torque_step_nm()
    assert np.allclose(lim.dhi[:, 1], up) and np.allclose(lim.dlo[:, 1], -down)


# ------------------------------------------------------------------ the speed plan
@st.composite
def roads(draw):
    """Random curvature along 150 m: a sum of arcs, clothoid ramps and a lane-change-like
    S, with random amplitudes (radii down to ~25 m)."""
    n = 101
    ell = np.linspace(0.0, 150.0, n)
    k = np.zeros(n)
    for _ in range(draw(st.integers(0, 3))):
        a = draw(st.floats(-0.04, 0.04))
        c = draw(st.floats(0.0, 150.0))
        w = draw(st.floats(5.0, 60.0))
        k += a * np.exp(-(((ell - c) / w) ** 2))
    if draw(st.booleans()):
        s0, ln = draw(st.floats(0.0, 120.0)), draw(st.floats(10.0, 60.0))
        amp = draw(st.floats(0.5, 4.0))
        r = np.clip((ell - s0) / ln, 0.0, 1.0)
        k += amp * (6.0 - 12.0 * r) / ln**2 * ((ell >= s0) & (ell <= s0 + ln))
    return ell, k


@given(roads(), st.floats(0.0, 35.0), st.floats(0.0, 40.0))
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_speed_plan_keeps_the_lateral_limits(road, v0, end_cap):
    ell, k = road
    cfg = PLANNING.speed
    sp = SpeedPlanner(cfg, VEHICLE.gravity_mps2)
    jerk = LIMITS.planned_lateral_jerk_max_mps3
    res = sp.plan(
        ell, k, 0.9, 40.0, start_speed_mps=v0, lateral_accel_max_mps2=AY_PLAN,
        lateral_jerk_max_mps3=jerk, end_speed_max_mps=end_cap,
    )  # fmt: skip
    if res.fallback:  # above even the emergency envelope: the flagged maximum braking
        return
    v = res.speed_mps
    b = v * v
    tol = 1e-3
    later = slice(1, None)  # the host is where it is: only later points are planned
    assert np.all(b[later] * np.abs(k[later]) <= AY_PLAN * (1 + tol) + tol)
    cap_pre = np.where(np.abs(k) > 0, AY_PLAN / np.maximum(np.abs(k), 1e-300), np.inf)
    cap_pre = np.minimum(cap_pre, 40.0**2)
    cap_j = curvature_rate_cap_b(ell, k, jerk, jerk_base_m(cap_pre, cfg))
    # where comfort braking from v0 cannot meet it, the cap is that braking line (flagged)
    line = v0 * v0 - 2.0 * cfg.decel_max_mps2 * (ell - ell[0])
    assert res.lateral_jerk_relaxed == bool(np.any(cap_j[1:] < line[1:]))
    cap_j = np.maximum(cap_j, line)
    assert np.all(b[later] <= cap_j[later] * (1 + tol) + tol)
    assert v[-1] <= end_cap * (1 + tol) + tol or v0 > end_cap
    a = np.diff(b) / (2.0 * np.diff(ell))
    brake = cfg.emergency_decel_mps2 if res.infeasible_start else cfg.decel_max_mps2
    assert np.all(a <= cfg.accel_max_mps2 + tol) and np.all(a >= -brake - tol)


def test_speed_plan_slows_for_a_curvature_rate():
    """The jerk cap can bind: a curvature step 0 -> 0.01 1/m (a straight into an R = 100 m
    arc) over the base of T = ``lateral_jerk_window_s`` at the 21.6 m/s curvature speed
    (sqrt(a_y / kappa)) allows v^3 kappa / (T 21.6 m/s) <= j, below the curvature speed."""
    ell = np.linspace(0.0, 150.0, 101)
    k = np.where(ell >= 75.0, 0.01, 0.0)
    sp = SpeedPlanner(PLANNING.speed, VEHICLE.gravity_mps2)
    kw = {"start_speed_mps": 19.0, "lateral_accel_max_mps2": AY_PLAN}
    free = sp.plan(ell, k, 0.9, 40.0, **kw)
    capped = sp.plan(ell, k, 0.9, 40.0, lateral_jerk_max_mps3=4.0, **kw)
    i = int(np.searchsorted(ell, 75.0))
    v_ay = math.sqrt(AY_PLAN / 0.01)
    v_j = (4.0 / (0.01 / (PLANNING.speed.lateral_jerk_window_s * v_ay))) ** (1.0 / 3.0)
    assert free.speed_mps[i] == pytest.approx(v_ay, abs=0.1)
    assert capped.speed_mps[i] <= v_j + 0.01
    assert capped.speed_mps[i] < free.speed_mps[i] - 0.8


# ------------------------------------------------------------------ look-ahead
@given(roads(), st.floats(0.5, 3.0))
@settings(max_examples=60, deadline=None)
def test_course_lookahead_can_be_met_by_braking(road, decel):
    ell, k = road
    cfg = dataclasses.replace(PLANNING.speed, decel_max_mps2=decel)
    la = CourseLookahead.build(
        ell, k, np.full(ell.size, 40.0), lateral_accel_max_mps2=AY_PLAN,
        lateral_jerk_max_mps3=4.0, jerk_mask=np.ones(ell.size, bool), speed_config=cfg,
    )  # fmt: skip
    env = la.envelope_b
    cap = np.minimum(np.where(np.abs(k) > 0, AY_PLAN / np.maximum(np.abs(k), 1e-300), np.inf), 1600)
    assert np.all(env <= cap + 1e-9)
    # from any point's envelope every later point is reachable braking at ``decel``
    assert np.all(np.diff(env) >= -2.0 * decel * np.diff(ell) - 1e-6)
    assert la.end_speed_max_mps(float(ell[-1]) + 1.0) == math.inf
