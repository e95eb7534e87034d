"""Schema of the planning-layer calibration (``ecu/calib/data/ecu/planning.yaml``).

Loaded through the shared mechanism of :mod:`ecu.calib.loader` (frozen dataclasses, ranges in the
field metadata, errors naming the file and the dotted field). Units are SI; the meaning of
every weight is documented in the YAML file and at the equation it scales.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from ecu.calib.loader import ConfigError, load_dataclass, rng
from ecu.calib.osqp_settings import OsqpSettings

__all__ = [
    "LaneChangeConfig",
    "OsqpSettings",
    "PathConfig",
    "PathWeights",
    "PlanningConfig",
    "SchedulingConfig",
    "SpeedConfig",
    "SpeedWeights",
    "load_planning_config",
]


@dataclass(frozen=True)
class PathWeights:
    """λ1..λ4 of eq. 19 (each term is a Riemann sum over the grid, see path_planner)."""

    lane_keeping: float = field(metadata=rng(ge=0, doc="λ1, B² (eq. 5) [1/m³]"))
    length: float = field(metadata=rng(ge=0, doc="λ2, S² (eq. 7-9) [1/m]"))
    curvature: float = field(metadata=rng(ge=0, doc="λ3, K² (eq. 12-16) [m]"))
    heading: float = field(metadata=rng(ge=0, doc="λ4, P² (eq. 17-18) [1/m]"))
    peak_curvature: float = field(metadata=rng(ge=0, doc="λ5 (extension): horizon · max κ² [m]"))


@dataclass(frozen=True)
class PathConfig:
    n_intervals: int = field(metadata=rng(ge=4, le=2000))
    horizon_m: float = field(metadata=rng(gt=5, le=2000))
    weights: PathWeights
    edge_margin_m: float = field(
        metadata=rng(ge=0, le=2, doc="kept from lane/road edges beyond half width")
    )
    obstacle_lateral_margin_m: float = field(metadata=rng(ge=0, le=5))
    corridor_violation_weight: float = field(
        metadata=rng(
            gt=0,
            doc="exact L1 penalty of the soft corridor [1/m^2]: cost per m of violation per m "
            "of road",
        )
    )
    corridor_violation_quadratic_weight: float = field(
        metadata=rng(ge=0, doc="quadratic term of the corridor slack [1/m^3]")
    )
    hard_edge_margin_m: float = field(
        metadata=rng(ge=0, le=2, doc="hard bound: kept from the road edges")
    )
    hard_obstacle_margin_m: float = field(
        metadata=rng(ge=0, le=5, doc="hard bound: kept from obstacle sides")
    )
    obstacle_longitudinal_margin_m: float = field(metadata=rng(ge=0, le=100))
    reentry_distance_m: float = field(
        metadata=rng(gt=0, doc="bounds widen to the start offset over this")
    )
    reentry_time_s: float = field(
        metadata=rng(ge=0, doc="... or over v_host times this, if longer")
    )
    reentry_curvature_1pm: float = field(
        metadata=rng(gt=0, doc="turn-back curvature for the heading excursion")
    )
    reentry_max_excursion_m: float = field(metadata=rng(ge=0))
    """Cap of that widening for a host heading out: more let plans drift further out at bend
    exits, replan after replan (positive feedback)."""
    pin_heading: bool
    pin_terminal_heading: bool
    stitch_curvature: bool
    stitch_max_offset_m: float = field(
        metadata=rng(ge=0, doc="stitch only if the host is this close to the plan")
    )
    terminal_fraction: float = field(
        metadata=rng(ge=0, le=1, doc="last share of the horizon with raised λ1")
    )
    terminal_weight_factor: float = field(
        metadata=rng(ge=1, doc="λ1 multiplier reached at the horizon end")
    )
    osqp: OsqpSettings
    lane_change_weights: PathWeights | None = None
    """Weights while changing lanes / returning; None = ``weights`` (may be left out)."""

    def validate(self) -> None:
        if self.hard_edge_margin_m > self.edge_margin_m:
            raise ConfigError("must be <= edge_margin_m", field_path="hard_edge_margin_m")
        if self.hard_obstacle_margin_m > self.obstacle_lateral_margin_m:
            raise ConfigError(
                "must be <= obstacle_lateral_margin_m", field_path="hard_obstacle_margin_m"
            )


@dataclass(frozen=True)
class SpeedWeights:
    """ε1, ε2 of eq. 24, scaling the integrals ∫(v - v_max)² ds and ∫ jerk² dt."""

    speed_tracking: float = field(metadata=rng(ge=0))
    jerk: float = field(metadata=rng(ge=0))


@dataclass(frozen=True)
class SpeedConfig:
    accel_max_mps2: float = field(metadata=rng(gt=0, le=10))
    decel_max_mps2: float = field(metadata=rng(gt=0, le=10, doc="comfort braking, positive"))
    emergency_decel_mps2: float = field(metadata=rng(gt=0, le=12))
    lateral_accel_max_mps2: float = field(metadata=rng(gt=0, le=12))
    friction_usage: float = field(metadata=rng(gt=0, le=1))
    speed_min_mps: float = field(metadata=rng(ge=0))
    reference_speed_mps: float = field(
        metadata=rng(gt=0, doc="linearisation speed of the cost weights")
    )
    weights: SpeedWeights
    obstacle_standoff_m: float = field(metadata=rng(ge=0))
    stitch_max_speed_error_mps: float = field(
        metadata=rng(ge=0, doc="continue the previous plan's acceleration if closer")
    )
    lateral_jerk_window_s: float = field(
        metadata=rng(gt=0, le=5, doc="the path's curvature rate is taken over this time")
    )
    lateral_jerk_base_speed_mps: float = field(
        metadata=rng(gt=0, le=30, doc="... at the host speed, at least this one")
    )
    osqp: OsqpSettings

    def validate(self) -> None:
        if self.emergency_decel_mps2 < self.decel_max_mps2:
            raise ConfigError("must be >= decel_max_mps2", field_path="emergency_decel_mps2")


@dataclass(frozen=True)
class LaneChangeConfig:
    """Table 1 lane-change profile: D_LC = TTC · v_host, clamped."""

    anchor_distance_m: float = field(metadata=rng(ge=0))
    min_distance_m: float = field(metadata=rng(gt=0))
    max_distance_m: float = field(metadata=rng(gt=0))
    min_duration_s: float = field(
        metadata=rng(gt=0, doc="the ramp between the anchors lasts at least this")
    )
    return_duration_s: float = field(
        metadata=rng(gt=0, doc="D_RB = v_host · this (no TTC when returning)")
    )

    def validate(self) -> None:
        if self.max_distance_m < self.min_distance_m:
            raise ConfigError("must be >= min_distance_m", field_path="max_distance_m")
        if self.min_distance_m <= 2 * self.anchor_distance_m:
            raise ConfigError(
                "must exceed twice anchor_distance_m (room for the ramp)",
                field_path="min_distance_m",
            )


@dataclass(frozen=True)
class SchedulingConfig:
    period_s: float = field(metadata=rng(gt=0, le=5))
    worker: Literal["process", "thread", "inline"]
    start_timeout_s: float = field(metadata=rng(gt=0))
    worker_nice: int = field(metadata=rng(ge=0, le=19))
    """The worker process's niceness above the control task's: planning must yield the CPU
    to the 20 ms loop (a plan may take 10-20 ms; the loop's budget is 18 ms)."""


@dataclass(frozen=True)
class PlanningConfig:
    path: PathConfig
    speed: SpeedConfig
    lane_change: LaneChangeConfig
    scheduling: SchedulingConfig


def load_planning_config(path: str | Path) -> PlanningConfig:
    """Load and validate ``ecu/calib/data/ecu/planning.yaml`` (top-level key ``planning``)."""
    return load_dataclass(PlanningConfig, path, key="planning")
