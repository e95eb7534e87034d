"""The adopted plan as timed points (ecu.planning.plan_points): exact on the speed planner's
constant-acceleration intervals, finite at standstill, the plan's end repeated."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.planning.plan import Plan, PlanKind
from ecu.planning.plan_points import POINT_COUNT, POINT_SPACING_S, plan_points, sample_plan

TIMES = POINT_SPACING_S * np.arange(POINT_COUNT)
S = np.arange(0.0, 200.0 + 1e-9, 2.0)


def sample(speed, start=0.0, times=TIMES, offset=None, station=S, arc=None):
    offset = np.zeros_like(station) if offset is None else offset
    with warnings.catch_warnings(), np.errstate(divide="raise", invalid="raise", over="raise"):
        warnings.simplefilter("error")  # no division by zero, no invalid value anywhere
        return sample_plan(station, offset, speed, start, times, arc_length_m=arc)


def test_constant_speed_advances_linearly_in_time():
    p = sample(np.full_like(S, 20.0), start=11.0)
    np.testing.assert_allclose(p.station_m, 11.0 + 20.0 * TIMES, atol=1e-9)
    np.testing.assert_allclose(p.speed_mps, 20.0)
    np.testing.assert_allclose(p.time_s, TIMES)
    assert not p.beyond_end.any()


def test_start_from_standstill_is_finite_and_exact():
    """v = sqrt(2 a s): constant acceleration from rest, s = a t^2 / 2 (linear interpolation
    of v in s would never leave the first point)."""
    a = 2.0
    p = sample(np.sqrt(2.0 * a * S))
    np.testing.assert_allclose(p.station_m, 0.5 * a * TIMES**2, atol=1e-9)
    np.testing.assert_allclose(p.speed_mps, a * TIMES, atol=1e-9)


def test_standstill_stays_put():
    p = sample(np.zeros_like(S), start=37.3)
    np.testing.assert_allclose(p.station_m, 37.3)
    np.testing.assert_allclose(p.speed_mps, 0.0)
    assert not p.beyond_end.any()


def test_braking_to_a_stop_stops_at_the_planned_place():
    """10 m/s braking at 2 m/s^2: stops 25 m on after 5 s and stays there."""
    s = np.arange(0.0, 200.0, 2.5)  # the stop (25 m) on a plan point: v^2 linear between
    v = np.sqrt(np.maximum(100.0 - 4.0 * s, 0.0))
    p = sample(v, times=np.array([0.0, 1.75, 4.0, 5.0, 8.0]), station=s)
    expect = [0.0, 10.0 * 1.75 - 1.75**2, 10.0 * 4.0 - 16.0, 25.0, 25.0]
    np.testing.assert_allclose(p.station_m, expect, atol=1e-9)
    np.testing.assert_allclose(p.speed_mps, [10.0, 6.5, 2.0, 0.0, 0.0], atol=1e-9)
    assert not p.beyond_end.any()


def test_a_plan_shorter_than_the_horizon_repeats_its_last_point():
    s = np.linspace(0.0, 20.0, 11)
    L = np.linspace(0.0, 1.0, 11)
    p = sample(np.full_like(s, 20.0), station=s, offset=L)
    inside = TIMES < 1.0
    np.testing.assert_allclose(p.station_m[inside], 20.0 * TIMES[inside], atol=1e-9)
    assert p.beyond_end.tolist() == (~inside).tolist()
    assert np.all(p.station_m[~inside] == 20.0) and np.all(p.offset_m[~inside] == 1.0)
    assert np.all(p.speed_mps[~inside] == 20.0)


def test_start_outside_the_plan_is_clipped_to_it():
    p = sample(np.full_like(S, 10.0), start=-5.0)
    assert p.station_m[0] == 0.0
    q = sample(np.full_like(S, 10.0), start=500.0)
    assert np.all(q.station_m == 200.0) and q.beyond_end.all()


def test_offsets_are_the_plans_at_the_predicted_stations():
    L = 3.5 / (1.0 + np.exp(-(S - 30.0) / 5.0))  # a lane change around s = 30 m
    p = sample(np.full_like(S, 16.0), start=10.0, offset=L)
    np.testing.assert_allclose(p.offset_m, np.interp(p.station_m, S, L))


def test_time_runs_along_the_arc_length_of_the_path():
    """A path 10 % longer than its stations (an offset path in a bend): the same speed covers
    10 % fewer stations."""
    p = sample(np.full_like(S, 22.0), arc=1.1 * S)
    np.testing.assert_allclose(p.station_m, 20.0 * TIMES, atol=1e-9)


@st.composite
def profiles(draw):
    n = draw(st.integers(2, 30))
    ds = draw(st.lists(st.floats(0.1, 10.0), min_size=n - 1, max_size=n - 1))
    s = np.concatenate(([0.0], np.cumsum(ds)))
    v = np.array(draw(st.lists(st.floats(0.0, 40.0), min_size=n, max_size=n)))
    start = draw(st.floats(-5.0, float(s[-1]) + 5.0))
    return s, v, start


@settings(max_examples=100, deadline=None)
@given(profiles())
def test_matches_a_fine_numerical_integration(profile):
    """Against explicit small steps of ds/dt = v(s) with v^2 linear in s between the points;
    stations never go back nor leave the plan, speeds stay within the plan's."""
    s, v, start = profile
    p = sample(v, start=start, station=s, times=TIMES)
    assert np.all(np.diff(p.station_m) >= -1e-12)
    assert np.all((p.station_m >= s[0]) & (p.station_m <= s[-1]))
    assert np.all((p.speed_mps >= v.min() - 1e-9) & (p.speed_mps <= v.max() + 1e-9))
    # reference: explicit midpoint steps of 1 ms, v^2 interpolated linearly in s
    b = v * v

    def speed(x: float) -> float:
        return float(np.sqrt(max(np.interp(x, s, b), 0.0)))

    dt = 1e-3
    per_point = round(POINT_SPACING_S / dt)
    x = float(np.clip(start, s[0], s[-1]))
    ref = [x]
    for _ in range(POINT_COUNT - 1):
        for _ in range(per_point):
            x = min(x + dt * speed(min(x + 0.5 * dt * speed(x), s[-1])), s[-1])
        ref.append(x)
    # explicit steps cannot start from (or pass through) a standstill the exact solution
    # leaves with constant acceleration: compare plans that keep moving
    if v.min() > 0.5:
        np.testing.assert_allclose(p.station_m, ref, atol=0.05 + 0.002 * max(ref))


def test_rejects_a_malformed_plan():
    with pytest.raises(ValueError):
        sample_plan(S[::-1], np.zeros_like(S), np.ones_like(S), 0.0, TIMES)
    v = np.ones_like(S)
    v[3] = np.nan
    with pytest.raises(ValueError):
        sample_plan(S, np.zeros_like(S), v, 0.0, TIMES)
    with pytest.raises(ValueError):
        sample_plan(S, np.zeros_like(S), np.ones_like(S), 0.0, -TIMES)


def test_plan_points_of_a_plan_use_its_arc_length():
    s = np.arange(0.0, 100.0, 1.0)
    plan = Plan(
        0.0, PlanKind.LANE_KEEP, s, np.full_like(s, 1.75), 1.2 * s, np.full_like(s, 1.75),
        np.zeros_like(s), np.zeros_like(s), np.full_like(s, 12.0),
    )  # fmt: skip
    p = plan_points(plan, 10.0)
    assert p.station_m.shape == (POINT_COUNT,)
    np.testing.assert_allclose(p.station_m, 10.0 + 10.0 * TIMES, atol=1e-9)
    np.testing.assert_allclose(p.offset_m, 1.75)
