"""Scenario files (``hil_tests/scenarios/*.yaml``): the world part, validated here.

A scenario names a map file and a vehicle file (paths relative to the scenario file), the run
duration, the host's initial state, the scripted traffic, an optional friction override and
the sensor options (noise and latency off by default, one seed) and the fault injection
(``faults``, validated by :mod:`plant_sim.faults`). The sections owned by the ECU and the HIL
runner (``ecu``, ``checks``) are kept as parsed mappings.

Example::

    name: t4_overtake_straight
    map: ../../ecu/calib/data/maps/t4_straight.yaml
    vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
    duration_s: 30
    host: {station_m: 10, lane: 0, speed_mps: 20}
    traffic:
      - name: slow_car
        gap_m: 30              # bumper to bumper ahead of the host (or station_m)
        lane: 0
        speed_mps: 15
        speed_profile:
          - {trigger: {time_s: 12}, target_speed_mps: 10, accel_mps2: 2}
        lane_changes:
          - {trigger: {host_gap_m: 15}, lane: 1, duration_s: 4}
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ecu.calib.loader import ConfigError, load_dataclass, rng
from plant_sim.faults import FaultsSection

__all__ = [
    "HostInit",
    "check_against_map",
    "LaneChange",
    "RadarOptions",
    "Scenario",
    "SensorChannelOptions",
    "SensorOptions",
    "SpeedPhase",
    "TrafficSpec",
    "Trigger",
    "load_scenario",
]


@dataclass(frozen=True)
class Trigger:
    """When a scripted action starts: exactly one condition.

    ``time_s``: simulation time reached; ``station_m``: the vehicle's own road station reached;
    ``host_gap_m``: the host's front bumper within this distance behind the vehicle's rear
    (along the road; host-relative position).
    """

    time_s: float | None = field(default=None, metadata=rng(ge=0))
    station_m: float | None = None
    host_gap_m: float | None = None

    def validate(self) -> None:
        n = sum(v is not None for v in (self.time_s, self.station_m, self.host_gap_m))
        if n != 1:
            raise ConfigError("give exactly one of time_s, station_m, host_gap_m")


@dataclass(frozen=True)
class SpeedPhase:
    """Change speed to ``target_speed_mps`` at ``accel_mps2`` (magnitude) once triggered."""

    trigger: Trigger
    target_speed_mps: float = field(metadata=rng(ge=0, le=80))
    accel_mps2: float = field(metadata=rng(gt=0, le=15))


@dataclass(frozen=True)
class LaneChange:
    """Move to ``lane`` (or to offset ``offset_m``) over ``duration_s``, quintic profile."""

    trigger: Trigger
    duration_s: float = field(metadata=rng(gt=0, le=30))
    lane: int | None = field(default=None, metadata=rng(ge=0))
    offset_m: float | None = None

    def validate(self) -> None:
        if (self.lane is None) == (self.offset_m is None):
            raise ConfigError("give exactly one of lane, offset_m", field_path="lane")


@dataclass(frozen=True)
class TrafficSpec:
    """A scripted vehicle moving along the road in road coordinates."""

    name: str
    speed_mps: float = field(metadata=rng(ge=0, le=80))
    station_m: float | None = None
    gap_m: float | None = None
    lane: int | None = field(default=None, metadata=rng(ge=0))
    offset_m: float | None = None
    length_m: float = field(default=4.8, metadata=rng(gt=0, le=25))
    width_m: float = field(default=1.85, metadata=rng(gt=0, le=3.5))
    speed_profile: list[SpeedPhase] = field(default_factory=list)
    lane_changes: list[LaneChange] = field(default_factory=list)

    def validate(self) -> None:
        if (self.station_m is None) == (self.gap_m is None):
            raise ConfigError("give exactly one of station_m, gap_m", field_path="station_m")
        if (self.lane is None) == (self.offset_m is None):
            raise ConfigError("give exactly one of lane, offset_m", field_path="lane")


@dataclass(frozen=True)
class HostInit:
    station_m: float
    speed_mps: float = field(metadata=rng(ge=0, le=80))
    lane: int | None = field(default=None, metadata=rng(ge=0))
    offset_m: float | None = None
    heading_offset_rad: float = field(default=0.0, metadata=rng(ge=-1.6, le=1.6))

    def validate(self) -> None:
        if (self.lane is None) == (self.offset_m is None):
            raise ConfigError("give exactly one of lane, offset_m", field_path="lane")


@dataclass(frozen=True)
class SensorChannelOptions:
    """Gaussian noise (standard deviations, 0 = off) and latency of one sensor."""

    latency_s: float = field(default=0.0, metadata=rng(ge=0, le=1.0))
    noise_std: float = field(default=0.0, metadata=rng(ge=0))
    """Std of the primary quantity, in its SI unit (rad/s, m/s^2, rad, m)."""
    noise_std_secondary: float = field(default=0.0, metadata=rng(ge=0))
    """Std of the secondary quantities: IMU accelerations [m/s^2] besides yaw rate [rad/s];
    localisation heading [rad] and velocity [m/s] besides position [m]; radar lateral
    offset [m] and relative speed [m/s] besides range [m]."""


@dataclass(frozen=True)
class RadarOptions:
    range_m: float = field(default=200.0, metadata=rng(gt=0, le=204.75))
    half_fov_deg: float = field(default=30.0, metadata=rng(gt=0, le=90))
    max_objects: int = field(default=8, metadata=rng(ge=1, le=8))
    min_range_m: float = field(default=0.5, metadata=rng(ge=0))
    channel: SensorChannelOptions = field(default_factory=SensorChannelOptions)


@dataclass(frozen=True)
class SensorOptions:
    seed: int = 0
    imu_includes_gravity_tilt: bool = False
    """False: the IMU reports the gravity-free kinematic accelerations (u' - vr, v' + ur).
    True: what an accelerometer on the rolling/pitching body reads (adds g sin(roll/pitch))."""
    wheel_speed: SensorChannelOptions = field(default_factory=SensorChannelOptions)
    imu: SensorChannelOptions = field(default_factory=SensorChannelOptions)
    steering: SensorChannelOptions = field(default_factory=SensorChannelOptions)
    powertrain: SensorChannelOptions = field(default_factory=SensorChannelOptions)
    localisation: SensorChannelOptions = field(default_factory=SensorChannelOptions)
    radar: RadarOptions = field(default_factory=RadarOptions)

    @property
    def max_latency_s(self) -> float:
        return max(
            c.latency_s
            for c in (
                self.wheel_speed,
                self.imu,
                self.steering,
                self.powertrain,
                self.localisation,
                self.radar.channel,
            )
        )


@dataclass(frozen=True)
class Scenario:
    name: str
    map: str
    vehicle: str
    duration_s: float = field(metadata=rng(gt=0, le=3600))
    host: HostInit
    description: str = ""
    traffic: list[TrafficSpec] = field(default_factory=list)
    friction_override: float | None = field(default=None, metadata=rng(gt=0, le=1.5))
    sensors: SensorOptions = field(default_factory=SensorOptions)
    ecu: dict[str, Any] = field(default_factory=dict)
    checks: dict[str, Any] = field(default_factory=dict)
    faults: FaultsSection = field(default_factory=FaultsSection)
    source_dir: str = ""
    """Directory the relative paths are resolved against (set by :func:`load_scenario`)."""

    def validate(self) -> None:
        names = [t.name for t in self.traffic]
        if len(set(names)) != len(names):
            raise ConfigError("traffic names must be unique", field_path="traffic")

    @property
    def map_path(self) -> Path:
        return Path(self.source_dir) / self.map

    @property
    def vehicle_path(self) -> Path:
        return Path(self.source_dir) / self.vehicle


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file; map and vehicle paths resolve next to it."""
    p = Path(path)
    sc = load_dataclass(Scenario, p)
    if sc.source_dir:
        raise ConfigError(
            "source_dir is set by the loader, not in the file", source=p, field_path="source_dir"
        )
    import dataclasses

    sc = dataclasses.replace(sc, source_dir=str(p.resolve().parent))
    for attr in ("map_path", "vehicle_path"):
        target = getattr(sc, attr)
        try:
            found, why = target.is_file(), ""
        except OSError as exc:  # e.g. a name too long for the file system
            found, why = False, f" ({exc.strerror or exc})"
        if not found:
            shown = str(target) if len(str(target)) <= 200 else f"{str(target)[:200]}..."
            raise ConfigError(
                f"file not found: {shown}{why}",
                source=p,
                field_path=attr.removesuffix("_path"),
            )
    return sc


