"""Collisions are events that end the scenario (plant_sim/sim.py, world.py, traffic.py, the
end of plant_sim/node.py's run): the contact time and the impact speed against the geometry,
the crash model (both bodies at rest, no overlap growing), traffic-vs-traffic contacts, the
end of run with ``SIM_Status.ScenarioEnd``."""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest

from dbc.codec import CanDatabase
from ecu.calib.road import Road
from plant_sim.node import STEP_MS, PlantNode
from plant_sim.plant_config import load_plant
from plant_sim.scenario import HostInit, LaneChange, SpeedPhase, TrafficSpec, Trigger
from plant_sim.sim import POST_CRASH_S, ActuatorCommands, Simulation
from plant_sim.world import box_contact, box_corners

REPO = Path(__file__).resolve().parents[1]
VEHICLE_FILE = REPO / "ecu" / "calib" / "data" / "vehicles" / "e_class_sedan.yaml"
VEHICLE, PLANT = load_plant(VEHICLE_FILE)
DT = PLANT.step_s
STRAIGHT = Road.from_segments([{"type": "straight", "length_m": 2000.0}])
THROTTLE = ActuatorCommands(0.0, 0.0, 0.0, 0.3, True)  # constant torque request, no ECU
LEN = 4.8  # traffic box


def _sim(host: HostInit, traffic: list[TrafficSpec]) -> Simulation:
    return Simulation(VEHICLE, PLANT, STRAIGHT, host, traffic)


def _host_box_x(sim: Simulation) -> tuple[float, float]:
    """Rear and front x of the host's box (straight road along x, heading 0)."""
    c = [x for x, _ in sim.host_corners()]
    return min(c), max(c)


def _depth(sim: Simulation, tv) -> float:
    """Penetration depth of the host and ``tv`` (0 if apart)."""
    p = tv.pose(sim.road)
    oc = box_corners(p.x_m, p.y_m, p.heading_rad, p.length_m, p.width_m)
    c = box_contact(sim.host_corners(), sim.car.psi_rad, oc, p.heading_rad, 0.0, 0.0)
    return 0.0 if c is None else c.depth_m


# ---- contact normal and closing speed -----------------------------------------------------
def test_box_contact_normal_is_the_face_struck_and_closing_speed_along_it():
    a = box_corners(0.0, 0.0, 0.0, 4.0, 2.0)
    # rear-end: b ahead by 3.99 m (0.01 m overlap), a closing at 5 m/s and sliding 1 m/s
    b = box_corners(3.99, 0.5, 0.0, 4.0, 2.0)
    c = box_contact(a, 0.0, b, 0.0, 5.0, 1.0)
    assert c is not None and (c.normal_x, c.normal_y) == pytest.approx((1.0, 0.0))
    assert c.depth_m == pytest.approx(0.01) and c.closing_speed_mps == pytest.approx(5.0)
    # side impact from the left: the normal is lateral though the longitudinal overlap is less
    # deep than a length, and the sliding speed does not count
    b = box_corners(1.0, 1.99, 0.0, 4.0, 2.0)
    c = box_contact(a, 0.0, b, 0.0, 8.0, 0.5)
    assert c is not None and (c.normal_x, c.normal_y) == pytest.approx((0.0, 1.0))
    assert c.closing_speed_mps == pytest.approx(0.5)
    # the normal points from a to b: b behind a, approaching a from behind (a slower)
    b = box_corners(-3.99, 0.0, 0.0, 4.0, 2.0)
    c = box_contact(a, 0.0, b, 0.0, -4.0, 0.0)
    assert c is not None and c.normal_x == pytest.approx(-1.0) and c.closing_speed_mps == 4.0
    assert box_contact(a, 0.0, box_corners(4.01, 0.0, 0.0, 4.0, 2.0), 0.0, 5.0, 0.0) is None


