"""Schema of the ECU process calibration (``ecu/calib/data/ecu/ecu.yaml``): loop, supervision,
input plausibility, tactical thresholds, the assumed footprint of radar objects, safe-stop and
degraded-mode behaviour, and the files of the control and planning calibrations.

Every calibration field is required: the shipped YAML is the only source of the values (a key
missing from a file is the loader's one-line error naming the file and the field). The only
fields that may be left out are those whose ``None`` has a meaning documented here.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

from ecu.calib.bundled import default_ecu_config_file
from ecu.calib.loader import ConfigError, load_dataclass, rng

Reaction = Literal["degrade", "soft_disable", "immediate_disable", "monitor"]
"""What an invalid consumed message raises (ecu.safety.supervision)."""


@dataclass(frozen=True)
class LoopParams:
    cycle_time_s: float = field(metadata=rng(gt=0, le=0.1))
    compute_budget_s: float = field(metadata=rng(gt=0))
    """Work that ends later than this after the cycle start sends the last safe command."""
    actuation_latency_s: float = field(metadata=rng(ge=0, le=0.2))
    """Realtime: the time from a measurement to its command taking effect, predicted over by
    the MPC (delay compensation); lockstep has no latency by its protocol."""
    tx_phase_s: float = field(metadata=rng(ge=0))
    """Realtime: the frames of a cycle are sent this long after its start (earlier work waits,
    later work sends at once), so that the command period does not vary with the compute
    time; 0 = as soon as computed. Adds this much latency to the commands."""
    planning_period_s: float = field(metadata=rng(gt=0))
    gc_in_slack: bool
    cpus: list[int] = field(metadata=rng(ge=0))
    """CPU affinity of the process; empty = not pinned."""
    lock_memory: bool
    lockstep_sync_timeout_s: float = field(metadata=rng(gt=0))
    sched_fifo_priority: int | None = field(default=None, metadata=rng(ge=1, le=99))
    """SCHED_FIFO priority where permitted; None = the default scheduler."""
    stall_trace_s: float | None = field(default=None, metadata=rng(gt=0))
    """Realtime diagnostics: a cycle still running this long after its start dumps the Python
    stacks of all threads to stderr (``faulthandler``, from a watchdog thread that needs no
    GIL); None = off."""

    def validate(self) -> None:
        if self.compute_budget_s > self.cycle_time_s:
            raise ValueError("compute_budget_s must not exceed cycle_time_s")
        if self.tx_phase_s > self.compute_budget_s:
            raise ValueError("tx_phase_s must not exceed compute_budget_s")


@dataclass(frozen=True)
class SupervisionParams:
    """Input supervision and controller state machine (ecu.safety.supervision)."""

    timeout_factor: float = field(metadata=rng(gt=1))
    errors_to_invalid: int = field(metadata=rng(ge=1))
    error_window_s: float = field(metadata=rng(gt=0))
    good_frames_to_recover: int = field(metadata=rng(ge=1))
    engage_after_valid_s: float = field(metadata=rng(ge=0))
    resume_after_s: float = field(metadata=rng(ge=0))
    qp_fallback_cycles_to_soft_disable: int = field(metadata=rng(ge=1))
    deadline_misses_to_soft_disable: int = field(metadata=rng(ge=1))
    planner_failures_to_soft_disable: int = field(metadata=rng(ge=1))
    messages: dict[str, Reaction]
    """The reaction to each consumed message becoming invalid."""


@dataclass(frozen=True)
class PlausibilityParams:
    """Plausibility of received values beyond E2E and DBC range (ecu.safety.plausibility)."""

    station_margin_m: float = field(metadata=rng(ge=0, le=1000))
    """How far beyond either end of the map (on its straight extensions) a pose is on it."""
    lateral_margin_m: float = field(metadata=rng(ge=0, le=50))
    """How far beyond the outer road edges a pose is on the map."""
    projection_tolerance_m: float = field(metadata=rng(gt=0, le=10))
    """Largest distance between a position and its projection's world point."""
    accel_max_mps2: float = field(metadata=rng(gt=0, le=100))
    """Largest acceleration of the host between two poses (beyond the friction limit)."""
    position_tolerance_m: float = field(metadata=rng(ge=0, le=100))
    """Localisation noise and jitter allowed on top of the reachable distance."""
    batch_s: float = field(metadata=rng(ge=0, le=1))
    """Reception-time uncertainty: the frames drained in one cycle share its time."""


