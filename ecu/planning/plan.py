"""The plan: what the planning layer hands to the control layer.

A plan is an immutable trajectory along the road: stations, lateral offsets, world positions,
headings, curvatures and target speeds at the same points, stamped with the ECU time at which
its inputs were sampled. The control task picks up the newest valid plan each cycle and never
waits for one (DESIGN.md §4 "Rates").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


class PlanKind(IntEnum):
    """What the planner was asked for (the tactical manoeuvre the plan serves)."""

    LANE_KEEP = 0
    FOLLOW = 1
    LANE_CHANGE = 2
    LANE_KEEP_PASS = 3
    RETURN_BACK = 4
    STOP = 5


@dataclass(frozen=True)
class Plan:
    """A planned path and speed profile (paper §2.1-2.3), all arrays of equal length n.

    Attributes:
        stamp_s: ECU monotonic time [s] of the vehicle state the plan was computed from.
        kind: manoeuvre the plan serves.
        station_m: road station s of each point [m], strictly increasing.
        offset_m: lateral offset L from the road reference line [m], positive to the left.
        x_m, y_m: world position of each point [m].
        heading_rad: path heading at each point [rad].
        curvature_1pm: signed path curvature [1/m], positive turning left.
        speed_mps: target speed at each point [m/s].
        valid: False for a plan that must not be used (solver failure without fallback).
        solve_time_s: compute time the planner spent on it [s] (for the status frame).
        fallback: True when the path QP could not solve (or the corridor was closed) and the
            planner returned its defined fallback path.
        course_infeasible: see the attribute.
        speed_fallback: True when the speed plan is the flagged maximum-deceleration profile
            (the host was above even the emergency-braking envelope): a defined answer that the
            controller follows, counted for diagnostics but not a planner failure.
    """

    stamp_s: float
    kind: PlanKind
    station_m: np.ndarray
    offset_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    curvature_1pm: np.ndarray
    speed_mps: np.ndarray
    valid: bool = True
    solve_time_s: float = 0.0
    fallback: bool = False
    speed_fallback: bool = False
    target_lane: int = 0
    lead_gap_m: float = field(default=float("nan"))
    course_infeasible: bool = False
    """The road ahead could not be followed within the limits from the current speed with
    comfort braking: the speed plan brakes harder, inside the friction circle, along the
    planned path (issue #16: the ECU reports it, ``ADAS_Diag.CourseInfeasible``)."""

    def __post_init__(self) -> None:
        n = self.station_m.shape[0]
        for name in (
            "offset_m",
            "x_m",
            "y_m",
            "heading_rad",
            "curvature_1pm",
            "speed_mps",
        ):
            arr = getattr(self, name)
            if arr.shape != (n,):
                raise ValueError(f"Plan.{name} has shape {arr.shape}, expected ({n},)")
        if n < 2:
            raise ValueError("a plan needs at least two points")

    @property
    def arc_length_m(self) -> np.ndarray:
        """Cumulative arc length along the planned path from its first point [m]."""
        ds = np.hypot(np.diff(self.x_m), np.diff(self.y_m))
        return np.concatenate(([0.0], np.cumsum(ds)))
