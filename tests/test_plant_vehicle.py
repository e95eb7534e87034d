"""Open-loop validation of the two-track vehicle (plant_sim/vehicle.py) against textbook
physics with the Table A1/A2 parameters, and against the ECU's 5-DOF model (ecu/control/model.py).

Figures (printed with -s): steady-state yaw-rate gain and understeer gradient vs linear
two-track/bicycle theory, step-steer response time and overshoot at 20 m/s, coast-down
deceleration vs the resistance formula, the limit where load transfer makes the difference.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from plant_sim.plant_config import load_plant
from plant_sim.vehicle import TwoTrackVehicle

VEHICLE_FILE = (
    Path(__file__).resolve().parents[1]
    / "ecu"
    / "calib"
    / "data"
    / "vehicles"
    / "e_class_sedan.yaml"
)
VEHICLE, PLANT = load_plant(VEHICLE_FILE)
DT = PLANT.step_s
NO_BRAKE = [0.0, 0.0, 0.0, 0.0]
M = VEHICLE.chassis.mass_kg
A = VEHICLE.chassis.cog_to_front_axle_m
B = VEHICLE.chassis.cog_to_rear_axle_m
L = A + B
IZ = VEHICLE.chassis.yaw_inertia_kgm2


def _car() -> TwoTrackVehicle:
    return TwoTrackVehicle(VEHICLE, PLANT)


def _axle_stiffness(car: TwoTrackVehicle) -> tuple[float, float]:
    cf = 2 * car.tyres[0].cornering_stiffness(car.static_load_n[0])
    cr = 2 * car.tyres[2].cornering_stiffness(car.static_load_n[2])
    return cf, cr


def _understeer_gradient(cf: float, cr: float) -> float:
    """K_us [rad/(m/s^2)]: delta = L/R + K_us a_y (linear bicycle theory)."""
    return M * (B / (L * cf) - A / (L * cr))


def _speed_hold_torque(car: TwoTrackVehicle, u_ref: float) -> float:
    """Rear drive torque: resistance feed-forward + proportional speed loop."""
    resist = car._c_drag * car.u_mps**2 + car.rolling_coefficient * M * VEHICLE.gravity_mps2
    return resist * car.radius_m + 3000.0 * (u_ref - car.u_mps)


def _run(car, seconds, delta_of_t, u_ref=None, mu=0.9):
    out = []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        td = _speed_hold_torque(car, u_ref) if u_ref is not None else 0.0
        car.step(DT, delta_of_t(t), td, NO_BRAKE, mu, mu)
        out.append((t + DT, car.u_mps, car.v_mps, car.r_radps, car.ay_mps2, car.ax_mps2))
    return np.array(out)


def _bicycle(u, cf, cr, delta_of_t, seconds):
    """Linear 2-DOF bicycle (v, r) at constant u, semi-implicit Euler at the plant step."""
    v = r = 0.0
    out = []
    for k in range(int(round(seconds / DT))):
        d = delta_of_t(k * DT)
        fyf = cf * (d - (v + A * r) / u)
        fyr = cr * (-(v - B * r) / u)
        v += DT * ((fyf + fyr) / M - u * r)
        r += DT * (A * fyf - B * fyr) / IZ
        out.append((k * DT + DT, r, u * r + 0.0))
    return np.array(out)


@pytest.mark.parametrize("u_ref", [10.0, 15.0, 20.0, 25.0])
def test_steady_state_cornering_matches_linear_theory(u_ref):
    """Small a_y (< 2 m/s^2): yaw-rate gain within 2.5 % of u / (L + K_us u^2), K_us from the
    plant tyres' axle stiffness (0.22 deg/g). The measured understeer gradient is within
    1.2e-4 rad/(m/s^2) (0.07 deg/g) of it: the remainder is two-track physics the bicycle
    lacks (rolling resistance proportional to the transferred wheel loads gives the outer
    front wheel more drag, a yaw moment towards understeer)."""
    car = _car()
    cf, cr = _axle_stiffness(car)
    kus = _understeer_gradient(cf, cr)
    delta = 0.01
    car.reset(0, 0, 0, u_ref)
    _run(car, 8.0, lambda t: delta, u_ref)
    u, r, ay = car.u_mps, car.r_radps, car.ay_mps2
    gain_theory = u / (L + kus * u * u)
    kus_measured = (delta - L * r / u) / (u * r)
    print(
        f"\nu={u:.2f} m/s ay={ay:.2f} m/s2 r/delta={r / delta:.4f} theory={gain_theory:.4f} "
        f"K_us theory={kus:.2e} measured={kus_measured:.2e} rad/(m/s2)"
    )
    assert ay < 2.0
    assert r / delta == pytest.approx(gain_theory, rel=0.025)
    assert kus_measured == pytest.approx(kus, abs=1.2e-4)
    # steady state really reached
    assert abs(car.yaw_accel_radps2) < 1e-4


def test_step_steer_at_20mps_response_time_and_overshoot():
    """ISO 7401-like step (instant road-wheel step 0.02 rad, ay ~ 2.5 m/s^2): the plant's yaw
    rate settles like the linear bicycle with the same axle stiffness (steady state within
    2 %, 90 % rise time within 50 ms; the tyre relaxation lag sigma_alpha / u = 22 ms delays
    the force build-up, the slightly lower steady state shortens the rise)."""
    car = _car()
    cf, cr = _axle_stiffness(car)
    u0, delta, t_step = 20.0, 0.02, 0.5
    car.reset(0, 0, 0, u0)
    sim = _run(car, 4.0, lambda t: delta if t >= t_step else 0.0, u0)
    lin = _bicycle(u0, cf, cr, lambda t: delta if t >= t_step else 0.0, 4.0)

    def metrics(t, r):
        r_ss = r[-1]
        t90 = t[np.argmax(r >= 0.9 * r_ss)] - t_step
        return r_ss, t90, r.max() / r_ss - 1.0

    r_ss, t90, ovs = metrics(sim[:, 0], sim[:, 3])
    lr_ss, lt90, lovs = metrics(lin[:, 0], lin[:, 1])
    print(
        f"\nstep steer 20 m/s: plant r_ss={r_ss:.4f} rad/s t90={t90 * 1000:.0f} ms "
        f"overshoot={ovs * 100:.1f} %; linear bicycle r_ss={lr_ss:.4f} t90={lt90 * 1000:.0f} ms "
        f"overshoot={lovs * 100:.1f} %"
    )
    assert r_ss == pytest.approx(lr_ss, rel=0.02)
    assert t90 == pytest.approx(lt90, abs=0.05)
    assert 0.05 < t90 < 0.4
    assert ovs < 0.2 and ovs == pytest.approx(lovs, abs=0.05)


def test_small_inputs_agree_with_the_ecu_5dof_model():
    """Small steering step at 20 m/s: the plant and the ECU's 5-DOF model (eqs. 35-45,
    Table A1 tyres, neutral steer) agree within 8 % in steady yaw rate and lateral
    acceleration; the gap is the plant's understeer (K_us) and its +-3 % stiffness split."""
    model = pytest.importorskip("ecu.control.model")
    p = model.ModelParameters.from_vehicle(VEHICLE)
    u0, delta, t_step, T = 20.0, 0.01, 0.2, 3.0
    x, w = model.steady_state(u0, p)
    ecu_r = []
    for k in range(int(T / DT)):
        w_k = w.copy()
        w_k[model.W.STEER] = VEHICLE.steering.ratio * (delta if k * DT >= t_step else 0.0)
        x = model.rk4_step(x, w_k, p, DT)
        ecu_r.append(x[model.S.R])
    car = _car()
    car.reset(0, 0, 0, u0)
    sim = _run(car, T, lambda t: delta if t >= t_step else 0.0, u0)
    r_plant, r_ecu = sim[-1, 3], ecu_r[-1]
    rms = math.sqrt(np.mean((sim[:, 3] - np.array(ecu_r)) ** 2))
    print(
        f"\nsmall step 20 m/s: plant r={r_plant:.4f} ECU 5-DOF r={r_ecu:.4f} rad/s "
        f"(diff {100 * (r_plant / r_ecu - 1):+.1f} %), rms diff {rms:.4f} rad/s"
    )
    assert r_plant == pytest.approx(r_ecu, rel=0.08)
    assert rms < 0.08 * abs(r_ecu)


