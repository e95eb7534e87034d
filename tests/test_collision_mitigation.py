"""Collision mitigation (ecu/safety/collision_mitigation.py): the required deceleration
against a simulation, TTC, the predicted-path test (adjacent lane, beside the road, leaving,
overtaken car, cut-in), the stages (FCW, partial, full, hold, release), with the shipped
calibration."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ecu.calib.ecu_config import load_ecu_config
from ecu.perception.tracker import HostPose, Track
from ecu.safety.collision_mitigation import (
    UNAVOIDABLE_DECEL_MPS2,
    AebState,
    CollisionMitigation,
    PredictedPath,
    assess,
    required_decel,
    time_to_collision,
)

CFG = load_ecu_config()
P = CFG.collision_mitigation
LEN, WID = CFG.objects.length_m, CFG.objects.width_m
BUMPER = 2.35
G = 9.8
DT = 0.02


def track(gap, v, L=0.0, a=0.0, vl=0.0, host_s=0.0, tid=1) -> Track:
    s = host_s + BUMPER + gap + 0.5 * LEN
    return Track(tid, s, L, v, a, vl, LEN, WID, 1.0, 0.0, False)


def cm_host(v, s=0.0, L=0.0) -> HostPose:
    return HostPose(s, L, v, BUMPER, 1.85)


def min_gap(gap, vh, vo, ao, a_host, td, t_end=60.0, dt=1e-3) -> float:
    """Simulated smallest gap: host at vh for td, then braking at a_host; the object keeps
    its deceleration ao (<= 0) to a stop."""
    g, t, m = gap, 0.0, gap
    while t < t_end and (vh > 0.0 or vo > 0.0):
        ah = a_host if t >= td else 0.0
        vh_n, vo_n = max(vh - ah * dt, 0.0), max(vo + ao * dt, 0.0)
        g += 0.5 * ((vo + vo_n) - (vh + vh_n)) * dt
        vh, vo, t = vh_n, vo_n, t + dt
        m = min(m, g)
        if vh == 0.0 and vo == 0.0:
            break
        if vh <= vo and ao == 0.0:
            break
    return m


@settings(max_examples=200, deadline=None)
@given(
    gap=st.floats(2.0, 80.0),
    vh=st.floats(1.0, 30.0),
    vo=st.floats(0.0, 30.0),
    ao=st.sampled_from([0.0, -1.0, -2.0, -4.0, -6.0, -8.0]) | st.floats(-9.0, 0.0),
    td=st.sampled_from([0.0, 0.2, 0.5]),
)
def test_required_decel_is_the_least_that_avoids(gap, vh, vo, ao, td):
    margin = 1.0
    a = required_decel(gap, vh, vo, ao, reaction_time_s=td, margin_m=margin)
    assert a >= 0.0
    tau = min(td, vo / -ao) if ao < 0 else td
    if gap - margin - vh * td + vo * tau + 0.5 * ao * tau * tau <= 0.0:
        margin = 0.0  # already inside the margin: the contact is what is avoided
    if a >= UNAVOIDABLE_DECEL_MPS2:
        # too late: even 50 m/s^2 after the reaction time does not keep the margin
        assert min_gap(gap - margin, vh, vo, ao, 50.0, td) < 0.05
        return
    assume(a < 40.0)
    # enough: braking at it keeps the margin (to the simulation's resolution)
    assert min_gap(gap - margin, vh, vo, ao, a * 1.001 + 1e-3, td) > -0.02
    # least: 3 % less does not (where it matters)
    if a > 0.3:
        assert min_gap(gap - margin, vh, vo, ao, a * 0.97, td) < 0.0


def test_required_decel_cases():
    # stationary object, no reaction time: v^2 / 2d
    assert required_decel(51.0, 20.0, 0.0, 0.0, reaction_time_s=0.0, margin_m=1.0) == (
        pytest.approx(4.0)
    )
    # same speed, lead braking far ahead and stopping first: the host has the lead's
    # stopping distance too (no false alarm from a distant lead's braking)
    a = required_decel(40.0, 14.0, 14.0, -6.0, reaction_time_s=0.2, margin_m=1.0)
    assert a < 3.0
    # the same at 12 m (Euro NCAP CCRb 50 km/h, 12 m, -6 m/s^2): the host must stop in the
    # gap left after its build-up plus the lead's remaining stopping distance
    g = 12.0 - 1.0 - 14.0 * 0.2 + (14.0 * 0.2 - 3.0 * 0.2**2)
    v1 = 14.0 - 6.0 * 0.2
    expected = 14.0**2 / (2.0 * (g + v1**2 / 12.0))
    a12 = required_decel(12.0, 14.0, 14.0, -6.0, reaction_time_s=0.2, margin_m=1.0)
    assert a12 == pytest.approx(expected) and a12 > a + 2.0
    # a lead braking less hard than it takes to match its speed in the gap
    a_rel = required_decel(10.0, 20.0, 15.0, -1.0, reaction_time_s=0.0, margin_m=1.0)
    assert a_rel == pytest.approx(1.0 + 25.0 / 18.0)
    # not closing in, lead at constant speed: nothing needed
    assert required_decel(10.0, 10.0, 12.0, 0.0, reaction_time_s=0.2, margin_m=1.0) == 0.0
    # inside the margin: unavoidable
    assert required_decel(0.5, 10.0, 0.0, 0.0, reaction_time_s=0.2, margin_m=1.0) == (
        UNAVOIDABLE_DECEL_MPS2
    )
    # inside the margin, same speed, not braking (a close cut-in): no threat
    assert required_decel(0.6, 20.0, 20.0, 0.0, reaction_time_s=0.2, margin_m=1.0) == 0.0
    # the same lead braking: the contact is avoided at more than its deceleration
    assert 4.0 < required_decel(2.5, 20.0, 20.0, -4.0, reaction_time_s=0.2, margin_m=1.0) < 50


def test_ttc():
    assert time_to_collision(20.0, 10.0, 0.5) == 2.0
    assert time_to_collision(20.0, 0.2, 0.5) == math.inf
    assert time_to_collision(-1.0, 5.0, 0.5) == 0.0


# ------------------------------------------------------------------ the predicted path
STRAIGHT = PredictedPath(np.array([0.0, 500.0]), np.array([0.0, 0.0]))


def test_in_path_only_what_the_host_will_reach():
    h = cm_host(20.0)
    inside = track(30.0, 0.0, L=0.5)
    adjacent = track(30.0, 0.0, L=3.5, tid=2)  # a stopped car in the next lane
    beside_road = track(30.0, 0.0, L=-3.0, tid=3)  # a parked car beside the road
    found = {th.track_id for th in assess([inside, adjacent, beside_road], h, STRAIGHT, P)}
    assert found == {1}


def test_overtaken_car_at_one_metre_clearance_is_not_a_threat():
    """The plan passes a slower car in the right lane with 1.0 m between the bodies."""
    clearance = 1.0
    dl = 0.5 * (1.85 + WID) + clearance
    h = cm_host(25.0, L=dl)
    path = PredictedPath(np.array([0.0, 500.0]), np.array([dl, dl]))
    slower = track(8.0, 15.0, L=0.0)
    assert assess([slower], h, path, P) == []


def test_a_plan_counts_only_as_far_as_the_host_can_move_sideways():
    """A plan that would swerve into the next lane 15 m before a stopped car at 20 m/s does
    not make it harmless: the host cannot get there by then."""
    h = cm_host(20.0, L=0.0)
    swerve = PredictedPath(np.array([0.0, 10.0, 20.0, 500.0]), np.array([0.0, 0.0, 3.5, 3.5]))
    stopped = track(15.0, 0.0)
    assert [th.track_id for th in assess([stopped], h, swerve, P)] == [1]


def test_the_planned_path_decides_not_the_lane():
    """Lane change under way: the host is still in lane 0, the plan leads into lane 1 long
    before it reaches the slower car ahead in lane 0."""
    h = cm_host(25.0, L=0.0)
    s = np.array([0.0, 20.0, 60.0, 500.0])
    path = PredictedPath(s, np.array([0.0, 1.0, 3.5, 3.5]))
    slow = track(45.0, 20.0)  # TTC 9 s: reached at s ~ 230 m, where the plan is in lane 1
    assert assess([slow], h, path, P) == []
    assert assess([slow], h, STRAIGHT, P) != []


def test_a_vehicle_leaving_the_path_does_not_count_and_a_cut_in_does():
    h = cm_host(20.0)
    leaving = track(20.0, 10.0, L=1.5, vl=1.5)  # TTC 2 s: it is 4.5 m to the left by then
    assert assess([leaving], h, STRAIGHT, P) == []
    cut_in = track(20.0, 10.0, L=3.0, vl=-1.5)  # from the next lane into ours
    assert [th.track_id for th in assess([cut_in], h, STRAIGHT, P)] == [1]


# ------------------------------------------------------------------ the stages
def drive_cm(gap0, vh0, vo, *, ao=0.0, seconds=10.0, friction=1.0, L_obj=0.0, params=P):
    """Closed loop of the function alone: the host decelerates as requested (first-order
    build-up, 0.1 s), the object keeps its speed/deceleration."""
    cm = CollisionMitigation(params, G)
    s_h, vh, a_h = 0.0, vh0, 0.0
    s_o, v_o = BUMPER + gap0 + 0.5 * LEN, vo
    log = []
    for k in range(round(seconds / DT)):
        t = k * DT
        tr = Track(1, s_o, L_obj, v_o, ao if v_o > 0 else 0.0, 0.0, LEN, WID, 1.0, 0.0, False)
        out = cm.step(t, cm_host(vh, s=s_h), [tr], STRAIGHT, friction, armed=True)
        a_h += (out.decel_mps2 - a_h) * DT / 0.1
        vh_n = max(vh - a_h * DT, 0.0)
        s_h += 0.5 * (vh + vh_n) * DT
        vh = vh_n
        vo_n = max(v_o + ao * DT, 0.0)
        s_o += 0.5 * (v_o + vo_n) * DT
        v_o = vo_n
        gap = s_o - 0.5 * LEN - s_h - BUMPER
        log.append((t, out, vh, gap))
    return cm, log


def test_stationary_target_warn_then_brake_then_hold():
    cm, log = drive_cm(60.0, 50 / 3.6, 0.0)
    states = [o.state for _, o, _, _ in log]
    first_fcw = next(t for t, o, _, _ in log if o.fcw)
    first_brake = next(t for t, o, _, _ in log if o.braking)
    assert first_fcw <= first_brake
    assert {AebState.PARTIAL, AebState.FULL} & set(states) and AebState.HOLD in states
    assert min(g for *_, g in log) > 0.0  # avoided
    assert log[-1][2] == 0.0
    assert cm.activations == 1


def test_full_braking_is_at_the_friction_limit():
    _, log = drive_cm(30.0, 80 / 3.6, 0.0, friction=1.0)
    full = [o.decel_mps2 for _, o, _, _ in log if o.state == AebState.FULL]
    assert max(full) == pytest.approx(P.friction_use * 1.0 * G)
    _, log = drive_cm(30.0, 80 / 3.6, 0.0, friction=0.5)
    full = [o.decel_mps2 for _, o, _, _ in log if o.state == AebState.FULL]
    assert max(full) == pytest.approx(P.friction_use * 0.5 * G)


def test_partial_braking_comes_first_when_there_is_time():
    _, log = drive_cm(40.0, 60 / 3.6, 20 / 3.6)
    states = [o.state for _, o, _, _ in log if o.state != AebState.OFF]
    assert states and states[0] == AebState.PARTIAL


def test_release_when_the_threat_is_gone_moving_target():
    """CCRm-like: braking ends once the host no longer closes in, without a stop."""
    cm, log = drive_cm(25.0, 60 / 3.6, 20 / 3.6, seconds=8.0)
    assert min(g for *_, g in log) > 0.0
    assert log[-1][1].state == AebState.OFF and log[-1][1].decel_mps2 == 0.0
    assert log[-1][2] > 3.0  # not braked to a stop
    assert cm.activations == 1


def test_hold_is_kept_while_the_object_stays_close():
    _, log = drive_cm(20.0, 30 / 3.6, 0.0, seconds=20.0)
    hold = [t for t, o, _, _ in log if o.state == AebState.HOLD]
    assert hold and hold[-1] == log[-1][0]  # still holding: the stopped car is still there


def test_hold_ends_after_the_minimum_when_the_object_drives_away():
    cm = CollisionMitigation(P, G)
    h_stop = cm_host(0.0)
    t = 0.0
    while cm.state != AebState.HOLD and t < 3.0:  # brake, stop
        v = max(10.0 - 8.0 * t, 0.0)
        cm.step(t, cm_host(v, s=0.0), [track(6.0, 0.0)], STRAIGHT, 1.0, armed=True)
        t += DT
    assert cm.state == AebState.HOLD and cm.activations == 1
    t_hold = t - DT
    while t < t_hold + P.hold_min_s + 0.5:
        out = cm.step(t, h_stop, [track(6.0, 2.0)], STRAIGHT, 1.0, armed=True)
        if t < t_hold + P.hold_min_s - 0.05:
            assert out.state == AebState.HOLD
        t += DT
    assert cm.state == AebState.OFF


def test_no_activation_for_adjacent_lane_or_beside_the_road():
    for L in (3.5, -3.5, -3.0):
        cm, log = drive_cm(15.0, 80 / 3.6, 0.0, L_obj=L, seconds=3.0)
        assert cm.activations == 0 and not any(o.fcw for _, o, _, _ in log)


def test_not_armed_requests_nothing():
    cm = CollisionMitigation(P, G)
    out = cm.step(0.0, cm_host(20.0), [track(5.0, 0.0)], STRAIGHT, 1.0, armed=False)
    assert not out.braking and out.state == AebState.OFF and cm.activations == 0


def test_disabled_does_nothing():
    cm, _ = drive_cm(20.0, 50 / 3.6, 0.0, params=replace(P, enabled=False), seconds=3.0)
    assert cm.activations == 0


# ------------------------------------------------------------------ through the normal chain
def _chain():
    from ecu.calib.control_config import load_control_config
    from ecu.calib.vehicle import load_vehicle
    from ecu.control.actuation import Actuation
    from tests.conftest import REPO

    vehicle = load_vehicle(REPO / "ecu/calib/data/vehicles/e_class_sedan.yaml")
    control = load_control_config(REPO / "ecu/calib/data/ecu/control.yaml")
    from ecu.safety.monitor import OutputMonitor

    mon = OutputMonitor.from_config(control.monitor, control.fallback, vehicle, DT)
    return vehicle, mon, Actuation(vehicle, control.actuation)


def test_full_braking_reaches_the_brakes_through_monitor_and_actuation():
    """The AEB request (jerk-limited as the function sends it) passes the output monitor
    unclipped with its stated brake rate and becomes the brake torque m a r; the monitor's
    comfort limits alone would hold it at -3000 N m and 500 N m per cycle."""
    from ecu.safety.monitor import CLIPPING_FLAGS, BrakeOverride

    vehicle, mon, act = _chain()
    m, r = vehicle.chassis.mass_kg, vehicle.wheels.effective_radius_m
    a_full = P.friction_use * 1.0 * G
    w_rear = 20.0 / r
    cm = CollisionMitigation(P, G)
    path = STRAIGHT
    t, last = 0.0, None
    plain = _chain()[1]
    for _ in range(40):
        out = cm.step(t, cm_host(20.0), [track(8.0, 0.0)], path, 1.0, armed=True)
        floor = -vehicle.brakes.max_total_torque_nm  # as the core sends it (ecu/core.py)
        aeb = BrakeOverride(max(-m * out.decel_mps2 * r, floor), floor, P.brake_rate_nmps)
        last = mon.step(np.array([[0.0, 400.0]]), True, 20.0, lambda: (0.0, 0.0), aeb)
        assert not (last.flags & CLIPPING_FLAGS)  # the monitor does not clip AEB
        comfort = plain.step(np.array([[0.0, aeb.wheel_torque_nm]]), True, 20.0, lambda: (0, 0))
        t += DT
    assert out.state == AebState.FULL
    full = min(m * a_full * r, vehicle.brakes.max_total_torque_nm)
    assert last.wheel_torque_nm == pytest.approx(-full)
    brake = act.command(last.wheel_torque_nm, w_rear, 4).brake_torque_nm
    assert brake == pytest.approx(full, rel=0.03)  # the engine's drag torque gives the rest
    assert comfort.wheel_torque_nm == pytest.approx(-3000.0)  # what the comfort limits allow


def test_the_core_warns_and_brakes_for_a_stopped_car_ahead():
    """In the core (no bus): the host cruises at 20 m/s towards a stopped car; FCW comes on
    first, then AEB brakes and counts one activation; the ADAS_Plan report carries both."""
    from ecu.core import RadarTrack
    from tests.test_ecu_core import CONFIG, PERIOD_S, drive, make_core

    core = make_core(replace(CONFIG, overtaking=False))  # else the plan changes lanes
    outs = drive(core, 0, 30)
    k0 = 30
    for k in range(k0, k0 + 120):
        rng_m = 70.0 - 20.0 * PERIOD_S * (k - k0)
        tr = (RadarTrack(track_id=3, range_m=rng_m, lateral_offset_m=0.0, rel_speed_mps=-20.0),)
        outs += drive(core, k, 1, tracks=tr)
    fcw = next(i for i, o in enumerate(outs) if o.plan is not None and o.plan.fcw)
    brake = next(i for i, o in enumerate(outs) if o.plan and o.plan.aeb_state != AebState.OFF)
    assert fcw <= brake
    assert outs[-1].counters.aeb_activations == 1
    assert outs[-1].torque.brake_nm > 4000.0 and outs[-1].torque.drive_nm == 0.0
    assert any(e.name == "aeb_state" for o in outs for e in o.events)
