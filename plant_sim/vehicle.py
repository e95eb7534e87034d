"""Two-track vehicle body with four wheel-spin states and relaxed combined-slip tyres.

States: world pose X, Y, psi; body velocities u (forward), v (left), r (yaw rate, CCW); wheel
spin rates omega_i; relaxed slips kappa'_i, tan(alpha')_i (first-order lag over the relaxation
length); the filtered body accelerations that drive the quasi-static load transfer (a lag for
the roll/pitch modes). Wheel order FL, FR, RL, RR; ISO axes (x forward, y left, z up).

Richer than the ECU's 5-DOF model (eqs. 35-45): four wheels with their own loads, longitudinal
and lateral load transfer (CoG height, roll-centre heights, roll-stiffness distribution), MF 2002
combined slip (:mod:`plant_sim.tyre`), tyre relaxation, aero drag and down-force (eq. 39 split),
rolling resistance, Coulomb brake and rolling-resistance friction that can hold a wheel at rest.

Integration (1 kHz): semi-implicit Euler. Forces from the state at the start of the step; wheel
spin and body velocities updated with them; the relaxed slips then updated with the *new* wheel
speeds, their |Vx|/sigma decay implicitly (unconditionally stable however fast the car goes);
the low-speed slip damping acts implicitly on the wheel spin (its rate R^2 c / J reaches
~2500 1/s, beyond explicit Euler at 1 ms). Brake and rolling-resistance torque are Coulomb
friction solved implicitly: a wheel that the friction can stop within the step is set to exactly
zero speed, so a braked car stands still with no creep and no jitter. There is no division by
the vehicle speed anywhere; the model starts from rest and stops cleanly.
"""

from __future__ import annotations

import math

from ecu.calib.vehicle import VehicleCalibration
from plant_sim.plant_config import PlantParams
from plant_sim.tyre import MagicFormulaTyre

__all__ = ["WHEEL_NAMES", "TwoTrackVehicle"]

WHEEL_NAMES = ("FL", "FR", "RL", "RR")
_SLIP_CLAMP = 3.0  # bound of the relaxed slip states kappa', tan(alpha') (MF saturated far below)


