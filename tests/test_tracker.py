"""Object tracker (ecu/perception/tracker.py): IDs, dropouts, the radar's minimum range, two
objects, gating, with the shipped calibration. The "radar" here is a model of the plant's
(plant_sim/sensors.py): the rear-face centre inside [min range, range] and the field of view,
a scan every 50 ms; the ECU steps every 20 ms."""

from __future__ import annotations

import math

from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ecu.calib.ecu_config import load_ecu_config
from ecu.perception.tracker import Detection, HostPose, ObjectTracker

CFG = load_ecu_config()
P = CFG.tracking
LEN, WID = CFG.objects.length_m, CFG.objects.width_m
BUMPER = 2.35  # front bumper ahead of the CoG [m]
DT = 0.02
SCAN = 0.05


def host(s: float, v: float, L: float = 0.0) -> HostPose:
    return HostPose(s, L, v, BUMPER, 1.85)


def radar(hp: HostPose, objs: list[tuple[int, float, float, float]]) -> list[Detection]:
    """(key, centre station, offset, speed) -> what the front radar reports."""
    out = []
    cov = P.sensors[0]
    for key, s, L, v in objs:
        gap = s - 0.5 * LEN - (hp.station_m + BUMPER)
        dy = L - hp.offset_m
        if cov.min_range_m <= gap <= cov.range_m and abs(dy) <= gap * math.tan(
            math.radians(cov.half_fov_deg)
        ):
            out.append(Detection(0, key, s, L, v))
    return out


def run(objects, host_speed, seconds, *, drop=lambda t: False, s0=0.0, tracker=None):
    """Simulate: ``objects(t)`` -> list of (key, s, L, v); host at constant speed. Returns
    (t, host, reported tracks, scans so far with a detection) per cycle."""
    tr = tracker or ObjectTracker(P, LEN, WID)
    history = []
    next_scan = 0.0
    seen = 0
    dets: list[Detection] = []
    for k in range(round(seconds / DT)):
        t = k * DT
        hp = host(s0 + host_speed * t, host_speed)
        new = t >= next_scan - 1e-9
        if new:
            next_scan += SCAN
            dets = [] if drop(t) else radar(hp, objects(t))
            seen += bool(dets)
        history.append((t, hp, tr.step(t, hp, dets, new_scan=new), seen))
    return history


def test_constant_speed_lead_keeps_one_id_and_its_state():
    hist = run(lambda t: [(1, 40.0 + 15.0 * t, 0.0, 15.0)], 20.0, 3.0)
    ids = {trk.track_id for _, _, tracks, _ in hist[10:] for trk in tracks}
    assert len(ids) == 1
    t, _, tracks, _ = hist[-1]
    (trk,) = tracks
    assert abs(trk.station_m - (40.0 + 15.0 * t)) < 0.5
    assert abs(trk.speed_mps - 15.0) < 0.1
    assert abs(trk.accel_mps2) < 0.3


def test_not_reported_before_confirmation():
    hist = run(lambda t: [(1, 40.0, 0.0, 0.0)], 0.0, 0.2)
    assert hist[0][2] == []  # one scan: tentative
    assert len(hist[-1][2]) == 1


def test_coasts_over_a_short_dropout_and_drops_after_a_long_one():
    lead = lambda t: [(1, 60.0 + 10.0 * t, 0.0, 10.0)]  # noqa: E731
    short = run(lead, 10.0, 2.0, drop=lambda t: 1.0 <= t < 1.0 + 0.8 * P.coast_max_s)
    ids = [tuple(x.track_id for x in tracks) for _, _, tracks, _ in short[10:]]
    assert all(i == ids[0] and len(i) == 1 for i in ids)  # never lost, same id
    long_ = run(lead, 10.0, 2.5, drop=lambda t: t >= 1.0)
    assert long_[-1][2] == []
    lost_at = next(t for t, _, tracks, _ in long_ if t > 1.0 and not tracks)
    assert lost_at <= 1.0 + P.coast_max_s + SCAN + 1e-6