def test_at_the_limit_load_transfer_makes_the_difference():
    """A steer that the linear model maps to 0.9 g: the plant saturates below mu g and yaws
    far less; with the load transfer switched off it would hold more lateral force."""
    car = _car()
    cf, cr = _axle_stiffness(car)
    u0 = 20.0
    kus = _understeer_gradient(cf, cr)
    r_lin = 0.9 * 9.8 / u0
    delta = r_lin * (L + kus * u0 * u0) / u0
    car.reset(0, 0, 0, u0)
    sim = _run(car, 3.0, lambda t: min(delta, delta * t / 0.5), u0)
    ay_max = np.max(sim[:, 4])
    r_end = sim[-1, 3]
    # same run without lateral load transfer (all loads static): more grip
    car2 = _car()
    car2._k_lat_f = car2._k_lat_r = 0.0
    car2.reset(0, 0, 0, u0)
    sim2 = _run(car2, 3.0, lambda t: min(delta, delta * t / 0.5), u0)
    ay2 = np.max(sim2[:, 4])
    print(
        f"\nlimit 20 m/s, delta={delta:.4f} rad: linear r={r_lin:.3f} rad/s ay=8.82; plant "
        f"r={r_end:.3f} ay_max={ay_max:.2f} m/s2; without lateral load transfer "
        f"ay_max={ay2:.2f}"
    )
    assert ay_max < 0.9 * 9.8
    assert r_end < 0.9 * r_lin
    assert ay2 > ay_max + 0.1


