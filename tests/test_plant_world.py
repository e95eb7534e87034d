"""World, traffic, scenario schema and sensors (plant_sim/world.py, traffic.py, scenario.py,
sensors.py)."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.calib.loader import ConfigError
from ecu.calib.road import Road
from plant_sim.plant_config import load_plant
from plant_sim.scenario import HostInit, RadarOptions, TrafficSpec, load_scenario
from plant_sim.sensors import RadarTracker, radar_detections
from plant_sim.sim import ActuatorCommands, Simulation
from plant_sim.traffic import TrafficPose, TrafficVehicle, quintic_blend
from plant_sim.world import box_corners, boxes_overlap

REPO = Path(__file__).resolve().parents[1]
VEHICLE_FILE = REPO / "ecu" / "calib" / "data" / "vehicles" / "e_class_sedan.yaml"
VEHICLE, PLANT = load_plant(VEHICLE_FILE)
DT = PLANT.step_s
STRAIGHT = Road.from_segments([{"type": "straight", "length_m": 2000.0}])
CURVED = Road.from_segments(
    [
        {"type": "straight", "length_m": 50.0},
        {"type": "arc", "radius_m": 100.0, "direction": "left", "angle_deg": 90.0},
        {"type": "straight", "length_m": 200.0},
    ]
)


# ---- separating-axis test -------------------------------------------------------------------
def _point_in_box(px, py, x, y, hd, ln, wd):
    c, s = math.cos(hd), math.sin(hd)
    lx = (px - x) * c + (py - y) * s
    ly = -(px - x) * s + (py - y) * c
    return abs(lx) <= ln / 2 and abs(ly) <= wd / 2


def test_boxes_overlap_basic_cases():
    a = box_corners(0, 0, 0, 5, 2)
    assert boxes_overlap(a, 0, box_corners(4.9, 0, 0, 5, 2), 0)
    assert not boxes_overlap(a, 0, box_corners(5.1, 0, 0, 5, 2), 0)
    assert not boxes_overlap(a, 0, box_corners(0, 2.05, 0, 5, 2), 0)
    # a rotated box whose corner pokes into the side; and one whose AABB overlaps but it doesn't
    assert boxes_overlap(a, 0, box_corners(0, 2.3, math.pi / 4, 2, 2), math.pi / 4)
    assert not boxes_overlap(a, 0, box_corners(3.9, 2.3, math.pi / 4, 2, 2), math.pi / 4)


@settings(max_examples=200, deadline=None)
@given(
    x=st.floats(-8, 8),
    y=st.floats(-4, 4),
    hd=st.floats(-math.pi, math.pi),
    ln=st.floats(1, 6),
    wd=st.floats(0.5, 3),
)
def test_boxes_overlap_agrees_with_corner_containment(x, y, hd, ln, wd):
    """If a corner of one box lies inside the other they overlap; if the test says disjoint, no
    corner of either is inside the other (a necessary condition, checked both ways)."""
    a = box_corners(0, 0, 0.3, 4.8, 1.9)
    b = box_corners(x, y, hd, ln, wd)
    inside = any(_point_in_box(px, py, x, y, hd, ln, wd) for px, py in a) or any(
        _point_in_box(px, py, 0, 0, 0.3, 4.8, 1.9) for px, py in b
    )
    if inside:
        assert boxes_overlap(a, 0.3, b, hd)
    if not boxes_overlap(a, 0.3, b, hd):
        assert not inside


# ---- traffic ------------------------------------------------------------------------------------
def test_quintic_blend_profile():
    assert quintic_blend(0.0) == (0.0, 0.0) and quintic_blend(1.0) == (1.0, 0.0)
    p, dp = quintic_blend(0.5)
    assert p == pytest.approx(0.5) and dp == pytest.approx(1.875)


def _tv(**kw) -> TrafficVehicle:
    spec = TrafficSpec(**{"name": "x", "speed_mps": 15.0, "station_m": 100.0, "lane": 0, **kw})
    lanes = [STRAIGHT.lane_centre_offset_m(i) for i in range(STRAIGHT.lanes.count)]
    return TrafficVehicle(spec, spec.station_m, lanes[0], lanes)


def test_speed_phase_by_time_reaches_target_at_rate():
    from plant_sim.scenario import SpeedPhase, Trigger

    tv = _tv(speed_profile=[SpeedPhase(Trigger(time_s=1.0), 5.0, 2.0)])
    t = 0.0
    speeds = []
    while t < 10.0:
        tv.step(DT, t, -1e9)
        t += DT
        speeds.append(tv.speed_mps)
    assert speeds[int(0.9 / DT)] == 15.0
    # 10 m/s at 2 m/s^2 = 5 s: target reached at t = 6 s
    assert speeds[int(5.5 / DT)] == pytest.approx(15 - 2 * 4.5, abs=0.01)
    assert speeds[-1] == pytest.approx(5.0)
    # distance: 15 m/s for 1 s, ramp 5 s (50 m), then 5 m/s for 4 s
    assert tv.station_m == pytest.approx(100 + 15 + 50 + 20, abs=0.05)


def test_lane_change_by_host_gap_is_a_smooth_quintic():
    from plant_sim.scenario import LaneChange, Trigger

    tv = _tv(lane_changes=[LaneChange(Trigger(host_gap_m=10.0), duration_s=4.0, lane=1)])
    l0, l1 = STRAIGHT.lane_centre_offset_m(0), STRAIGHT.lane_centre_offset_m(1)
    host_front = 80.0  # gap 17.6 m, closing at 5 m/s: trigger after ~1.5 s
    t = 0.0
    hist = []
    while t < 12.0:
        host_front += 20.0 * DT  # host closes in at 5 m/s relative
        tv.step(DT, t, host_front)
        t += DT
        hist.append((t, tv.offset_m, tv.lateral_speed_mps, tv.station_m - 2.4 - host_front))
    start = next(h for h in hist if h[1] != l0)
    assert start[3] == pytest.approx(10.0, abs=0.05)  # triggered at the 10 m gap
    t0 = start[0] - DT
    mid = min(hist, key=lambda h: abs(h[0] - (t0 + 2.0)))
    assert mid[1] == pytest.approx(0.5 * (l0 + l1), abs=1e-3)
    assert mid[2] == pytest.approx(1.875 * (l1 - l0) / 4.0, rel=1e-3)
    assert hist[-1][1] == pytest.approx(l1) and hist[-1][2] == 0.0
    vmax = max(abs(h[2]) for h in hist)
    assert vmax == pytest.approx(1.875 * (l1 - l0) / 4.0, rel=1e-3)


def test_traffic_pose_follows_curved_road():
    spec = TrafficSpec(name="c", speed_mps=10.0, station_m=80.0, offset_m=1.0)
    tv = TrafficVehicle(spec, 80.0, 1.0, [0.0])
    p = tv.pose(CURVED)
    x, y = CURVED.to_world(80.0, 1.0)
    assert (p.x_m, p.y_m) == pytest.approx((x, y))
    assert p.heading_rad == pytest.approx(CURVED.heading(80.0))
    # on the arc of radius 100, 1 m left of the centreline: speed 10 (1 - 1/100)
    assert math.hypot(p.vx_mps, p.vy_mps) == pytest.approx(10 * (1 - 0.01))


# ---- scenario files -----------------------------------------------------------------------------
SCENARIO = """
name: demo
map: maps/straight.yaml
vehicle: vehicles/car.yaml
duration_s: 10
host: {station_m: 20, lane: 0, speed_mps: 20}
traffic:
  - {name: lead, gap_m: 30, lane: 0, speed_mps: 15,
     speed_profile: [{trigger: {time_s: 2}, target_speed_mps: 10, accel_mps2: 2}]}
