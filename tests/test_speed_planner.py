"""Speed planning (eqs. 20-28): constraints hold on random roads, infeasible start, variants."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse.linalg as spla
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.calib.planning_config import load_planning_config
from ecu.planning.speed import SpeedPlanner
from ecu.planning.spline import second_derivative_system

ROOT = Path(__file__).resolve().parents[1]
CFG = load_planning_config(ROOT / "ecu/calib/data/ecu/planning.yaml").speed
G = 9.8
TOL = 1e-6


@st.composite
def problems(draw):
    n = draw(st.sampled_from([30, 101]))
    ds = draw(st.floats(0.5, 3.0))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    h = ds * np.clip(1 + 0.03 * rng.standard_normal(n - 1), 0.5, 1.5)
    ell = np.concatenate(([0.0], np.cumsum(h)))
    k = np.zeros(n)
    for _ in range(draw(st.integers(0, 3))):
        amp = draw(st.floats(-1 / 25, 1 / 25))
        c = draw(st.floats(0.0, float(ell[-1])))
        w = draw(st.floats(3.0, 60.0))
        k += amp * np.exp(-0.5 * ((ell - c) / w) ** 2)
    split = draw(st.floats(0.0, float(ell[-1])))
    mu = np.where(ell < split, draw(st.floats(0.3, 1.0)), draw(st.floats(0.3, 1.0)))
    vlim = np.where(
        ell < draw(st.floats(0.0, float(ell[-1]))), draw(st.floats(5, 35)), draw(st.floats(5, 35))
    )
    cap = draw(st.one_of(st.just(math.inf), st.floats(3.0, 40.0)))
    v0 = draw(st.floats(0.0, 35.0))
    return ell, k, mu, vlim, cap, v0


def check_plan(r, ell, k, mu, vlim, cap, v0, cfg=CFG, a_lat=None, jerk_bound=10.0):
    v = r.speed_mps
    assert v.shape == ell.shape and np.all(np.isfinite(v)) and np.all(v >= 0)
    assert v[0] == pytest.approx(v0, abs=1e-9)
    b = v * v
    h = np.diff(ell)
    a = np.diff(b) / (2 * h)
    r_fric = cfg.friction_usage * mu * G
    a_lat = cfg.lateral_accel_max_mps2 if a_lat is None else a_lat
    if r.fallback:  # defined answer: never brakes harder than the emergency limit
        assert np.all(a >= -cfg.emergency_decel_mps2 - 1e-6)
        return
    d_max = cfg.emergency_decel_mps2 if r.infeasible_start else cfg.decel_max_mps2
    # speed bounds (the host's own point 0 is where it is)
    assert np.all(v[1:] <= np.minimum(vlim, cap)[1:] + TOL)
    ay = np.abs(k) * b
    assert np.all(ay[1:] <= np.minimum(a_lat, r_fric)[1:] * (1 + 1e-9) + TOL)  # eq. 22
    # acceleration limits and the friction circle at both ends of every interval (eq. 25-27)
    assert np.all(a <= cfg.accel_max_mps2 + TOL) and np.all(a >= -d_max - TOL)
    for j in (slice(0, -1), slice(1, None)):
        over = a**2 + ay[j] ** 2 - r_fric[j] ** 2
        assert np.all(over[1:] <= 1e-6), np.max(over)
    # jerk: soft in the cost. The smoothing never makes the profile jerkier (eq. 24's jerk
    # term) than the envelope, a feasible point of the QP with no tracking cost (up to the
    # solver's tolerance: 1e-3 is a 0.1 m/s² acceleration change over 10 m, say)
    if r.method == "qp":
        assert jerk_cost(b, h) <= jerk_cost(r.envelope_mps**2, h) * (1 + 1e-3) + 1e-3
    # And a generous bound on it, unless braking from the start is forced: an infeasible
    # start (emergency braking) or an envelope that brakes at the limit from the host's
    # speed (the plan, below the envelope, must too) then sets the jerk, not the cost.
    a_env = np.diff(r.envelope_mps**2) / (2 * h)
    forced = r.infeasible_start or a_env[0] <= -cfg.decel_max_mps2 + 1e-3
    if not forced:
        jerk = v[1:-1] * np.diff(a) / (0.5 * (h[1:] + h[:-1]))
        assert np.max(np.abs(jerk), initial=0.0) < jerk_bound


def jerk_cost(b: np.ndarray, h: np.ndarray) -> float:
    """∫ (b''/2)² dℓ of b = v² on its points (natural spline on the intervals h)."""
    T, R = second_derivative_system(h)
    m = spla.spsolve(T.tocsc(), R @ b)
    cell = np.concatenate(([h[0]], 0.5 * (h[:-1] + h[1:]), [h[-1]]))
    return float(np.sum(cell * (0.5 * m) ** 2))


@settings(max_examples=120, deadline=None)
@given(p=problems())
def test_constraints_hold_on_random_roads(p):
    ell, k, mu, vlim, cap, v0 = p
    planner = SpeedPlanner(CFG, G)
    r = planner.plan(ell, k, mu, vlim, start_speed_mps=v0, speed_cap_mps=cap)
    check_plan(r, ell, k, mu, vlim, cap, v0)
    assert r.solved or r.fallback
    if not r.infeasible_start:
        assert np.all(r.speed_mps <= r.envelope_mps + 1e-6)


def test_uneven_point_spacing_gives_a_smooth_acceleration():
    """The jerk term is on the points' own intervals, not the point index.

    A hard stop on unevenly spaced points (an offset path is longer outside a bend): with a
    spline even in the index, a = Δb / (2 Δℓ) rippled with the spacing, a jerk of 13 m/s³
    at 0.5 m spacing (found by the random-road test). Now it stays smooth, and the spline's
    rows of A and cells of P follow a new spacing in place, in the same OSQP workspace.
    """
    rng = np.random.default_rng(7)
    planner = SpeedPlanner(CFG, G)
    solvers = set()
    for spread in (0.03, 0.10, 0.0):
        h = 0.5 * np.clip(1 + spread * rng.standard_normal(29), 0.5, 1.5)
        ell = np.concatenate(([0.0], np.cumsum(h)))
        vlim = np.where(ell < 7.4, 19.0, 17.0)
        r = planner.plan(ell, 0.0, 1.0, vlim, start_speed_mps=19.0)
        assert r.solved and r.infeasible_start  # 19 -> 17 m/s in 7.4 m: 4.8 m/s²
        check_plan(r, ell, np.zeros(30), np.ones(30), vlim, math.inf, 19.0, jerk_bound=1.0)
        solvers.add(id(planner._qps[30].qp.workspace))
    assert len(solvers) == 1


def test_repair_of_a_solver_answer_keeps_the_start_speed():
    """Enforcing a bound a solver answer misses by its tolerance never moves b_0 (v0²)."""
    h, up, dn = np.ones(3), np.full(3, 5.0), np.full(3, 4.0)  # 2 h a: +10, -8 per step
    b = SpeedPlanner._repair(np.array([100.0, 91.9, 83.8, 75.7]), h, up, dn)
    assert b[0] == 100.0
    steps = np.diff(b)
    assert np.all(steps >= -8.0) and np.all(steps <= 10.0)
    np.testing.assert_allclose(b, [100.0, 92.0, 84.0, 76.0])  # raised, not lowered
    fast = SpeedPlanner._repair(np.array([100.0, 111.0, 120.0, 125.0]), h, up, dn)
    np.testing.assert_allclose(fast, [100.0, 110.0, 120.0, 125.0])


def test_curvature_limit_in_a_bend_and_low_mu():
    ell = np.linspace(0.0, 150.0, 101)
    k = np.where((ell > 60) & (ell < 120), 1 / 50.0, 0.0)
    planner = SpeedPlanner(CFG, G)
    r = planner.plan(ell, k, 0.9, 30.0, start_speed_mps=20.0)
    assert r.solved and not r.fallback
    in_bend = (ell > 62) & (ell < 118)
    v_max = math.sqrt(CFG.lateral_accel_max_mps2 * 50.0)  # eq. 22 corrected: sqrt(a_y / |K|)
    assert np.all(r.speed_mps[in_bend] <= v_max + 1e-6)
    assert np.max(r.speed_mps[in_bend]) > v_max - 1.0  # and it does not crawl
    low = planner.plan(ell, k, 0.3, 30.0, start_speed_mps=10.0)
    assert np.all(low.speed_mps[in_bend] <= math.sqrt(0.3 * G * 50.0) + 1e-6)


def test_infeasible_start_brakes_harder_then_falls_back():
    ell = np.linspace(0.0, 150.0, 101)
    planner = SpeedPlanner(CFG, G)
    limit = np.where(ell > 60.0, 10.0, 30.0)
    # 25 -> 10 m/s in 60 m needs 4.4 m/s²: above comfort, below emergency: smooth QP, flagged
    r = planner.plan(ell, 0.0, 0.9, limit, start_speed_mps=25.0)
    assert r.infeasible_start and r.solved and not r.fallback
    check_plan(r, ell, np.zeros_like(ell), np.full_like(ell, 0.9), limit, math.inf, 25.0)
    assert np.min(np.diff(r.speed_mps**2) / (2 * np.diff(ell))) < -CFG.decel_max_mps2
    # 35 -> 10 m/s in 60 m needs 9.4 m/s²: impossible: maximum-deceleration fallback
    f = planner.plan(ell, 0.0, 0.9, limit, start_speed_mps=35.0)
    assert f.fallback and f.infeasible_start and not f.solved
    assert f.speed_mps[0] == pytest.approx(35.0)
    a = np.diff(f.speed_mps**2) / (2 * np.diff(ell))
    assert a[0] == pytest.approx(-CFG.emergency_decel_mps2, rel=1e-6)
    assert np.all(a >= -CFG.emergency_decel_mps2 - 1e-9)
    assert np.all(f.speed_mps[ell > 120] <= 10.0 + 1e-9)  # below the limit once it caught up


def test_external_profile_is_used_and_capped():
    ell = np.linspace(0.0, 150.0, 101)
    k = np.where(ell > 100, 1 / 40.0, 0.0)
    planner = SpeedPlanner(CFG, G)
    ext = np.full(ell.size, 25.0)
    r = planner.plan(ell, k, 0.9, 30.0, start_speed_mps=18.0, external_speed_mps=ext)
    assert r.status == "external"
    # the ACC profile's own smoothness is the ACC's business: no jerk bound here
    check_plan(
        r,
        ell,
        k,
        np.full_like(ell, 0.9),
        np.full_like(ell, 30.0),
        math.inf,
        18.0,
        jerk_bound=math.inf,
    )
    slow = planner.plan(
        ell, 0.0, 0.9, 30.0, start_speed_mps=18.0, external_speed_mps=np.full(ell.size, 15.0)
    )
    assert np.all(slow.speed_mps[1:] <= 15.0 + 1e-9)


def test_scalar_cap_and_lateral_override():
    ell = np.linspace(0.0, 150.0, 101)
    k = np.full(ell.size, 1 / 100.0)
    planner = SpeedPlanner(CFG, G)
    r = planner.plan(ell, k, 0.9, 30.0, start_speed_mps=10.0, speed_cap_mps=12.0)
    assert np.all(r.speed_mps <= 12.0 + 1e-9)
    o = planner.plan(ell, k, 0.9, 30.0, start_speed_mps=10.0, lateral_accel_max_mps2=1.0)
    check_plan(
        o, ell, k, np.full_like(ell, 0.9), np.full_like(ell, 30.0), math.inf, 10.0, a_lat=1.0
    )
    assert np.max(o.speed_mps) <= math.sqrt(100.0) + 1e-6


def test_start_acceleration_is_continued():
    ell = np.linspace(0.0, 150.0, 101)
    planner = SpeedPlanner(CFG, G)
    free = planner.plan(ell, 0.0, 0.9, 30.0, start_speed_mps=20.0)
    pinned = planner.plan(ell, 0.0, 0.9, 30.0, start_speed_mps=20.0, start_accel_mps2=-0.8)
    a_pt = 0.5 * np.gradient(pinned.speed_mps**2, ell)
    assert a_pt[0] == pytest.approx(-0.8, abs=0.1)
    assert 0.5 * np.gradient(free.speed_mps**2, ell)[0] > 0.5  # free: it accelerates at once


@pytest.mark.parametrize("method", ["envelope", "socp_clarabel"])
def test_variants_satisfy_the_same_constraints(method):
    ell = np.linspace(0.0, 150.0, 101)
    k = 1 / 60.0 * np.exp(-0.5 * ((ell - 90.0) / 15.0) ** 2)
    planner = SpeedPlanner(CFG, G, method=method)
    r = planner.plan(ell, k, 0.5, 30.0, start_speed_mps=18.0)
    jb = math.inf if method == "envelope" else 10.0  # the bare envelope is bang-bang
    check_plan(
        r, ell, k, np.full_like(ell, 0.5), np.full_like(ell, 30.0), math.inf, 18.0, jerk_bound=jb
    )


def test_qp_is_close_to_the_exact_cone_program_when_friction_is_inactive():
    ell = np.linspace(0.0, 150.0, 101)
    k = np.where((ell > 60) & (ell < 120), 1 / 50.0, 0.0)
    qp = SpeedPlanner(CFG, G).plan(ell, k, 0.9, 25.0, start_speed_mps=20.0)
    socp = SpeedPlanner(CFG, G, method="socp_clarabel").plan(
        ell, k, 0.9, 25.0, start_speed_mps=20.0
    )
    assert np.max(np.abs(qp.speed_mps - socp.speed_mps)) < 0.05


def test_same_inputs_same_output_and_bad_input():
    ell = np.linspace(0.0, 150.0, 101)
    a = SpeedPlanner(CFG, G).plan(ell, 0.01, 0.9, 25.0, start_speed_mps=20.0)
    b = SpeedPlanner(CFG, G).plan(ell, 0.01, 0.9, 25.0, start_speed_mps=20.0)
    assert np.array_equal(a.speed_mps, b.speed_mps)
    p = SpeedPlanner(CFG, G)
    with pytest.raises(ValueError):
        p.plan(ell, 0.0, 0.9, 25.0, start_speed_mps=-1.0)
    with pytest.raises(ValueError):
        p.plan(ell[::-1], 0.0, 0.9, 25.0, start_speed_mps=1.0)
    with pytest.raises(ValueError):
        p.plan(ell, np.nan, 0.9, 25.0, start_speed_mps=1.0)
    with pytest.raises(ValueError):
        p.plan(ell, 0.0, 0.0, 25.0, start_speed_mps=1.0)
    with pytest.raises(ValueError):
        SpeedPlanner(CFG, G, method="magic")
    with pytest.raises(ValueError):
        SpeedPlanner(dataclasses.replace(CFG), 3.0)