def test_coast_down_matches_resistance_formula():
    """No drive, no brakes: deceleration = (drag + f_r (m g + down-force)) / (m + sum J / r^2)."""
    car = _car()
    car.reset(0, 0, 0, 30.0)
    aero = VEHICLE.aero
    g = VEHICLE.gravity_mps2
    j_sum = VEHICLE.wheels.front_inertia_kgm2 + VEHICLE.wheels.rear_inertia_kgm2
    m_eff = M + j_sum / car.radius_m**2
    for t_end in (1.0, 5.0, 15.0):
        while car_time(car) < t_end:
            car.step(DT, 0.0, 0.0, NO_BRAKE, 0.9, 0.9)
            car._t = car_time(car) + DT
        u = car.u_mps
        q = 0.5 * aero.air_density_kgpm3 * aero.frontal_area_m2 * u * u
        decel_theory = (
            q * aero.drag_coefficient
            + VEHICLE.resistance.rolling_coefficient * (M * g + q * aero.lift_coefficient)
        ) / m_eff
        # body deceleration seen over the next 10 ms
        u0 = car.u_mps
        for _ in range(10):
            car.step(DT, 0.0, 0.0, NO_BRAKE, 0.9, 0.9)
        decel = (u0 - car.u_mps) / (10 * DT)
        car._t = car_time(car) + 10 * DT
        print(f"\ncoast-down u={u:.2f} m/s decel={decel:.4f} formula={decel_theory:.4f} m/s2")
        assert decel == pytest.approx(decel_theory, rel=0.01)


def car_time(car) -> float:
    return getattr(car, "_t", 0.0)


def test_standstill_is_exact_and_stays_put():
    """At rest, no inputs: every state stays exactly zero (no division by speed)."""
    car = _car()
    car.reset(5.0, -2.0, 0.3, 0.0)
    for _ in range(2000):
        car.step(DT, 0.05, 0.0, NO_BRAKE, 0.9, 0.9)
    assert (car.x_m, car.y_m, car.psi_rad) == (5.0, -2.0, 0.3)
    assert car.u_mps == car.v_mps == car.r_radps == 0.0
    assert car.omega_radps == [0.0] * 4


def test_braked_stop_settles_without_creep_or_jitter():
    """Brake to a stop: the wheels lock at exactly zero speed, the body settles on the tyre
    springs (low-speed slip damping) and then does not move."""
    car = _car()
    car.reset(0, 0, 0, 5.0)
    for _ in range(3000):
        car.step(DT, 0.0, 0.0, [600.0] * 4, 0.9, 0.9)
    assert car.omega_radps == [0.0] * 4
    x_stop = car.x_m
    u_hist = []
    for _ in range(10000):  # 10 s
        car.step(DT, 0.0, 300.0, [600.0] * 4, 0.9, 0.9)  # creep torque against the brakes
        u_hist.append(car.u_mps)
    assert abs(car.x_m - x_stop) < 1e-4
    assert max(abs(u) for u in u_hist) < 1e-4
    assert car.omega_radps == [0.0] * 4