# ---- host into a stopped car ---------------------------------------------------------------
def _drive_into_stopped_car(lead_speed: float = 0.0):
    sim = _sim(
        HostInit(station_m=20.0, lane=0, speed_mps=15.0),
        [TrafficSpec(name="stopped", gap_m=20.0, lane=0, speed_mps=lead_speed)],
    )
    tv = sim.traffic[0]
    prev = None
    while not sim.events:
        _, front = _host_box_x(sim)
        prev = (sim.time_s, front, sim.car.u_mps, tv.station_m - 0.5 * LEN)
        sim.step(THROTTLE)
        assert sim.time_s < 5.0, "no contact"
    return sim, tv, prev


def test_host_into_stopped_car_contact_time_impact_speed_and_stop():
    sim, tv, (t0, front0, u0, rear_lead) = _drive_into_stopped_car()
    ev = sim.events[0]
    assert ev.kind == "collision" and ev.detail == "stopped"
    # analytic contact: the host's front reaches the stopped car's rear (box geometry); the
    # event is the plant step in which the front crosses it
    _, front1 = _host_box_x(sim)
    assert front0 < rear_lead <= front1
    t_contact = t0 + DT * (rear_lead - front0) / (front1 - front0)
    assert 0.0 <= ev.time_s - t_contact <= DT
    assert ev.time_s == sim.crash_time_s and sim.collision_active
    # impact speed = closing speed (the lead is at rest): the host's speed at contact
    assert ev.impact_speed_mps == pytest.approx(u0, abs=0.02)
    assert sim.impact_speed_mps == ev.impact_speed_mps > 10.0
    assert ev.relative_speed_mps == pytest.approx(ev.impact_speed_mps, abs=1e-3)
    # penetration: one step's closing travel at most
    depth0 = _depth(sim, tv)
    assert 0.0 <= depth0 <= u0 * DT + 1e-9
    # both at rest; full throttle for 1 s more moves nothing and the overlap does not grow
    assert sim.car.u_mps == sim.car.v_mps == sim.car.r_radps == 0.0 and tv.speed_mps == 0.0
    pose_h, pose_t = (sim.car.x_m, sim.car.y_m, sim.car.psi_rad), tv.pose(sim.road)
    assert not sim.scenario_over
    for _ in range(1000):
        sim.step(ActuatorCommands(0.3, 0.0, 0.0, 1.0, True))
        assert _depth(sim, tv) <= depth0 + 1e-12
    assert (sim.car.x_m, sim.car.y_m, sim.car.psi_rad) == pose_h and tv.pose(sim.road) == pose_t
    assert sim.truth().u_mps == 0.0 and sim.wheel_speeds().fl_radps == 0.0
    assert sim.scenario_over and sim.collision_active
    assert [e.kind for e in sim.events] == ["collision"]  # one event per contact


def test_scenario_over_post_crash_time_after_the_first_contact():
    sim, _, _ = _drive_into_stopped_car()
    t_crash = sim.crash_time_s
    while not sim.scenario_over:
        sim.step(THROTTLE)
    assert sim.time_s == pytest.approx(t_crash + POST_CRASH_S, abs=0.5 * DT)


def test_impact_speed_is_the_closing_speed_with_a_moving_lead():
    sim, tv, (_, _, u0, _) = _drive_into_stopped_car(lead_speed=5.0)
    ev = sim.events[0]
    assert ev.impact_speed_mps == pytest.approx(u0 - 5.0, abs=0.02)
    assert tv.speed_mps == 0.0 and sim.car.u_mps == 0.0


def test_scripted_car_from_behind_into_the_stopped_host_analytic_time_and_speed():
    """A scripted car's motion is analytic: contact at gap / v, impact speed v; the host at
    rest is not pushed and the scripted car stops instead of driving through it."""
    sim = _sim(HostInit(station_m=50.0, lane=0, speed_mps=0.0), [])
    host_rear, _ = _host_box_x(sim)
    gap, v = 7.0, 10.0
    spec = TrafficSpec(name="rammer", station_m=host_rear - gap - 0.5 * LEN, lane=0, speed_mps=v)
    sim = _sim(HostInit(station_m=50.0, lane=0, speed_mps=0.0), [spec])
    idle = ActuatorCommands()  # ECU not engaged: the ESP holds the host
    while not sim.events:
        sim.step(idle)
    ev = sim.events[0]
    assert ev.kind == "collision" and ev.detail == "rammer"
    assert 0.0 <= ev.time_s - gap / v <= DT + 1e-9
    assert ev.impact_speed_mps == pytest.approx(v, abs=1e-6)
    tv = sim.traffic[0]
    depth0 = _depth(sim, tv)
    assert depth0 <= v * DT + 1e-9
    sim.run(2000, idle)
    assert _depth(sim, tv) == depth0 and tv.speed_mps == 0.0
    assert sim.traffic[0].station_m < host_rear  # never through the host


