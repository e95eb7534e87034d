"""The world around the host: the shared road map, the host's road coordinates, friction under
each axle, collisions (oriented boxes, separating-axis test, with the contact normal and the
closing speed across it) and road-boundary departure.

The road is :class:`ecu.calib.road.Road` (the same map file the ECU loads); nothing here
re-implements
it. Road queries are the costly part of a 1 kHz step, so the host is projected onto the road
(``to_road`` with the previous station as hint) every ``refresh_steps`` steps and its station
extrapolated in between; friction and the departure test use that refresh. Collision
candidates are pre-selected by station distance; the exact box test runs only near a vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = [
    "Contact",
    "HostRoadState",
    "box_contact",
    "box_corners",
    "boxes_overlap",
    "corners_off_road",
]


def box_corners(
    x_m: float, y_m: float, heading_rad: float, length_m: float, width_m: float
) -> list[tuple[float, float]]:
    """Corners of an oriented rectangle centred at (x, y): FL, FR, RR, RL."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    hl, hw = 0.5 * length_m, 0.5 * width_m
    return [
        (x_m + lx * c - ly * s, y_m + lx * s + ly * c)
        for lx, ly in ((hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw))
    ]


def boxes_overlap(
    a: Sequence[tuple[float, float]],
    a_heading: float,
    b: Sequence[tuple[float, float]],
    b_heading: float,
) -> bool:
    """Separating-axis test of two rectangles given by their corners and headings.

    The candidate axes are the two edge normals of each rectangle; the boxes overlap (touching
    counts) unless their projections on one axis are disjoint.
    """
    for hd in (a_heading, b_heading):
        for ax, ay in ((math.cos(hd), math.sin(hd)), (-math.sin(hd), math.cos(hd))):
            pa = [px * ax + py * ay for px, py in a]
            pb = [px * ax + py * ay for px, py in b]
            if max(pa) < min(pb) or max(pb) < min(pa):
                return False
    return True


@dataclass(frozen=True, slots=True)
class Contact:
    """Two overlapping boxes: the unit contact normal (world frame, from the first box towards
    the second), the penetration depth along it and the closing speed across it (the relative
    velocity of the first body minus the second's, projected on the normal; > 0 approaching)."""

    normal_x: float
    normal_y: float
    depth_m: float
    closing_speed_mps: float


def box_contact(
    a: Sequence[tuple[float, float]],
    a_heading: float,
    b: Sequence[tuple[float, float]],
    b_heading: float,
    rel_vx_mps: float,
    rel_vy_mps: float,
) -> Contact | None:
    """Separating-axis test with the contact of two rectangles (None if they are disjoint).

    ``rel_v`` is the velocity of body ``a`` minus that of ``b`` (world frame). On each of the
    four edge normals the overlap depth d and the closing speed c (``rel_v`` on the normal
    pointing from ``a``'s interval towards ``b``'s) are taken; the contact normal is the face
    crossed most recently, the axis with the least d / c among the closing ones (a swept
    separating-axis test: at the first contact d <= c * step there, while the other axes
    overlap by a body's length or width). With nothing closing (boxes placed overlapping) it
    is the axis of least depth.
    """
    best: tuple[float, float, float, float, float] | None = None  # key, nx, ny, d, c
    for hd in (a_heading, b_heading):
        for ax, ay in ((math.cos(hd), math.sin(hd)), (-math.sin(hd), math.cos(hd))):
            pa = [px * ax + py * ay for px, py in a]
            pb = [px * ax + py * ay for px, py in b]
            lo_a, hi_a, lo_b, hi_b = min(pa), max(pa), min(pb), max(pb)
            if hi_a < lo_b or hi_b < lo_a:
                return None
            d = min(hi_a, hi_b) - max(lo_a, lo_b)
            if lo_a + hi_a > lo_b + hi_b:  # a lies on the high side: normal a -> b is -axis
                ax, ay = -ax, -ay
            c = rel_vx_mps * ax + rel_vy_mps * ay
            # closing axes first (key d / c), then by depth alone
            key = d / c if c > 1e-9 else math.inf
            if best is None or (key, d) < (best[0], best[3]):
                best = (key, ax, ay, d, c)
    assert best is not None
    _, nx, ny, d, c = best
    return Contact(nx, ny, d, c)


def corners_off_road(road: Any, corners: Sequence[tuple[float, float]], s_hint: float) -> bool:
    """True if any corner lies beyond the road's left or right edge (offset outside)."""
    left = road.left_edge_offset_m
    right = road.right_edge_offset_m
    for x, y in corners:
        _, L = road.to_road(x, y, s_hint)
        if L > left or L < right:
            return True
    return False


class HostRoadState:
    """Host station/offset tracking with periodic exact projection."""

    def __init__(self, road: Any, x_m: float, y_m: float, s_guess: float | None = None) -> None:
        self.road = road
        self.station_m, self.offset_m = road.to_road(x_m, y_m, s_guess)
        self.road_heading_rad = road.heading(self.station_m)
        self.road_curvature_1pm = road.curvature(self.station_m)

    def project(self, x_m: float, y_m: float) -> None:
        """Exact projection with the current station as hint."""
        road = self.road
        self.station_m, self.offset_m = road.to_road(x_m, y_m, self.station_m)
        self.road_heading_rad = road.heading(self.station_m)
        self.road_curvature_1pm = road.curvature(self.station_m)

    def extrapolate(self, dt: float, u_mps: float, v_mps: float, psi_rad: float) -> None:
        """Advance the station with the along-road speed (between exact projections)."""
        d = psi_rad - self.road_heading_rad
        den = 1.0 - self.road_curvature_1pm * self.offset_m
        if den < 0.1:
            den = 0.1
        c, s = math.cos(d), math.sin(d)
        self.station_m += dt * (u_mps * c - v_mps * s) / den
        self.offset_m += dt * (u_mps * s + v_mps * c)
