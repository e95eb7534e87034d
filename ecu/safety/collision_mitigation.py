"""Collision mitigation: forward collision warning (FCW) and autonomous emergency braking (AEB).

A function above the comfort controls (DESIGN.md §9; UN R152, ISO 22839, the Euro NCAP AEB
Car-to-Car protocol): it has authority over the ACC (ISO 15622, comfort-limited) and the speed
plan, up to the friction limit. Pure logic: no I/O, no clock (the caller passes the ECU time).

Threat assessment (:func:`assess`), per confirmed track ahead of the host:

* **in the predicted path**: the object's box, its lateral motion extrapolated to the time the
  host reaches it (at most ``lateral_prediction_max_s``), overlaps the host's box centred on
  the planned path's offset at that station (bounded by how far the host can move sideways by
  then at ``path_lateral_accel_mps2``), both widened by ``path_margin_m`` per side. An
  object beside the road, in the adjacent lane, the car being overtaken (the plan passes it) or
  a vehicle leaving the path does not count;
* **time to collision** ``TTC = gap / (v_host - v_obj)`` (gap bumper to bumper, closing only);
* **required deceleration** (:func:`required_decel`): the smallest constant host deceleration,
  applied after the brakes' build-up time ``reaction_time_s``, that keeps the host
  ``stop_margin_m`` behind the object, which keeps its own deceleration (estimated by the
  tracker; an acceleration is not counted on) until it stops.

Staged response (:class:`CollisionMitigation`): FCW when ``TTC <= fcw_ttc_s`` or the required
deceleration exceeds ``fcw_decel_mps2`` (beyond the ACC's authority); partial braking when it
exceeds ``partial_decel_trigger_mps2`` (at least ``partial_decel_mps2``); full braking (the
friction limit ``friction_use * mu * g``, at most ``full_decel_max_mps2``) when it exceeds
``full_decel_trigger_mps2`` or ``TTC <= full_ttc_s``; brake hold at standstill; release only
when the threat is gone (no longer closing in and within the ACC's authority; at standstill
after ``hold_min_s`` once the object ahead is gone or drives away). The deceleration request
rises at ``jerk_mps3`` and ramps out at ``release_jerk_mps3``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dbc.enums import AebState
from ecu.calib.ecu_config import CollisionMitigationParams
from ecu.perception.tracker import HostPose, Track

__all__ = [
    "AebState",
    "CmOutput",
    "CollisionMitigation",
    "PredictedPath",
    "Threat",
    "assess",
    "required_decel",
    "time_to_collision",
]

UNAVOIDABLE_DECEL_MPS2 = 100.0
"""The required deceleration reported when no braking can keep the margin any more."""


@dataclass(frozen=True)
class PredictedPath:
    """The host's planned path: lateral offset over station (increasing stations)."""

    station_m: np.ndarray
    offset_m: np.ndarray

    def offset_at(self, station_m: float) -> float:
        return float(np.interp(station_m, self.station_m, self.offset_m))


@dataclass(frozen=True)
class Threat:
    """The assessment of one in-path object."""

    track_id: int
    gap_m: float
    closing_speed_mps: float
    ttc_s: float
    required_decel_mps2: float
    object_speed_mps: float


@dataclass(frozen=True)
class CmOutput:
    fcw: bool
    state: AebState
    decel_mps2: float
    """Deceleration request (>= 0); 0 = no override of the ACC and the speed plan."""
    threat: Threat | None
    """The most demanding in-path object (None: nothing in the path)."""
    activated: bool
    """Braking started this cycle (one AEB activation)."""

    @property
    def braking(self) -> bool:
        return self.decel_mps2 > 0.0


def time_to_collision(gap_m: float, closing_speed_mps: float, min_closing_mps: float) -> float:
    """``TTC = gap / closing speed`` (0 at contact; inf when not closing in)."""
    if not closing_speed_mps > min_closing_mps:
        return math.inf
    return max(gap_m, 0.0) / closing_speed_mps


def _travel(v0: float, b: float, t: float) -> float:
    """Distance covered in ``t`` from ``v0`` at deceleration ``b >= 0`` (stopping, no reverse)."""
    if b <= 0.0:
        return v0 * t
    tau = min(t, v0 / b)
    return v0 * tau - 0.5 * b * tau * tau