@dataclass(frozen=True)
class TacticalParams:
    """Thresholds of the driving-mode state machine, paper §4.1-4.2 (ecu.tactical)."""

    free_headway_s: float = field(metadata=rng(gt=0))
    lane_change_headway_s: float = field(metadata=rng(gt=0))
    follow_headway_s: float = field(metadata=rng(gt=0))
    prepare_headway_s: float = field(metadata=rng(gt=0))
    headway_hysteresis_s: float = field(metadata=rng(ge=0))
    pass_distance_m: float = field(metadata=rng(ge=0))
    overtake_speed_margin_mps: float = field(metadata=rng(ge=0))
    adjacent_gap_front_m: float = field(metadata=rng(ge=0))
    adjacent_gap_rear_m: float = field(metadata=rng(ge=0))
    lane_change_duration_s: float = field(metadata=rng(gt=0))
    in_lane_tolerance_m: float = field(metadata=rng(gt=0))
    min_dwell_s: float = field(metadata=rng(ge=0))
    radar_range_m: float = field(metadata=rng(gt=0))
    headway_speed_floor_mps: float = field(metadata=rng(gt=0))
    """Headway is gap / max(v_host, this): a slow host close behind a stopped car is
    following, not free (the plain gap / v grows without bound as v -> 0)."""
    overtaking_enabled: bool

    def validate(self) -> None:
        if not self.follow_headway_s < self.lane_change_headway_s < self.free_headway_s:
            raise ValueError(
                "need follow_headway_s < lane_change_headway_s < free_headway_s "
                f"(got {self.follow_headway_s}, {self.lane_change_headway_s}, "
                f"{self.free_headway_s})"
            )
        if self.prepare_headway_s <= self.lane_change_headway_s:
            raise ValueError("prepare_headway_s must exceed lane_change_headway_s")


@dataclass(frozen=True)
class ObjectParams:
    """The footprint the ECU assumes for a radar-tracked object (the radar reports the range
    to its rear and no size): used to place its centre, by the tactical gaps and as the
    planner's obstacle box."""

    length_m: float = field(metadata=rng(gt=0, le=25))
    width_m: float = field(metadata=rng(gt=0, le=5))


@dataclass(frozen=True)
class SensorCoverage:
    """Where a sensor sees an object (the tracker's blind-zone test): the centre of the
    object's near face within [min_range_m, range_m] ahead of the host's front bumper and
    within the half field of view."""

    sensor_id: int = field(metadata=rng(ge=0, le=15))
    min_range_m: float = field(metadata=rng(ge=0, le=10))
    range_m: float = field(metadata=rng(gt=0, le=300))
    half_fov_deg: float = field(metadata=rng(gt=0, le=90))


@dataclass(frozen=True)
class TrackerParams:
    """Object tracking in road coordinates (ecu.perception.tracker)."""

    sensors: list[SensorCoverage]
    gate_station_m: float = field(metadata=rng(gt=0, le=50))
    gate_station_per_speed_s: float = field(metadata=rng(ge=0, le=5))
    """The station gate widens by this times the speed difference (a wrong speed estimate)."""
    gate_offset_m: float = field(metadata=rng(gt=0, le=5))
    confirm_hits: int = field(metadata=rng(ge=1, le=10))
    """Associated scans before a track is reported."""
    coast_max_s: float = field(metadata=rng(ge=0, le=5))
    """A confirmed track unseen where a sensor should see it is kept this long (dropouts)."""
    tentative_coast_max_s: float = field(metadata=rng(ge=0, le=5))
    blind_zone_gap_m: float = field(metadata=rng(ge=0, le=20))
    """Blind zone: from ``blind_zone_rear_m`` behind to this far ahead of the front bumper."""
    blind_zone_rear_m: float = field(metadata=rng(ge=0, le=5))
    blind_zone_lateral_margin_m: float = field(metadata=rng(ge=0, le=2))
    alpha_station: float = field(metadata=rng(gt=0, le=1))
    alpha_speed: float = field(metadata=rng(gt=0, le=1))
    beta_accel: float = field(metadata=rng(ge=0, le=1))
    alpha_offset: float = field(metadata=rng(gt=0, le=1))
    beta_lateral: float = field(metadata=rng(ge=0, le=1))
    accel_abs_max_mps2: float = field(metadata=rng(gt=0, le=20))
    lateral_speed_abs_max_mps: float = field(metadata=rng(gt=0, le=10))

    def validate(self) -> None:
        if not self.sensors:
            raise ValueError("sensors: at least one sensor")
        if len({s.sensor_id for s in self.sensors}) != len(self.sensors):
            raise ValueError("sensors: sensor_id must be unique")