def test_a_close_object_never_vanishes_below_the_minimum_range():
    """The host closes in on a stopped car and stops 0.3 m behind it (below the radar's 0.5 m
    minimum range): the track survives, at the real place, and does not drive away."""

    def s_host(t: float) -> float:  # 10 m/s, braking at 4 m/s^2 from t = 0
        return 10.0 * min(t, 2.5) - 2.0 * min(t, 2.5) ** 2

    v0, a = 10.0, 4.0
    stop = v0 * v0 / (2 * a)
    s_obj = BUMPER + stop + 0.3 + 0.5 * LEN  # its rear 0.3 m ahead of the stopped bumper
    tr = ObjectTracker(P, LEN, WID)
    hist = []
    next_scan = 0.0
    dets: list[Detection] = []
    for k in range(round(20.0 / DT)):
        t = k * DT
        v = max(v0 - a * t, 0.0)
        hp = host(s_host(t), v)
        if t >= next_scan - 1e-9:
            next_scan += SCAN
            dets = radar(hp, [(1, s_obj, 0.0, 0.0)])
        hist.append((t, dets, tr.step(t, hp, dets, new_scan=True)))
    assert hist[-1][1] == []  # the radar has not seen it for a long time
    assert not any(h[1] for h in hist[-100:])
    ids = {x.track_id for _, _, tracks in hist[10:] for x in tracks}
    assert len(ids) == 1 and all(len(h[2]) == 1 for h in hist[10:])
    last = hist[-1][2][0]
    assert last.in_blind_zone
    assert abs(last.station_m - s_obj) < 0.3
    assert last.speed_mps < 0.1


def test_unseen_close_object_is_never_predicted_into_the_host():
    """A lead 1 m ahead moving at the host's speed vanishes (both then stopped in the model
    ahead): whatever its stale deceleration, its rear stays at or ahead of the bumper."""
    tr = ObjectTracker(P, LEN, WID)
    t = 0.0
    for _ in range(5):  # seen, braking hard
        hp = host(0.0, 0.0)
        tr.step(t, hp, [Detection(0, 1, BUMPER + 0.2 + 0.5 * LEN, 0.0, 0.0)], new_scan=True)
        t += SCAN
    for _ in range(500):
        (trk,) = tr.step(t, host(0.0, 0.0), [], new_scan=True)
        assert trk.station_m - 0.5 * LEN >= BUMPER - 1e-9
        t += DT


def test_two_objects_keep_their_ids():
    """Two cars side by side (lanes 0 and 1), then one overtakes the other."""
    objs = lambda t: [(1, 50.0 + 12.0 * t, 0.0, 12.0), (2, 45.0 + 14.0 * t, 3.5, 14.0)]  # noqa: E731
    hist = run(objs, 13.0, 6.0)
    firsts = {round(x.offset_m): x.track_id for x in hist[10][2]}
    assert set(firsts) == {0, 4}
    for _, _, tracks, _ in hist[10:]:
        assert len(tracks) == 2
        for x in tracks:
            assert x.track_id == firsts[round(x.offset_m)]


def test_gating_does_not_swap_lanes():
    """A detection in the adjacent lane is not associated with a track in this lane."""
    tr = ObjectTracker(P, LEN, WID)
    hp = host(0.0, 10.0)
    t = 0.0
    for _ in range(3):
        (a,) = tr.step(t, hp, [Detection(0, 1, 30.0, 0.0, 10.0)]) or [None]
        t += SCAN
    tracks = tr.step(t, hp, [Detection(0, 1, 30.5, 3.5, 10.0)])
    assert a is not None and all(x.track_id != a.track_id or x.offset_m < 1.0 for x in tracks)


def test_lateral_speed_of_a_car_leaving_the_lane():
    objs = lambda t: [(1, 40.0 + 10.0 * t, min(1.0 * t, 3.5), 10.0)]  # noqa: E731
    hist = run(objs, 10.0, 2.5)
    assert abs(hist[-1][2][0].lateral_speed_mps - 1.0) < 0.2


def test_deceleration_estimate_of_a_braking_lead():
    def objs(t):
        tb = max(t - 1.0, 0.0)
        v = max(20.0 - 6.0 * tb, 0.0)
        tau = min(tb, 20.0 / 6.0)
        return [(1, 40.0 + 20.0 * t - (20.0 * tb - 20.0 * tau + 3.0 * tau * tau), 0.0, v)]

    hist = run(objs, 20.0, 2.5)
    a_est = hist[-1][2][0].accel_mps2
    assert -7.0 < a_est < -5.0


@settings(max_examples=40, deadline=None)
@given(
    gap=st.floats(5.0, 120.0),
    v_obj=st.floats(0.0, 30.0),
    v_host=st.floats(0.0, 30.0),
    lat=st.floats(-6.0, 6.0),
)
def test_a_steadily_seen_object_gives_one_track_near_the_truth(gap, v_obj, v_host, lat):
    assume(gap - (v_host - v_obj) * 0.5 > 1.0)  # no collision in the half second
    s0 = BUMPER + gap + 0.5 * LEN
    hist = run(lambda t: [(9, s0 + v_obj * t, lat, v_obj)], v_host, 0.5)
    for t, _, tracks, seen in hist:
        assert len(tracks) <= 1
        if tracks:
            assert abs(tracks[0].station_m - (s0 + v_obj * t)) < 1.5
            assert abs(tracks[0].offset_m - lat) < 0.1
        # the object stays in view once seen: reported from the confirming scan on
        assert bool(tracks) == (seen >= P.confirm_hits)
