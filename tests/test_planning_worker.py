"""Planner facade and the planning worker (scheduling, determinism, failures, shutdown)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from ecu.planning.lane_change import plan_lane_change
from ecu.planning.plan import Plan, PlanKind
from ecu.planning.planner import (
    ExternalSpeedProfile,
    Planner,
    PlannerSetup,
    PlanningRequest,
    RoadObstacle,
)
from ecu.runtime.planner_worker import PlannerWorker

ROOT = Path(__file__).resolve().parents[1]


def setup_for(map_name: str = "t3_bend90") -> PlannerSetup:
    return PlannerSetup.from_files(
        ROOT / "ecu/calib/data/maps" / f"{map_name}.yaml",
        ROOT / "ecu/calib/data/ecu/planning.yaml",
        ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml",
    )


SETUP = setup_for()


def requests(n: int = 6) -> list[PlanningRequest]:
    return [
        PlanningRequest(
            stamp_s=0.1 * i, station_m=2.0 * i, offset_m=-1.875, speed_mps=20.0, target_lane=0
        )
        for i in range(n)
    ]


def same(a: Plan, b: Plan) -> bool:
    names = ("station_m", "offset_m", "x_m", "y_m", "heading_rad", "curvature_1pm", "speed_mps")
    return a.stamp_s == b.stamp_s and all(
        np.array_equal(getattr(a, f), getattr(b, f)) for f in names
    )


def test_planner_lane_keep_plan():
    planner = SETUP.build()
    plan = planner.plan(
        PlanningRequest(stamp_s=1.5, station_m=0.0, offset_m=-1.875, speed_mps=20.0)
    )
    n = SETUP.config.path.n_intervals + 1
    assert plan.valid and not plan.fallback and plan.kind == PlanKind.LANE_KEEP
    assert plan.stamp_s == 1.5 and plan.station_m.shape == (n,)
    assert plan.speed_mps[0] == pytest.approx(20.0)
    assert np.all(plan.speed_mps <= 25.0 + 1e-9)  # road limit
    x, y = planner.road.to_world(plan.station_m, plan.offset_m)
    assert np.allclose(x, plan.x_m) and np.allclose(y, plan.y_m)
    assert np.all(np.diff(plan.arc_length_m) > 0)


def test_planner_kinds():
    planner = setup_for("t4_straight").build()
    lc = plan_lane_change(
        planner.road.lanes,
        host_station_m=10.0,
        host_offset_m=-1.875,
        host_speed_mps=20.0,
        target_lane=1,
        config=SETUP.config.lane_change,
        gap_m=25.0,
        obstacle_speed_mps=15.0,
    )
    p = planner.plan(
        PlanningRequest(
            stamp_s=0,
            station_m=10.0,
            offset_m=-1.875,
            speed_mps=20.0,
            kind=PlanKind.LANE_CHANGE,
            lane_change=lc,
        )
    )
    assert p.target_lane == 1 and p.offset_m[-1] == pytest.approx(1.875, abs=0.05)
    # FOLLOW: the ACC profile is the speed plan (capped by the envelope), obstacles ignored
    ext = ExternalSpeedProfile(np.array([0.0, 500.0]), np.array([20.0, 14.0]))
    lead = RoadObstacle(station_m=40.0, offset_m=-1.875, length_m=5.0, width_m=1.9, speed_mps=14.0)
    f = planner.plan(
        PlanningRequest(
            stamp_s=0,
            station_m=0.0,
            offset_m=-1.875,
            speed_mps=20.0,
            kind=PlanKind.FOLLOW,
            external_speed=ext,
            obstacles=(lead,),
        )
    )
    assert not f.fallback and np.allclose(f.offset_m, -1.875, atol=1e-3)
    assert np.all(f.speed_mps[1:] <= ext.at(f.station_m)[1:] + 1e-9)
    # STOP: brakes to standstill within the horizon
    planner.reset()
    st = planner.plan(
        PlanningRequest(
            stamp_s=0, station_m=0.0, offset_m=-1.875, speed_mps=10.0, kind=PlanKind.STOP
        )
    )
    assert st.speed_mps[-1] == pytest.approx(0.0, abs=1e-6)


def test_blocked_lane_gives_flagged_fallback_that_stops_before_the_obstacle():
    planner = setup_for("t4_straight").build()
    wall = RoadObstacle(station_m=120.0, offset_m=-1.875, length_m=5.0, width_m=1.9, speed_mps=0.0)
    p = planner.plan(
        PlanningRequest(
            stamp_s=0, station_m=0.0, offset_m=-1.875, speed_mps=15.0, obstacles=(wall,)
        )
    )
    assert p.fallback and p.valid
    closed = 120.0 - 2.5 - 2.5 - SETUP.config.path.obstacle_longitudinal_margin_m
    before = p.station_m >= closed - SETUP.config.speed.obstacle_standoff_m + 1.5  # grid step
    assert np.all(p.speed_mps[before] <= 1e-6)


def test_request_validation():
    with pytest.raises(ValueError):
        PlanningRequest(stamp_s=0, station_m=math.nan, offset_m=0.0, speed_mps=1.0)
    with pytest.raises(ValueError):
        PlanningRequest(stamp_s=0, station_m=0.0, offset_m=0.0, speed_mps=-1.0)
    with pytest.raises(ValueError):
        PlanningRequest(
            stamp_s=0, station_m=0.0, offset_m=0.0, speed_mps=1.0, kind=PlanKind.LANE_CHANGE
        )
    with pytest.raises(ValueError):
        ExternalSpeedProfile(np.array([0.0, 0.0]), np.array([1.0, 2.0]))


def test_inline_thread_and_process_workers_give_identical_plans():
    reqs = requests()
    ref = []
    planner = SETUP.build()
    for r in reqs:
        ref.append(planner.plan(r))
    for mode in ("inline", "thread", "process"):
        with PlannerWorker(SETUP, mode=mode, deterministic=True) as w:
            got = []
            for r in reqs:
                w.submit(r)
                got.append(w.latest(wait=True, timeout_s=30.0))
            assert w.stats.errors == 0 and w.stats.planned == len(reqs)
        assert all(same(a, b) for a, b in zip(ref, got, strict=True)), mode


def test_deterministic_mode_releases_plans_only_on_wait():
    with PlannerWorker(SETUP, mode="thread", deterministic=True) as w:
        w.submit(requests(1)[0])
        first = w.latest(wait=True, timeout_s=30.0)
        assert first is not None and first.stamp_s == 0.0
        w.submit(requests(2)[1])
        time.sleep(0.3)  # the worker is long done: still not visible without wait
        assert w.latest() is first
        second = w.latest(wait=True, timeout_s=30.0)
        assert second is not None and second.stamp_s == pytest.approx(0.1)
        # queued requests are all planned, in order
        for r in requests(5)[2:]:
            w.submit(r)
        last = w.latest(wait=True, timeout_s=30.0)
        assert last.stamp_s == pytest.approx(0.4) and w.stats.planned == 5 and w.stats.replaced == 0


def test_realtime_mode_submit_never_blocks_and_replaces_pending():
    with PlannerWorker(SETUP, mode="process") as w:
        assert w.latest() is None
        reqs = requests(8)
        t0 = time.perf_counter()
        for r in reqs:
            w.submit(r)
        submit_s = time.perf_counter() - t0
        last = w.latest(wait=True, timeout_s=30.0)
        assert last is not None and last.stamp_s == pytest.approx(reqs[-1].stamp_s)
        assert w.stats.submitted == 8
        assert w.stats.planned + w.stats.replaced == 8
        assert w.stats.replaced >= 1  # at most one in flight: later ones replaced a pending
        assert submit_s < 1.0  # no wait on planning (a plan takes ms; this is a loose guard)
        assert w.alive
    assert not w.alive


def test_worker_survives_a_planner_exception(monkeypatch):
    original = Planner.plan

    def flaky(self, request):
        if request.stamp_s == 0.1:
            raise RuntimeError("injected failure")
        return original(self, request)

    monkeypatch.setattr(Planner, "plan", flaky)
    with PlannerWorker(SETUP, mode="thread", deterministic=True) as w:
        reqs = requests(3)
        w.submit(reqs[0])
        p0 = w.latest(wait=True, timeout_s=30.0)
        w.submit(reqs[1])
        assert w.latest(wait=True, timeout_s=30.0) is p0  # failure: previous plan kept
        assert w.stats.errors == 1 and "injected failure" in w.stats.last_error
        w.submit(reqs[2])
        assert w.latest(wait=True, timeout_s=30.0).stamp_s == pytest.approx(0.2)


def test_close_is_clean_and_idempotent():
    w = PlannerWorker(SETUP, mode="process")
    w.close()
    w.close()
    assert not w.alive
    assert w._chan._proc.exitcode == 0
    with pytest.raises(RuntimeError):
        w.submit(requests(1)[0])
