"""ACC MPC (eqs. 29-33): headway convergence, bounds, lead braking to standstill."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ecu.calib.control_config import load_control_config
from ecu.calib.vehicle import load_vehicle
from ecu.control.acc import AccMpc
from ecu.solvers.qp import QpStatus

ROOT = Path(__file__).resolve().parents[1]
CONFIG = load_control_config(ROOT / "ecu/calib/data/ecu/control.yaml").acc
LENGTH = load_vehicle(ROOT / "ecu/calib/data/vehicles/e_class_sedan.yaml").chassis.length_m
TOL = 1e-3  # OSQP tolerance on the accelerations


def simulate(
    acc: AccMpc,
    *,
    vh: float,
    vp: float,
    gap: float,
    seconds: float,
    lead_accel=lambda t: 0.0,
    use_lead_accel: bool = False,
    set_speed=np.inf,
):
    """Point-mass kinematics of host and lead at the ACC's sample time."""
    ts = acc.ts
    sh, sp = 0.0, gap
    log: dict[str, list] = {
        "t": [],
        "a": [],
        "vh": [],
        "gap": [],
        "vp": [],
        "status": [],
        "usable": [],
    }
    for k in range(int(round(seconds / ts))):
        t = k * ts
        ap = lead_accel(t) if vp > 0 else 0.0
        out = acc.step(
            vh, sp - sh, vp, lead_accel_mps2=ap if use_lead_accel else 0.0, set_speed_mps=set_speed
        )
        a = out.accel_cmd_mps2
        for key, val in (
            ("t", t),
            ("a", a),
            ("vh", vh),
            ("gap", sp - sh),
            ("vp", vp),
            ("status", out.qp.status),
            ("usable", out.qp.usable and not out.fallback),
        ):
            log[key].append(val)
        # exact kinematics over the step (speeds never negative)
        vh_new = max(vh + a * ts, 0.0)
        sh += 0.5 * (vh + vh_new) * ts
        vh = vh_new
        vp_new = max(vp + ap * ts, 0.0)
        sp += 0.5 * (vp + vp_new) * ts
        vp = vp_new
    return {k: np.array(v) for k, v in log.items()}


def assert_solved(log) -> None:
    """Every cycle has a QP solution; the iteration budget's accepted iterates are rare."""
    assert np.all(log["usable"])
    assert np.mean(log["status"] == QpStatus.SOLVED) > 0.95


def check_bounds(log, cfg=CONFIG, ts=CONFIG.sample_time_s) -> None:
    assert np.all(log["a"] >= cfg.accel_min_mps2 - TOL)
    assert np.all(log["a"] <= cfg.accel_max_mps2 + TOL)
    jerk = np.diff(np.concatenate(([0.0], log["a"]))) / ts
    assert np.all(jerk >= cfg.jerk_min_mps3 - TOL / ts)
    assert np.all(jerk <= cfg.jerk_max_mps3 + TOL / ts)


def test_closing_on_slower_lead_converges_to_time_headway() -> None:
    acc = AccMpc(CONFIG, LENGTH)
    log = simulate(acc, vh=25.0, vp=15.0, gap=80.0, seconds=40.0)
    assert_solved(log)
    check_bounds(log)
    desired = LENGTH + CONFIG.standstill_gap_m + CONFIG.time_headway_s * 15.0
    assert log["gap"][-1] == pytest.approx(desired, abs=0.1)
    assert log["vh"][-1] == pytest.approx(15.0, abs=0.02)
    # never closer than the desired distance minus a small undershoot
    assert np.min(log["gap"]) > desired - 1.0


def test_gap_opening_behind_faster_lead_respects_set_speed() -> None:
    acc = AccMpc(CONFIG, LENGTH)
    log = simulate(acc, vh=20.0, vp=22.0, gap=30.0, seconds=30.0, set_speed=21.0)
    check_bounds(log)
    assert np.max(log["vh"]) <= 21.0 + 1e-3


@pytest.mark.parametrize("anticipate", [False, True], ids=["lead_accel_unknown", "known"])
def test_lead_braking_to_standstill_gives_no_collision(anticipate: bool) -> None:
    acc = AccMpc(CONFIG, LENGTH)
    # settle at the headway first, then the lead brakes at 3 m/s^2 to standstill
    log = simulate(
        acc,
        vh=20.0,
        vp=20.0,
        gap=LENGTH + CONFIG.standstill_gap_m + 40.0,
        seconds=40.0,
        lead_accel=lambda t: -3.0 if t >= 10.0 else 0.0,
        use_lead_accel=anticipate,
    )
    assert_solved(log)
    check_bounds(log)
    bumper_gap = log["gap"] - LENGTH  # CoG-to-CoG distance minus one car length
    assert np.min(bumper_gap) > 0.5  # no collision
    assert log["vh"][-1] < 0.1 and np.all(log["vh"] >= 0.0)
    assert log["vp"][-1] == 0.0


