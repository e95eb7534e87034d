"""The plant simulation: host vehicle, actuators, world and traffic advanced in 1 kHz steps.

:class:`Simulation` is pure (no bus, no clock): :meth:`Simulation.step` advances one plant step
with the latest actuator commands; the true state, the events (collision, road departure) and
the sensor readings are available at any time. The bus node (lead's ``plant_sim/node.py``)
decides when to sample sensors and what to do when commands stop arriving; for the latter
:meth:`Simulation.safe_stop_commands` gives the gateway's safe reaction (hold the steering
request, ramp the drive torque out, brake at 2 m/s^2 to standstill and hold).

Order within a step: EPS -> brakes (ABS on last step's slips) -> powertrain torque -> vehicle
-> powertrain speeds and gear -> traffic -> host road tracking, friction, events.

Collisions are events that end the scenario. Bodies are the oriented boxes of
:mod:`plant_sim.world`, tested every plant step (1 ms), host against each traffic vehicle and
each pair of traffic vehicles:

- **Impact speed** (``SIM_Status.ImpactSpeed``, :attr:`Event.impact_speed_mps`): the closing
  speed at the first contact, the relative velocity of the two bodies' reference points (the
  host's CoG, the traffic box centre) in the world frame projected on the contact normal (the
  normal of the face struck, :func:`plant_sim.world.box_contact`). For a rear-end impact that
  is the relative longitudinal speed, the quantity Euro NCAP's AEB Car-to-Car protocol reports
  as the relative impact speed (V_rel,impact = V_VUT - V_target at the time of collision);
  for a side impact it is the lateral closing speed, not the sliding speed along the side.
  The magnitude of the relative velocity vector is kept as :attr:`Event.relative_speed_mps`.
- **Crash model**: perfectly plastic against an immovable obstacle, for both bodies: in the
  step of first contact both come to rest at their poses of that step (the host's body
  velocities, yaw rate, wheel spins and accelerations zeroed, the body pinned there from then
  on; the traffic vehicle's script ended, :meth:`TrafficVehicle.wreck`). The penetration
  stays what one step's closing travel made it (v_close x 1 ms) and never grows: no vehicle
  drives through another. The actuators (EPS, brakes, powertrain) keep following the ECU so
  that its reaction is logged. A vehicle that later touches a wreck (or the pinned host) is
  stopped the same way, with its own event.
- **End of run**: the host's first collision sets :attr:`Simulation.crash_time_s` and
  :attr:`Simulation.impact_speed_mps`; the scenario is over :data:`POST_CRASH_S` later
  (:attr:`Simulation.scenario_over`), when the bus node sends its last ``SIM_Status``
  (``ScenarioEnd = 1``, ``Collision = 1``, the impact speed) and stops.
- Two scripted vehicles that touch make a ``traffic_collision`` event (detail ``"a/b"``) and
  both become wrecks (a defect of the scenario's scripts, reported, never passed through); the
  run goes on, the host now has two stopped vehicles in its way.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ecu.calib.road import Road, load_road
from ecu.calib.vehicle import VehicleCalibration
from plant_sim.brakes import BrakeSystem
from plant_sim.plant_config import PlantParams, load_plant
from plant_sim.powertrain import AutomaticPowertrain
from plant_sim.scenario import (
    HostInit,
    Scenario,
    SensorOptions,
    TrafficSpec,
    check_against_map,
    load_scenario,
)
from plant_sim.sensors import (
    BrakeReading,
    HostTruth,
    ImuReading,
    NoiseSource,
    PoseReading,
    PowertrainReading,
    RadarObject,
    RadarTracker,
    SteeringReading,
    WheelSpeedReading,
    brake_status,
    imu,
    localisation,
    powertrain_status,
    radar_detections,
    steering_angle,
    wheel_speeds,
)
from plant_sim.steering import ElectricPowerSteering
from plant_sim.traffic import TrafficPose, TrafficVehicle
from plant_sim.vehicle import TwoTrackVehicle
from plant_sim.world import HostRoadState, box_contact, box_corners, corners_off_road

__all__ = ["POST_CRASH_S", "ActuatorCommands", "Event", "Simulation"]

# after the host's first collision the plant runs this long (ECU's reaction in the log), then
# the scenario ends
POST_CRASH_S = 0.5

_SENSOR_NAMES = ("wheel_speed", "imu", "steering", "powertrain", "localisation", "radar")


@dataclass(frozen=True, slots=True)
class ActuatorCommands:
    """The ECU's latest requests (DBC ADAS_SteerCmd / ADAS_TorqueCmd), SI units."""

    steer_wheel_angle_rad: float = 0.0
    drive_torque_nm: float = 0.0  # wheel torque (recorded; the engine follows the throttle)
    brake_torque_nm: float = 0.0  # total of the four wheels, >= 0
    throttle: float = 0.0  # 0..1
    enable: bool = False


