"""The input guards of issue #23 one by one: plausibility of LOC_Pose (on the map, reachable),
the road projection far beyond the map's ends, the specific fault code in supervision, the
receive layer's implausible frames, bus specs, scenarios against their map, option ranges."""

from __future__ import annotations

import math
from dataclasses import replace

import can
import pytest

from dbc.bus.spec import BusSpecError, parse_bus_spec
from dbc.cli_util import number_option_error
from dbc.codec import CanDatabase, FramePacker
from ecu.calib.bundled import load_default_ecu_config
from ecu.calib.ecu_config import DrivingParams
from ecu.calib.loader import ConfigError, field_bounds
from ecu.calib.road import load_road
from ecu.io.rx import RxLayer
from ecu.safety.plausibility import InputPlausibility, PoseCheck, projection
from ecu.safety.supervision import FaultCode, MessageMonitor, Supervisor
from plant_sim.scenario import check_against_map, load_scenario
from tests.conftest import REPO

T4 = load_road(REPO / "ecu/calib/data/maps/t4_straight.yaml")  # 600 m straight along x, 2 lanes
BEND = load_road(REPO / "ecu/calib/data/maps/t3_bend90.yaml")
CFG = load_default_ecu_config()


# ------------------------------------------------------------------------------ road
@pytest.mark.parametrize("road", [T4, BEND], ids=["straight", "bend"])
@pytest.mark.parametrize("beyond", [77.0, 78.0, 500.0, 8000.0])
@pytest.mark.parametrize("offset", [0.0, -1.875, 12.0])
def test_to_road_is_finite_and_exact_far_beyond_either_end(road, beyond, offset):
    """Issue #23: 77 m or more beyond an end, ``to_road`` gave (inf, nan). The straight end
    extensions hold any distance now, without a station hint (the first pose)."""
    for s0 in (-beyond, road.length_m + beyond):
        x, y = road.to_world(s0, offset)
        s, L = road.to_road(x, y)
        assert s == pytest.approx(s0, abs=1e-6) and L == pytest.approx(offset, abs=1e-6)


def test_projection_reports_a_search_pinned_at_its_window():
    x, y = T4.to_world(400.0, -1.875)
    s, _, residual = projection(T4, x, y, s_hint=100.0)  # window 70..130 m
    assert s == pytest.approx(130.0) and residual == pytest.approx(270.0)
    assert projection(T4, x, y)[2] < 1e-9


# ------------------------------------------------------------------------------ LOC_Pose
def test_a_pose_on_the_road_is_plausible_and_becomes_the_reference():
    chk = PoseCheck(T4, CFG.plausibility)
    v = chk.check(20.0, -1.875, 0.0)
    assert v.fault is None and v.station_m == pytest.approx(20.0)
    chk.motion(20.0, 0.0)
    assert chk.check(20.4, -1.875, 0.02).fault is None


@pytest.mark.parametrize(
    ("x", "y", "why"),
    [
        (8000.0, -1.875, "station 8000.0 m is off the map"),
        (-8388.608, -8388.608, "off the map"),
        (701.0, 0.0, "station 701.0 m is off the map"),
        (-101.0, 0.0, "station -101.0 m is off the map"),
        (300.0, 13.8, "offset 13.8 m is off the road"),
        (300.0, -14.0, "offset -14.0 m is off the road"),
        (math.nan, 0.0, "position not finite"),
    ],
)
def test_a_pose_off_the_map_is_implausible(x, y, why):
    v = PoseCheck(T4, CFG.plausibility).check(x, y, 0.0)
    assert v.fault == FaultCode.LOC_IMPLAUSIBLE and why in v.why


def test_the_map_margins_are_inclusive():
    p = CFG.plausibility
    chk = PoseCheck(T4, p)
    assert chk.judge(T4.length_m + p.station_margin_m - 0.01, 0.0, 0.0).fault is None
    assert chk.judge(-p.station_margin_m + 0.01, 0.0, 0.0).fault is None
    assert chk.judge(300.0, T4.left_edge_offset_m + p.lateral_margin_m - 0.01, 0.0).fault is None


def test_a_jump_beyond_reach_is_implausible_until_time_makes_it_reachable():
    chk = PoseCheck(T4, CFG.plausibility)
    assert chk.check(100.0, -1.875, 0.0).fault is None
    chk.motion(20.0, 0.0)
    # 40 m in 20 ms at 20 m/s: (20 + 15 * 0.06) * 0.06 + 5 = 6.3 m reachable
    v = chk.check(140.0, -1.875, 0.02)
    assert v.fault == FaultCode.LOC_IMPLAUSIBLE and "reachable" in v.why
    assert chk.reach_m(0.02) == pytest.approx((20.0 + 15.0 * 0.06) * 0.06 + 5.0)
    # the reference stays the last good pose; 1.5 s later 40 m are reachable
    assert chk.check(140.0, -1.875, 1.5).fault is None
    assert chk.check(140.4, -1.875, 1.52).fault is None


