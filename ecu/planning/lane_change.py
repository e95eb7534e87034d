"""Lane-change and return reference profiles (paper Table 1, sec. 4.2).

Table 1: D_LC = TTC × v_host; four anchor points (s_h, L_h), (s_h + 20, L_h),
(s_h + D_LC - 20, L_t), (s_h + D_LC, L_t), linearly interpolated into the reference Ld(s) of
the path QP, which then smooths it. Generalisations:

- the target offset L_t is the centre of the target lane (the paper writes -L_obst, which is
  the same thing for two lanes symmetric about the reference line and an obstacle centred in
  its lane);
- TTC = bumper-to-bumper gap / closing speed; with no closing speed (or no obstacle) the
  profile uses the longest distance;
- D_LC is clamped to [D_min, max_distance_m], D_min = max(min_distance_m,
  2 · anchor + v_host · min_duration_s): the ramp between the inner anchors lasts at least
  ``min_duration_s`` (a 3 s lane change at 20 m/s keeps the lateral acceleration of the ramp
  well under 1 m/s² after the QP smooths it), and a too-close obstacle cannot make it abrupt;
- returning back (phase 3) has no obstacle ahead to take a TTC from: D_RB = v_host ·
  ``return_duration_s``, same clamps.

The profile is fixed when the manoeuvre starts (a tactical event) and carried in every
planning request of that manoeuvre, so replanning every 100 ms follows the same anchors
instead of pushing the ramp ahead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ecu.calib.planning_config import LaneChangeConfig
from ecu.calib.road import Lanes

__all__ = [
    "LaneChangeProfile",
    "lane_change_distance_m",
    "plan_lane_change",
    "plan_return",
]


@dataclass(frozen=True)
class LaneChangeProfile:
    """Anchored lateral reference of one lane change (Table 1, steps 1-2)."""

    start_station_m: float
    start_offset_m: float
    target_offset_m: float
    distance_m: float
    anchor_distance_m: float
    start_lane: int
    target_lane: int

    def __post_init__(self) -> None:
        for name in ("start_station_m", "start_offset_m", "target_offset_m", "distance_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"LaneChangeProfile.{name} must be finite")
        if not self.distance_m > 2.0 * self.anchor_distance_m:
            raise ValueError("lane-change distance must exceed twice the anchor distance")

    @property
    def end_station_m(self) -> float:
        return self.start_station_m + self.distance_m

    def anchors(self) -> tuple[np.ndarray, np.ndarray]:
        """The four anchor points (stations, offsets) of Table 1."""
        s0, d, a = self.start_station_m, self.distance_m, self.anchor_distance_m
        s = np.array([s0, s0 + a, s0 + d - a, s0 + d])
        L = np.array(
            [self.start_offset_m, self.start_offset_m, self.target_offset_m, self.target_offset_m]
        )
        return s, L

    def reference_offset_m(self, station_m: Any) -> np.ndarray:
        """Ld(s) by linear interpolation of the anchors, held constant outside them."""
        s, L = self.anchors()
        return np.interp(np.asarray(station_m, dtype=float), s, L)

    @property
    def lanes(self) -> tuple[int, int]:
        """Lane span the manoeuvre uses (for the path corridor)."""
        return min(self.start_lane, self.target_lane), max(self.start_lane, self.target_lane)


def _clamp_distance(d: float, host_speed_mps: float, config: LaneChangeConfig) -> float:
    d_min = max(
        config.min_distance_m,
        2.0 * config.anchor_distance_m + max(host_speed_mps, 0.0) * config.min_duration_s,
    )
    d_max = max(config.max_distance_m, d_min)
    return float(min(max(d, d_min), d_max))


def lane_change_distance_m(
    gap_m: float, host_speed_mps: float, obstacle_speed_mps: float, config: LaneChangeConfig
) -> float:
    """D_LC = TTC × v_host (Table 1, step 1), clamped as described in the module docstring."""
    for name, v in (
        ("gap", gap_m),
        ("host speed", host_speed_mps),
        ("obstacle speed", obstacle_speed_mps),
    ):
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v!r}")
    closing = host_speed_mps - obstacle_speed_mps
    if closing <= 0.1 or gap_m <= 0.0:
        d = config.max_distance_m if gap_m > 0.0 else 0.0
    else:
        d = gap_m / closing * host_speed_mps
    return _clamp_distance(d, host_speed_mps, config)


def plan_lane_change(
    lanes: Lanes,
    *,
    host_station_m: float,
    host_offset_m: float,
    host_speed_mps: float,
    target_lane: int,
    config: LaneChangeConfig,
    gap_m: float = math.inf,
    obstacle_speed_mps: float = 0.0,
) -> LaneChangeProfile:
    """Profile of a lane change to ``target_lane`` starting at the host's pose now."""
    target = lanes.lane_centre_offset_m(target_lane)
    if math.isfinite(gap_m):
        d = lane_change_distance_m(gap_m, host_speed_mps, obstacle_speed_mps, config)
    else:
        d = _clamp_distance(config.max_distance_m, host_speed_mps, config)
    return LaneChangeProfile(
        start_station_m=float(host_station_m),
        start_offset_m=float(host_offset_m),
        target_offset_m=float(target),
        distance_m=d,
        anchor_distance_m=config.anchor_distance_m,
        start_lane=int(lanes.lane_of_offset(host_offset_m)),
        target_lane=int(target_lane),
    )


def plan_return(
    lanes: Lanes,
    *,
    host_station_m: float,
    host_offset_m: float,
    host_speed_mps: float,
    original_lane: int,
    config: LaneChangeConfig,
) -> LaneChangeProfile:
    """Profile of the return manoeuvre (overtaking phase 3): D_RB = v_host · return_duration_s."""
    d = _clamp_distance(max(host_speed_mps, 0.0) * config.return_duration_s, host_speed_mps, config)
    return LaneChangeProfile(
        start_station_m=float(host_station_m),
        start_offset_m=float(host_offset_m),
        target_offset_m=float(lanes.lane_centre_offset_m(original_lane)),
        distance_m=d,
        anchor_distance_m=config.anchor_distance_m,
        start_lane=int(lanes.lane_of_offset(host_offset_m)),
        target_lane=int(original_lane),
    )
