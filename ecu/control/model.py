"""5-DOF single-track prediction model of the LTV-MPC (Cao et al. 2018, eqs. 35-45).

State ``x = [u, v, psi, r, omega_f, omega_r, X, Y]`` (indices in :class:`S`): longitudinal and
lateral speed [m/s], yaw angle [rad], yaw rate [rad/s], front/rear wheel speeds [rad/s] and the
CoG position [m] in a frame of the caller's choice (the MPC uses the local driver frame of
eq. 34, where the vehicle starts at X = Y = psi = 0). Input ``w = [delta_sw, T_w]``:
steering-wheel angle [rad] and total wheel torque [N m] (positive drive, negative brake).

Sign conventions (ISO 8855): x forward, y left, yaw and steering positive to the left. The
paper's slip angle of eq. 41 is the negative of the usual one, which is why ``By < 0``.

Every function is vectorised: states of shape ``(N, 8)`` and inputs ``(N, 2)`` are evaluated
at N points at once (single points ``(8,)``/``(2,)`` are accepted and returned squeezed).

Implementation notes, all documented deviations or numerical choices:

* Low speed: the slip definitions divide by the speed. Eq. 41 uses
  ``u_s = max(u, u_floor)`` and eq. 42 divides by ``max(u, r_w*omega, u_floor)``, so the model
  is exact above the floor (default 1 m/s) and has no pole at standstill.
* Combined slip norm (eq. 43) is ``sigma = sqrt(sigma_x^2 + sigma_y^2 + eps^2)`` with a tiny
  eps so that eq. 45's ``sigma_x / sigma`` is smooth at zero slip.
* Eq. 44 read literally: ``F_sx(s) = F_x(s / (1 - |s|))`` and
  ``F_sy(s) = F_y(atan(s / (1 - |sigma_x|)))``, evaluated at ``s = sigma`` in eq. 45. The
  longitudinal abscissa ``sigma/(1 - sigma)`` is singular at sigma = 1 (slip angle near
  45 deg); sigma is capped below it (``combined_slip_cap``).
* Eq. 35 is used as written: the front tyre forces are not rotated by the road-wheel angle
  (small-angle form of the paper). Optional (default on, ``include_driving_resistance``):
  aerodynamic drag ``0.5 rho Cd A u^2`` and rolling resistance ``f m g tanh(u/u_floor)`` act
  on the body in the u-equation; the paper's eq. 35 has none, the plant has both, and without
  them the speed loop has a steady-state offset.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from ecu.calib.vehicle import VehicleCalibration

N_STATES = 8
N_INPUTS = 2


class S(IntEnum):
    """State indices."""

    U = 0
    V = 1
    PSI = 2
    R = 3
    OMEGA_F = 4
    OMEGA_R = 5
    X = 6
    Y = 7


class W(IntEnum):
    """Input indices."""

    STEER = 0
    TORQUE = 1


@dataclass(frozen=True)
class ModelParameters:
    """Parameters of eqs. 35-45 (Table A1), built from the shared vehicle calibration."""

    mass_kg: float
    yaw_inertia_kgm2: float
    a_m: float
    b_m: float
    wheel_radius_m: float
    wheel_inertia_front_kgm2: float
    wheel_inertia_rear_kgm2: float
    Bx: float
    Cx: float
    By: float
    Cy: float
    mu: float
    steering_ratio: float
    gravity_mps2: float
    air_density_kgpm3: float
    frontal_area_m2: float
    lift_coefficient: float
    downforce_front_share: float
    drag_coefficient: float
    rolling_coefficient: float
    brake_front_share: float
    speed_floor_mps: float = 1.0
    slip_norm_epsilon: float = 1e-6
    combined_slip_cap: float = 0.9
    include_driving_resistance: bool = True

    @classmethod
    def from_vehicle(
        cls,
        vehicle: VehicleCalibration,
        *,
        speed_floor_mps: float = 1.0,
        slip_norm_epsilon: float = 1e-6,
        combined_slip_cap: float = 0.9,
        include_driving_resistance: bool = True,
    ) -> ModelParameters:
        c, w, t, a = vehicle.chassis, vehicle.wheels, vehicle.tyre_single_track, vehicle.aero
        return cls(
            mass_kg=c.mass_kg,
            yaw_inertia_kgm2=c.yaw_inertia_kgm2,
            a_m=c.cog_to_front_axle_m,
            b_m=c.cog_to_rear_axle_m,
            wheel_radius_m=w.effective_radius_m,
            wheel_inertia_front_kgm2=w.front_inertia_kgm2,
            wheel_inertia_rear_kgm2=w.rear_inertia_kgm2,
            Bx=t.Bx,
            Cx=t.Cx,
            By=t.By,
            Cy=t.Cy,
            mu=vehicle.road_friction_nominal,
            steering_ratio=vehicle.steering.ratio,
            gravity_mps2=vehicle.gravity_mps2,
            air_density_kgpm3=a.air_density_kgpm3,
            frontal_area_m2=a.frontal_area_m2,
            lift_coefficient=a.lift_coefficient,
            downforce_front_share=a.downforce_front_share,
            drag_coefficient=a.drag_coefficient,
            rolling_coefficient=vehicle.resistance.rolling_coefficient,
            brake_front_share=vehicle.brakes.front_share,
            speed_floor_mps=speed_floor_mps,
            slip_norm_epsilon=slip_norm_epsilon,
            combined_slip_cap=combined_slip_cap,
            include_driving_resistance=include_driving_resistance,
        )

    @property
    def wheelbase_m(self) -> float:
        return self.a_m + self.b_m

    def cornering_stiffness_npr(self, speed_mps: float = 0.0) -> tuple[float, float]:
        """Axle cornering stiffness |dFy/dalpha| at zero slip [N/rad] (slope of eq. 37)."""
        fzf, fzr = _vertical_loads(np.asarray(float(speed_mps)), self)
        k = abs(self.By * self.Cy)
        return float(k * fzf), float(k * fzr)

    def driving_resistance_n(self, speed_mps: np.ndarray | float) -> np.ndarray:
        """Aerodynamic drag + rolling resistance [N] (zero if the option is off)."""
        u = np.asarray(speed_mps, dtype=float)
        if not self.include_driving_resistance:
            return np.zeros_like(u)
        return (
            0.5 * self.air_density_kgpm3 * self.drag_coefficient * self.frontal_area_m2 * u * u
            + self.rolling_coefficient
            * self.mass_kg
            * self.gravity_mps2
            * np.tanh(u / self.speed_floor_mps)
        )


def _vertical_loads(u: np.ndarray, p: ModelParameters) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 39: static axle loads plus the aerodynamic down-force split by epsilon."""
    l = p.wheelbase_m
    f_down = 0.5 * p.air_density_kgpm3 * p.lift_coefficient * p.frontal_area_m2 * u * u
    fzf = p.mass_kg * p.gravity_mps2 * p.b_m / l + p.downforce_front_share * f_down
    fzr = p.mass_kg * p.gravity_mps2 * p.a_m / l + (1.0 - p.downforce_front_share) * f_down
    return fzf, fzr