def test_reach_without_a_speed_is_the_dbc_maximum():
    chk = PoseCheck(T4, CFG.plausibility)
    assert chk.reach_m(0.0) == math.inf
    chk.check(100.0, -1.875, 0.0)
    assert chk.reach_m(0.0) == pytest.approx((81.92 + 15.0 * 0.04) * 0.04 + 5.0)


def test_after_an_outage_the_projection_is_searched_globally():
    """A long gap since the last good pose (reach beyond the local window): a far but
    reachable pose projects correctly, not onto the old window's edge."""
    chk = PoseCheck(T4, CFG.plausibility)
    chk.check(100.0, -1.875, 0.0)
    chk.motion(25.0, 0.0)
    v = chk.check(300.0, -1.875, 8.0)
    assert v.fault is None and v.station_m == pytest.approx(300.0)


def test_input_plausibility_only_judges_loc_pose_and_learns_the_speed():
    ip = InputPlausibility(T4, CFG.plausibility)
    assert ip.check("IMU_Data", {"YawRate": 3.0}, 0.0) is None
    assert ip.check("LOC_Motion", {"VelLong": -81.92, "VelLat": 5.115}, 0.0) is None
    assert ip.pose.speed_mps == pytest.approx(math.hypot(81.92, 5.115))
    assert ip.check("LOC_Pose", {"PosX": 9000.0, "PosY": 0.0}, 0.0) == FaultCode.LOC_IMPLAUSIBLE
    assert "off the map" in ip.last_reason


# ------------------------------------------------------------------------------ supervision
def test_implausible_frames_make_the_message_invalid_with_their_own_code():
    p = replace(CFG.supervision, messages={"LOC_Pose": "soft_disable"})
    sup = Supervisor(p, {"LOC_Pose": 0.02})
    for k in range(20):
        sup.frame_ok("LOC_Pose", k * 0.02)
        sup.update(k * 0.02, False)
    assert sup.fault == FaultCode.NONE
    for k in range(20, 26):  # one rejected frame per cycle: timeout (100 ms) and 5 errors
        sup.frame_rejected("LOC_Pose", k * 0.02, FaultCode.LOC_IMPLAUSIBLE)
        st = sup.update(k * 0.02, False)
    assert st.fault == FaultCode.LOC_IMPLAUSIBLE and "LOC_Pose" in st.invalid


def test_a_real_timeout_of_the_localisation_stays_loc_lost():
    p = replace(CFG.supervision, messages={"LOC_Pose": "soft_disable"})
    sup = Supervisor(p, {"LOC_Pose": 0.02})
    for k in range(20):
        sup.frame_ok("LOC_Pose", k * 0.02)
        sup.update(k * 0.02, False)
    assert sup.update(1.0, False).fault == FaultCode.LOC_LOST


def test_the_monitor_keeps_the_specific_code_through_the_timeout_it_causes():
    mon = MessageMonitor("LOC_Pose", 0.02, "soft_disable", CFG.supervision)
    mon.good(0.0)
    mon.error(0.05, FaultCode.LOC_IMPLAUSIBLE)
    mon.check(0.2)
    assert mon.last_error == FaultCode.LOC_IMPLAUSIBLE
    mon2 = MessageMonitor("LOC_Pose", 0.02, "soft_disable", CFG.supervision)
    mon2.good(0.0)
    mon2.error(0.05, FaultCode.INPUT_E2E)
    mon2.check(0.2)
    assert mon2.last_error == FaultCode.INPUT_TIMEOUT  # unchanged for the other causes


def test_the_receive_layer_rejects_counts_and_never_keeps_an_implausible_frame():
    db = CanDatabase()
    bus = can.Bus(interface="virtual", channel="plaus-rx", receive_own_messages=False)
    try:
        sup = Supervisor(replace(CFG.supervision, messages={"LOC_Pose": "soft_disable"}),
                         {"LOC_Pose": 0.02})  # fmt: skip
        ip = InputPlausibility(T4, CFG.plausibility)
        rx = RxLayer(bus, db, sup, plausibility=ip.check)
        packer = FramePacker(db)
        rx.handle(packer.encode("LOC_Pose", {"PosX": 20.0, "PosY": -1.875}), 0.0)
        rx.handle(packer.encode("LOC_Pose", {"PosX": 8000.0, "PosY": -1.875}), 0.02)
        assert rx.latest["LOC_Pose"]["PosX"] == pytest.approx(20.0)
        assert rx.implausible == {"LOC_Pose": 1} and rx.implausible_total == 1
        assert sup.monitors["LOC_Pose"].last_error == FaultCode.LOC_IMPLAUSIBLE
        assert sum(rx.reject_counts().values()) == 0  # not a codec rejection
    finally:
        bus.shutdown()