def required_decel(
    gap_m: float,
    host_speed_mps: float,
    object_speed_mps: float,
    object_accel_mps2: float,
    *,
    reaction_time_s: float,
    margin_m: float,
) -> float:
    """The smallest constant host deceleration [m/s^2, >= 0] that keeps the host ``margin_m``
    behind the object: the host keeps its speed for ``reaction_time_s`` (the brakes' build-up),
    then brakes; the object keeps ``object_accel_mps2`` if negative (until it stops), its speed
    otherwise. Already inside the margin, the contact itself is to be avoided;
    :data:`UNAVOIDABLE_DECEL_MPS2` when even that is too late.

    Two cases (relative kinematics): the closest approach comes while the object still moves
    (speeds equal: ``a = b_o + dv^2 / (2 g)``, valid if that moment precedes the object's stop),
    or after it has stopped (``a = v_h^2 / (2 (g + s_o))``, ``s_o`` its remaining stopping
    distance)."""
    vh = max(host_speed_mps, 0.0)
    vo = max(object_speed_mps, 0.0)
    b = max(-object_accel_mps2, 0.0)
    td = reaction_time_s
    g = gap_m - margin_m - vh * td + _travel(vo, b, td)
    vo1 = max(vo - b * td, 0.0)
    if vh <= 0.0:
        return 0.0
    if g <= 0.0:
        # already inside the margin: avoid the contact at least
        g = gap_m - vh * td + _travel(vo, b, td)
        if g <= 0.0:
            # an object keeping its distance is no threat; else contact is unavoidable
            return 0.0 if vh <= vo1 and b <= 0.0 else UNAVOIDABLE_DECEL_MPS2
    dv = vh - vo1
    if b <= 0.0:
        return dv * dv / (2.0 * g) if dv > 0.0 else 0.0
    s_o = vo1 * vo1 / (2.0 * b)
    a_stop = vh * vh / (2.0 * (g + s_o))
    if dv > 0.0:
        a_rel = b + dv * dv / (2.0 * g)
        t_meet = 2.0 * g / dv  # (dv / (a_rel - b)): when the speeds are equal
        if vo1 > 0.0 and t_meet <= vo1 / b:
            return max(a_rel, a_stop)
    return a_stop


def _in_path(
    tr: Track, host: HostPose, path: PredictedPath | None, t_s: float, p: CollisionMitigationParams
) -> bool:
    t = min(max(t_s, 0.0), p.lateral_prediction_max_s)
    s_meet = tr.station_m + tr.speed_mps * t
    lat = tr.offset_m + tr.lateral_speed_mps * t
    centre = host.offset_m
    if path is not None:
        # the plan, as far as the host can move sideways by then (a plan is no evasion)
        reach = 0.5 * p.path_lateral_accel_mps2 * t * t
        centre += min(max(path.offset_at(s_meet) - host.offset_m, -reach), reach)
    return abs(lat - centre) < 0.5 * (tr.width_m + host.width_m) + p.path_margin_m


def assess(
    tracks: Sequence[Track],
    host: HostPose,
    path: PredictedPath | None,
    p: CollisionMitigationParams,
) -> list[Threat]:
    """Every track ahead of the host in its predicted path (module docstring), nearest first."""
    out = []
    bumper = host.station_m + host.front_bumper_dx_m
    for tr in tracks:
        gap = tr.station_m - 0.5 * tr.length_m - bumper
        if gap < -0.5 * tr.length_m:
            continue  # beside or behind the host
        closing = host.speed_mps - tr.speed_mps
        ttc = time_to_collision(gap, closing, p.min_closing_speed_mps)
        if not _in_path(tr, host, path, ttc if math.isfinite(ttc) else 0.0, p):
            continue
        a_req = required_decel(
            gap, host.speed_mps, tr.speed_mps, min(tr.accel_mps2, 0.0),
            reaction_time_s=p.reaction_time_s, margin_m=p.stop_margin_m,
        )  # fmt: skip
        if ttc > p.horizon_s and a_req < p.fcw_decel_mps2:
            a_req = min(a_req, p.release_decel_mps2)  # far away: not a threat yet
        out.append(Threat(tr.track_id, gap, closing, ttc, a_req, tr.speed_mps))
    out.sort(key=lambda th: th.gap_m)
    return out