def check_against_map(sc: Scenario, road: Any, source: str | Path | None = None) -> None:
    """Raise :class:`ConfigError` (naming the scenario file and the field) unless the scenario
    fits its map (an :class:`ecu.calib.road.Road`): every lane it names exists, the host starts on
    the road (station within the map, offset between the road edges), every vehicle starts on
    the map and within a lane width of the road edges, and every station trigger lies on the
    map. A scenario that does not fit would start a run that cannot mean anything (the host
    off the map, traffic in a lane that is not there)."""
    lanes = road.lanes.count
    length = road.length_m
    edge = road.lanes.left_edge_offset_m

    def fail(msg: str, where: str) -> None:
        raise ConfigError(f"{msg} (map {road.name}: {lanes} lane(s), {length:g} m)", source=source,
                          field_path=where)  # fmt: skip

    def lane(value: int | None, where: str) -> None:
        if value is not None and not 0 <= value < lanes:
            fail(f"lane {value} is not on the map (lanes 0 to {lanes - 1})", where)

    def station(value: float | None, where: str) -> None:
        if value is not None and not 0.0 <= value <= length:
            fail(f"station {value:g} m is off the map (0 to {length:g} m)", where)

    def offset(value: float | None, where: str, limit: float) -> None:
        if value is not None and not -limit <= value <= limit:
            fail(f"offset {value:g} m is off the road (within {limit:g} m of its centre)", where)

    def trigger(t: Trigger, where: str) -> None:
        station(t.station_m, f"{where}.trigger.station_m")

    h = sc.host
    lane(h.lane, "host.lane")
    station(h.station_m, "host.station_m")
    offset(h.offset_m, "host.offset_m", edge)
    for i, t in enumerate(sc.traffic):
        where = f"traffic[{i}]"
        lane(t.lane, f"{where}.lane")
        station(t.station_m, f"{where}.station_m")
        if t.gap_m is not None:
            station(h.station_m + t.gap_m, f"{where}.gap_m")
        offset(t.offset_m, f"{where}.offset_m", edge + road.lanes.width_m)
        for j, ph in enumerate(t.speed_profile):
            trigger(ph.trigger, f"{where}.speed_profile[{j}]")
        for j, lc in enumerate(t.lane_changes):
            lane(lc.lane, f"{where}.lane_changes[{j}].lane")
            offset(lc.offset_m, f"{where}.lane_changes[{j}].offset_m", edge + road.lanes.width_m)
            trigger(lc.trigger, f"{where}.lane_changes[{j}]")