@dataclass(frozen=True)
class CollisionMitigationParams:
    """FCW and AEB (ecu.safety.collision_mitigation; UN R152, ISO 22839, Euro NCAP AEB C2C)."""

    enabled: bool
    path_margin_m: float = field(metadata=rng(ge=0, le=1))
    """An object is in the predicted path when its box overlaps the host's swept box, widened
    by this on each side, at the predicted time of reaching it."""
    path_lateral_accel_mps2: float = field(metadata=rng(gt=0, le=12))
    """The planned path counts only as far as the host reaches sideways at this acceleration
    by the time it meets the object (a plan is not an evasion that happens)."""
    lateral_prediction_max_s: float = field(metadata=rng(ge=0, le=10))
    """The object's lateral motion is extrapolated at most this far."""
    horizon_s: float = field(metadata=rng(gt=0, le=10))
    """Only objects reached within this time (TTC) are threats."""
    min_closing_speed_mps: float = field(metadata=rng(ge=0, le=5))
    stop_margin_m: float = field(metadata=rng(ge=0, le=5))
    """The required deceleration stops the host this far behind the object."""
    reaction_time_s: float = field(metadata=rng(ge=0, le=1))
    """Request to full pressure (the brakes' build-up): travelled before braking acts."""
    fcw_ttc_s: float = field(metadata=rng(gt=0, le=5))
    fcw_decel_mps2: float = field(metadata=rng(gt=0, le=10))
    fcw_min_s: float = field(metadata=rng(ge=0, le=5))
    """A warning, once given, lasts at least this long."""
    partial_decel_trigger_mps2: float = field(metadata=rng(gt=0, le=10))
    partial_decel_mps2: float = field(metadata=rng(gt=0, le=10))
    full_decel_trigger_mps2: float = field(metadata=rng(gt=0, le=10))
    full_ttc_s: float = field(metadata=rng(ge=0, le=5))
    full_decel_max_mps2: float = field(metadata=rng(gt=0, le=12))
    friction_use: float = field(metadata=rng(gt=0, le=1))
    """Full braking asks this fraction of the road's mu * g (ABS does the rest)."""
    decel_gain: float = field(metadata=rng(ge=1, le=3))
    """Partial braking asks max(partial_decel, gain * required deceleration)."""
    jerk_mps3: float = field(metadata=rng(gt=0, le=500))
    """Rate of the deceleration request while braking builds up."""
    release_jerk_mps3: float = field(metadata=rng(gt=0, le=500))
    release_closing_speed_mps: float = field(metadata=rng(ge=0, le=5))
    release_decel_mps2: float = field(metadata=rng(ge=0, le=10))
    release_confirm_s: float = field(metadata=rng(ge=0, le=5))
    standstill_speed_mps: float = field(metadata=rng(gt=0, le=2))
    hold_decel_mps2: float = field(metadata=rng(gt=0, le=5))
    hold_min_s: float = field(metadata=rng(ge=0, le=30))
    hold_release_gap_m: float = field(metadata=rng(ge=0, le=50))
    """At standstill the hold ends when no in-path object is closer than this (or the one
    ahead drives away at ``hold_release_speed_mps``), after ``hold_min_s``."""
    hold_release_speed_mps: float = field(metadata=rng(gt=0, le=10))
    brake_rate_nmps: float = field(metadata=rng(gt=0, le=1e6))
    """The output monitor's wheel-torque rate while AEB brakes (its comfort rate would hold
    full braking back)."""

    def validate(self) -> None:
        if not self.partial_decel_trigger_mps2 <= self.full_decel_trigger_mps2:
            raise ValueError("need partial_decel_trigger_mps2 <= full_decel_trigger_mps2")
        if not self.partial_decel_mps2 <= self.full_decel_max_mps2:
            raise ValueError("need partial_decel_mps2 <= full_decel_max_mps2")


