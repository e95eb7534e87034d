"""Actuators: EPS servo (plant_sim/steering.py) and brakes with ABS and hold
(plant_sim/brakes.py), alone and in the closed plant (stopping distance from 100 km/h)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from ecu.calib.road import Road
from plant_sim.brakes import BrakeSystem
from plant_sim.plant_config import load_plant
from plant_sim.scenario import HostInit
from plant_sim.sim import ActuatorCommands, Simulation
from plant_sim.steering import ElectricPowerSteering

VEHICLE_FILE = (
    Path(__file__).resolve().parents[1]
    / "ecu"
    / "calib"
    / "data"
    / "vehicles"
    / "e_class_sedan.yaml"
)
VEHICLE, PLANT = load_plant(VEHICLE_FILE)
DT = PLANT.step_s
ROAD = Road.from_segments([{"type": "straight", "length_m": 3000.0}])


def test_eps_delay_lag_and_ratio():
    eps = ElectricPowerSteering(PLANT.eps, VEHICLE.steering.ratio, DT)
    n_delay = round(PLANT.eps.delay_s / DT)
    req = math.radians(10.0)  # small: the rate limit does not bite
    out = [eps.step(req) for _ in range(400)]
    # nothing moves during the transport delay, then a first-order rise
    assert all(o == 0.0 for o in out[:n_delay])
    assert out[n_delay] > 0.0
    k63 = next(k for k, o in enumerate(out) if o * VEHICLE.steering.ratio >= 0.632 * req)
    assert (k63 + 1 - n_delay) * DT == pytest.approx(PLANT.eps.time_constant_s, abs=2 * DT)
    assert eps.road_wheel_angle_rad == pytest.approx(eps.angle_rad / 18.0)
    assert eps.angle_rad == pytest.approx(req, rel=1e-3)


def test_eps_rate_and_angle_limits():
    eps = ElectricPowerSteering(PLANT.eps, VEHICLE.steering.ratio, DT)
    rate = math.radians(PLANT.eps.rate_limit_deg_per_s)
    prev = 0.0
    for _ in range(3000):
        eps.step(math.radians(900.0))
        assert eps.angle_rad - prev <= rate * DT + 1e-12
        prev = eps.angle_rad
    assert eps.angle_rad == pytest.approx(math.radians(PLANT.eps.max_angle_deg))
    assert abs(eps.rate_radps) <= rate + 1e-9


def _brakes(**abs_changes) -> BrakeSystem:
    abs_p = dataclasses.replace(PLANT.abs, **abs_changes)
    return BrakeSystem(VEHICLE.brakes, PLANT.brake_actuator, abs_p, DT)


def test_brake_delay_lag_split_and_saturation():
    br = _brakes()
    n_delay = round(PLANT.brake_actuator.delay_s / DT)
    slips = [0.0] * 4
    step = 0.5 * PLANT.brake_actuator.build_rate_nmps * PLANT.brake_actuator.time_constant_s
    outs = [list(br.step(step, 0.0, 20.0, slips)) for _ in range(600)]  # below the rate limit
    assert all(sum(o) == 0.0 for o in outs[:n_delay])
    total = [sum(o) for o in outs]
    k63 = next(k for k, t in enumerate(total) if t >= 0.632 * step)
    assert (k63 + 1 - n_delay) * DT == pytest.approx(
        PLANT.brake_actuator.time_constant_s, abs=3 * DT
    )
    tau = VEHICLE.brakes.front_share
    fl, fr, rl, rr = outs[-1]
    assert fl == fr and rl == rr
    assert (fl + fr) / total[-1] == pytest.approx(tau)
    for _ in range(2000):
        br.step(1e6, 0.0, 20.0, slips)
    assert br.applied_total_nm == pytest.approx(VEHICLE.brakes.max_total_torque_nm, rel=1e-6)


def test_abs_dumps_holds_and_reapplies_per_wheel():
    br = _brakes()
    for _ in range(3000):  # settle the actuator lag
        br.step(6000.0, 0.0, 20.0, [0.0] * 4)
    full = list(br.wheel_torque_nm)
    # FL locks: only FL is dumped
    for _ in range(20):
        br.step(6000.0, 0.0, 20.0, [-0.5, 0.0, 0.0, 0.0])
    assert br.abs_active
    assert br.wheel_torque_nm[0] < full[0] and br.wheel_torque_nm[1] == pytest.approx(full[1])
    f_after_dump = br.abs_factor[0]
    assert f_after_dump == pytest.approx(1 - 20 * PLANT.abs.dump_rate_per_s * DT)
    # slip between the thresholds: hold
    mid = -0.5 * (PLANT.abs.slip_release + PLANT.abs.slip_reapply)
    for _ in range(20):
        br.step(6000.0, 0.0, 20.0, [mid, 0.0, 0.0, 0.0])
    assert br.abs_factor[0] == f_after_dump
    # recovered: re-apply at the slower rate
    for _ in range(20):
        br.step(6000.0, 0.0, 20.0, [0.0] * 4)
    assert br.abs_factor[0] == pytest.approx(f_after_dump + 20 * PLANT.abs.apply_rate_per_s * DT)
    # below the ABS speed threshold the wheels may lock
    br.step(6000.0, 0.0, 0.5 * PLANT.abs.min_speed_mps, [-1.0] * 4)
    assert br.abs_factor == [1.0] * 4 and not br.abs_active


def test_standstill_hold_engages_and_releases_with_throttle():
    br = _brakes()
    br.step(100.0, 0.0, 0.0, [0.0] * 4)
    assert br.hold_active
    for _ in range(300):
        br.step(0.0, 0.0, 0.0, [0.0] * 4)  # request gone: the hold keeps the car
    assert br.applied_total_nm == pytest.approx(PLANT.brake_actuator.hold_torque_nm)
    br.step(0.0, 0.2, 0.0, [0.0] * 4)
    assert not br.hold_active


def _stop_from_100(vehicle, plant, request_nm):
    sim = Simulation(vehicle, plant, ROAD, HostInit(station_m=10, lane=0, speed_mps=100 / 3.6))
    x0 = sim.car.x_m
    cmd = ActuatorCommands(0.0, 0.0, request_nm, 0.0, True)
    abs_time = 0.0
    max_dev = 0.0
    while sim.car.u_mps > 0.01 and sim.time_s < 10.0:
        sim.step(cmd)
        abs_time += DT if sim.brakes.abs_active else 0.0
        max_dev = max(max_dev, abs(sim.car.psi_rad))
    return sim.car.x_m - x0, sim.time_s, abs_time, max_dev


def test_braking_from_100_kph_with_abs():
    """Full braking on mu = 0.9. With brakes able to lock all four wheels (tau 0.65, 12 kN m)
    ABS stops within 15 % of v^2/(2 mu g) + v t_actuator and far shorter than with locked
    wheels; as calibrated (tau 0.5, 6 kN m total, front axle not at its limit) it is longer."""
    v0 = 100 / 3.6
    g = VEHICLE.gravity_mps2
    t_act = PLANT.brake_actuator.delay_s + PLANT.brake_actuator.time_constant_s
    ideal = v0**2 / (2 * 0.9 * g) + v0 * t_act
    strong = dataclasses.replace(
        VEHICLE,
        brakes=dataclasses.replace(VEHICLE.brakes, front_share=0.65, max_total_torque_nm=12000.0),
    )
    d_abs, t_abs, abs_time, dev = _stop_from_100(strong, PLANT, 12000.0)
    no_abs = dataclasses.replace(PLANT, abs=dataclasses.replace(PLANT.abs, min_speed_mps=1e3))
    d_lock, _, _, _ = _stop_from_100(strong, no_abs, 12000.0)
    d_cal, t_cal, _, _ = _stop_from_100(VEHICLE, PLANT, VEHICLE.brakes.max_total_torque_nm)
    print(
        f"\n100-0 km/h mu 0.9: formula {ideal:.1f} m; ABS (strong brakes) {d_abs:.1f} m in "
        f"{t_abs:.2f} s, ABS active {abs_time:.2f} s; locked wheels {d_lock:.1f} m; as "
        f"calibrated (tau 0.5, 6000 N m) {d_cal:.1f} m in {t_cal:.2f} s"
    )
    assert ideal < d_abs < 1.15 * ideal
    assert d_lock > 1.15 * d_abs
    assert abs_time > 0.5 * t_abs
    assert dev < 0.01  # straight-line stability under ABS
    assert d_abs < d_cal < 1.35 * ideal


def test_brake_pressure_build_up_is_rate_limited_to_150_200_ms():
    """Open loop, a step to full pressure: a hydraulic brake with an ESP pump reaches full
    pressure in 150-200 ms (issue #17); the rise never exceeds the calibrated build rate."""
    br = _brakes()
    full = VEHICLE.brakes.max_total_torque_nm
    slips = [0.0] * 4
    total = [sum(br.step(full, 0.0, 20.0, slips)) for _ in range(round(0.5 / DT))]
    t90 = next(k for k, x in enumerate(total) if x >= 0.90 * full) * DT
    t95 = next(k for k, x in enumerate(total) if x >= 0.95 * full) * DT
    print(f"\nstep to {full:.0f} N m: 90 % at {t90 * 1e3:.0f} ms, 95 % at {t95 * 1e3:.0f} ms")
    assert 0.14 <= t90 and t95 <= 0.20
    rise = max(b - a for a, b in zip(total, total[1:], strict=False))
    assert rise <= PLANT.brake_actuator.build_rate_nmps * DT * (1 + 1e-9)


def _decel_at(request_nm: float, road: Road, seconds: float = 1.0) -> tuple[float, bool]:
    """Open loop in the closed plant from 20 m/s: the mean deceleration over the last 0.3 s of
    ``seconds`` of a constant brake request, and whether ABS acted."""
    sim = Simulation(VEHICLE, PLANT, road, HostInit(station_m=10, lane=0, speed_mps=20.0))
    cmd = ActuatorCommands(0.0, 0.0, request_nm, 0.0, True)
    acc, abs_on = [], False
    n = round(seconds / DT)
    for k in range(n):
        sim.step(cmd)
        abs_on |= sim.brakes.abs_active
        if k >= n - round(0.3 / DT):
            acc.append(-sim.car.ax_mps2)
    return sum(acc) / len(acc), abs_on


@pytest.mark.parametrize("decel_mps2", [2.0, 4.0, 6.0])
def test_brakes_deliver_the_commanded_deceleration(decel_mps2):
    """Open loop: a brake torque request of m a r (what the ECU's AEB sends for a) decelerates
    the car by a, on top of its coasting resistance, within 5 % (mu = 0.9, ABS not needed).
    Beyond ~6 m/s^2 the rear axle of the calibrated split (Table A1 tau = 0.5, no brake-force
    distribution modelled) reaches its adhesion and ABS holds it: the next test."""
    m, r = VEHICLE.chassis.mass_kg, VEHICLE.wheels.effective_radius_m
    coast, _ = _decel_at(0.0, ROAD)
    braked, abs_on = _decel_at(m * decel_mps2 * r, ROAD)
    print(f"\n{decel_mps2} m/s^2 asked: {braked - coast:.2f} m/s^2 (coasting {coast:.2f})")
    assert braked - coast == pytest.approx(decel_mps2, rel=0.05)
    assert not abs_on


@pytest.mark.parametrize("mu", [0.3, 0.9])
def test_full_braking_is_held_below_the_friction_limit_by_abs(mu):
    """Open loop: full brake pressure: ABS acts and keeps the deceleration within mu g and
    above 75 % of it (on mu 0.9 the rear axle of tau = 0.5 limits it, ~0.8 mu g)."""
    road = Road.from_segments([{"type": "straight", "length_m": 3000.0}], friction=mu)
    decel, abs_on = _decel_at(VEHICLE.brakes.max_total_torque_nm, road)
    mu_g = mu * VEHICLE.gravity_mps2
    print(f"\nfull request on mu {mu}: {decel:.2f} m/s^2 (mu g {mu_g:.2f})")
    assert abs_on
    assert 0.75 * mu_g <= decel <= 1.02 * mu_g