def test_side_by_side_pass_at_0p3_m_clearance_is_no_collision():
    half_host = 0.5 * VEHICLE.chassis.width_m
    width = 1.85
    offset = half_host + 0.3 + 0.5 * width  # host in lane 0 at its centre
    L0 = STRAIGHT.lane_centre_offset_m(0)
    spec = TrafficSpec(
        name="beside", gap_m=2.0, offset_m=L0 + offset, speed_mps=10.0, width_m=width
    )
    sim = _sim(HostInit(station_m=20.0, lane=0, speed_mps=20.0), [spec])
    tv = sim.traffic[0]
    passed = False
    clearance = math.inf
    for _ in range(3000):
        sim.step(ActuatorCommands(0.0, 0.0, 0.0, 0.2, True))
        rear, _ = _host_box_x(sim)
        passed |= rear > tv.station_m + 0.5 * LEN
        ys = [y for _, y in sim.host_corners()]
        p = tv.pose(sim.road)
        clearance = min(clearance, (p.y_m - 0.5 * p.width_m) - max(ys))
    assert passed and sim.events == [] and not sim.collision_active
    assert clearance == pytest.approx(0.3, abs=0.02)
    assert sim.crash_time_s is None and sim.impact_speed_mps == 0.0 and not sim.scenario_over


def test_side_swipe_by_a_cut_in_impact_speed_is_the_lateral_closing_speed():
    """A cut-in into the host's side: the impact speed is the lateral closing speed, not the
    speed difference along the road; the cut-in car stops with its heading of the contact."""
    cut = TrafficSpec(
        name="cut_in",
        gap_m=-3.0,  # beside the host, its rear 3 m behind the host's front
        lane=1,
        speed_mps=20.0,
        lane_changes=[LaneChange(Trigger(time_s=0.2), duration_s=2.0, lane=0)],
    )
    sim = _sim(HostInit(station_m=30.0, lane=0, speed_mps=20.0), [cut])
    tv = sim.traffic[0]
    while not sim.events:
        lat = tv.lateral_speed_mps
        sim.step(ActuatorCommands(0.0, 0.0, 0.0, 0.22, True))
        assert sim.time_s < 3.0
    ev = sim.events[0]
    assert ev.impact_speed_mps == pytest.approx(abs(lat), rel=0.05)
    assert ev.relative_speed_mps >= ev.impact_speed_mps
    heading = tv.pose(sim.road).heading_rad
    assert heading != 0.0  # frozen mid-manoeuvre, not snapped back along the road
    depth0 = _depth(sim, tv)
    sim.run(500, THROTTLE)
    assert tv.pose(sim.road).heading_rad == heading and _depth(sim, tv) <= depth0 + 1e-12


# ---- traffic vs traffic ------------------------------------------------------------------
def test_two_scripted_cars_touching_is_an_event_and_both_stop():
    """Scripted vehicles are not drivers: the faster one catches the slower one; the contact is
    reported (it is a defect of the script) and neither drives through the other."""
    traffic = [
        TrafficSpec(name="slow", station_m=120.0, lane=1, speed_mps=8.0),
        TrafficSpec(name="fast", station_m=100.0, lane=1, speed_mps=18.0),
    ]
    sim = _sim(HostInit(station_m=10.0, lane=0, speed_mps=10.0), traffic)
    slow, fast = sim.traffic
    while not sim.events:
        sim.step(THROTTLE)
        assert sim.time_s < 5.0
    ev = sim.events[0]
    # (120 - 100 - 4.8) m closed at 10 m/s
    assert ev.kind == "traffic_collision" and ev.detail == "slow/fast"
    assert 0.0 <= ev.time_s - 15.2 / 10.0 <= DT + 1e-9
    assert ev.impact_speed_mps == pytest.approx(10.0, abs=1e-6)
    assert slow.wrecked and fast.wrecked and slow.speed_mps == fast.speed_mps == 0.0
    gap = (slow.station_m - 0.5 * LEN) - (fast.station_m + 0.5 * LEN)
    sim.run(1000, THROTTLE)
    assert (slow.station_m - 0.5 * LEN) - (fast.station_m + 0.5 * LEN) == gap >= -10.0 * DT
    # not the host's collision: no crash, the run goes on
    assert sim.crash_time_s is None and not sim.collision_active
    assert [e.kind for e in sim.events] == ["traffic_collision"]