class TwoTrackVehicle:
    """The vehicle body, wheels and tyres. Scalars are plain floats, wheels 4-lists (speed)."""

    def __init__(self, vehicle: VehicleCalibration, plant: PlantParams) -> None:
        ch = vehicle.chassis
        g = vehicle.gravity_mps2
        self.gravity_mps2 = g
        self.mass_kg = ch.mass_kg
        self.yaw_inertia_kgm2 = ch.yaw_inertia_kgm2
        a, b = ch.cog_to_front_axle_m, ch.cog_to_rear_axle_m
        self.a_m, self.b_m = a, b
        self.wheelbase_m = a + b
        tf, tr = ch.track_front_m, ch.track_rear_m
        self.track_front_m, self.track_rear_m = tf, tr
        self.length_m, self.width_m = ch.length_m, ch.width_m
        self.cog_height_m = ch.cog_height_m
        self.wheel_x_m = [a, a, -b, -b]
        self.wheel_y_m = [0.5 * tf, -0.5 * tf, 0.5 * tr, -0.5 * tr]
        self.radius_m = vehicle.wheels.effective_radius_m
        # Table A1 gives the inertia per axle of the single-track model: half per wheel.
        jf = 0.5 * vehicle.wheels.front_inertia_kgm2
        jr = 0.5 * vehicle.wheels.rear_inertia_kgm2
        self.wheel_inertia_kgm2 = [jf, jf, jr, jr]
        tyre_f = MagicFormulaTyre(plant.tyres.front)
        tyre_r = MagicFormulaTyre(plant.tyres.rear)
        self.tyres = [tyre_f, tyre_f, tyre_r, tyre_r]
        m = self.mass_kg
        L = self.wheelbase_m
        fz_f = 0.5 * m * g * b / L
        fz_r = 0.5 * m * g * a / L
        self.static_load_n = [fz_f, fz_f, fz_r, fz_r]
        # load transfer: long. per wheel m h / (2 L) * ax; lat. per wheel m k * ay (k per axle)
        susp = plant.suspension
        h = self.cog_height_m
        h_rc = susp.roll_centre_height_front_m * b / L + susp.roll_centre_height_rear_m * a / L
        share_f = ch.roll_stiffness_front_share
        self._k_long = m * h / (2.0 * L)
        self._k_lat_f = m * (b / L * susp.roll_centre_height_front_m + (h - h_rc) * share_f) / tf
        self._k_lat_r = (
            m * (a / L * susp.roll_centre_height_rear_m + (h - h_rc) * (1 - share_f)) / tr
        )
        self._lt_tau_s = susp.load_transfer_time_constant_s
        self.roll_gradient_rad_per_mps2 = susp.roll_gradient_rad_per_mps2
        self.pitch_gradient_rad_per_mps2 = susp.pitch_gradient_rad_per_mps2
        aero = vehicle.aero
        self._c_drag = 0.5 * aero.air_density_kgpm3 * aero.drag_coefficient * aero.frontal_area_m2
        c_lift = 0.5 * aero.air_density_kgpm3 * aero.lift_coefficient * aero.frontal_area_m2
        eps = aero.downforce_front_share
        self._c_down = [0.5 * eps * c_lift] * 2 + [0.5 * (1 - eps) * c_lift] * 2
        self.rolling_coefficient = vehicle.resistance.rolling_coefficient
        # relaxation lengths and low-speed slip damping (sized at the static load)
        self._sigma_k = []
        self._sigma_a = []
        self._d_long = []  # extra slip per slip velocity [s/m]
        self._d_lat = []
        self._c_long = []  # the same as a damping coefficient [N s/m] (implicit wheel update)
        ls = plant.low_speed
        m_quarter = 0.25 * m
        for i in range(4):
            tp = plant.tyres.front if i < 2 else plant.tyres.rear
            kx = self.tyres[i].slip_stiffness(self.static_load_n[i])
            ky = self.tyres[i].cornering_stiffness(self.static_load_n[i])
            sk, sa = tp.relaxation_length_long_m, tp.relaxation_length_lat_m
            self._sigma_k.append(sk)
            self._sigma_a.append(sa)
            c_x = 2.0 * ls.damping_ratio_long * math.sqrt(kx / sk * m_quarter)
            c_y = 2.0 * ls.damping_ratio_lat * math.sqrt(ky / sa * m_quarter)
            self._c_long.append(c_x)
            self._d_long.append(c_x / kx)
            self._d_lat.append(c_y / ky)
        self._v_low = ls.threshold_mps
        self._pi_over_vlow = math.pi / ls.threshold_mps
        self.reset(0.0, 0.0, 0.0, 0.0)

    # ---- state ---------------------------------------------------------------------------
    def reset(
        self,
        x_m: float,
        y_m: float,
        psi_rad: float,
        u_mps: float,
        v_mps: float = 0.0,
        r_radps: float = 0.0,
    ) -> None:
        """Put the car at a pose with body velocities, wheels rolling freely, tyres relaxed."""
        for name, val in (
            ("x_m", x_m),
            ("y_m", y_m),
            ("psi_rad", psi_rad),
            ("u_mps", u_mps),
            ("v_mps", v_mps),
            ("r_radps", r_radps),
        ):
            if not math.isfinite(val):
                raise ValueError(f"{name} must be finite, got {val!r}")
        self.x_m, self.y_m, self.psi_rad = float(x_m), float(y_m), float(psi_rad)
        self.u_mps, self.v_mps, self.r_radps = float(u_mps), float(v_mps), float(r_radps)
        self.omega_radps = [(u_mps - r_radps * yi) / self.radius_m for yi in self.wheel_y_m]
        self.kappa_relaxed = [0.0] * 4
        self.tan_alpha_relaxed = [0.0] * 4
        self.ax_filtered_mps2 = 0.0
        self.ay_filtered_mps2 = 0.0
        self.ax_mps2 = 0.0  # kinematic (gravity-free) body accelerations of the last step
        self.ay_mps2 = 0.0
        self.yaw_accel_radps2 = 0.0
        self.fz_n = list(self.static_load_n)
        self.fx_n = [0.0] * 4  # wheel-frame tyre forces of the last step
        self.fy_n = [0.0] * 4
        self.slip_kappa = [0.0] * 4  # effective slips fed to the tyre in the last step
        self.slip_alpha_rad = [0.0] * 4
        self.wheel_ground_speed_mps = [u_mps] * 4  # hub speed along the wheel (ABS reference)
        self.steer_angle_rad = 0.0

    @property
    def speed_mps(self) -> float:
        return math.hypot(self.u_mps, self.v_mps)

    @property
    def roll_angle_rad(self) -> float:
        """Quasi-static body roll [rad], positive = right side down (ISO), i.e. outward in a
        left turn."""
        return self.roll_gradient_rad_per_mps2 * self.ay_filtered_mps2

    @property
    def pitch_angle_rad(self) -> float:
        """Quasi-static pitch, positive nose down (braking)."""
        return -self.pitch_gradient_rad_per_mps2 * self.ax_filtered_mps2

    # ---- one step ------------------------------------------------------------------------
    def step(
        self,
        dt: float,
        steer_angle_rad: float,
        rear_drive_torque_nm: float,
        friction_torque_nm: list[float],
        mu_front: float,
        mu_rear: float,
        rear_coupled_inertia_kgm2: float = 0.0,
    ) -> None:
        """Advance by ``dt``.

        Args:
            steer_angle_rad: road-wheel angle of both front wheels (parallel steer).
            rear_drive_torque_nm: driveline torque into the open rear differential (split
                equally to RL and RR).
            friction_torque_nm: brake torque capacity per wheel (>= 0, FL, FR, RL, RR); rolling
                resistance is added here. Coulomb friction: it never drives a wheel.
            mu_front, mu_rear: road adhesion under each axle.
            rear_coupled_inertia_kgm2: engine inertia reflected to the rear axle when the
                converter is locked (i^2 J_e); the two rear wheels then share it through the
                differential (sum mode), solved with kinetic friction.
        """
        cos, sin, atan, fabs = math.cos, math.sin, math.atan, math.fabs
        u, v, r = self.u_mps, self.v_mps, self.r_radps
        R = self.radius_m
        cd, sd = cos(steer_angle_rad), sin(steer_angle_rad)
        self.steer_angle_rad = steer_angle_rad
        # loads (quasi-static transfer from the filtered accelerations, aero down-force)
        dlong = self._k_long * self.ax_filtered_mps2
        dlat_f = self._k_lat_f * self.ay_filtered_mps2
        dlat_r = self._k_lat_r * self.ay_filtered_mps2
        u2 = u * u
        cdn = self._c_down
        fzs = self.static_load_n
        fz = self.fz_n
        fz[0] = max(0.0, fzs[0] - dlong - dlat_f + cdn[0] * u2)
        fz[1] = max(0.0, fzs[1] - dlong + dlat_f + cdn[1] * u2)
        fz[2] = max(0.0, fzs[2] + dlong - dlat_r + cdn[2] * u2)
        fz[3] = max(0.0, fzs[3] + dlong + dlat_r + cdn[3] * u2)
        # tyres
        omega = self.omega_radps
        kap = self.kappa_relaxed
        tal = self.tan_alpha_relaxed
        fxl, fyl = self.fx_n, self.fy_n
        wx, wy = self.wheel_x_m, self.wheel_y_m
        vxw_l = self.wheel_ground_speed_mps
        vyw_l = [0.0, 0.0, 0.0, 0.0]
        wlow = [0.0, 0.0, 0.0, 0.0]
        v_low = self._v_low
        sum_fx = 0.0
        sum_fy = 0.0
        mz = 0.0
        tyres = self.tyres
        mu_f, mu_r = mu_front, mu_rear
        for i in range(4):
            vxh = u - r * wy[i]
            vyh = v + r * wx[i]
            if i < 2:
                vxw = vxh * cd + vyh * sd
                vyw = vyh * cd - vxh * sd
                mu = mu_f
            else:
                vxw, vyw, mu = vxh, vyh, mu_r
            vxw_l[i] = vxw
            vyw_l[i] = vyw
            k = kap[i]
            ta = tal[i]
            avx = fabs(vxw)
            if avx < v_low:
                w = 0.5 * (1.0 + cos(self._pi_over_vlow * avx))
                wlow[i] = w
                k += w * self._d_long[i] * (omega[i] * R - vxw)
                ta -= w * self._d_lat[i] * vyw
            alpha = atan(ta)
            self.slip_kappa[i] = k
            self.slip_alpha_rad[i] = alpha
            fx, fy = tyres[i].forces(k, alpha, fz[i], mu)
            fxl[i] = fx
            fyl[i] = fy
        # wheel spin (implicit low-speed damping and Coulomb friction)
        jw = self.wheel_inertia_kgm2
        rr = self.rolling_coefficient * R
        half_drive = 0.5 * rear_drive_torque_nm
        n_free = 2 if rear_coupled_inertia_kgm2 > 0.0 else 4
        for i in range(n_free):
            cap = friction_torque_nm[i] + rr * fz[i]
            gj = jw[i] + dt * R * R * self._c_long[i] * wlow[i]
            t_net = (half_drive if i >= 2 else 0.0) - R * fxl[i]
            om = omega[i] + dt * t_net / gj
            stop = dt * cap / gj
            if om > stop:
                om -= stop
            elif om < -stop:
                om += stop
            else:
                om = 0.0
            w = wlow[i]
            if w > 0.0:
                # the damping slip term's force at the new wheel speed (the same force acts on
                # wheel and body: no phantom inertia), kept inside the friction circle
                fx = fxl[i] + self._c_long[i] * w * R * (om - omega[i])
                fmax2 = (mu_f if i < 2 else mu_r) ** 2 * fz[i] * fz[i] - fyl[i] * fyl[i]
                if fmax2 <= 0.0:
                    fx = 0.0
                elif fx * fx > fmax2:
                    fx = math.copysign(math.sqrt(fmax2), fx)
                fxl[i] = fx
            omega[i] = om
        if n_free == 2:
            # locked converter: (J + J_e'/2)(w_L' + w_R') = T - R(F_L + F_R) - friction
            oml, omr = omega[2], omega[3]
            fl = (friction_torque_nm[2] + rr * fz[2]) * (1.0 if oml >= 0.0 else -1.0)
            fr = (friction_torque_nm[3] + rr * fz[3]) * (1.0 if omr >= 0.0 else -1.0)
            j = jw[2]
            s_acc = (rear_drive_torque_nm - R * (fxl[2] + fxl[3]) - fl - fr) / (
                j + 0.5 * rear_coupled_inertia_kgm2
            )
            d_acc = (-R * (fxl[2] - fxl[3]) - (fl - fr)) / j
            omega[2] = oml + dt * 0.5 * (s_acc + d_acc)
            omega[3] = omr + dt * 0.5 * (s_acc - d_acc)
        # body accelerations (kinematic, gravity-free) and yaw acceleration
        for i in range(4):
            fx = fxl[i]
            fy = fyl[i]
            if i < 2:
                fxb = fx * cd - fy * sd
                fyb = fx * sd + fy * cd
            else:
                fxb, fyb = fx, fy
            sum_fx += fxb
            sum_fy += fyb
            mz += wx[i] * fyb - wy[i] * fxb
        m = self.mass_kg
        ax = (sum_fx - self._c_drag * u * fabs(u)) / m
        ay = sum_fy / m
        rdot = mz / self.yaw_inertia_kgm2
        self.ax_mps2, self.ay_mps2, self.yaw_accel_radps2 = ax, ay, rdot
        # body velocities and pose (symplectic: pose from the new velocities)
        u_n = u + dt * (ax + v * r)
        v_n = v + dt * (ay - u * r)
        r_n = r + dt * rdot
        self.u_mps, self.v_mps, self.r_radps = u_n, v_n, r_n
        psi = self.psi_rad
        cp, sp = cos(psi), sin(psi)
        self.x_m += dt * (u_n * cp - v_n * sp)
        self.y_m += dt * (u_n * sp + v_n * cp)
        self.psi_rad = psi + dt * r_n
        # relaxed slips with the new wheel speeds, |Vx|/sigma decay implicit
        for i in range(4):
            vxw = vxw_l[i]
            avx = fabs(vxw)
            sk = self._sigma_k[i]
            k = (kap[i] + dt / sk * (omega[i] * R - vxw)) / (1.0 + dt * avx / sk)
            sa = self._sigma_a[i]
            ta = (tal[i] - dt / sa * vyw_l[i]) / (1.0 + dt * avx / sa)
            kap[i] = -_SLIP_CLAMP if k < -_SLIP_CLAMP else (_SLIP_CLAMP if k > _SLIP_CLAMP else k)
            tal[i] = (
                -_SLIP_CLAMP if ta < -_SLIP_CLAMP else (_SLIP_CLAMP if ta > _SLIP_CLAMP else ta)
            )
        # suspension lag of the load transfer
        c = dt / (self._lt_tau_s + dt)
        self.ax_filtered_mps2 += c * (ax - self.ax_filtered_mps2)
        self.ay_filtered_mps2 += c * (ay - self.ay_filtered_mps2)

    # ---- helpers for actuators and sensors -----------------------------------------------
    def wheel_slip(self, i: int, min_speed_mps: float = 0.5) -> float:
        """Measured longitudinal slip (omega r - v) / max(|v|, min_speed) of wheel i."""
        v = self.wheel_ground_speed_mps[i]
        return (self.omega_radps[i] * self.radius_m - v) / max(abs(v), min_speed_mps)

    def corners_world(self) -> list[tuple[float, float]]:
        """World positions of the body's four corners (FL, FR, RR, RL), CoG-centred box."""
        cp, sp = math.cos(self.psi_rad), math.sin(self.psi_rad)
        hl = 0.5 * self.length_m
        hw = 0.5 * self.width_m
        # the box is placed around the axle midpoint offset: front overhang as rear (simple)
        xc = 0.5 * (self.a_m - self.b_m)
        pts = []
        for lx, ly in ((xc + hl, hw), (xc + hl, -hw), (xc - hl, -hw), (xc - hl, hw)):
            pts.append((self.x_m + lx * cp - ly * sp, self.y_m + lx * sp + ly * cp))
        return pts