def _magic_formula(k: np.ndarray, b: float, c: float, mu: float, fz: np.ndarray):
    """Eq. 37 pure-slip curve ``mu Fz sin(C atan(B k / mu))`` and its slope dF/dk."""
    z = b * k / mu
    th = np.arctan(z)
    f = mu * fz * np.sin(c * th)
    df = mu * fz * np.cos(c * th) * c * (b / mu) / (1.0 + z * z)
    return f, df


@dataclass(frozen=True)
class TyreForces:
    """Combined-slip forces of eq. 45 and their partial derivatives."""

    fx: np.ndarray
    fy: np.ndarray
    dfx_dkappa: np.ndarray | None
    dfx_dalpha: np.ndarray | None
    dfx_dfz: np.ndarray | None
    dfy_dkappa: np.ndarray | None
    dfy_dalpha: np.ndarray | None
    dfy_dfz: np.ndarray | None


def combined_slip_forces(
    kappa: np.ndarray,
    alpha: np.ndarray,
    fz: np.ndarray,
    p: ModelParameters,
    *,
    partials: bool = True,
) -> TyreForces:
    """Tyre forces under combined slip, eqs. 37, 40, 43-45, with analytic partials.

    With ``partials=False`` only ``fx`` and ``fy`` are computed (the partials are None).
    """
    kappa = np.asarray(kappa, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    fz = np.asarray(fz, dtype=float)
    sk = 1.0 + np.abs(kappa)
    sgk = np.sign(kappa)
    # eq. 40
    sx = kappa / sk
    dsx_dk = 1.0 / (sk * sk)
    t = np.tan(alpha)
    sy = t / sk
    dsy_da = (1.0 + t * t) / sk
    dsy_dk = -t * sgk / (sk * sk)
    # eq. 43 (regularised norm)
    sig = np.sqrt(sx * sx + sy * sy + p.slip_norm_epsilon**2)
    # eq. 44, longitudinal abscissa kappa = s / (1 - s), evaluated at s = sigma (eq. 45)
    capped = sig < p.combined_slip_cap
    sc = np.where(capped, sig, p.combined_slip_cap)
    kx = sc / (1.0 - sc)
    dkx_dsig = np.where(capped, 1.0 / ((1.0 - sc) ** 2), 0.0)
    fsx, dfsx_dkx = _magic_formula(kx, p.Bx, p.Cx, p.mu, fz)
    dfsx_dsig = dfsx_dkx * dkx_dsig
    # eq. 44, lateral abscissa alpha = atan(s / (1 - |sigma_x|)), evaluated at s = sigma
    d = 1.0 - np.abs(sx)
    w = sig / d
    ay = np.arctan(w)
    fsy, dfsy_day = _magic_formula(ay, p.By, p.Cy, p.mu, fz)
    day_dw = 1.0 / (1.0 + w * w)
    dfsy_dsig = dfsy_day * day_dw / d
    dfsy_dsx_direct = dfsy_day * day_dw * sig * np.sign(sx) / (d * d)
    # eq. 45
    hx = fsx / sig
    hy = fsy / sig
    fx = sx * hx
    fy = sy * hy
    if not partials:
        return TyreForces(fx, fy, *([None] * 6))
    dhx_dsig = (dfsx_dsig - hx) / sig
    dhy_dsig = (dfsy_dsig - hy) / sig
    dsig_dsx = sx / sig
    dsig_dsy = sy / sig
    dfx_dsx = hx + sx * dhx_dsig * dsig_dsx
    dfx_dsy = sx * dhx_dsig * dsig_dsy
    dfy_dsx = sy * (dhy_dsig * dsig_dsx + dfsy_dsx_direct / sig)
    dfy_dsy = hy + sy * dhy_dsig * dsig_dsy
    return TyreForces(
        fx=fx,
        fy=fy,
        dfx_dkappa=dfx_dsx * dsx_dk + dfx_dsy * dsy_dk,
        dfx_dalpha=dfx_dsy * dsy_da,
        dfx_dfz=fx / fz,
        dfy_dkappa=dfy_dsx * dsx_dk + dfy_dsy * dsy_dk,
        dfy_dalpha=dfy_dsy * dsy_da,
        dfy_dfz=fy / fz,
    )


def _as_batch(x: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    x = np.asarray(x, dtype=float)
    w = np.asarray(w, dtype=float)
    single = x.ndim == 1
    x2 = np.atleast_2d(x)
    w2 = np.atleast_2d(w)
    if x2.shape[1] != N_STATES or w2.shape[1] != N_INPUTS or x2.shape[0] != w2.shape[0]:
        raise ValueError(
            f"expected states (N, {N_STATES}) and inputs (N, {N_INPUTS}), got "
            f"{x.shape} and {w.shape}"
        )
    return x2, w2, single


def derivatives(
    x: np.ndarray, w: np.ndarray, p: ModelParameters, *, jacobians: bool = True
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """State derivative f(x, w) of eq. 35 and, optionally, analytic A = df/dx, B = df/dw.

    Returns ``(xdot, A, B)`` of shapes ``(N, 8)``, ``(N, 8, 8)``, ``(N, 8, 2)`` (or squeezed for
    a single point); A and B are None when ``jacobians`` is False.
    """
    x2, w2, single = _as_batch(x, w)
    n = x2.shape[0]
    u, v, psi, r, omf, omr = (x2[:, i] for i in range(6))
    delta, tw = w2[:, 0], w2[:, 1]
    m, iz, a, b, rw = p.mass_kg, p.yaw_inertia_kgm2, p.a_m, p.b_m, p.wheel_radius_m
    floor = p.speed_floor_mps

    # eq. 36: torque split (rear-wheel drive; braking split by tau)
    braking = tw < 0.0
    tau = p.brake_front_share
    twf = np.where(braking, tau * tw, 0.0)
    twr = np.where(braking, (1.0 - tau) * tw, tw)
    dtwf_dtw = np.where(braking, tau, 0.0)
    dtwr_dtw = np.where(braking, 1.0 - tau, 1.0)

    # eq. 39: vertical loads
    fzf, fzr = _vertical_loads(u, p)
    dfz_du_common = p.air_density_kgpm3 * p.lift_coefficient * p.frontal_area_m2 * u
    dfzf_du = p.downforce_front_share * dfz_du_common
    dfzr_du = (1.0 - p.downforce_front_share) * dfz_du_common

    # eq. 41: slip angles with the speed floor
    u_above = u > floor
    us = np.where(u_above, u, floor)
    dus_du = u_above.astype(float)
    alpha_f = (v + a * r) / us - delta / p.steering_ratio
    alpha_r = (v - b * r) / us

    # eq. 42: longitudinal slip, denominator max(u, rw*omega, floor)
    def slip(omega: np.ndarray):
        rwo = rw * omega
        den_is_u = (u >= rwo) & (u >= floor)
        den_is_w = (~den_is_u) & (rwo >= floor)
        den = np.where(den_is_u, u, np.where(den_is_w, rwo, floor))
        kap = (rwo - u) / den
        dk_du = (-1.0 - kap * den_is_u) / den
        dk_dw = (rw - kap * rw * den_is_w) / den
        return kap, dk_du, dk_dw

    kf, dkf_du, dkf_dw = slip(omf)
    kr, dkr_du, dkr_dw = slip(omr)

    tyre = combined_slip_forces(
        np.concatenate((kf, kr)),
        np.concatenate((alpha_f, alpha_r)),
        np.concatenate((fzf, fzr)),
        p,
        partials=jacobians,
    )
    fxf, fxr = tyre.fx[:n], tyre.fx[n:]
    fyf, fyr = tyre.fy[:n], tyre.fy[n:]

    f_res = p.driving_resistance_n(u)
    cpsi, spsi = np.cos(psi), np.sin(psi)
    xdot = np.empty((n, N_STATES))
    xdot[:, S.U] = (fxf + fxr - f_res) / m + v * r
    xdot[:, S.V] = (fyf + fyr) / m - u * r
    xdot[:, S.PSI] = r
    xdot[:, S.R] = (a * fyf - b * fyr) / iz
    xdot[:, S.OMEGA_F] = (twf - fxf * rw) / p.wheel_inertia_front_kgm2
    xdot[:, S.OMEGA_R] = (twr - fxr * rw) / p.wheel_inertia_rear_kgm2
    xdot[:, S.X] = u * cpsi - v * spsi
    xdot[:, S.Y] = u * spsi + v * cpsi
    if not jacobians:
        return (xdot[0] if single else xdot), None, None

    # Chain rule: partials of the axle forces w.r.t. (u, v, r, omega_axle, delta).
    dfx_dk, dfx_da, dfx_dfz = tyre.dfx_dkappa, tyre.dfx_dalpha, tyre.dfx_dfz
    dfy_dk, dfy_da, dfy_dfz = tyre.dfy_dkappa, tyre.dfy_dalpha, tyre.dfy_dfz
    assert dfx_dk is not None and dfx_da is not None and dfx_dfz is not None  # partials=jacobians
    assert dfy_dk is not None and dfy_da is not None and dfy_dfz is not None

    def axle(sl: slice, dk_du, dk_dw, dalpha_du, dalpha_dv, dalpha_dr, dalpha_dd, dfz_du):
        out = {}
        for name, dk, da, dfz in (
            ("x", dfx_dk[sl], dfx_da[sl], dfx_dfz[sl]),
            ("y", dfy_dk[sl], dfy_da[sl], dfy_dfz[sl]),
        ):
            out[name + "u"] = dk * dk_du + da * dalpha_du + dfz * dfz_du
            out[name + "v"] = da * dalpha_dv
            out[name + "r"] = da * dalpha_dr
            out[name + "w"] = dk * dk_dw
            out[name + "d"] = da * dalpha_dd
        return out

    inv_us2 = dus_du / (us * us)
    front = axle(
        slice(0, n),
        dkf_du,
        dkf_dw,
        -(v + a * r) * inv_us2,
        1.0 / us,
        a / us,
        np.full(n, -1.0 / p.steering_ratio),
        dfzf_du,
    )
    rear = axle(
        slice(n, 2 * n),
        dkr_du,
        dkr_dw,
        -(v - b * r) * inv_us2,
        1.0 / us,
        -b / us,
        np.zeros(n),
        dfzr_du,
    )
    if p.include_driving_resistance:
        dres_du = (
            p.air_density_kgpm3 * p.drag_coefficient * p.frontal_area_m2 * u
            + p.rolling_coefficient * m * p.gravity_mps2 / (floor * np.cosh(u / floor) ** 2)
        )
    else:
        dres_du = np.zeros(n)

    A = np.zeros((n, N_STATES, N_STATES))
    B = np.zeros((n, N_STATES, N_INPUTS))
    U, V, PSI, R, WF, WR, X, Y = S
    # u-dot
    A[:, U, U] = (front["xu"] + rear["xu"] - dres_du) / m
    A[:, U, V] = (front["xv"] + rear["xv"]) / m + r
    A[:, U, R] = (front["xr"] + rear["xr"]) / m + v
    A[:, U, WF] = front["xw"] / m
    A[:, U, WR] = rear["xw"] / m
    B[:, U, 0] = front["xd"] / m
    # v-dot
    A[:, V, U] = (front["yu"] + rear["yu"]) / m - r
    A[:, V, V] = (front["yv"] + rear["yv"]) / m
    A[:, V, R] = (front["yr"] + rear["yr"]) / m - u
    A[:, V, WF] = front["yw"] / m
    A[:, V, WR] = rear["yw"] / m
    B[:, V, 0] = front["yd"] / m
    # psi-dot
    A[:, PSI, R] = 1.0
    # r-dot
    for col, key in ((U, "u"), (V, "v"), (R, "r")):
        A[:, R, col] = (a * front["y" + key] - b * rear["y" + key]) / iz
    A[:, R, WF] = a * front["yw"] / iz
    A[:, R, WR] = -b * rear["yw"] / iz
    B[:, R, 0] = a * front["yd"] / iz
    # wheel spin
    jf, jr = p.wheel_inertia_front_kgm2, p.wheel_inertia_rear_kgm2
    for col, key in ((U, "u"), (V, "v"), (R, "r")):
        A[:, WF, col] = -rw * front["x" + key] / jf
        A[:, WR, col] = -rw * rear["x" + key] / jr
    A[:, WF, WF] = -rw * front["xw"] / jf
    A[:, WR, WR] = -rw * rear["xw"] / jr
    B[:, WF, 0] = -rw * front["xd"] / jf
    B[:, WF, 1] = dtwf_dtw / jf
    B[:, WR, 1] = dtwr_dtw / jr
    # position
    A[:, X, U] = cpsi
    A[:, X, V] = -spsi
    A[:, X, PSI] = -u * spsi - v * cpsi
    A[:, Y, U] = spsi
    A[:, Y, V] = cpsi
    A[:, Y, PSI] = u * cpsi - v * spsi
    if single:
        return xdot[0], A[0], B[0]
    return xdot, A, B


def discretise(
    x: np.ndarray, w: np.ndarray, p: ModelParameters, ts: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linearly-implicit (Rosenbrock-Euler) step and its discrete Jacobians.

    ``x+ = x + Ts (I - Ts A)^-1 f(x, w)`` with ``A = df/dx`` at (x, w). This is the
    linearly-implicit Euler method: L-stable, so the stiff wheel-spin modes (lambda Ts of -5
    to -30 at 20 ms) are damped instead of amplified as explicit Euler would. Linearised
    around (x, w) it gives eq. 46's ``A(k) = Ad = (I - Ts A)^-1``, ``B(k) = Bd = Ts Ad B``.
    Returns ``(x_next, Ad, Bd)``, batched like :func:`derivatives`.
    """
    xdot, A, B = derivatives(x, w, p)
    assert A is not None and B is not None  # jacobians requested
    eye = np.eye(N_STATES)
    ad = np.linalg.inv(eye - ts * A)
    x_arr = np.asarray(x, dtype=float)
    x_next = x_arr + ts * np.einsum("...ij,...j->...i", ad, xdot)
    bd = ts * ad @ B
    return x_next, ad, bd


def rosenbrock_euler_step(
    x: np.ndarray, w: np.ndarray, p: ModelParameters, ts: float
) -> np.ndarray:
    """One linearly-implicit Euler step of the nonlinear model (see :func:`discretise`)."""
    return discretise(x, w, p, ts)[0]


def rk4_step(x: np.ndarray, w: np.ndarray, p: ModelParameters, h: float) -> np.ndarray:
    """Classical explicit RK4 step (for fine plant-side integration with h << Ts in tests)."""

    def f(z: np.ndarray) -> np.ndarray:
        return derivatives(z, w, p, jacobians=False)[0]

    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def steady_state(
    speed_mps: float,
    p: ModelParameters,
    *,
    yaw_rad: float = 0.0,
    x_m: float = 0.0,
    y_m: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Straight-line cruise at ``speed_mps``: the state and the input that holds it.

    The rear wheel slips just enough to overcome the driving resistance (found by Newton on
    the rear-wheel speed); the front wheel rolls freely.
    """
    u = float(speed_mps)
    tw = float(p.driving_resistance_n(np.asarray(u))) * p.wheel_radius_m
    x = np.zeros(N_STATES)
    x[S.U] = u
    x[S.PSI] = yaw_rad
    x[S.X], x[S.Y] = x_m, y_m
    x[S.OMEGA_F] = u / p.wheel_radius_m
    x[S.OMEGA_R] = u / p.wheel_radius_m
    w = np.array([0.0, tw])
    for _ in range(30):
        xdot, A, _ = derivatives(x, w, p)
        assert A is not None  # jacobians requested
        # solve for omega_f, omega_r so that both wheel accelerations vanish
        J = A[[S.OMEGA_F, S.OMEGA_R]][:, [S.OMEGA_F, S.OMEGA_R]]
        step = np.linalg.solve(J, xdot[[S.OMEGA_F, S.OMEGA_R]])
        x[[S.OMEGA_F, S.OMEGA_R]] -= step
        if np.max(np.abs(step)) < 1e-12:
            break
    return x, w
