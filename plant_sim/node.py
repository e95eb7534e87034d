"""The plant simulator's bus node: sensors out at the DBC's cycle times, commands in.

Each 20 ms step k (simulated time t_k = 20 k ms) the node

1. sends ``SIM_Clock(t_k)`` and every frame due at t_k (sensors, ground truth, plant status),
   then ``SIM_Sync(k)``;
2. in **lockstep** waits for the ECU's ``ADAS_Status`` with ``StepEcho == k mod 256`` (the ECU's
   commands for step k arrive before it), with a wall-clock timeout that is counted; in
   **realtime** it takes whatever commands have arrived;
3. advances the 1 kHz simulation by 20 steps, sending ``SIM_Clock(t_k + 10 ms)`` and the frames
   due then on the way (10 ms messages), then (realtime) sleeps until the wall clock reaches
   t_{k+1}.

Commands are E2E-checked like every frame and, with a SecOC key (the ``plant-sim`` command
requires one; docs/secoc.md), authenticated: the node executes only the torque and steering
commands of a bundle whose MAC (carried in ``ADAS_SteerCmd``) verifies with a fresh freshness
value (the step it answers, within the command timeout of the node's own step), and in
lockstep takes an ``ADAS_Status`` as the end of the ECU's step only after that step's
authenticated commands. A forged frame changes no state: the ECU's own frames that follow are
accepted (no alive-counter resynchronisation is needed; the freshness is time-based). The
"enabled ECU status" the actuators require is the enable bits of the authenticated commands;
the unauthenticated ``ADAS_Status`` is never used for actuation.

If they stop (no valid steering and torque command for ``command_timeout_factor`` cycle times)
or the ECU disables them after having engaged, the node does what a vehicle gateway does: it
holds the steering request, ramps drive torque out and brakes at 2 m/s² to standstill
(:meth:`Simulation.safe_stop_commands`), and reports it (``SIM_Status.CmdTimeout``). Before the
ECU engages the first time, the node's own cruise control holds the scenario's initial speed in
lane (the "driver" who hands over).

The scenario's frame faults (``faults.frames``, :class:`plant_sim.faults.FrameFaultLayer`) sit
in the transmit path: every frame passes the layer, which may drop, delay, duplicate, reorder or
corrupt it, on simulated time (so a lockstep run with frame faults stays reproducible).
``frames_sent`` counts what actually went on the bus.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from typing import Literal

import can

from dbc.codec import CanDatabase, FramePacker, FrameParser
from dbc.enums import MeasState, PosQuality, RadarStatus, SyncMode
from dbc.schedule import TxSchedule
from dbc.secoc import SecOcReceiver
from plant_sim.faults import FrameFaultLayer
from plant_sim.sim import ActuatorCommands, Simulation

Mode = Literal["lockstep", "realtime"]
STEP_MS = 20
PLANT_DT_MS = 1


@dataclass
class NodeStats:
    steps: int = 0
    frames_sent: int = 0
    commands_accepted: int = 0
    lockstep_timeouts: int = 0
    command_timeouts: int = 0
    safe_stop_steps: int = 0
    collisions: int = 0
    departures: int = 0
    engaged_at_s: float | None = None
    realtime_late_steps: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    fault_actions: dict[str, int] = field(default_factory=dict)


class PlantNode:
    def __init__(
        self,
        sim: Simulation,
        bus: can.BusABC,
        *,
        mode: Mode = "lockstep",
        duration_s: float | None = None,
        database: CanDatabase | None = None,
        status_timeout_s: float = 2.0,
        start_timeout_s: float = 30.0,
        command_timeout_factor: float = 5.0,
        secoc_key: bytes | None = None,
    ) -> None:
        self.sim = sim
        self.bus = bus
        self.mode = mode
        self.db = database or CanDatabase()
        self.duration_s = duration_s if duration_s is not None else sim.scenario.duration_s
        self.status_timeout_s = status_timeout_s
        self.start_timeout_s = start_timeout_s
        self.packer = FramePacker(self.db, secoc_key)
        ecu_tx = ["ADAS_SteerCmd", "ADAS_TorqueCmd", "ADAS_Status"]
        # the freshness window is the command timeout: an older command is not used anyway
        self.secoc = (
            SecOcReceiver(self.db.db, secoc_key, window_steps=int(command_timeout_factor))
            if secoc_key is not None
            else None
        )
        self.parser = FrameParser(self.db, accept=ecu_tx, secoc=self.secoc)
        self._auth_echo: int | None = None
        """StepEcho of the newest authenticated command bundle."""
        sent_by_plant = [
            s.name
            for s in self.db.specs.values()
            if not set(s.senders) & {"ADAS_ECU"} and s.name not in ("SIM_Sync", "SIM_Clock")
        ]
        self.schedule = TxSchedule(self.db, names=sent_by_plant, tick_ms=10)
        cmd_cycle = self.db.specs["ADAS_SteerCmd"].cycle_time_s
        self.command_timeout_s = command_timeout_factor * cmd_cycle
        self.stats = NodeStats()
        self.faults = FrameFaultLayer(sim.scenario.faults.frames)
        self._tick_s = 0.0
        self._steer: dict | None = None
        self._torque: dict | None = None
        self._steer_t = -math.inf
        self._torque_t = -math.inf
        self._status_echo: int | None = None
        self._engaged_once = False
        self._commands = ActuatorCommands()
        self._cruise_i = 0.0
        self._v0 = sim.truth().u_mps
        self._stop = False
        self._scan = 0
        self._radar_objects: list = []
        self._frames = {
            "ESP_WheelSpeeds": self._wheel_speeds,
            "IMU_Data": self._imu,
            "EPS_Status": self._eps,
            "PCM_Powertrain": self._powertrain,
            "ESP_Brake": self._brake,
            "LOC_Pose": self._loc_pose,
            "LOC_Motion": self._loc_motion,
            "RADAR_Header": self._radar_header,
            "RADAR_Object": self._radar_objects_frames,
            "SIM_TruthPose": self._truth_pose,
            "SIM_TruthMotion": self._truth_motion,
            "SIM_TruthAccel": self._truth_accel,
            "SIM_Status": self._sim_status,
            "SIM_TrafficTruth": self._traffic_truth,
        }
        missing = {s.name for s in self.db.specs.values() if s.name in sent_by_plant} - set(
            self._frames
        )
        if missing:
            raise ValueError(f"plant node sends no values for {', '.join(sorted(missing))}")

    def stop(self) -> None:
        self._stop = True

    # ------------------------------------------------------------------ receive
    def _handle(self, frame: can.Message) -> None:
        d = self.parser.decode(frame)
        if d is None:
            return
        now = self.sim.time_s
        if d.name == "ADAS_SteerCmd":
            self._steer, self._steer_t = d.values, now
            self._auth_echo = int(d.values["StepEcho"])
            for p in d.authenticated:  # the bundle's ADAS_TorqueCmd (SecOC)
                self._torque, self._torque_t = p.values, now
                self.stats.commands_accepted += 1
        elif d.name == "ADAS_TorqueCmd":
            self._torque, self._torque_t = d.values, now
        else:
            echo = int(d.values["StepEcho"])
            if self.secoc is None or echo == self._auth_echo:
                self._status_echo = echo
        self.stats.commands_accepted += 1

    def _drain(self) -> None:
        while (frame := self.bus.recv(timeout=0.0)) is not None:
            self._handle(frame)

    def _wait_status(self, step: int, timeout_s: float) -> bool:
        want = step % 256
        end = time.monotonic() + timeout_s
        while self._status_echo != want:
            left = end - time.monotonic()
            if left <= 0 or self._stop:
                return False
            frame = self.bus.recv(timeout=min(left, 0.1))
            if frame is not None:
                self._handle(frame)
        return True

    # ------------------------------------------------------------------ commands
    def _fresh(self) -> bool:
        now = self.sim.time_s
        return (
            self._steer is not None
            and self._torque is not None
            and now - self._steer_t <= self.command_timeout_s
            and now - self._torque_t <= self.command_timeout_s
        )

    def _enabled(self) -> bool:
        assert self._steer is not None and self._torque is not None
        return bool(self._steer["SteerReqEnable"]) and bool(self._torque["TorqueReqEnable"])

    def _cruise(self) -> ActuatorCommands:
        """Before the first engagement: hold the initial speed in lane (the handing-over
        driver). A PI throttle law on speed; steering straight ahead of the lane heading."""
        t = self.sim.truth()
        err = self._v0 - t.u_mps
        self._cruise_i = min(max(self._cruise_i + 0.2 * err * 0.001, 0.0), 0.6)
        throttle = min(max(self._cruise_i + 0.3 * err, 0.0), 1.0)
        return ActuatorCommands(0.0, 0.0, 0.0, throttle, True)

    def _current_commands(self) -> ActuatorCommands:
        fresh = self._fresh()
        if fresh and self._enabled():
            if not self._engaged_once:
                self._engaged_once = True
                self.stats.engaged_at_s = self.sim.time_s
            if self.sim.safe_stop_active:
                self.sim.end_safe_stop()
            s, q = self._steer, self._torque
            assert s is not None and q is not None
            return ActuatorCommands(
                steer_wheel_angle_rad=s["SteerWheelAngleReq"],
                drive_torque_nm=q["DriveTorqueReq"],
                brake_torque_nm=q["BrakeTorqueReq"],
                throttle=q["ThrottleReq"],
                enable=True,
            )
        if not self._engaged_once:
            return self._cruise()
        if not self.sim.safe_stop_active and not fresh:
            self.stats.command_timeouts += 1
        self.stats.safe_stop_steps += 1
        return self.sim.safe_stop_commands()

    # ------------------------------------------------------------------ transmit
    def _send(self, name: str, values: dict) -> None:
        frame = self.packer.encode(name, values)
        if not self.faults:
            self.bus.send(frame)
            self.stats.frames_sent += 1
            return
        for f in self.faults.transmit(frame, self._tick_s):
            self.bus.send(f)
            self.stats.frames_sent += 1

    def _send_clock(self) -> None:
        self.bus.send(self.packer.encode("SIM_Clock", {"SimTime": self._tick_s}))
        self.stats.frames_sent += 1

    def _send_due(self, t_ms: int, step: int) -> None:
        self._tick_s = t_ms / 1000.0
        # the bench clock first: every frame of the batch is stamped with its simulated send
        # time (dbc/benchclock.py); it is the bench's, not a vehicle frame, so no fault hits it
        self._send_clock()
        if self.faults:
            for f in self.faults.release(self._tick_s):
                self.bus.send(f)
                self.stats.frames_sent += 1
        for spec in self.schedule.due(t_ms):
            for values in self._frames[spec.name](step):
                self._send(spec.name, values)

    # one function per message: the frames (SI values) it sends now; multiplexed ones send
    # one frame per slot
    def _wheel_speeds(self, step: int) -> list[dict]:
        w = self.sim.wheel_speeds()
        return [
            {
                "WheelSpeedFL": w.fl_radps,
                "WheelSpeedFR": w.fr_radps,
                "WheelSpeedRL": w.rl_radps,
                "WheelSpeedRR": w.rr_radps,
            }
        ]

    def _imu(self, step: int) -> list[dict]:
        m = self.sim.imu()
        return [{"YawRate": m.yaw_rate_radps, "LongAccel": m.ax_mps2, "LatAccel": m.ay_mps2}]

    def _eps(self, step: int) -> list[dict]:
        s = self.sim.steering()
        return [
            {
                "EpsActive": int(s.active),
                "EpsFault": 0,
                "SteerWheelAngle": s.angle_rad,
                "SteerWheelRate": s.rate_radps,
            }
        ]

    def _powertrain(self, step: int) -> list[dict]:
        p = self.sim.powertrain_status()
        return [
            {
                "Gear": p.gear,
                "EngineSpeed": p.engine_speed_rpm * math.pi / 30.0,
                "EngineTorque": p.engine_torque_nm,
                "ThrottlePos": p.throttle,
                "ShiftInProgress": int(p.shift_in_progress),
                "WheelDriveTorque": max(p.wheel_drive_torque_nm, 0.0),
            }
        ]

    def _brake(self, step: int) -> list[dict]:
        b = self.sim.brake_status()
        return [
            {
                "AbsActive": int(b.abs_active),
                "BrakeHold": int(b.hold),
                "Standstill": int(b.standstill),
                "BrakeTorqueActual": b.brake_torque_nm,
                "VehicleSpeed": max(b.vehicle_speed_mps, 0.0),
            }
        ]

    def _loc_pose(self, step: int) -> list[dict]:
        pose = self.sim.localisation()
        return [{"PosQuality": PosQuality.GOOD, "PosX": pose.x_m, "PosY": pose.y_m}]

    def _loc_motion(self, step: int) -> list[dict]:
        pose = self.sim.localisation()
        return [
            {"Heading": pose.heading_rad, "VelLong": pose.vel_long_mps, "VelLat": pose.vel_lat_mps}
        ]

    def _radar_header(self, step: int) -> list[dict]:
        slots = self.db.specs["RADAR_Object"].frames_per_cycle
        self._radar_objects = self.sim.radar()[:slots]
        self._scan += 1
        n = len(self._radar_objects)
        return [
            {"ObjectCount": n, "RadarStatus": RadarStatus.OK, "ScanIndex": (self._scan - 1) % 65536}
        ]

    def _radar_objects_frames(self, step: int) -> list[dict]:
        frames = []
        for slot in range(self.db.specs["RADAR_Object"].frames_per_cycle):
            if slot < len(self._radar_objects):
                o = self._radar_objects[slot]
                frames.append(
                    {
                        "ObjectIndex": slot,
                        "TrackId": o.track_id % 256,
                        "Valid": 1,
                        "MeasState": MeasState.NEW if o.new else MeasState.TRACKED,
                        "Range": o.range_m,
                        "LateralOffset": o.lateral_offset_m,
                        "RelSpeed": o.rel_speed_mps,
                    }
                )
            else:
                frames.append({"ObjectIndex": slot, "Valid": 0, "MeasState": MeasState.EMPTY})
        return frames

    def _truth_pose(self, step: int) -> list[dict]:
        t = self.sim.truth()
        return [{"TruthX": t.x_m, "TruthY": t.y_m}]

    def _truth_motion(self, step: int) -> list[dict]:
        t = self.sim.truth()
        yaw = math.remainder(t.psi_rad, 2 * math.pi)
        return [
            {"TruthYaw": yaw, "TruthVx": t.u_mps, "TruthVy": t.v_mps, "TruthYawRate": t.r_radps}
        ]

    def _truth_accel(self, step: int) -> list[dict]:
        t = self.sim.truth()
        return [
            {
                "TruthAx": t.ax_mps2,
                "TruthAy": t.ay_mps2,
                "TruthStation": max(t.station_m, 0.0),
                "TruthOffset": t.offset_m,
            }
        ]

    def _sim_status(self, step: int) -> list[dict]:
        return [self._status_values(step, end=False)]

    def _traffic_truth(self, step: int) -> list[dict]:
        frames = []
        vehicles = self.sim.traffic
        for slot in range(self.db.specs["SIM_TrafficTruth"].frames_per_cycle):
            if slot < len(vehicles):
                v = vehicles[slot]
                frames.append(
                    {
                        "VehicleIndex": slot,
                        "TrafficValid": 1,
                        "TrafficStation": max(v.station_m, 0.0),
                        "TrafficOffset": v.offset_m,
                        "TrafficSpeed": max(v.speed_mps, 0.0),
                    }
                )
        return frames or [{"VehicleIndex": 0, "TrafficValid": 0}]

    def _status_values(self, step: int, end: bool) -> dict:
        return {
            "Collision": int(self.sim.collision_active),
            "RoadDeparture": int(self.sim.departure_active),
            "CmdTimeout": int(self.sim.safe_stop_active),
            "ScenarioEnd": int(end),
            "SimTime": step * STEP_MS / 1000.0,
            "LockstepTimeouts": min(self.stats.lockstep_timeouts, 255),
            # the host's first collision (0 without); saturates at the DBC's maximum
            "ImpactSpeed": min(self.sim.impact_speed_mps, 63.75),
        }

    # ------------------------------------------------------------------ main loop
    def run(self) -> NodeStats:
        n_steps = int(round(self.duration_s * 1000 / STEP_MS))
        lockstep = self.mode == "lockstep"
        t_wall0 = time.monotonic()
        for step in range(n_steps):
            # a collision ends the scenario POST_CRASH_S after the first contact (sim.py)
            if self._stop or self.sim.scenario_over:
                break
            t_ms = step * STEP_MS
            if self.secoc is not None:
                self.secoc.now_step = step  # the receiver's time: commands answer step <= this
            self._send_due(t_ms, step)
            self._send(
                "SIM_Sync",
                {"Mode": SyncMode.LOCKSTEP if lockstep else SyncMode.REALTIME, "Step": step},
            )
            if lockstep:
                timeout = self.start_timeout_s if step == 0 else self.status_timeout_s
                if not self._wait_status(step, timeout):
                    self.stats.lockstep_timeouts += 1
            else:
                self._drain()
            for sub in range(STEP_MS // PLANT_DT_MS):
                if sub == 10:
                    if not lockstep:
                        self._drain()
                    self._send_due(t_ms + 10, step)
                self.sim.step(self._current_commands())
            self.stats.steps += 1
            if not lockstep:
                target = t_wall0 + (step + 1) * STEP_MS / 1000.0
                now = time.monotonic()
                if now > target + STEP_MS / 1000.0:
                    self.stats.realtime_late_steps += 1
                while (dt := target - time.monotonic()) > 0:
                    time.sleep(dt)
        self._tick_s = self.stats.steps * STEP_MS / 1000.0
        self._send_clock()
        self._send("SIM_Status", self._status_values(self.stats.steps, end=True))
        self.stats.collisions = sum(1 for e in self.sim.events if e.kind == "collision")
        self.stats.departures = sum(1 for e in self.sim.events if e.kind == "road_departure")
        self.stats.rejected = {f"{k[0]}:{k[1]}": v for k, v in self.parser.rejected.items()}
        self.stats.fault_actions = dict(self.faults.stats)
        return self.stats

    def summary(self) -> str:
        s = self.stats
        return json.dumps(
            {
                "plant": "done",
                "sim_time_s": round(self.sim.time_s, 3),
                "steps": s.steps,
                "frames_sent": s.frames_sent,
                "commands_accepted": s.commands_accepted,
                "engaged_at_s": s.engaged_at_s,
                "lockstep_timeouts": s.lockstep_timeouts,
                "command_timeouts": s.command_timeouts,
                "safe_stop_steps": s.safe_stop_steps,
                "collisions": s.collisions,
                "departures": s.departures,
                "realtime_late_steps": s.realtime_late_steps,
                "rejected": s.rejected,
                "fault_actions": s.fault_actions,
            }
        )
