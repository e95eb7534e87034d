"""Powertrain (plant_sim/powertrain.py): engine map interpolation, idle control, converter
stall, shift schedule with hysteresis, lock-up, and the 0-100 km/h time of the whole car."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from ecu.calib.road import Road
from plant_sim.plant_config import load_plant
from plant_sim.powertrain import AutomaticPowertrain, interp1
from plant_sim.scenario import HostInit
from plant_sim.sim import ActuatorCommands, Simulation

VEHICLE_FILE = (
    Path(__file__).resolve().parents[1]
    / "ecu"
    / "calib"
    / "data"
    / "vehicles"
    / "e_class_sedan.yaml"
)
VEHICLE, PLANT = load_plant(VEHICLE_FILE)
ROAD = Road.from_segments([{"type": "straight", "length_m": 3000.0}])


def _sim(speed=0.0) -> Simulation:
    return Simulation(VEHICLE, PLANT, ROAD, HostInit(station_m=10.0, lane=0, speed_mps=speed))


def test_engine_map_bilinear_interpolation():
    pt = AutomaticPowertrain(VEHICLE, PLANT, PLANT.step_s)
    m = VEHICLE.powertrain.engine.map
    tab = m.table()
    for i, thr in enumerate(m.throttle):
        for j, rpm in enumerate(m.rpm):
            assert pt.engine_map_torque(thr, rpm) == pytest.approx(tab[i, j], abs=1e-12)
    # centre of a cell = mean of its corners; clamped outside the table
    t_mid = 0.5 * (m.throttle[3] + m.throttle[4])
    r_mid = 0.5 * (m.rpm[5] + m.rpm[6])
    assert pt.engine_map_torque(t_mid, r_mid) == pytest.approx(tab[3:5, 5:7].mean())
    assert pt.engine_map_torque(1.0, 9000.0) == tab[-1, -1]
    assert pt.engine_map_torque(0.0, 100.0) == tab[0, 0]
    # peak power of the map is the calibrated 150 kW
    p_max = max(tab[-1, j] * rpm * math.pi / 30 for j, rpm in enumerate(m.rpm))
    assert p_max == pytest.approx(VEHICLE.powertrain.engine.max_power_kw * 1e3, rel=0.03)


def test_interp1_clamps_and_interpolates():
    assert interp1([0.0, 1.0, 2.0], [0.0, 10.0, 0.0], 0.5) == 5.0
    assert interp1([0.0, 1.0], [3.0, 4.0], -1.0) == 3.0
    assert interp1([0.0, 1.0], [3.0, 4.0], 5.0) == 4.0


def test_idle_speed_held_at_standstill_in_drive():
    """Brakes held, throttle 0: the idle controller holds 750 rpm against the converter."""
    sim = _sim()
    sim.run(5000, ActuatorCommands(0.0, 0.0, 2000.0, 0.0, True))
    pt = sim.powertrain
    assert pt.engine_speed_rpm == pytest.approx(VEHICLE.powertrain.engine.idle_rpm, abs=15)
    assert pt.gear == 1 and 0.0 < pt.throttle_effective <= PLANT.idle_control.max_throttle
    assert pt.turbine_torque_nm > 0  # creep torque, held by the brakes
    assert abs(sim.car.u_mps) < 1e-9


@pytest.mark.parametrize("throttle", [0.2, 0.3])
def test_converter_stall_speed(throttle):
    """Stall test (brakes on): engine speed where map torque = pump torque (n/K)^2. (At wide
    open throttle the stall torque, 2 x 470 N m x 14.7 x 0.95 at the axle, overpowers the rear
    brakes' share of the 6000 N m brake capacity and the wheels turn, as on a real car.)"""
    sim = _sim()
    sim.run(3000, ActuatorCommands(0.0, 0.0, 6000.0, throttle, True))
    pt = sim.powertrain
    rpm = pt.engine_speed_rpm
    k0 = PLANT.converter.k_factor_rpm_per_sqrt_nm[0]
    assert pt.throttle_effective == throttle  # above what the idle controller asks for
    assert (rpm / k0) ** 2 == pytest.approx(pt.engine_map_torque(throttle, rpm), rel=0.02)
    assert 800 < rpm < 1800
    assert sim.car.omega_radps == [0.0] * 4
    assert pt.turbine_torque_nm == pytest.approx(
        PLANT.converter.torque_ratio[0] * (rpm / k0) ** 2, rel=0.02
    )
    assert abs(sim.car.u_mps) < 1e-6


def test_zero_to_hundred_and_shift_sequence():
    """Wide-open throttle from rest: ~8 s for a 150 kW 1800 kg RWD sedan (traction control
    on the rear wheels at launch), up-shifts 1-2-3 in order, lock-up in 3rd."""
    sim = _sim()
    cmd = ActuatorCommands(0.0, 0.0, 0.0, 1.0, True)
    gears = [1]
    t100 = None
    locked_seen = False
    while sim.time_s < 20.0:
        sim.step(cmd)
        if sim.powertrain.gear != gears[-1]:
            gears.append(sim.powertrain.gear)
        locked_seen |= sim.powertrain.lockup_state == "locked"
        if t100 is None and sim.car.u_mps >= 100 / 3.6:
            t100 = sim.time_s
    print(f"\n0-100 km/h: {t100:.2f} s, gears {gears}, v(20 s) = {sim.car.u_mps * 3.6:.0f} km/h")
    assert t100 is not None and 6.5 < t100 < 9.0
    assert gears[:4] == [1, 2, 3, 4]
    assert locked_seen
    assert sim.powertrain.engine_speed_rpm <= VEHICLE.powertrain.engine.max_rpm + 100


def test_shift_schedule_hysteresis_no_hunting():
    """At a steady speed between the 2->3 up-shift and 3->2 down-shift lines the gear stays."""
    pt = AutomaticPowertrain(VEHICLE, PLANT, PLANT.step_s)
    up_23 = interp1(PLANT.gearbox.throttle, PLANT.gearbox.upshift_speed_kph[1], 0.25) / 3.6
    dn_32 = interp1(PLANT.gearbox.throttle, PLANT.gearbox.downshift_speed_kph[1], 0.25) / 3.6
    v = 0.5 * (up_23 + dn_32)
    for gear in (2, 3):
        pt.reset(gear)
        w = v / VEHICLE.wheels.effective_radius_m
        for _ in range(3000):
            pt.drive_torque(0.25, 0.0, w, w)
            pt.advance(w, w)
        assert pt.gear == gear
    # above the up-shift line: shifts up once, and after shift_time_s it is in the new gear
    pt.reset(2)
    w = 1.05 * up_23 / VEHICLE.wheels.effective_radius_m
    n_shift = None
    for k in range(3000):
        pt.drive_torque(0.25, 0.0, w, w)
        pt.advance(w, w)
        if n_shift is None and pt.shifting:
            n_shift = k
    assert pt.gear == 3
    assert n_shift * PLANT.step_s == pytest.approx(PLANT.gearbox.min_time_in_gear_s, abs=2e-3)


def test_kickdown_and_downshifts_to_first_when_stopping():
    sim = _sim(speed=25.0)
    assert sim.powertrain.gear >= 4 and sim.powertrain.lockup_state == "locked"
    sim.run(2500, ActuatorCommands(0.0, 0.0, 0.0, 1.0, True))  # kick-down: 5 -> 4 -> 3
    assert sim.powertrain.gear <= 3
    sim.run(12000, ActuatorCommands(0.0, 0.0, 2500.0, 0.0, True))  # brake to a stop
    assert sim.car.u_mps == pytest.approx(0.0, abs=1e-3)
    assert sim.powertrain.gear == 1
    assert sim.powertrain.lockup_state == "open"
    assert sim.powertrain.engine_speed_rpm == pytest.approx(750, abs=40)


def test_gear_validation():
    pt = AutomaticPowertrain(VEHICLE, PLANT, PLANT.step_s)
    with pytest.raises(ValueError, match="gear"):
        pt.reset(6)