def test_speed_profile_is_the_integrated_accel_profile() -> None:
    acc = AccMpc(CONFIG, LENGTH)
    out = acc.step(18.0, 40.0, 15.0)
    assert out.speed_profile_mps.shape == (CONFIG.prediction_horizon + 1,)
    np.testing.assert_allclose(
        out.speed_profile_mps[1:], 18.0 + CONFIG.sample_time_s * np.cumsum(out.accel_profile_mps2)
    )
    assert out.accel_cmd_mps2 < 0  # too close and closing: brake


def test_stopped_behind_stopped_lead_stays_stopped() -> None:
    acc = AccMpc(CONFIG, LENGTH)
    log = simulate(acc, vh=0.0, vp=0.0, gap=LENGTH + CONFIG.standstill_gap_m, seconds=2.0)
    assert np.all(log["vh"] == 0.0)
    assert_solved(log)


def test_qp_failure_uses_the_fallback_law_within_bounds() -> None:
    starved = dataclasses.replace(CONFIG.osqp, max_iter=1, eps_abs=1e-12, eps_rel=1e-12)
    acc = AccMpc(dataclasses.replace(CONFIG, osqp=starved), LENGTH)
    out = acc.step(20.0, 20.0, 10.0)
    assert out.fallback and out.qp.status != QpStatus.SOLVED
    assert CONFIG.accel_min_mps2 <= out.accel_cmd_mps2 < 0.0
    assert abs(out.accel_cmd_mps2) <= -CONFIG.jerk_min_mps3 * CONFIG.sample_time_s + 1e-12


def test_non_finite_inputs_raise() -> None:
    with pytest.raises(ValueError, match="finite"):
        AccMpc(CONFIG, LENGTH).step(20.0, float("nan"), 10.0)


def test_changing_the_time_headway_rebuilds_the_prediction() -> None:
    """The tactical layer may replace ``cfg`` with another tau_d (as ecu.runtime.app does)."""
    acc = AccMpc(CONFIG, LENGTH)
    acc.step(20.0, 50.0, 20.0)
    acc.cfg = dataclasses.replace(acc.cfg, time_headway_s=1.0)
    log = simulate(acc, vh=20.0, vp=20.0, gap=60.0, seconds=40.0)
    assert log["gap"][-1] == pytest.approx(LENGTH + CONFIG.standstill_gap_m + 20.0, abs=0.1)
    fresh = AccMpc(dataclasses.replace(CONFIG, time_headway_s=1.0), LENGTH)
    np.testing.assert_allclose(acc._model.sens, fresh._model.sens)
    # switching back reuses the first headway's QP (no new factorisation)
    first_qp = acc._models[CONFIG.time_headway_s].qp
    acc.cfg = dataclasses.replace(acc.cfg, time_headway_s=CONFIG.time_headway_s)
    acc.step(20.0, 50.0, 20.0)
    assert acc.qp is first_qp and len(acc._models) == 2


def test_prepared_headways_are_factorised_before_the_first_step() -> None:
    acc = AccMpc(CONFIG, LENGTH)
    acc.prepare((CONFIG.time_headway_s, 1.0))
    assert set(acc._models) == {CONFIG.time_headway_s, 1.0}
    assert all(m.qp._hessian_set and m.qp.shifted_solution() is None for m in acc._models.values())


def test_an_exhausted_iteration_budget_gives_a_clamped_usable_command() -> None:
    """max_iter reached: the iterate is used only if its primal residual is small, and the
    command stays inside the acceleration and jerk bounds."""
    tight = dataclasses.replace(
        CONFIG, osqp=dataclasses.replace(CONFIG.osqp, max_iter=5, accept_max_iter_residual=1e3)
    )
    acc = AccMpc(tight, LENGTH)
    out = acc.step(25.0, 20.0, 10.0)  # far too close: the bounds are active
    assert out.qp.status in (QpStatus.MAX_ITER_REACHED, QpStatus.SOLVED_INACCURATE)
    assert out.qp.inexact and out.qp.usable and not out.fallback
    ts = tight.sample_time_s
    assert tight.jerk_min_mps3 * ts - 1e-12 <= out.accel_cmd_mps2 <= tight.jerk_max_mps3 * ts
    assert np.all(out.accel_profile_mps2 >= tight.accel_min_mps2)
    never = dataclasses.replace(
        tight, osqp=dataclasses.replace(tight.osqp, accept_max_iter_residual=0.0)
    )
    out = AccMpc(never, LENGTH).step(25.0, 20.0, 10.0)
    assert not out.qp.usable and out.fallback