@dataclass(frozen=True)
class SafeStopParams:
    decel_mps2: float = field(metadata=rng(gt=0, le=6))
    jerk_mps3: float = field(metadata=rng(gt=0))


@dataclass(frozen=True)
class StandstillParams:
    engage_speed_mps: float = field(metadata=rng(gt=0))
    """Below this speed behind a stopped lead (or in a safe stop) the ECU brakes to a hold."""
    lead_stopped_speed_mps: float = field(metadata=rng(ge=0))
    hold_brake_torque_nm: float = field(metadata=rng(gt=0))


@dataclass(frozen=True)
class DegradedParams:
    speed_factor: float = field(metadata=rng(gt=0, le=1))
    """Cautious speed: the desired speed is multiplied by this in DEGRADED."""


@dataclass(frozen=True)
class SecOcParams:
    """SecOC verification of secured frames (docs/secoc.md)."""

    window_steps: int = field(metadata=rng(ge=0, le=255))
    """How many 20 ms steps old a secured command's freshness value may be (its step behind
    the receiver's newest authenticated SIM_Sync step); the 8-bit StepEcho rebuilds at most
    255."""


@dataclass(frozen=True)
class DrivingParams:
    desired_speed_mps: float = field(metadata=rng(gt=0, le=60))
    """Maximum speed of the run (scenario limit, paper: 25 m/s in Tests 3-4)."""
    lateral_accel_max_mps2: float = field(metadata=rng(gt=0, le=12))
    """Lateral acceleration the speed planner allows (paper: 0.5 g)."""
    planner_lateral_margin: float = field(metadata=rng(gt=0.5, le=1))
    """The speed planner plans to this fraction of ``lateral_accel_max_mps2``: replanning
    every 100 ms must not find the host above its own envelope in a bend (an infeasible start
    is flagged as a planner fallback)."""
    planner_lateral_jerk_margin: float = field(metadata=rng(gt=0.2, le=1))
    """The speed planner keeps the path's lateral jerk (``v^3 |dkappa/ds|``) to this fraction
    of the output monitor's ISO 11270 limit: the MPC's steering corrections need the rest
    (issue #16, :mod:`ecu.calib.limits`)."""
    monitor_lateral_margin: float = field(metadata=rng(ge=1, le=3))
    """The output monitor's lateral-acceleration envelope is at least this times the planned
    limit (it must never clip a plan the planner considers feasible)."""


@dataclass(frozen=True)
class EcuConfig:
    control_config: str
    """The control calibration file, relative to this file."""
    planning_config: str
    """The planning calibration file, relative to this file."""
    loop: LoopParams
    supervision: SupervisionParams
    plausibility: PlausibilityParams
    tactical: TacticalParams
    objects: ObjectParams
    tracking: TrackerParams
    collision_mitigation: CollisionMitigationParams
    safe_stop: SafeStopParams
    degraded: DegradedParams
    standstill: StandstillParams
    driving: DrivingParams
    secoc: SecOcParams
    spoofed_frames_to_fault: int = field(metadata=rng(ge=1))
    source_dir: str = ""
    """Not a calibration key: the folder the file was read from (set by
    :func:`load_ecu_config`; '' = the working directory)."""

    def path(self, name: str) -> Path:
        return Path(self.source_dir) / name


DEFAULT_ECU_CONFIG = default_ecu_config_file()
"""The shipped ECU calibration (``ecu/calib/data/ecu/ecu.yaml``, package data)."""


def load_ecu_config(path: str | Path = DEFAULT_ECU_CONFIG) -> EcuConfig:
    """Load and validate an ECU calibration file (default: the shipped one)."""
    cfg = load_dataclass(EcuConfig, path)
    if cfg.source_dir:
        raise ConfigError(
            "set by the loader, not in the file", source=path, field_path="source_dir"
        )
    return replace(cfg, source_dir=str(Path(path).resolve().parent))