# ------------------------------------------------------------------------------ bus specs
@pytest.mark.parametrize(
    ("spec", "why"),
    [
        ("udp_multicast:1.2.3.4", "multicast group address"),
        ("udp_multicast:not-an-address", "multicast group address"),
        ("udp_multicast,port=99999", "port must be 1 to 65535"),
        ("udp_multicast,port=0", "port must be 1 to 65535"),
        ("udp_multicast,port=1e3", "must be int"),
        ("udp_multicast,port=abc", "must be int"),
        ("udp_multicast,hop_limit=5", "unknown udp_multicast option 'hop_limit'"),
    ],
)
def test_bad_multicast_specs_are_refused_when_parsed(spec, why):
    with pytest.raises(BusSpecError, match=why):
        parse_bus_spec(spec)


@pytest.mark.parametrize(
    "spec", ["udp_multicast", "udp_multicast:239.74.163.9,port=43200", "udp_multicast:ff15::1"]
)
def test_good_multicast_specs_parse(spec):
    assert parse_bus_spec(spec).interface == "udp_multicast"


# ------------------------------------------------------------------------------ scenarios
def _scenario(tmp_path, body: str):
    path = tmp_path / "sc.yaml"
    path.write_text(
        f"name: sc\nmap: {REPO / 'ecu/calib/data/maps/t4_straight.yaml'}\n"
        f"vehicle: {REPO / 'ecu/calib/data/vehicles/e_class_sedan.yaml'}\nduration_s: 5\n{body}"
    )
    return path, load_scenario(path)


@pytest.mark.parametrize(
    ("body", "where"),
    [
        ("host: {station_m: 10, lane: 7, speed_mps: 20}\n", "host.lane"),
        ("host: {station_m: -1, lane: 0, speed_mps: 20}\n", "host.station_m"),
        ("host: {station_m: 601, lane: 0, speed_mps: 20}\n", "host.station_m"),
        ("host: {station_m: 10, offset_m: 4.0, speed_mps: 20}\n", "host.offset_m"),
        ("host: {station_m: 10, lane: 0, speed_mps: 20}\n"
         "traffic: [{name: a, speed_mps: 10, gap_m: 30, lane: 2}]\n", "traffic[0].lane"),
        ("host: {station_m: 10, lane: 0, speed_mps: 20}\n"
         "traffic: [{name: a, speed_mps: 10, gap_m: 900, lane: 0}]\n", "traffic[0].gap_m"),
        ("host: {station_m: 10, lane: 0, speed_mps: 20}\n"
         "traffic: [{name: a, speed_mps: 10, station_m: 50, lane: 0, lane_changes: "
         "[{trigger: {time_s: 1}, lane: 3, duration_s: 3}]}]\n", "traffic[0].lane_changes[0].lane"),
        ("host: {station_m: 10, lane: 0, speed_mps: 20}\n"
         "traffic: [{name: a, speed_mps: 10, station_m: 50, lane: 0, speed_profile: "
         "[{trigger: {station_m: 5000}, target_speed_mps: 5, accel_mps2: 1}]}]\n",
         "traffic[0].speed_profile[0].trigger.station_m"),
    ],
)  # fmt: skip
def test_a_scenario_that_does_not_fit_its_map_is_refused(tmp_path, body, where):
    path, sc = _scenario(tmp_path, body)
    with pytest.raises(ConfigError) as exc:
        check_against_map(sc, T4, source=path)
    assert exc.value.field_path == where and str(path) in str(exc.value)


def test_every_bundled_scenario_fits_its_map():
    from hil_tests.runner import SCENARIO_DIR, list_scenarios

    for name in list_scenarios():
        sc = load_scenario(SCENARIO_DIR / f"{name}.yaml")
        check_against_map(sc, load_road(sc.map_path))


# ------------------------------------------------------------------------------ options
def test_option_ranges_come_from_the_calibration_fields():
    assert field_bounds(DrivingParams, "desired_speed_mps") == {
        "gt": 0, "ge": None, "le": 60, "lt": None,
    }  # fmt: skip


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, -5.0, 0.0, 61.0, 1e300])
def test_a_number_option_must_be_finite_and_in_range(bad):
    msg = number_option_error("--max-speed", bad, gt=0, le=60, unit="m/s")
    assert msg is not None and msg.startswith("--max-speed must be a finite number in (0, 60]")
    assert "\n" not in msg


def test_a_good_or_absent_number_option_is_fine():
    assert number_option_error("--max-speed", 25.0, gt=0, le=60) is None
    assert number_option_error("--max-speed", None, gt=0, le=60) is None
    assert number_option_error("--duration", 0.0, ge=0) is None