@dataclass(frozen=True, slots=True)
class Event:
    """``collision`` (host and the traffic vehicle named in ``detail``), ``traffic_collision``
    (two traffic vehicles, ``detail`` ``"a/b"``) or ``road_departure``; collisions carry the
    impact speed (closing speed across the contact normal) and the relative speed (magnitude
    of the relative velocity) at the first contact."""

    time_s: float
    kind: str  # "collision" | "traffic_collision" | "road_departure"
    detail: str = ""
    impact_speed_mps: float = 0.0
    relative_speed_mps: float = 0.0


class Simulation:
    """Host + world in lockstep 1 kHz steps. Build with :meth:`from_scenario` or directly."""

    def __init__(
        self,
        vehicle: VehicleCalibration,
        plant: PlantParams,
        road: Road,
        host: HostInit,
        traffic: Sequence[TrafficSpec] = (),
        *,
        friction_override: float | None = None,
        sensors: SensorOptions | None = None,
        refresh_steps: int = 10,
    ) -> None:
        self.vehicle_calibration = vehicle
        self.params = plant
        self.road = road
        self.dt = plant.step_s
        self.refresh_steps = int(refresh_steps)
        if self.refresh_steps < 1:
            raise ValueError("refresh_steps must be >= 1")
        self.friction_override = friction_override
        self.sensor_options = sensors if sensors is not None else SensorOptions()
        self.car = TwoTrackVehicle(vehicle, plant)
        self.eps = ElectricPowerSteering(plant.eps, vehicle.steering.ratio, self.dt)
        self.brakes = BrakeSystem(vehicle.brakes, plant.brake_actuator, plant.abs, self.dt)
        self.powertrain = AutomaticPowertrain(vehicle, plant, self.dt)
        car = self.car
        # host box: centred between the axles (equal overhangs), CoG ahead of its centre
        self._box_dx = 0.5 * (car.a_m - car.b_m)
        self._host_front_dx = self._box_dx + 0.5 * car.length_m
        self._host_radius = 0.5 * math.hypot(car.length_m, car.width_m)
        self._host_init = host
        self._traffic_specs = list(traffic)
        self.scenario: Scenario | None = None  # set by from_scenario
        self.reset()

    @classmethod
    def from_scenario(cls, scenario: Scenario | str | Path, **kwargs: Any) -> Simulation:
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        vehicle, plant = load_plant(sc.vehicle_path)
        road = load_road(sc.map_path)
        check_against_map(sc, road, source=None if isinstance(scenario, Scenario) else scenario)
        sim = cls(
            vehicle,
            plant,
            road,
            sc.host,
            sc.traffic,
            friction_override=sc.friction_override,
            sensors=sc.sensors,
            **kwargs,
        )
        sim.scenario = sc
        return sim

    # ---- set-up ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the initial state (same scenario, same seeds)."""
        road = self.road
        h = self._host_init
        L0 = road.lane_centre_offset_m(h.lane) if h.lane is not None else h.offset_m
        s_cog = h.station_m
        x, y = road.to_world(s_cog, L0)
        psi = road.heading(s_cog) + h.heading_offset_rad
        self.car.reset(x, y, psi, h.speed_mps)
        self.eps.reset(0.0)
        self.brakes.reset()
        if h.speed_mps > 0.0:
            self.powertrain.reset_rolling(h.speed_mps)
        else:
            self.powertrain.reset(1)
        self.host_road = HostRoadState(road, x, y, s_cog)
        lane_offsets = [road.lane_centre_offset_m(i) for i in range(road.lanes.count)]
        self.traffic: list[TrafficVehicle] = []
        for spec in self._traffic_specs:
            lanes_used = [spec.lane] + [lc.lane for lc in spec.lane_changes]
            for lane in lanes_used:
                if lane is not None and not 0 <= lane < road.lanes.count:
                    raise ValueError(f"traffic {spec.name!r}: lane {lane} not on this road")
            L = lane_offsets[spec.lane] if spec.lane is not None else spec.offset_m
            if spec.station_m is not None:
                s = spec.station_m
            else:
                s = s_cog + self._host_front_dx + spec.gap_m + 0.5 * spec.length_m
            self.traffic.append(TrafficVehicle(spec, s, L, lane_offsets))
        self.time_s = 0.0
        self.step_count = 0
        self.commands = ActuatorCommands()
        self.events: list[Event] = []
        self.collision_active = False
        self.departure_active = False
        self.collided_with: set[str] = set()
        self.crash_time_s: float | None = None  # the host's first collision
        self.impact_speed_mps = 0.0  # ... and its impact speed
        self.host_wrecked = False
        self._traffic_hits: set[tuple[int, int]] = set()
        self._update_friction()
        self._noise = NoiseSource.streams(self.sensor_options.seed, _SENSOR_NAMES)
        self._radar_tracker = RadarTracker(self.sensor_options.radar.max_objects)
        lat = self.sensor_options.max_latency_s
        self._history: deque | None = None
        if lat > 0.0:
            self._history = deque(maxlen=int(round(lat / self.dt)) + 2)
        self._safe: dict[str, float] | None = None
        self._slips = [0.0, 0.0, 0.0, 0.0]
        self._traction_min_speed = self.params.traction_control.min_speed_mps

    def _update_friction(self) -> None:
        if self.friction_override is not None:
            self.mu_front = self.mu_rear = self.friction_override
            return
        s = self.host_road.station_m
        d = self.car.psi_rad - self.host_road.road_heading_rad
        c = math.cos(d)
        self.mu_front = self.road.friction(s + self.car.a_m * c)
        self.mu_rear = self.road.friction(s - self.car.b_m * c)

    # ---- the step -------------------------------------------------------------------------
    def step(self, commands: ActuatorCommands) -> None:
        """Advance one plant step (``params.step_s``) with the latest commands."""
        steer = commands.steer_wheel_angle_rad
        thr = commands.throttle
        brk = commands.brake_torque_nm
        if not (
            math.isfinite(steer)
            and math.isfinite(thr)
            and math.isfinite(brk)
            and math.isfinite(commands.drive_torque_nm)
        ):
            raise ValueError(f"actuator commands must be finite, got {commands!r}")
        self.commands = commands
        car = self.car
        if commands.enable:
            thr = 0.0 if thr < 0.0 else (1.0 if thr > 1.0 else thr)
            if brk < 0.0:
                brk = 0.0
        else:
            # no ECU authority: EPS holds its angle, no throttle, standstill held by the ESP
            steer = self.eps.angle_rad
            thr = 0.0
            brk = self.brakes.actuator.hold_torque_nm if self.brakes.standstill else 0.0
        dt = self.dt
        delta = self.eps.step(steer)
        slips = self._slips
        vmin = self._traction_min_speed
        for i in range(4):
            slips[i] = car.wheel_slip(i, vmin)
        u = car.u_mps
        friction = self.brakes.step(brk, thr, u, slips)
        pt = self.powertrain
        om = car.omega_radps
        rear_slip = slips[2] if slips[2] > slips[3] else slips[3]
        t_drive, j_coupled = pt.drive_torque(thr, brk, om[2], om[3], rear_slip)
        if not self.host_wrecked:  # a wreck's body stays pinned at rest (the crash model)
            car.step(dt, delta, t_drive, friction, self.mu_front, self.mu_rear, j_coupled)
        pt.advance(om[2], om[3])
        t = self.time_s
        hr = self.host_road
        host_front_s = hr.station_m + self._host_front_dx
        for tv in self.traffic:
            tv.step(dt, t, host_front_s)
        self.step_count += 1
        self.time_s = self.step_count * dt  # no accumulated rounding
        if self.step_count % self.refresh_steps == 0:
            hr.project(car.x_m, car.y_m)
            self._update_friction()
            self._check_departure()
        else:
            hr.extrapolate(dt, car.u_mps, car.v_mps, car.psi_rad)
        self._check_collisions()
        if self._history is not None:
            self._history.append((self.truth(), self.traffic_poses()))

    def run(self, n_steps: int, commands: ActuatorCommands) -> None:
        for _ in range(n_steps):
            self.step(commands)

    # ---- events ---------------------------------------------------------------------------
    def host_corners(self) -> list[tuple[float, float]]:
        car = self.car
        c, s = math.cos(car.psi_rad), math.sin(car.psi_rad)
        cx = car.x_m + self._box_dx * c
        cy = car.y_m + self._box_dx * s
        return box_corners(cx, cy, car.psi_rad, car.length_m, car.width_m)

    def _check_departure(self) -> None:
        off = corners_off_road(self.road, self.host_corners(), self.host_road.station_m)
        if off and not self.departure_active:
            self.events.append(Event(self.time_s, "road_departure"))
        self.departure_active = off

    @property
    def scenario_over(self) -> bool:
        """True :data:`POST_CRASH_S` after the host's first collision."""
        t = self.crash_time_s
        return t is not None and self.time_s >= t + POST_CRASH_S - 0.5 * self.dt

    def _host_velocity(self) -> tuple[float, float]:
        car = self.car
        c, s = math.cos(car.psi_rad), math.sin(car.psi_rad)
        return car.u_mps * c - car.v_mps * s, car.u_mps * s + car.v_mps * c

    def _check_collisions(self) -> None:
        hr = self.host_road
        s_h = hr.station_m + self._box_dx
        L_h = hr.offset_m
        hit_any = False
        corners = None
        hvx = hvy = 0.0
        for tv in self.traffic:
            reach = self._host_radius + 0.5 * math.hypot(tv.length_m, tv.width_m) + 1.0
            if abs(tv.station_m - s_h) > reach or abs(tv.offset_m - L_h) > reach:
                continue
            if corners is None:
                corners = self.host_corners()
                hvx, hvy = self._host_velocity()
            p = tv.pose(self.road)
            oc = box_corners(p.x_m, p.y_m, p.heading_rad, p.length_m, p.width_m)
            rvx, rvy = hvx - p.vx_mps, hvy - p.vy_mps
            contact = box_contact(corners, self.car.psi_rad, oc, p.heading_rad, rvx, rvy)
            if contact is None:
                continue
            hit_any = True
            if tv.name in self.collided_with:
                continue
            self.collided_with.add(tv.name)
            impact = max(contact.closing_speed_mps, 0.0)
            rel = math.hypot(rvx, rvy)
            self.events.append(Event(self.time_s, "collision", tv.name, impact, rel))
            tv.wreck(self.road)
            if not self.host_wrecked:
                self.crash_time_s = self.time_s
                self.impact_speed_mps = impact
                self._wreck_host()
                hvx = hvy = 0.0  # later contacts in this loop meet a host at rest
        self.collision_active = hit_any
        self._check_traffic_collisions()

    def _wreck_host(self) -> None:
        """The crash model for the host: at rest at the pose of first contact, for good."""
        car = self.car
        car.reset(car.x_m, car.y_m, car.psi_rad, 0.0)
        self.host_wrecked = True

    def _check_traffic_collisions(self) -> None:
        """Scripted vehicles touching each other: an event, and both become wrecks."""
        tr = self.traffic
        n = len(tr)
        for i in range(n - 1):
            a = tr[i]
            for j in range(i + 1, n):
                b = tr[j]
                if (i, j) in self._traffic_hits or (a.wrecked and b.wrecked):
                    continue
                reach = 0.5 * (
                    math.hypot(a.length_m, a.width_m) + math.hypot(b.length_m, b.width_m)
                )
                if (
                    abs(a.station_m - b.station_m) > reach + 1.0
                    or abs(a.offset_m - b.offset_m) > reach + 1.0
                ):
                    continue
                pa, pb = a.pose(self.road), b.pose(self.road)
                ca = box_corners(pa.x_m, pa.y_m, pa.heading_rad, pa.length_m, pa.width_m)
                cb = box_corners(pb.x_m, pb.y_m, pb.heading_rad, pb.length_m, pb.width_m)
                rvx, rvy = pa.vx_mps - pb.vx_mps, pa.vy_mps - pb.vy_mps
                contact = box_contact(ca, pa.heading_rad, cb, pb.heading_rad, rvx, rvy)
                if contact is None:
                    continue
                self._traffic_hits.add((i, j))
                impact = max(contact.closing_speed_mps, 0.0)
                detail = f"{a.name}/{b.name}"
                rel = math.hypot(rvx, rvy)
                self.events.append(Event(self.time_s, "traffic_collision", detail, impact, rel))
                a.wreck(self.road)
                b.wreck(self.road)

    # ---- true state -----------------------------------------------------------------------
    def truth(self) -> HostTruth:
        car, pt, br, eps = self.car, self.powertrain, self.brakes, self.eps
        return HostTruth(
            time_s=self.time_s,
            x_m=car.x_m,
            y_m=car.y_m,
            psi_rad=car.psi_rad,
            u_mps=car.u_mps,
            v_mps=car.v_mps,
            r_radps=car.r_radps,
            ax_mps2=car.ax_mps2,
            ay_mps2=car.ay_mps2,
            roll_rad=car.roll_angle_rad,
            pitch_rad=car.pitch_angle_rad,
            wheel_speeds_radps=tuple(car.omega_radps),
            wheel_radius_m=car.radius_m,
            steer_wheel_angle_rad=eps.angle_rad,
            steer_wheel_rate_radps=eps.rate_radps,
            eps_active=self.commands.enable,
            engine_speed_rpm=pt.engine_speed_rpm,
            gear=pt.gear,
            engine_torque_nm=pt.engine_torque_nm,
            throttle=pt.throttle_effective,
            shift_in_progress=pt.shifting,
            wheel_drive_torque_nm=pt.axle_torque_nm,
            brake_torque_nm=br.applied_total_nm,
            abs_active=br.abs_active,
            brake_hold=br.hold_active,
            standstill=br.standstill,
            station_m=self.host_road.station_m,
            offset_m=self.host_road.offset_m,
            radar_mount_x_m=self._host_front_dx,
        )

    def traffic_poses(self) -> list[TrafficPose]:
        return [tv.pose(self.road) for tv in self.traffic]

    def state_vector(self) -> tuple[float, ...]:
        """Every continuous state as one tuple (determinism checks, logging)."""
        car, pt = self.car, self.powertrain
        return (
            self.time_s,
            car.x_m,
            car.y_m,
            car.psi_rad,
            car.u_mps,
            car.v_mps,
            car.r_radps,
            *car.omega_radps,
            *car.kappa_relaxed,
            *car.tan_alpha_relaxed,
            car.ax_filtered_mps2,
            car.ay_filtered_mps2,
            self.eps.angle_rad,
            self.brakes.actual_total_nm,
            *self.brakes.abs_factor,
            pt.engine_speed_radps,
            float(pt.gear),
            pt.shift_progress,
            pt.lockup_capacity_nm,
            *(v for tv in self.traffic for v in (tv.station_m, tv.offset_m, tv.speed_mps)),
        )

    # ---- sensors --------------------------------------------------------------------------
    def _delayed(self, latency_s: float) -> tuple[HostTruth, list[TrafficPose] | None]:
        if latency_s <= 0.0 or self._history is None or not self._history:
            return self.truth(), None
        k = int(round(latency_s / self.dt))
        hist = self._history
        idx = len(hist) - 1 - k
        return hist[max(idx, 0)]

    def wheel_speeds(self) -> WheelSpeedReading:
        o = self.sensor_options.wheel_speed
        return wheel_speeds(self._delayed(o.latency_s)[0], self._noise["wheel_speed"], o.noise_std)

    def imu(self) -> ImuReading:
        o = self.sensor_options.imu
        return imu(
            self._delayed(o.latency_s)[0],
            self._noise["imu"],
            o.noise_std,
            o.noise_std_secondary,
            self.sensor_options.imu_includes_gravity_tilt,
            self.vehicle_calibration.gravity_mps2,
        )

    def steering(self) -> SteeringReading:
        o = self.sensor_options.steering
        return steering_angle(self._delayed(o.latency_s)[0], self._noise["steering"], o.noise_std)

    def powertrain_status(self) -> PowertrainReading:
        o = self.sensor_options.powertrain
        return powertrain_status(
            self._delayed(o.latency_s)[0], self._noise["powertrain"], o.noise_std
        )

    def brake_status(self) -> BrakeReading:
        return brake_status(self.truth())

    def localisation(self) -> PoseReading:
        o = self.sensor_options.localisation
        return localisation(
            self._delayed(o.latency_s)[0],
            self._noise["localisation"],
            o.noise_std,
            o.noise_std_secondary,
        )

    def radar(self) -> list[RadarObject]:
        """One radar scan (call at the radar's cycle; track ids persist between scans)."""
        opts = self.sensor_options.radar
        truth, poses = self._delayed(opts.channel.latency_s)
        if poses is None:
            poses = self.traffic_poses()
        dets = radar_detections(truth, poses, opts, self._noise["radar"])
        return self._radar_tracker.update(dets)

    # ---- command loss ---------------------------------------------------------------------
    def safe_stop_commands(self) -> ActuatorCommands:
        """The gateway's reaction while commands are missing (call once per step, then
        :meth:`step` with the result): steering request held, drive torque and throttle
        ramped to zero over ``safe_stop.drive_ramp_time_s``, brake torque closed-loop on
        ``safe_stop.decel_mps2`` down to standstill, then the standstill hold.
        :meth:`end_safe_stop` forgets the reaction when commands return."""
        p = self.params.safe_stop
        car = self.car
        if self._safe is None:
            c = self.commands
            self._safe = {
                "t0": self.time_s,
                "steer": c.steer_wheel_angle_rad if c.enable else self.eps.angle_rad,
                "drive": c.drive_torque_nm if c.enable else 0.0,
                "thr": c.throttle if c.enable else 0.0,
                "i": 0.0,
            }
        st = self._safe
        k = max(0.0, 1.0 - (self.time_s - st["t0"]) / p.drive_ramp_time_s)
        decel = -car.ax_mps2
        err = p.decel_mps2 - decel
        moving = car.u_mps > self.brakes.actuator.standstill_speed_mps
        if moving:
            st["i"] = min(max(st["i"] + p.ki_per_s * err * self.dt, -p.decel_mps2), p.decel_mps2)
        a_cmd = max(0.0, p.decel_mps2 + p.kp * err + st["i"]) if moving else p.decel_mps2
        brake = a_cmd * car.mass_kg * car.radius_m
        return ActuatorCommands(st["steer"], st["drive"] * k, brake, st["thr"] * k, True)

    def end_safe_stop(self) -> None:
        self._safe = None

    @property
    def safe_stop_active(self) -> bool:
        return self._safe is not None