def test_start_from_rest_with_drive_torque():
    car = _car()
    car.reset(0, 0, 0, 0.0)
    for _ in range(2000):
        car.step(DT, 0.0, 2000.0, NO_BRAKE, 0.9, 0.9)
    # 2000 N m at the rear axle ~ 5.5 kN: a ~ 2.9 m/s^2 minus resistance and wheel inertia
    assert 5.0 < car.u_mps < 6.2
    assert car.x_m > 4.0 and abs(car.y_m) < 1e-9 and abs(car.psi_rad) < 1e-12
    assert all(0 < s < 0.1 for s in car.slip_kappa[2:])


def test_tyre_forces_bounded_in_a_limit_manoeuvre():
    """Combined braking and steering at the limit: every tyre |F| <= mu Fz."""
    car = _car()
    car.reset(0, 0, 0, 25.0)
    for k in range(3000):
        car.step(DT, 0.08 if k > 200 else 0.0, 0.0, [1500.0] * 4, 0.8, 0.8)
        for i in range(4):
            assert math.hypot(car.fx_n[i], car.fy_n[i]) <= 0.8 * car.fz_n[i] + 1e-6


def test_bad_initial_state_rejected():
    car = _car()
    with pytest.raises(ValueError, match="u_mps"):
        car.reset(0, 0, 0, float("nan"))


def _manoeuvre(dt: float) -> list[float]:
    """Brake-in-turn to a stop then drive off: wheel lock/stick, tyre springs, low speed."""
    car = _car()
    car.reset(0, 0, 0, 25.0)
    n = int(round(8.0 / dt))
    for k in range(n):
        t = k * dt
        delta = 0.04 if 0.5 < t < 4.0 else 0.0
        brake = [900.0] * 4 if 1.0 < t < 5.5 else [0.0] * 4
        drive = 1500.0 if t > 6.0 else 0.0
        car.step(dt, delta, drive, brake, 0.9, 0.9)
    return [car.x_m, car.y_m, car.psi_rad, car.u_mps, car.v_mps, car.r_radps]


def test_integration_at_1khz_is_stable_and_converged():
    """Semi-implicit step at 1 ms against 0.125 ms on a manoeuvre through every regime (braking
    in a turn with a wheel near lock, stop, standstill on the tyre springs, drive-off): the
    stiff parts (wheel-tyre mode sqrt(r^2 K_x / (J sigma_k)) ~ 210 rad/s, low-speed slip
    damping r^2 c / J ~ 2600 1/s, Coulomb brake stick) are stable, the error is first order
    (halves with the step) and at 1 ms below 10 cm / 0.35 deg / 1 cm/s after 70 m."""
    fine = _manoeuvre(PLANT.step_s / 8)
    base = _manoeuvre(PLANT.step_s)
    half = _manoeuvre(PLANT.step_s / 2)

    def err(x):
        return math.hypot(x[0] - fine[0], x[1] - fine[1])

    print(
        f"\n1 ms vs 0.125 ms: position {err(base):.4f} m (0.5 ms: {err(half):.4f} m), "
        f"yaw {base[2] - fine[2]:.2e} rad, speed {base[3] - fine[3]:.2e} m/s"
    )
    assert all(math.isfinite(v) for v in base)
    assert err(base) < 0.1
    assert abs(base[2] - fine[2]) < 6e-3
    assert abs(base[3] - fine[3]) < 0.01
    assert 1.6 < err(base) / err(half) < 2.6
    car = _car()
    wheel_mode = math.sqrt(
        car.radius_m**2
        * car.tyres[0].slip_stiffness(car.static_load_n[0])
        / (car.wheel_inertia_kgm2[0] * car._sigma_k[0])
    )
    damping_rate = car.radius_m**2 * car._c_long[0] / car.wheel_inertia_kgm2[0]
    assert 150 < wheel_mode < 300 and damping_rate * PLANT.step_s > 2.0  # explicit would fail
