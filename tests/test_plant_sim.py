"""The whole plant (plant_sim/sim.py): determinism, standstill and start, disabled ECU,
command-loss safe stop, bad commands."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from ecu.calib.road import Road
from plant_sim.plant_config import load_plant
from plant_sim.scenario import (
    HostInit,
    LaneChange,
    SensorChannelOptions,
    SensorOptions,
    SpeedPhase,
    TrafficSpec,
    Trigger,
)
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
DT = PLANT.step_s
ROAD = Road.from_segments(
    [
        {"type": "straight", "length_m": 100.0},
        {"type": "arc", "radius_m": 120.0, "direction": "left", "angle_deg": 60.0},
        {"type": "straight", "length_m": 1000.0},
    ]
)


def _scripted_run(seed: int) -> list[tuple[float, ...]]:
    traffic = [
        TrafficSpec(
            name="lead",
            gap_m=40.0,
            lane=0,
            speed_mps=15.0,
            speed_profile=[SpeedPhase(Trigger(time_s=1.0), 8.0, 3.0)],
        ),
        TrafficSpec(
            name="cut_in",
            station_m=120.0,
            lane=1,
            speed_mps=18.0,
            lane_changes=[LaneChange(Trigger(host_gap_m=25.0), duration_s=3.0, lane=0)],
        ),
    ]
    sensors = SensorOptions(
        seed=seed,
        imu=SensorChannelOptions(noise_std=0.01, latency_s=0.01),
        radar=SensorOptions().radar,
    )
    sim = Simulation(
        VEHICLE,
        PLANT,
        ROAD,
        HostInit(station_m=10.0, lane=0, speed_mps=20.0),
        traffic,
        sensors=sensors,
    )
    states = []
    for k in range(4000):
        t = k * DT
        steer = 0.6 * math.sin(2.0 * t)  # weave with throttle and brake pulses
        cmd = ActuatorCommands(
            steer, 0.0, 1500.0 if 2.0 < t < 2.5 else 0.0, 0.4 if t < 2.0 else 0.1, True
        )
        sim.step(cmd)
        if k % 50 == 0:
            imu = sim.imu()
            radar = sim.radar()
            states.append(
                sim.state_vector()
                + (imu.yaw_rate_radps,)
                + tuple(v for o in radar for v in (o.track_id, o.range_m))
            )
    return states


def test_same_inputs_give_bit_identical_trajectories():
    a = _scripted_run(5)
    b = _scripted_run(5)
    assert a == b  # exact float equality, every state and sensor reading
    assert _scripted_run(6) != a  # the noise seed matters


def test_stand_still_with_brakes_for_10_s_then_start():
    sim = Simulation(VEHICLE, PLANT, ROAD, HostInit(station_m=10.0, lane=0, speed_mps=0.0))
    x0, y0 = sim.car.x_m, sim.car.y_m
    sim.run(10000, ActuatorCommands(0.0, 0.0, 1500.0, 0.0, True))  # D engaged, creep torque
    assert (sim.car.x_m, sim.car.y_m) == (x0, y0)
    assert sim.car.u_mps == 0.0 and sim.car.omega_radps == [0.0] * 4
    assert sim.brakes.standstill and sim.brakes.hold_active
    # request released, throttle 0: the hold keeps it (no creep)
    sim.run(2000, ActuatorCommands(0.0, 0.0, 0.0, 0.0, True))
    assert sim.car.x_m == x0
    # throttle: hold releases and the car drives off
    sim.run(3000, ActuatorCommands(0.0, 0.0, 0.0, 0.3, True))
    assert not sim.brakes.hold_active
    assert 3.0 < sim.car.u_mps < 12.0 and sim.car.x_m > x0 + 4.0
    assert abs(sim.car.y_m - y0) < 1e-6


def test_disabled_ecu_holds_steering_and_standstill():
    sim = Simulation(VEHICLE, PLANT, ROAD, HostInit(station_m=10.0, lane=0, speed_mps=0.0))
    sim.run(500, ActuatorCommands(0.3, 0.0, 0.0, 0.8, enable=False))
    assert sim.eps.angle_rad == 0.0 and sim.car.x_m == sim.road.to_world(10.0, -1.875)[0]
    assert sim.powertrain.driver_throttle == 0.0


def test_safe_stop_brakes_at_2_mps2_to_standstill_holding_steering():
    sim = Simulation(VEHICLE, PLANT, ROAD, HostInit(station_m=10.0, lane=0, speed_mps=20.0))
    sim.run(1000, ActuatorCommands(0.05, 300.0, 0.0, 0.3, True))
    v0 = sim.car.u_mps
    t0 = sim.time_s
    decels = []
    while sim.time_s < t0 + 15.0:
        cmd = sim.safe_stop_commands()
        assert cmd.steer_wheel_angle_rad == 0.05
        sim.step(cmd)
        if sim.time_s > t0 + 1.5 and sim.car.u_mps > 1.0:
            decels.append(-sim.car.ax_mps2)
    assert sim.safe_stop_active
    assert sim.commands.throttle == 0.0 and sim.commands.drive_torque_nm == 0.0
    mean = sum(decels) / len(decels)
    print(
        f"\nsafe stop from {v0:.1f} m/s: mean decel {mean:.2f} m/s2, "
        f"range {min(decels):.2f}..{max(decels):.2f}"
    )
    assert mean == pytest.approx(PLANT.safe_stop.decel_mps2, abs=0.1)
    assert max(decels) < 2.6
    assert abs(sim.car.u_mps) < 1e-6 and sim.brakes.hold_active
    sim.end_safe_stop()
    assert not sim.safe_stop_active


@pytest.mark.parametrize(
    "field", ["steer_wheel_angle_rad", "throttle", "brake_torque_nm", "drive_torque_nm"]
)
def test_non_finite_commands_rejected(field):
    sim = Simulation(VEHICLE, PLANT, ROAD, HostInit(station_m=10.0, lane=0, speed_mps=10.0))
    cmd = ActuatorCommands(**{field: float("nan"), "enable": True})
    with pytest.raises(ValueError, match="finite"):
        sim.step(cmd)


def test_out_of_range_commands_saturate_like_actuators():
    sim = Simulation(VEHICLE, PLANT, ROAD, HostInit(station_m=10.0, lane=0, speed_mps=10.0))
    sim.run(200, ActuatorCommands(100.0, 0.0, -50.0, 7.0, True))
    assert sim.powertrain.driver_throttle == 1.0
    assert sim.brakes.actual_total_nm == 0.0
    assert abs(sim.eps.angle_rad) <= math.radians(PLANT.eps.max_angle_deg)


def test_host_starts_on_its_lane_and_tracks_the_road():
    sim = Simulation(VEHICLE, PLANT, ROAD, HostInit(station_m=150.0, lane=1, speed_mps=15.0))
    assert sim.host_road.station_m == pytest.approx(150.0)
    assert sim.host_road.offset_m == pytest.approx(ROAD.lane_centre_offset_m(1))
    assert sim.car.psi_rad == pytest.approx(ROAD.heading(150.0))
    # follow the arc with the steady-state steer (kinematic + small understeer)
    kappa = 1 / 120.0
    delta_sw = VEHICLE.steering.ratio * (3.05 * kappa + 4.8e-4 * 15.0**2 * kappa)
    torque = 0.0
    for _ in range(4000):
        sim.step(ActuatorCommands(delta_sw, torque, 0.0, 0.12, True))
    assert 150.0 + 50 < sim.host_road.station_m < 150 + 65
    assert sim.truth().station_m == sim.host_road.station_m
    assert abs(sim.host_road.offset_m - ROAD.lane_centre_offset_m(1)) < 1.5


def test_traffic_lane_outside_the_road_is_rejected():
    bad = TrafficSpec(
        name="x",
        gap_m=10.0,
        lane=0,
        speed_mps=10.0,
        lane_changes=[LaneChange(Trigger(time_s=1.0), duration_s=2.0, lane=5)],
    )
    with pytest.raises(ValueError, match="lane 5"):
        Simulation(VEHICLE, PLANT, ROAD, HostInit(station_m=10.0, lane=0, speed_mps=10.0), [bad])
