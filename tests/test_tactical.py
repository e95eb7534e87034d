"""Tactical layer: every transition of the mode state machine, table-driven (paper §4)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from ecu.calib.bundled import load_default_ecu_config
from ecu.tactical.state_machine import (
    HostState,
    LaneInfo,
    RoadObject,
    TacticalLayer,
    TacticalState,
)

LK, AF, LC, LKP, RB = (
    TacticalState.LANE_KEEP,
    TacticalState.FOLLOW,
    TacticalState.LANE_CHANGE,
    TacticalState.LANE_KEEP_PASS,
    TacticalState.RETURN_BACK,
)
P = load_default_ecu_config().tactical
"""The shipped thresholds (ecu/calib/data/ecu/ecu.yaml), the ones the product runs."""
LANES = LaneInfo(count=2, width_m=3.75)
RIGHT, LEFT = LANES.centre(0), LANES.centre(1)  # -1.875, +1.875


def host(s=0.0, L=RIGHT, v=20.0, vdes=25.0):
    return HostState(station_m=s, offset_m=L, speed_mps=v, length_m=5.0, desired_speed_mps=vdes)


def car(tid, s, L=RIGHT, v=15.0):
    return RoadObject(track_id=tid, station_m=s, offset_m=L, speed_mps=v, length_m=5.0)


def layer_in(state: TacticalState, overtaken: RoadObject | None = None) -> TacticalLayer:
    t = TacticalLayer(P, LANES)
    m = t._m
    m.state, m.since_s, m.original_lane = state, -100.0, 0
    m.target_lane = 1 if state in (LC, LKP) else 0
    if overtaken is not None:
        m.overtaken_id, m.overtaken = overtaken.track_id, overtaken
    return t


# gap = ds - 5 m (bumper to bumper); headway = gap / 20 m/s
CASES = [
    # name, start, host, objects, expected state, expected target lane, event
    ("LK stays with no object", LK, host(), [], LK, 0, False),
    ("LK stays, lead beyond 5 s", LK, host(), [car(1, 115.0)], LK, 0, False),
    ("LK stays, lead in other lane", LK, host(), [car(1, 40.0, LEFT)], LK, 0, False),
    ("LK -> FOLLOW, headway 1.5 s", LK, host(), [car(1, 35.0)], AF, 0, True),
    ("LK -> FOLLOW, lead not slower", LK, host(v=20, vdes=20), [car(1, 65.0, v=20)], AF, 0, True),
    (
        "LK -> FOLLOW, adjacent lane blocked",
        LK,
        host(),
        [car(1, 65.0), car(2, 10.0, LEFT, v=20)],
        AF,
        0,
        True,
    ),
    ("LK -> LC, headway 3 s, lane free", LK, host(), [car(1, 65.0)], LC, 1, True),
    ("FOLLOW stays, headway 1.5 s", AF, host(), [car(1, 35.0)], AF, 0, False),
    ("FOLLOW -> LK, lead gone", AF, host(), [], LK, 0, True),
    ("FOLLOW -> LK, lead far", AF, host(), [car(1, 120.0)], LK, 0, True),
    ("FOLLOW -> LC, headway 2.75 s", AF, host(), [car(1, 60.0)], LC, 1, True),
    (
        "FOLLOW stays, adjacent car alongside",
        AF,
        host(),
        [car(1, 60.0), car(2, 2.0, LEFT, v=20)],
        AF,
        0,
        False,
    ),
    ("LC stays while crossing", LC, host(L=0.0), [car(1, 40.0)], LC, 1, False),
    ("LC -> LKP in target lane", LC, host(L=LEFT - 0.1), [car(1, 30.0)], LKP, 1, True),
    (
        "LC -> RB abort, target lane fills",
        LC,
        host(L=-0.5),
        [car(1, 30.0), car(3, 8.0, LEFT, v=22)],
        RB,
        0,
        True,
    ),
    ("LKP stays beside the car", LKP, host(s=100, L=LEFT), [car(1, 100.0)], LKP, 1, False),
    ("LKP stays, passed by 15 m only", LKP, host(s=120, L=LEFT), [car(1, 100.0)], LKP, 1, False),
    ("LKP -> RB passed by 20 m", LKP, host(s=125.1, L=LEFT), [car(1, 100.0)], RB, 0, True),
    (
        "LKP stays, original lane occupied ahead",
        LKP,
        host(s=140, L=LEFT),
        [car(1, 100.0), car(4, 150.0, RIGHT, v=15)],
        LKP,
        1,
        False,
    ),
    ("RB stays while crossing", RB, host(s=200, L=0.0), [], RB, 0, False),
    ("RB -> LK in original lane", RB, host(s=220, L=RIGHT + 0.2), [], LK, 0, True),
    (
        "RB -> FOLLOW, back behind a close car",
        RB,
        host(s=220, L=RIGHT),
        [car(5, 250.0)],
        AF,
        0,
        True,
    ),
]


@pytest.mark.parametrize(("name", "start", "h", "objs", "want", "lane", "event"), CASES)
def test_transition(name, start, h, objs, want, lane, event):
    overtaken = next((o for o in objs if o.track_id == 1), None)
    t = layer_in(start, overtaken if start in (LC, LKP) else None)
    d = t.step(0.0, h, objs)
    assert (d.state, d.target_lane, d.event) == (want, lane, event), name


def test_every_transition_is_covered():
    pairs = {(c[1], c[4]) for c in CASES if c[1] != c[4]}
    assert pairs == {
        (LK, AF),
        (LK, LC),
        (AF, LK),
        (AF, LC),
        (LC, LKP),
        (LC, RB),
        (LKP, RB),
        (RB, LK),
        (RB, AF),
    }


def test_dwell_time_prevents_chatter():
    t = TacticalLayer(replace(P, min_dwell_s=1.0), LANES)
    assert t.step(0.0, host(), [car(1, 35.0)]).state == AF
    # lead vanishes for one cycle: the mode must not flip back before the dwell time
    assert t.step(0.02, host(), []).state == AF
    assert t.step(0.5, host(), []).state == AF
    assert t.step(1.02, host(), []).state == LK


def test_headway_hysteresis():
    t = TacticalLayer(P, LANES)
    # 4.8 s headway: inside 5 s but not below 5 - 0.5 s -> stays in LK
    assert t.step(0.0, host(v=20, vdes=20), [car(1, 101.0, v=20)]).state == LK
    assert t.step(2.0, host(v=20, vdes=20), [car(1, 89.0, v=20)]).state == AF  # 4.2 s


def test_degraded_mode_forbids_lane_changes():
    t = TacticalLayer(P, LANES)
    t.overtaking_allowed = False
    d = t.step(0.0, host(), [car(1, 65.0)])
    assert d.state == AF and d.desired_headway_s == P.follow_headway_s


def test_follow_prepares_for_overtaking_with_a_longer_headway():
    p = P
    t = TacticalLayer(p, LANES)
    d = t.step(0.0, host(), [car(1, 35.0)])
    assert d.state == AF and d.desired_headway_s == p.prepare_headway_s
    t2 = TacticalLayer(p, LANES)
    d2 = t2.step(0.0, host(), [car(1, 35.0), car(2, 0.0, LEFT, v=20)])
    assert d2.state == AF and d2.desired_headway_s == p.follow_headway_s


def test_full_overtaking_sequence_on_a_straight_road():
    """Kinematic replay of paper Test 4: follow, LC, LKP, RB, LK."""
    p = P
    t = TacticalLayer(p, LANES)
    s, L, v = 0.0, RIGHT, 20.0
    obj_s, obj_v = 35.0, 15.0
    seq = [t.state]
    for k in range(2500):
        now = k * 0.02
        d = t.step(now, host(s=s, L=L, v=v), [car(1, obj_s, v=obj_v)])
        if seq[-1] != d.state:
            seq.append(d.state)
        # crude plant: speed follows the ACC headway target in follow, else accelerates
        if d.state == AF and d.lead is not None:
            gap = d.lead.station_m - s - 5.0
            v += 0.02 * max(-3.0, min(1.5, 0.3 * (gap - d.desired_headway_s * v)))
        else:
            v = min(v + 0.02 * 1.0, 25.0)
        target = LANES.centre(d.target_lane)
        L += max(-0.02 * 0.9, min(0.02 * 0.9, target - L))
        s += v * 0.02
        obj_s += obj_v * 0.02
        if seq[-1] == LK and len(seq) > 1:
            break
    assert seq == [LK, AF, LC, LKP, RB, LK]


def test_params_validation():
    with pytest.raises(ValueError):
        replace(P, lane_change_headway_s=6.0).validate()


def test_overtaken_car_out_of_view_is_predicted_not_frozen():
    """Alongside, the forward radar loses the overtaken car: it must be predicted at its last
    speed, not taken as standing where it was last seen (that returned the host onto it)."""
    t = TacticalLayer(P, LANES)
    seen = car(1, 40.0, RIGHT, v=15.0)
    m = t._m
    m.state, m.since_s, m.original_lane, m.target_lane = LKP, -100.0, 0, 1
    m.overtaken_id, m.overtaken, m.overtaken_seen_s = 1, seen, 0.0
    # 2 s later, no radar object: the car is now at about 40 + 30 = 70 m
    assert t.step(2.0, host(s=90.0, L=LEFT, v=25.0), []).state == LKP  # 15 m ahead of it only
    assert t.step(3.0, host(s=120.0, L=LEFT, v=25.0), []).state == RB  # 30 m: passed


def test_slow_host_behind_a_stopped_car_is_following():
    t = TacticalLayer(P, LANES)
    t._m.state, t._m.since_s, t._m.original_lane, t._m.target_lane = AF, -100.0, 0, 0
    d = t.step(0.0, host(v=1.0, vdes=20.0), [car(1, 12.0, v=0.0)])  # 7 m gap at 1 m/s
    assert d.state == AF and d.headway_s == pytest.approx(7.0 / 5.0)
