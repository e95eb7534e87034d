"""Output monitor: limits always hold whatever the optimiser returns; the fallback chain."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.calib.control_config import load_control_config
from ecu.calib.vehicle import load_vehicle
from ecu.safety.monitor import (
    CLIPPING_FLAGS,
    CommandSource,
    FallbackController,
    LateralGeometry,
    LimitFlag,
    LocalPath,
    OutputMonitor,
)

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = load_vehicle(ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml")
CONFIG = load_control_config(ROOT / "ecu/calib/data/ecu/control.yaml")
LIM = CONFIG.monitor
TS = CONFIG.sample_time_s
NC = CONFIG.control_horizon
GEOM = LateralGeometry.from_vehicle(VEHICLE)
STEER_MAX = math.radians(LIM.steer_wheel_angle_max_deg)
STEER_STEP = math.radians(LIM.steer_wheel_rate_max_degps) * TS
EPS = 1e-9


def new_monitor(**fallback_changes) -> OutputMonitor:
    fb = dataclasses.replace(CONFIG.fallback, **fallback_changes)
    return OutputMonitor.from_config(LIM, fb, VEHICLE, TS)


wild = st.floats(allow_nan=True, allow_infinity=True, width=64)
mostly_sane = st.one_of(st.floats(-5.0, 5.0), st.floats(-1e4, 1e4), wild)
speeds = st.one_of(st.floats(0.0, 60.0), st.floats(-5.0, 0.0), wild)


@st.composite
def cycles(draw):
    n = draw(st.integers(1, 6))
    seq = draw(
        st.one_of(
            st.none(),
            st.lists(st.tuples(mostly_sane, mostly_sane), min_size=n, max_size=n),
        )
    )
    return (
        None if seq is None else np.array(seq, dtype=float).reshape(-1, 2),
        draw(st.booleans()),
        draw(speeds),
        (draw(mostly_sane), draw(mostly_sane)),
    )


def check_limits(mon: OutputMonitor, prev: tuple[float, float], out, speed: float) -> None:
    s, t = out.steer_wheel_angle_rad, out.wheel_torque_nm
    assert math.isfinite(s) and math.isfinite(t)
    assert abs(s) <= STEER_MAX + EPS
    assert LIM.wheel_torque_min_nm - EPS <= t <= LIM.wheel_torque_max_nm + EPS
    assert abs(s - prev[0]) <= STEER_STEP + EPS
    assert -LIM.wheel_torque_rate_down_nmps * TS - EPS <= t - prev[1]
    assert t - prev[1] <= LIM.wheel_torque_rate_up_nmps * TS + EPS
    cap = LIM.envelope_speed_max_mps
    v = abs(speed) if abs(speed) <= cap else cap
    gain = GEOM.gain(v)
    # lateral jerk envelope always; lateral accel envelope whenever reachable this cycle
    assert gain * abs(s - prev[0]) <= LIM.lateral_jerk_max_mps3 * TS * (1 + 1e-9) + EPS
    ay_prev, ay = gain * abs(prev[0]), gain * abs(s)
    if ay_prev <= LIM.lateral_accel_max_mps2:
        assert ay <= LIM.lateral_accel_max_mps2 * (1 + 1e-9) + EPS
    else:
        assert ay < ay_prev  # moving back into the envelope


@settings(max_examples=300, deadline=None)
@given(
    steps=st.lists(cycles(), min_size=1, max_size=40),
    start=st.tuples(st.floats(-3.0, 3.0), st.floats(-3000.0, 1600.0)),
)
def test_limits_always_hold_under_fuzzed_optimiser_outputs(steps, start) -> None:
    mon = new_monitor()
    mon.reset(*start)
    for candidate, accepted, speed, fb in steps:
        prev = mon.previous_command
        out = mon.step(candidate, accepted, speed, lambda fb=fb: fb)
        check_limits(mon, prev, out, speed)
        if out.source == CommandSource.MPC:
            assert accepted and candidate is not None and np.all(np.isfinite(candidate))
        if not accepted or candidate is None or not np.all(np.isfinite(candidate)):
            assert out.source != CommandSource.MPC


@settings(max_examples=100, deadline=None)
@given(n_fail=st.integers(1, 70), max_shift=st.integers(0, NC - 1))
def test_fallback_chain_order(n_fail: int, max_shift: int) -> None:
    mon = new_monitor(max_shifted_steps=max_shift)
    seq = np.column_stack((np.linspace(0.0, 0.01, NC), np.linspace(100.0, 150.0, NC)))
    out = mon.step(seq, True, 20.0, lambda: (0.0, 0.0))
    assert out.source == CommandSource.MPC and out.shifted_steps == 0
    calls = []

    def fallback():
        calls.append(1)
        return 0.002, 120.0

    for k in range(1, n_fail + 1):
        bad = np.full((NC, 2), np.nan) if k % 2 else seq  # NaN, or a not-solved QP
        out = mon.step(bad, k % 2 == 1, 20.0, fallback)  # NaN "solved", or not solved
        if k <= max_shift:
            assert out.source == CommandSource.SHIFTED_SOLUTION and out.shifted_steps == k
            assert out.steer_wheel_angle_rad == pytest.approx(seq[k, 0])
            assert out.wheel_torque_nm == pytest.approx(seq[k, 1])
            assert not calls  # the fallback controller is computed only when needed
        else:
            assert out.source == CommandSource.FALLBACK_CONTROLLER
    # recovery: a good solution is used again at once
    assert mon.step(seq, True, 20.0, fallback).source == CommandSource.MPC


def test_non_finite_fallback_gives_hold_with_gentle_braking() -> None:
    mon = new_monitor(max_shifted_steps=0)
    mon.reset(0.1, 500.0)
    torques = []
    for _ in range(20):
        out = mon.step(None, False, 15.0, lambda: (math.nan, 0.0))
        assert out.source == CommandSource.HOLD
        assert out.steer_wheel_angle_rad == pytest.approx(0.1)  # steering held
        torques.append(out.wheel_torque_nm)
    hold = (
        -VEHICLE.chassis.mass_kg
        * CONFIG.fallback.hold_decel_mps2
        * VEHICLE.wheels.effective_radius_m
    )
    assert torques[-1] == pytest.approx(hold)
    assert np.all(np.diff(torques) >= -LIM.wheel_torque_rate_down_nmps * TS - 1e-9)  # ramped


def test_fallback_exception_gives_hold() -> None:
    mon = new_monitor(max_shifted_steps=0)

    def broken():
        raise ZeroDivisionError

    assert mon.step(None, False, 10.0, broken).source == CommandSource.HOLD


def test_lateral_accel_envelope_limits_steering_at_speed() -> None:
    mon = new_monitor()
    for _ in range(100):  # ask for full lock at 30 m/s
        out = mon.step(np.array([[STEER_MAX, 0.0]]), True, 30.0, lambda: (0.0, 0.0))
    assert out.flags & LimitFlag.LATERAL_ACCEL
    assert GEOM.lateral_accel(out.steer_wheel_angle_rad, 30.0) == pytest.approx(
        LIM.lateral_accel_max_mps2
    )
    # at walking speed the same request is only rate limited, up to the full angle
    slow = new_monitor()
    for _ in range(100):
        out = slow.step(np.array([[STEER_MAX, 0.0]]), True, 1.0, lambda: (0.0, 0.0))
    assert out.steer_wheel_angle_rad == pytest.approx(STEER_MAX)


def test_envelope_estimate_is_the_steady_state_gain() -> None:
    """a_y = u^2 delta_sw / (G L (1 + K u^2)); the calibration is neutral steer (K = 0)."""
    assert abs(GEOM.stability_factor_s2pm2) < 1e-12
    l = VEHICLE.chassis.wheelbase_m
    assert GEOM.lateral_accel(0.2, 20.0) == pytest.approx(400 * 0.2 / (VEHICLE.steering.ratio * l))


def test_pure_pursuit_steers_towards_the_path() -> None:
    fb = FallbackController(CONFIG.fallback, VEHICLE)
    x = np.linspace(-10.0, 100.0, 111)
    arc = x - x[0]
    right = LocalPath(x, np.full_like(x, -1.0), arc, 10.0)  # path 1 m to the right
    steer, torque = fb.command(right, 20.0, 20.0)
    assert steer < 0
    on = LocalPath(x, np.zeros_like(x), arc, 10.0)
    steer0, _ = fb.command(on, 20.0, 20.0)
    assert steer0 == 0.0
    _, t_slow = fb.command(on, 25.0, 20.0)
    _, t_fast = fb.command(on, 15.0, 20.0)
    assert t_slow > torque > t_fast and t_fast < 0


def test_configuration_keeps_mpc_bounds_inside_monitor_limits(tmp_path) -> None:
    import yaml

    from ecu.calib.control_config import load_control_config as load
    from ecu.calib.loader import ConfigError

    data = yaml.safe_load((ROOT / "ecu/calib/data/ecu/control.yaml").read_text())
    data["bounds"]["wheel_torque_max_nm"] = 2000.0  # beyond the monitor's 1600 N m
    bad = tmp_path / "control.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="bounds.wheel_torque_max_nm"):
        load(bad)
    data["bounds"]["wheel_torque_max_nm"] = 1600.0
    data["monitor"]["lateral_jerk_max_mps3"] = -1.0
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="monitor.lateral_jerk_max_mps3"):
        load(bad)


def test_an_envelope_clamp_within_reach_is_no_rate_or_jerk_clip() -> None:
    """At the lateral-acceleration envelope, a request for full lock is clipped by the
    envelope alone: the increment left is within one cycle's reach, so neither the rate nor
    the jerk limit changed the command (they are not flagged)."""
    mon = new_monitor()
    env = LIM.lateral_accel_max_mps2 / GEOM.gain(30.0)
    mon.reset(env - 1e-4, 0.0)
    s, t, flags = mon.limit(STEER_MAX, 0.0, 30.0)
    assert s == pytest.approx(env) and t == 0.0
    assert flags == LimitFlag.LATERAL_ACCEL
    # the same request from straight ahead: the envelope and the jerk window both clip
    mon.reset(0.0, 0.0)
    s, _, flags = mon.limit(STEER_MAX, 0.0, 30.0)
    assert flags == LimitFlag.LATERAL_ACCEL | LimitFlag.LATERAL_JERK
    assert GEOM.gain(30.0) * s / TS == pytest.approx(LIM.lateral_jerk_max_mps3)


def test_speed_implausible_is_not_a_clip() -> None:
    assert not LimitFlag.SPEED_IMPLAUSIBLE & CLIPPING_FLAGS
    mon = new_monitor()
    s, t, flags = mon.limit(0.0, 0.0, math.nan)
    assert (s, t) == (0.0, 0.0) and flags == LimitFlag.SPEED_IMPLAUSIBLE


@settings(max_examples=300, deadline=None)
@given(
    prev=st.tuples(st.floats(-3.0, 3.0), st.floats(-3000.0, 1600.0)),
    cmd=st.tuples(st.floats(-4.0, 4.0), st.floats(-4000.0, 2500.0)),
    speed=st.one_of(st.floats(0.0, 80.0), st.just(math.nan)),
)
def test_clipping_flags_mean_the_command_was_changed(prev, cmd, speed) -> None:
    """No clipping flag: the command passes unchanged. A rate flag: the command left ends on
    the increment window's edge. The torque flags likewise (what ADAS_Diag counts)."""
    mon = new_monitor()
    mon.reset(*prev)
    p_s, p_t = mon.previous_command
    s, t, flags = mon.limit(cmd[0], cmd[1], speed)
    if not flags & CLIPPING_FLAGS:
        assert (s, t) == cmd
    if not flags & (LimitFlag.STEER_ANGLE | LimitFlag.LATERAL_ACCEL | LimitFlag.STEER_RATE
                    | LimitFlag.LATERAL_JERK):  # fmt: skip
        assert s == cmd[0]
    if flags & (LimitFlag.STEER_RATE | LimitFlag.LATERAL_JERK):
        v = min(abs(speed), LIM.envelope_speed_max_mps) if speed == speed else 70.0
        step = min(STEER_STEP, LIM.lateral_jerk_max_mps3 * TS / max(GEOM.gain(v), 1e-12))
        assert s != cmd[0] and abs(s - p_s) == pytest.approx(step, rel=1e-9, abs=1e-12)
    if flags & LimitFlag.TORQUE_RATE:
        assert t != cmd[1]
        assert t - p_t == pytest.approx(
            LIM.wheel_torque_rate_up_nmps * TS if t > p_t else -LIM.wheel_torque_rate_down_nmps * TS
        )
    if not flags & (LimitFlag.TORQUE | LimitFlag.TORQUE_RATE):
        assert t == cmd[1]