class CollisionMitigation:
    """The FCW/AEB state machine (module docstring); :meth:`step` once per control cycle."""

    def __init__(self, params: CollisionMitigationParams, gravity_mps2: float) -> None:
        self.p = params
        self.g = gravity_mps2
        self.activations = 0
        """Braking interventions so far (``ADAS_Diag`` page 8)."""
        self.warnings = 0
        """Forward collision warnings so far."""
        self.reset()

    def reset(self) -> None:
        self.state = AebState.OFF
        self.decel_mps2 = 0.0
        self._fcw_until_s = -math.inf
        self._fcw = False
        self._release_since_s: float | None = None
        self._hold_since_s = -math.inf
        self._t: float | None = None

    def step(
        self,
        now_s: float,
        host: HostPose,
        tracks: Sequence[Track],
        path: PredictedPath | None,
        friction: float,
        *,
        armed: bool,
    ) -> CmOutput:
        """One cycle. ``armed``: the ECU commands the vehicle (else nothing is requested and
        the state machine starts from OFF)."""
        p = self.p
        dt = 0.0 if self._t is None else max(now_s - self._t, 0.0)
        self._t = now_s
        threats = assess(tracks, host, path, p) if p.enabled else []
        threat = max(threats, key=lambda th: th.required_decel_mps2, default=None)
        if not armed:
            self.reset()
            self._t = now_s
            return CmOutput(False, AebState.OFF, 0.0, threat, False)
        a_req = threat.required_decel_mps2 if threat else 0.0
        ttc = min((th.ttc_s for th in threats), default=math.inf)
        a_max = min(p.full_decel_max_mps2, p.friction_use * friction * self.g)
        full = a_req >= p.full_decel_trigger_mps2 or ttc <= p.full_ttc_s
        activated = False
        st = self.state
        if st == AebState.OFF and host.speed_mps > p.standstill_speed_mps:
            if full or a_req >= p.partial_decel_trigger_mps2:
                st = AebState.FULL if full else AebState.PARTIAL
                activated = True
                self.activations += 1
                self._release_since_s = None
        elif st == AebState.PARTIAL and full:
            st = AebState.FULL
        if st in (AebState.PARTIAL, AebState.FULL):
            if host.speed_mps <= p.standstill_speed_mps:
                st, self._hold_since_s = AebState.HOLD, now_s
            elif self._threat_gone(threats, a_req):
                if self._release_since_s is None:
                    self._release_since_s = now_s
                if now_s - self._release_since_s >= p.release_confirm_s - 1e-9:
                    st = AebState.OFF
            else:
                self._release_since_s = None
        elif st == AebState.HOLD and now_s - self._hold_since_s >= p.hold_min_s - 1e-9:
            ahead = threats[0] if threats else None
            if (
                ahead is None
                or ahead.gap_m > p.hold_release_gap_m
                or ahead.object_speed_mps >= p.hold_release_speed_mps
            ):
                st = AebState.OFF
        self.state = st
        target = {
            AebState.OFF: 0.0,
            AebState.PARTIAL: min(max(p.partial_decel_mps2, p.decel_gain * a_req), a_max),
            AebState.FULL: a_max,
            AebState.HOLD: p.hold_decel_mps2,
        }[st]
        if target >= self.decel_mps2:
            self.decel_mps2 = min(target, self.decel_mps2 + p.jerk_mps3 * dt)
        else:
            self.decel_mps2 = max(target, self.decel_mps2 - p.release_jerk_mps3 * dt)
        warn = a_req >= p.fcw_decel_mps2 or ttc <= p.fcw_ttc_s
        if warn or st in (AebState.PARTIAL, AebState.FULL):
            self._fcw_until_s = now_s + p.fcw_min_s
        fcw = now_s < self._fcw_until_s or warn
        if fcw and not self._fcw:
            self.warnings += 1
        self._fcw = fcw
        return CmOutput(fcw, st, self.decel_mps2, threat, activated)

    def _threat_gone(self, threats: Sequence[Threat], a_req: float) -> bool:
        p = self.p
        closing = max((th.closing_speed_mps for th in threats), default=-math.inf)
        return closing <= p.release_closing_speed_mps and a_req <= p.release_decel_mps2
