"""Look-ahead beyond the planning window: the speed the course ahead allows (issue #16).

The speed plan (:mod:`ecu.planning.speed`) sees the path of its window only (150 m), shorter
than the braking distance from motorway speed at the comfort deceleration (30 m/s at 2 m/s^2:
225 m). :class:`CourseLookahead` holds, for the whole map, the speed cap of the course the
host will drive (the road centreline's curvature, and on a map course such as ISO 3888 the
optimised course path's, :meth:`ecu.planning.planner.Planner.course_path`): ``v^2 |kappa| <=
a_y,max``, ``v^3 |dkappa/ds| <= j_lat`` (:mod:`ecu.calib.limits`) and the speed limit, and
its backward envelope with the comfort deceleration,

    B(s) = min over s' >= s of ( v_cap(s')^2 + 2 d (s' - s) ),

so that the speed plan's last point is capped at ``sqrt(B(s_end))``: a plan never ends faster
than the road beyond it can be met from with comfort braking, and the car slows in time
(looking ahead the whole map, at least the braking distance). Pure numbers: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ecu.calib.planning_config import SpeedConfig
from ecu.planning.speed import curvature_rate_cap_b, jerk_base_m

__all__ = ["CourseLookahead"]


@dataclass(frozen=True)
class CourseLookahead:
    """Backward speed envelope of the course over the whole map (module docstring)."""

    station_m: np.ndarray
    envelope_b: np.ndarray
    """B(s) [m^2/s^2] at ``station_m``."""

    @classmethod
    def build(
        cls,
        station_m: np.ndarray,
        curvature_1pm: np.ndarray,
        speed_limit_mps: np.ndarray,
        *,
        lateral_accel_max_mps2: float,
        lateral_jerk_max_mps3: float | None,
        jerk_mask: np.ndarray,
        speed_config: SpeedConfig,
    ) -> CourseLookahead:
        """From the course's curvature along station (increasing, the arc length of the
        course taken as its station: the offsets are small against the radii); the lateral
        jerk where ``jerk_mask`` is set (on an optimised path: a road's own curvature steps
        are smoothed by the path QP, whose path the window's speed plan checks), from the
        curvature rate as :func:`ecu.planning.speed.curvature_rate_cap_b`; braking at the speed
        plan's comfort deceleration."""
        decel_mps2 = speed_config.decel_max_mps2
        s = np.asarray(station_m, dtype=float)
        k = np.asarray(curvature_1pm, dtype=float)
        if s.ndim != 1 or s.size < 2 or np.any(np.diff(s) <= 0) or k.shape != s.shape:
            raise ValueError("course look-ahead: stations must increase, one curvature each")
        if not (lateral_accel_max_mps2 > 0 and decel_mps2 > 0):
            raise ValueError("course look-ahead: limits must be > 0")
        with np.errstate(divide="ignore"):
            cap_b = np.where(
                np.abs(k) > 0, lateral_accel_max_mps2 / np.maximum(np.abs(k), 1e-300), np.inf
            )
        cap_b = np.minimum(cap_b, np.asarray(speed_limit_mps, dtype=float) ** 2)
        if lateral_jerk_max_mps3 is not None:
            base = jerk_base_m(cap_b, speed_config)
            cap_j = curvature_rate_cap_b(s, k, lateral_jerk_max_mps3, base)
            cap_b = np.where(jerk_mask, np.minimum(cap_b, cap_j), cap_b)
        # B(s_i) = min_{j >= i} cap_b[j] + 2 d (s_j - s_i): a reversed running minimum
        w = cap_b + 2.0 * decel_mps2 * s
        env = np.minimum.accumulate(w[::-1])[::-1] - 2.0 * decel_mps2 * s
        return cls(s, env)

    def end_speed_max_mps(self, station_m: float) -> float:
        """The fastest a plan may end at ``station_m`` (inf beyond the map: nothing known)."""
        if station_m > self.station_m[-1]:
            return math.inf
        b = float(np.interp(station_m, self.station_m, self.envelope_b))
        return math.sqrt(max(b, 0.0))
