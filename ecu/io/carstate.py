"""Frames -> state (the openpilot CarState shape): the newest decoded values of the consumed
messages (:class:`ecu.io.rx.RxLayer`) as the core's :class:`ecu.core.CarState`.

Every signal name the ECU reads is here (the receive bookkeeping of :mod:`ecu.io.rx` aside:
``RADAR_Object.ObjectIndex``, ``SIM_Sync.Step``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from ecu.control.controller import VehicleState
from ecu.core import CarState, CycleInputs, RadarTrack, Verdict

Values = Mapping[str, Mapping[str, float]]
"""The newest accepted values per message (SI units)."""
STATE_MESSAGES = (
    "LOC_Pose",
    "LOC_Motion",
    "IMU_Data",
    "ESP_WheelSpeeds",
    "EPS_Status",
    "PCM_Powertrain",
)
"""The messages of :func:`vehicle_state`: no state until each has arrived once."""


def vehicle_state(latest: Values) -> VehicleState | None:
    """The vehicle state of the newest frames (wheel speeds as received), None until every
    message of :data:`STATE_MESSAGES` has arrived."""
    if any(n not in latest for n in STATE_MESSAGES):
        return None
    pose, mot, imu, ws, eps, pcm = (latest[n] for n in STATE_MESSAGES)
    return VehicleState(
        x_m=pose["PosX"],
        y_m=pose["PosY"],
        yaw_rad=mot["Heading"],
        speed_long_mps=mot["VelLong"],
        speed_lat_mps=mot["VelLat"],
        yaw_rate_radps=imu["YawRate"],
        wheel_speed_front_radps=0.5 * (ws["WheelSpeedFL"] + ws["WheelSpeedFR"]),
        wheel_speed_rear_radps=0.5 * (ws["WheelSpeedRL"] + ws["WheelSpeedRR"]),
        steer_wheel_angle_rad=eps["SteerWheelAngle"],
        gear=int(pcm["Gear"]),
        engine_speed_rpm=pcm["EngineSpeed"] * 30.0 / math.pi,
    )


def radar_tracks(slots: Mapping[int, Mapping[str, float]]) -> list[RadarTrack]:
    """The valid objects of a radar scan (``RADAR_Object`` values per slot), by slot."""
    tracks = []
    for slot in sorted(slots):
        v = slots[slot]
        if int(v.get("Valid", 0)) == 1:
            tracks.append(
                RadarTrack(
                    track_id=int(v["TrackId"]),
                    range_m=v["Range"],
                    lateral_offset_m=v["LateralOffset"],
                    rel_speed_mps=v["RelSpeed"],
                )
            )
    return tracks


def car_state(latest: Values, tracks: list[RadarTrack]) -> CarState:
    """The core's view of the vehicle from the newest frames and the radar's newest scan."""
    eps = latest.get("EPS_Status")
    return CarState(
        vehicle=vehicle_state(latest),
        standstill=bool(latest.get("ESP_Brake", {}).get("Standstill", 0)),
        eps_fault=eps is not None and bool(int(eps.get("EpsFault", 0))),
        radar_tracks=tuple(tracks),
        radar_scan=_scan_index(latest),
    )


def _scan_index(latest: Values) -> int | None:
    """``RADAR_Header.ScanIndex`` of the newest scan (None before the first header)."""
    hdr = latest.get("RADAR_Header")
    return None if hdr is None or "ScanIndex" not in hdr else int(hdr["ScanIndex"])


def cycle_inputs(
    step: int,
    latest: Values,
    tracks: list[RadarTrack],
    *,
    spoofed_frames: int,
    verdicts: tuple[Verdict, ...],
    stall_s: float = 0.0,
    cycle_start_s: float = 0.0,
) -> CycleInputs:
    """Everything the core's step consumes, from the receive side's state."""
    return CycleInputs(
        step=step,
        car=car_state(latest, tracks),
        spoofed_frames=spoofed_frames,
        verdicts=verdicts,
        stall_s=stall_s,
        cycle_start_s=cycle_start_s,
    )
