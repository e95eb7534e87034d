"""Plausibility of received values beyond their E2E protection and DBC range (DESIGN.md §9).

E2E stops corruption, not wrong content: a frame whose CRC and alive counter are right and
whose every signal lies in its DBC range can still carry a value the ECU must not use. Such a
frame is rejected like a corrupted one (the supervisor counts it against the message, which
becomes invalid after ``errors_to_invalid`` rejections; its values are never used) with a
specific fault code. Checked here:

``LOC_Pose`` (:class:`PoseCheck`), fault ``LOC_IMPLAUSIBLE``:

* on the map: the position's projection onto the centreline is a true foot point (within
  ``projection_tolerance_m`` of the point), its station lies within the map extended by
  ``station_margin_m`` at both ends (the map's straight end extensions) and its offset within
  the outer road edges widened by ``lateral_margin_m``;
* reachable from the previous accepted pose: the step is at most
  ``(v + a_max dt') dt' + position_tolerance_m``, with ``dt'`` the time since that pose plus
  ``batch_s`` (frames drained in one cycle share its time stamp), ``v`` the newest accepted
  ``LOC_Motion`` speed (the largest speed the DBC can carry before there is one) and ``a_max``
  a friction-limit acceleration. The bound grows with the time since the last accepted pose,
  so a real jump (localisation re-converging after an outage) is accepted after a while; the
  message is invalid meanwhile.

Pure logic (no I/O, no clock): the caller passes the reception time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ecu.calib.ecu_config import PlausibilityParams
from ecu.calib.road import Road
from ecu.safety.supervision import FaultCode

DBC_SPEED_MAX_MPS = 81.92
"""The largest magnitude ``LOC_Motion.VelLong`` can carry."""


@dataclass(frozen=True)
class PoseVerdict:
    """One ``LOC_Pose`` judged: None ``fault`` = plausible; ``why`` says what failed."""

    fault: FaultCode | None
    why: str = ""
    station_m: float = math.nan
    offset_m: float = math.nan


def projection(
    road: Road, x_m: float, y_m: float, s_hint: float | None = None
) -> tuple[float, float, float]:
    """(station, offset, residual) of a world point: the projection onto the centreline and
    the distance between the point and the projection's world point (large when the search
    was pinned at its window or did not converge; infinite when the projection is not
    finite)."""
    s, L = road.to_road(x_m, y_m, s_hint=s_hint)
    s, L = float(s), float(L)
    if not (math.isfinite(s) and math.isfinite(L)):
        return s, L, math.inf
    xw, yw = road.to_world(s, L)
    return s, L, math.hypot(float(xw) - x_m, float(yw) - y_m)


class PoseCheck:
    """Plausibility of the ``LOC_Pose`` frames of one ECU (module docstring)."""

    def __init__(self, road: Road, params: PlausibilityParams) -> None:
        self.road = road
        self.p = params
        self._last: tuple[float, float, float, float] | None = None
        """(time, x, y, station) of the last accepted pose."""
        self.speed_mps: float | None = None
        """The newest accepted ``LOC_Motion`` speed magnitude (None: none yet)."""

    def motion(self, vel_long_mps: float, vel_lat_mps: float) -> None:
        """An accepted ``LOC_Motion``: its speed bounds the next pose steps."""
        v = math.hypot(vel_long_mps, vel_lat_mps)
        self.speed_mps = v if math.isfinite(v) else None

    def reach_m(self, now_s: float) -> float:
        """How far the host can have moved since the last accepted pose (inf: no pose yet)."""
        if self._last is None:
            return math.inf
        dt = max(now_s - self._last[0], 0.0) + self.p.batch_s
        v = DBC_SPEED_MAX_MPS if self.speed_mps is None else self.speed_mps
        return (v + self.p.accel_max_mps2 * dt) * dt + self.p.position_tolerance_m

    def judge(self, x_m: float, y_m: float, now_s: float) -> PoseVerdict:
        """Judge one pose without remembering it."""
        if not (math.isfinite(x_m) and math.isfinite(y_m)):
            return PoseVerdict(FaultCode.LOC_IMPLAUSIBLE, "position not finite")
        reach = self.reach_m(now_s)
        hint = None
        if self._last is not None:
            _, x0, y0, s0 = self._last
            step = math.hypot(x_m - x0, y_m - y0)
            if not step <= reach:
                return PoseVerdict(
                    FaultCode.LOC_IMPLAUSIBLE,
                    f"moved {step:.1f} m since the last pose, at most {reach:.1f} m is reachable",
                )
            hint = s0 if reach < 30.0 else None  # within the projection's local window
        s, L, residual = projection(self.road, x_m, y_m, hint)
        if not residual <= self.p.projection_tolerance_m:
            if hint is not None:  # a local search pinned at its window: search globally
                s, L, residual = projection(self.road, x_m, y_m, None)
            if not residual <= self.p.projection_tolerance_m:
                return PoseVerdict(FaultCode.LOC_IMPLAUSIBLE, "no projection onto the map")
        margin = self.p.station_margin_m
        if not -margin <= s <= self.road.length_m + margin:
            return PoseVerdict(
                FaultCode.LOC_IMPLAUSIBLE,
                f"station {s:.1f} m is off the map (0 to {self.road.length_m:.1f} m, "
                f"{margin:g} m margin)",
                s,
                L,
            )
        lo = self.road.right_edge_offset_m - self.p.lateral_margin_m
        hi = self.road.left_edge_offset_m + self.p.lateral_margin_m
        if not lo <= L <= hi:
            return PoseVerdict(
                FaultCode.LOC_IMPLAUSIBLE,
                f"offset {L:.1f} m is off the road ({lo:.1f} to {hi:.1f} m)",
                s,
                L,
            )
        return PoseVerdict(None, "", s, L)

    def check(self, x_m: float, y_m: float, now_s: float) -> PoseVerdict:
        """Judge one received pose; a plausible one becomes the reference of the next."""
        verdict = self.judge(x_m, y_m, now_s)
        if verdict.fault is None:
            self._last = (now_s, x_m, y_m, verdict.station_m)
        return verdict


class InputPlausibility:
    """The receive layer's plausibility hook: every accepted-by-the-codec frame of a consumed
    message passes here before its values are used (``check`` returns the fault code of an
    implausible frame, None otherwise)."""

    def __init__(self, road: Road, params: PlausibilityParams) -> None:
        self.pose = PoseCheck(road, params)
        self.last_reason: str = ""
        """Why the last implausible frame was rejected."""

    def check(self, name: str, values: dict[str, float], now_s: float) -> FaultCode | None:
        if name == "LOC_Pose":
            verdict = self.pose.check(values["PosX"], values["PosY"], now_s)
            if verdict.fault is not None:
                self.last_reason = verdict.why
            return verdict.fault
        if name == "LOC_Motion":
            self.pose.motion(values["VelLong"], values["VelLat"])
        return None
