"""Actuator mapping: torque split (eq. 36) and throttle from the engine map (eq. 53)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.calib.bundled import load_default_control_config
from ecu.calib.control_config import ActuationConfig
from ecu.calib.vehicle import load_vehicle
from ecu.control.actuation import RPM_PER_RADPS, Actuation, ActuationFlag, ThrottleMap

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = load_vehicle(ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml")
PT = VEHICLE.powertrain
MAP = ThrottleMap(PT.engine.map)
ACT = Actuation(VEHICLE, load_default_control_config().actuation)
PAPER = Actuation(VEHICLE, ActuationConfig(engine_drag_compensation=False))
TAU = VEHICLE.brakes.front_share


def wheel_speed_for_rpm(rpm: float, gear: int) -> float:
    return rpm / RPM_PER_RADPS / (PT.gear_ratios[gear - 1] * PT.differential_ratio)


def test_forward_map_reproduces_grid_points() -> None:
    tab = PT.engine.map.table()
    for i, thr in enumerate(PT.engine.map.throttle):
        for j, rpm in enumerate(PT.engine.map.rpm):
            assert MAP.torque(thr, rpm)[0] == pytest.approx(tab[i, j])


@settings(max_examples=200, deadline=None)
@given(throttle=st.floats(0.0, 1.0), rpm=st.floats(750.0, 6500.0))
def test_inverse_map_is_exact_inverse_of_forward_map(throttle: float, rpm: float) -> None:
    torque = MAP.torque(throttle, rpm)
    back, above, below = MAP.throttle(torque, rpm)
    assert back[0] == pytest.approx(throttle, abs=1e-9)
    assert not above[0] and not below[0]


def test_throttle_follows_eq53() -> None:
    """gamma = MAP(u i_g i_0 / r_w, T_w / (i_g i_0 eta)) at a mid-map point."""
    gear, rpm = 3, 2500.0
    om = wheel_speed_for_rpm(rpm, gear)
    ratio = PT.gear_ratios[gear - 1] * PT.differential_ratio
    te = 150.0
    tw = te * ratio * PT.driveline_efficiency
    cmd = ACT.command(tw, om, gear)
    assert cmd.engine_speed_rpm == pytest.approx(rpm)
    assert cmd.engine_torque_nm == pytest.approx(te)
    # hand inversion of the 2500 rpm column: between throttle 0.3 (135.4) and 0.4 (179.5)
    expect = 0.3 + 0.1 * (150.0 - 135.4) / (179.5 - 135.4)
    assert cmd.throttle == pytest.approx(expect)
    assert cmd.drive_torque_nm == pytest.approx(tw) and cmd.brake_torque_nm == 0.0
    assert cmd.flags == ActuationFlag.NONE


@pytest.mark.parametrize("act", [ACT, PAPER], ids=["drag_compensated", "paper"])
def test_braking_request_is_split_by_tau(act: Actuation) -> None:
    cmd = act.command(-2000.0, wheel_speed_for_rpm(2000.0, 4), 4)
    assert cmd.throttle == 0.0 and cmd.drive_torque_nm == 0.0
    assert cmd.brake_torque_front_nm == pytest.approx(TAU * cmd.brake_torque_nm)
    assert cmd.brake_torque_rear_nm == pytest.approx((1 - TAU) * cmd.brake_torque_nm)
    if act is PAPER:
        assert cmd.brake_torque_nm == pytest.approx(2000.0)
    else:  # the engine drag already delivers part of the braking
        assert cmd.brake_torque_nm < 2000.0
        net = cmd.powertrain_wheel_torque_nm - cmd.brake_torque_nm
        assert net == pytest.approx(-2000.0)


@settings(max_examples=200, deadline=None)
@given(tw=st.floats(-5000.0, 5000.0), rpm=st.floats(900.0, 6000.0), gear=st.integers(1, 5))
def test_drag_compensated_split_delivers_the_request(tw: float, rpm: float, gear: int) -> None:
    cmd = ACT.command(tw, wheel_speed_for_rpm(rpm, gear), gear)
    assert 0.0 <= cmd.throttle <= 1.0
    assert cmd.brake_torque_nm >= 0.0 and cmd.drive_torque_nm >= 0.0
    net = cmd.powertrain_wheel_torque_nm - cmd.brake_torque_nm
    saturated = cmd.flags & (ActuationFlag.TORQUE_ABOVE_MAP | ActuationFlag.BRAKE_SATURATED)
    if not saturated:
        assert net == pytest.approx(tw, abs=1e-6 * max(1.0, abs(tw)))
    if cmd.flags & ActuationFlag.TORQUE_ABOVE_MAP:
        assert cmd.throttle == 1.0 and net < tw
    assert cmd.brake_torque_nm <= VEHICLE.brakes.max_total_torque_nm


def test_engine_speed_below_idle_and_above_max_are_clamped_and_flagged() -> None:
    low = ACT.command(300.0, 0.5, 1)
    assert low.engine_speed_rpm == PT.engine.idle_rpm
    assert low.flags & ActuationFlag.ENGINE_SPEED_BELOW_IDLE
    high = ACT.command(300.0, wheel_speed_for_rpm(8000.0, 2), 2)
    assert high.engine_speed_rpm == PT.engine.max_rpm
    assert high.flags & ActuationFlag.ENGINE_SPEED_ABOVE_MAX
    assert 0.0 <= low.throttle <= 1.0 and 0.0 <= high.throttle <= 1.0


def test_request_beyond_full_load_saturates_throttle() -> None:
    cmd = ACT.command(1e5, wheel_speed_for_rpm(3000.0, 5), 5)
    assert cmd.throttle == 1.0 and cmd.flags & ActuationFlag.TORQUE_ABOVE_MAP
    te_max = MAP.limits(3000.0)[1][0]
    assert cmd.engine_torque_nm == pytest.approx(te_max)


def test_paper_split_adds_engine_drag_to_braking() -> None:
    """Eq. 36 as written: a negative request is all brake torque with the throttle closed,
    so the closed-throttle engine drag comes on top (why drag compensation is the default)."""
    om = wheel_speed_for_rpm(4000.0, 1)
    paper = PAPER.command(-500.0, om, 1)
    assert paper.throttle == 0.0 and paper.brake_torque_nm == pytest.approx(500.0)
    assert paper.powertrain_wheel_torque_nm < 0.0
    assert paper.powertrain_wheel_torque_nm - paper.brake_torque_nm < -500.0
    small = PAPER.command(5.0, om, 1)  # a small positive request is met with a bit of throttle
    assert 0.0 < small.throttle < 0.1
    assert small.powertrain_wheel_torque_nm == pytest.approx(5.0)


def test_neutral_gives_no_drive() -> None:
    cmd = ACT.command(800.0, 50.0, 0)
    assert cmd.throttle == 0.0 and cmd.drive_torque_nm == 0.0
    assert cmd.flags & ActuationFlag.NO_DRIVE_GEAR
    brake = ACT.command(-800.0, 50.0, 0)
    assert brake.brake_torque_nm == pytest.approx(800.0)
    assert ACT.command(100.0, 50.0, 15).flags & ActuationFlag.NO_DRIVE_GEAR  # DBC INVALID


def test_brake_saturation_is_flagged() -> None:
    cmd = PAPER.command(-1e5, 30.0, 3)
    assert cmd.brake_torque_nm == VEHICLE.brakes.max_total_torque_nm
    assert cmd.flags & ActuationFlag.BRAKE_SATURATED


def test_non_finite_inputs_are_flagged_never_propagated() -> None:
    for tw, om in ((math.nan, 30.0), (200.0, math.inf)):
        cmd = ACT.command(tw, om, 3)
        assert cmd.flags & ActuationFlag.INVALID_INPUT
        values = dataclasses.astuple(cmd)[:-1]
        assert all(math.isfinite(v) for v in values if v is not cmd.wheel_torque_nm)


def test_vectorised_split_equals_scalar_calls() -> None:
    rng = np.random.default_rng(1)
    tw = rng.uniform(-4000, 3000, 64)
    om = rng.uniform(0.0, 90.0, 64)
    gear = rng.integers(0, 6, 64)
    d = ACT.split(tw, om, gear)
    for i in range(64):
        c = ACT.command(tw[i], om[i], int(gear[i]))
        assert c.throttle == d["throttle"][i] and c.brake_torque_nm == d["brake_torque_nm"][i]
        assert int(c.flags) == int(d["flags"][i])