sensors: {seed: 7, imu: {noise_std: 0.01, latency_s: 0.02}}
ecu: {anything: [1, 2]}
checks: {no_collision: true}
"""


def _write_scenario(tmp_path: Path, text: str) -> Path:
    (tmp_path / "maps").mkdir()
    (tmp_path / "vehicles").mkdir()
    shutil.copy(
        REPO / "ecu" / "calib" / "data" / "maps" / "t4_straight.yaml",
        tmp_path / "maps" / "straight.yaml",
    )
    shutil.copy(VEHICLE_FILE, tmp_path / "vehicles" / "car.yaml")
    p = tmp_path / "sub" / "scenario.yaml"
    p.parent.mkdir()
    p.write_text(text.replace("maps/", "../maps/").replace("vehicles/", "../vehicles/"))
    return p


def test_scenario_loads_with_relative_paths_and_opaque_sections(tmp_path):
    sc = load_scenario(_write_scenario(tmp_path, SCENARIO))
    assert sc.map_path.resolve() == (tmp_path / "maps" / "straight.yaml").resolve()
    assert sc.ecu == {"anything": [1, 2]} and sc.checks == {"no_collision": True}
    assert sc.sensors.seed == 7 and sc.sensors.imu.latency_s == 0.02
    assert sc.sensors.wheel_speed.noise_std == 0.0  # off by default
    sim = Simulation.from_scenario(sc)
    lead = sim.traffic[0]
    # gap is bumper to bumper: host front (CoG + 2.375 m) + 30 m + half the lead's length
    assert lead.station_m == pytest.approx(20 + 2.375 + 30 + 2.4)


@pytest.mark.parametrize(
    ("edit", "where"),
    [
        (("gap_m: 30", "gap_m: 30, station_m: 50"), "traffic[0].station_m"),
        (("lane: 0, speed_mps: 20", "speed_mps: 20"), "host.lane"),
        (("{time_s: 2}", "{time_s: 2, station_m: 3}"), "traffic[0].speed_profile[0].trigger"),
        (("duration_s: 10", "duration_s: -1"), "duration_s"),
        (("seed: 7", "seed: 7, sonar: {}"), "sensors"),
        (("maps/straight.yaml", "maps/missing.yaml"), "map"),
    ],
)
def test_scenario_errors_name_the_field(tmp_path, edit, where):
    bad = SCENARIO.replace(*edit)
    with pytest.raises(ConfigError, match=r"scenario\.yaml: " + re_escape(where)):
        load_scenario(_write_scenario(tmp_path, bad))


def re_escape(s: str) -> str:
    import re

    return re.escape(s)


# ---- events -------------------------------------------------------------------------------------
def test_collision_event_with_slower_vehicle():
    sim = Simulation(
        VEHICLE,
        PLANT,
        STRAIGHT,
        HostInit(station_m=20, lane=0, speed_mps=20),
        [TrafficSpec(name="slow", gap_m=10.0, lane=0, speed_mps=10.0)],
    )
    cmd = ActuatorCommands(0.0, 0.0, 0.0, 0.2, True)
    while not sim.events and sim.time_s < 5:
        sim.step(cmd)
    ev = sim.events[0]
    assert ev.kind == "collision" and ev.detail == "slow"
    # closing at ~10 m/s over 10 m: contact after ~1 s, within one plant step of the geometry
    host_front = sim.host_road.station_m + 2.375
    lead_rear = sim.traffic[0].station_m - 2.4
    assert host_front - lead_rear == pytest.approx(0.0, abs=0.02)
    assert 0.9 < ev.time_s < 1.1


def test_no_collision_with_vehicle_in_the_other_lane():
    sim = Simulation(
        VEHICLE,
        PLANT,
        STRAIGHT,
        HostInit(station_m=20, lane=0, speed_mps=20),
        [TrafficSpec(name="beside", gap_m=5.0, lane=1, speed_mps=10.0)],
    )
    sim.run(3000, ActuatorCommands(0.0, 0.0, 0.0, 0.2, True))
    assert sim.events == [] and not sim.collision_active


def test_road_departure_when_a_corner_crosses_the_edge():
    # host 0.2 m from the right edge with its body, drifting right by a small steer
    edge = STRAIGHT.right_edge_offset_m
    sim = Simulation(
        VEHICLE,
        PLANT,
        STRAIGHT,
        HostInit(station_m=20, offset_m=edge + 0.925 + 0.2, speed_mps=10.0),
    )
    sim.run(100, ActuatorCommands(0.0, 0.0, 0.0, 0.1, True))
    assert not sim.departure_active
    sim.run(3000, ActuatorCommands(math.radians(-30), 0.0, 0.0, 0.1, True))
    assert sim.departure_active and sim.events[0].kind == "road_departure"
    t_dep = sim.events[0].time_s
    # detected within the 10 ms refresh of a corner crossing the edge
    assert 0.1 < t_dep < 3.0


# ---- sensors ------------------------------------------------------------------------------------
def _host_truth(sim):
    return sim.truth()


def test_radar_range_fov_and_kinematics():
    sim = Simulation(VEHICLE, PLANT, STRAIGHT, HostInit(station_m=20, lane=0, speed_mps=20))
    t = sim.truth()
    front = t.x_m + t.radar_mount_x_m
    y = t.y_m
    objs = [
        TrafficPose(front + 30 + 2.4, y, 0.0, 15.0, 0.0, 4.8, 1.8),  # ahead, closing 5 m/s
        TrafficPose(front + 30 + 2.4, y + 3.75, 0.0, 25.0, 0.0, 4.8, 1.8),  # adjacent lane
        TrafficPose(front + 3 + 2.4, y + 3.75, 0.0, 20.0, 0.0, 4.8, 1.8),  # beside: out of FOV
        TrafficPose(front + 250, y, 0.0, 20.0, 0.0, 4.8, 1.8),  # beyond range
        TrafficPose(front - 20, y, 0.0, 20.0, 0.0, 4.8, 1.8),  # behind
    ]
    dets = radar_detections(t, objs, RadarOptions())
    assert [d[0] for d in dets] == [0, 1]
    _, rng_m, lat, vrel = dets[0]
    assert rng_m == pytest.approx(30.0) and lat == pytest.approx(0.0) and vrel == pytest.approx(-5)
    assert dets[1][2] == pytest.approx(3.75) and dets[1][3] == pytest.approx(5.0)
    narrow = radar_detections(t, objs, RadarOptions(half_fov_deg=5.0))
    assert [d[0] for d in narrow] == [0]


def test_radar_track_ids_are_stable_and_freed():
    tr = RadarTracker(max_objects=2)
    a = tr.update([(0, 30.0, 0.0, -1.0), (1, 40.0, 3.0, 0.0)])
    assert [o.track_id for o in a] == [1, 2] and all(o.new for o in a)
    b = tr.update([(1, 39.0, 3.0, 0.0), (0, 41.0, 0.0, -1.0), (2, 60.0, 0.0, 0.0)])
    assert [(o.track_id, o.new) for o in b] == [(2, False), (1, False)]  # max 2 reported
    c = tr.update([(2, 59.0, 0.0, 0.0)])  # objects 0 and 1 lost
    assert [o.track_id for o in c] == [3]
    d = tr.update([(0, 30.0, 0.0, 0.0), (2, 58.0, 0.0, 0.0)])
    assert d[0].new and d[0].track_id not in (3,) and d[1].track_id == 3


def test_sensor_noise_seeded_independent_and_off_by_default():
    from plant_sim.scenario import SensorChannelOptions, SensorOptions

    def readings(seed, imu_std, wheel_std):
        opts = SensorOptions(
            seed=seed,
            imu=SensorChannelOptions(noise_std=imu_std),
            wheel_speed=SensorChannelOptions(noise_std=wheel_std),
        )
        sim = Simulation(
            VEHICLE, PLANT, STRAIGHT, HostInit(station_m=20, lane=0, speed_mps=20), sensors=opts
        )
        out = []
        for _ in range(5):
            sim.run(10, ActuatorCommands(0.0, 0.0, 0.0, 0.2, True))
            out.append((sim.imu().yaw_rate_radps, sim.wheel_speeds().fl_radps))
        return out

    clean = readings(0, 0.0, 0.0)
    assert all(r[0] == 0.0 for r in clean)
    n1, n2 = readings(3, 0.01, 0.0), readings(3, 0.01, 0.0)
    assert n1 == n2  # same seed, same noise
    assert any(r[0] != 0.0 for r in n1)
    both = readings(3, 0.01, 0.05)
    assert [r[0] for r in both] == [r[0] for r in n1]  # wheel noise does not shift IMU noise
    assert readings(4, 0.01, 0.0) != n1


def test_sensor_latency_returns_the_delayed_truth():
    from plant_sim.scenario import SensorChannelOptions, SensorOptions

    opts = SensorOptions(localisation=SensorChannelOptions(latency_s=0.05))
    sim = Simulation(
        VEHICLE, PLANT, STRAIGHT, HostInit(station_m=20, lane=0, speed_mps=20), sensors=opts
    )
    xs = []
    for _ in range(200):
        sim.step(ActuatorCommands(0.0, 0.0, 0.0, 0.2, True))
        xs.append(sim.car.x_m)
    assert sim.localisation().x_m == xs[-1 - 50]
    assert sim.wheel_speeds().fl_radps == abs(sim.car.omega_radps[0])  # no latency there


def test_imu_gravity_tilt_option():
    from plant_sim.sensors import imu

    sim = Simulation(VEHICLE, PLANT, CURVED, HostInit(station_m=20, lane=0, speed_mps=15))
    sim.run(3000, ActuatorCommands(math.radians(30), 0.0, 0.0, 0.2, True))
    t = sim.truth()
    kin = imu(t)
    tilt = imu(t, gravity_tilt=True, gravity_mps2=9.8)
    assert kin.ay_mps2 == t.ay_mps2 and kin.ay_mps2 > 1.0
    assert tilt.ay_mps2 == pytest.approx(
        t.ay_mps2 * math.cos(t.roll_rad) + 9.8 * math.sin(t.roll_rad)
    )
    assert tilt.ay_mps2 > kin.ay_mps2