def test_a_scripted_car_into_a_wreck_stops_too():
    traffic = [
        TrafficSpec(name="stopped", station_m=200.0, lane=1, speed_mps=0.0),
        TrafficSpec(
            name="braking",
            station_m=150.0,
            lane=1,
            speed_mps=15.0,
            speed_profile=[SpeedPhase(Trigger(time_s=100.0), 0.0, 1.0)],
        ),
    ]
    sim = _sim(HostInit(station_m=10.0, lane=0, speed_mps=10.0), traffic)
    sim.run(5000, THROTTLE)
    (ev,) = sim.events
    assert ev.detail == "stopped/braking" and ev.impact_speed_mps == pytest.approx(15.0)
    assert sim.traffic[1].station_m + 0.5 * LEN <= sim.traffic[0].station_m - 0.5 * LEN + 0.015


def test_collision_runs_stay_bit_identical():
    def run():
        sim, _, _ = _drive_into_stopped_car()
        sim.run(300, THROTTLE)
        return sim.state_vector(), sim.events

    assert run() == run()


# ---- the bus node: SIM_Status at the end ----------------------------------------------------
def test_node_ends_the_run_after_a_collision_with_scenario_end(tmp_path):
    sc = tmp_path / "crash.yaml"
    sc.write_text(
        f"""name: crash
map: {REPO / "ecu" / "calib" / "data" / "maps" / "t4_straight.yaml"}
vehicle: {VEHICLE_FILE}
duration_s: 10
host: {{station_m: 10.0, lane: 0, speed_mps: 15.0}}
traffic:
  - {{name: stopped, gap_m: 15.0, lane: 0, speed_mps: 0.0}}
"""
    )
    sim = Simulation.from_scenario(sc)
    db = CanDatabase()
    with (
        can.Bus(interface="virtual", channel="crash", receive_own_messages=False) as tx,
        can.Bus(interface="virtual", channel="crash") as rx,
    ):
        # no ECU: the node's cruise drives on at 15 m/s; lockstep without waiting
        node = PlantNode(sim, tx, database=db, status_timeout_s=0.0, start_timeout_s=0.0)
        stats = node.run()
        status = []
        while (f := rx.recv(timeout=0.0)) is not None:
            if f.arbitration_id == db.specs["SIM_Status"].frame_id:
                status.append(db.db.decode_message(f.arbitration_id, f.data))
    t_crash = sim.crash_time_s
    assert t_crash is not None and 0.9 < t_crash < 1.1  # (15 - 0) m at ~15 m/s
    assert stats.collisions == 1
    # the run ends at the first 20 ms step at or after the crash + POST_CRASH_S
    end_s = math.ceil(round((t_crash + POST_CRASH_S) * 1000) / STEP_MS) * STEP_MS / 1000
    assert stats.steps * STEP_MS / 1000 == pytest.approx(end_s)
    last = status[-1]
    assert last["ScenarioEnd"] == 1 and last["Collision"] == 1
    assert last["SimTime"] == pytest.approx(end_s)
    assert last["ImpactSpeed"] == pytest.approx(sim.impact_speed_mps, abs=0.125)
    assert last["ImpactSpeed"] > 13.0
    before = [m for m in status if m["SimTime"] < t_crash]
    assert before and all(m["Collision"] == 0 and m["ImpactSpeed"] == 0 for m in before)
    assert sum(m["ScenarioEnd"] for m in status) == 1
