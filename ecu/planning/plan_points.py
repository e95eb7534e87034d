"""The adopted plan as a few timed points (DBC ``ADAS_PlanPoint``), a pure function.

A plan is a path in road coordinates (station s, offset L) with a speed profile v over its
points; it does not say *when* the host is where. The timed prediction of a plan is the host
driving it from the station where the plan takes effect: ds/dt follows the planned speed.

Model. The speed planner (:mod:`ecu.planning.speed`) plans b = v^2 at the path points with
constant acceleration on each interval of the path's arc length l: b is linear in l,
``a_j = (b_{j+1} - b_j) / (2 dl_j)``. The same model is integrated here, exactly, interval
by interval: an interval from speed v_a to v_b takes ``dt = 2 dl / (v_a + v_b)`` (finite from
or to standstill, no division by a speed), and within it ``l(tau) = l_a + v_a tau + a tau^2 / 2``,
``v(tau) = v_a + a tau``. Where both ends of an interval are at standstill the host stays
where it is (dt infinite): every later point repeats that place at speed 0. Arc length and
station differ on offset or lane-change paths; times come from arc length (the planner's own
metric), points are reported at the station of that arc length.

The start is the host's station at the moment the plan takes effect, clipped to the plan's
station range. A plan that ends before a point's time (the host would have driven past its
last point) repeats its last point: station, offset and speed of the plan's end (the station
then stops advancing while the speed stays > 0; ``beyond_end`` says so).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ecu.planning.plan import Plan

POINT_COUNT = 8
"""Points per plan (``ADAS_PlanPoint.PointIndex`` 0..7)."""
POINT_SPACING_S = 0.25
"""Point i is the predicted state i x 0.25 s after the plan takes effect."""
_STANDSTILL_MPS = 1e-9
"""Below this sum of an interval's end speeds the host does not move on it."""

__all__ = ["POINT_COUNT", "POINT_SPACING_S", "PlanPoints", "plan_points", "sample_plan"]


@dataclass(frozen=True)
class PlanPoints:
    """Predicted states of the host driving a plan, at ``time_s`` after it took effect."""

    time_s: np.ndarray
    station_m: np.ndarray
    offset_m: np.ndarray
    speed_mps: np.ndarray
    beyond_end: np.ndarray
    """True where the time is past the plan's end (the point repeats the plan's last)."""


def sample_plan(
    station_m: np.ndarray,
    offset_m: np.ndarray,
    speed_mps: np.ndarray,
    start_station_m: float,
    times_s: np.ndarray,
    arc_length_m: np.ndarray | None = None,
) -> PlanPoints:
    """The plan's predicted (station, offset, speed) at ``times_s`` (>= 0, s) after the host
    starts on it at ``start_station_m`` (module docstring). ``arc_length_m``: the path's arc
    length at its points (default: the stations, a path along the reference line)."""
    s = np.asarray(station_m, dtype=float)
    L = np.asarray(offset_m, dtype=float)
    v = np.maximum(np.asarray(speed_mps, dtype=float), 0.0)
    t = np.asarray(times_s, dtype=float)
    ell = s - s[0] if arc_length_m is None else np.asarray(arc_length_m, dtype=float)
    n = s.shape[0]
    if n < 2 or s.ndim != 1 or L.shape != s.shape or v.shape != s.shape or ell.shape != s.shape:
        raise ValueError("plan points: station, offset, speed, arc length of equal length >= 2")
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(L)) and np.all(np.isfinite(v))):
        raise ValueError("plan points: the plan is not finite")
    if np.any(np.diff(s) <= 0.0) or np.any(np.diff(ell) < 0.0) or not np.all(np.isfinite(ell)):
        raise ValueError("plan points: stations must increase, arc length must not decrease")
    if not np.all(np.isfinite(t)) or np.any(t < 0.0) or not np.isfinite(start_station_m):
        raise ValueError("plan points: times must be finite and >= 0, the start finite")

    b = v * v
    dl = np.diff(ell)
    accel = np.divide(np.diff(b), 2.0 * dl, out=np.zeros(n - 1), where=dl > 0.0)
    # the knots from the start on: the start itself, then the plan's later points
    s0 = float(np.clip(start_station_m, s[0], s[-1]))
    j0 = int(np.clip(np.searchsorted(s, s0, side="right") - 1, 0, n - 2))
    l0 = float(np.interp(s0, s, ell))
    b0 = max(float(b[j0] + 2.0 * accel[j0] * (l0 - ell[j0])), 0.0)
    k_l = np.concatenate(([l0], ell[j0 + 1 :]))
    k_v = np.concatenate(([np.sqrt(b0)], v[j0 + 1 :]))
    k_a = accel[j0:]
    k_dl = np.diff(k_l)
    v_sum = k_v[:-1] + k_v[1:]
    moving = v_sum > _STANDSTILL_MPS
    dt = np.full(k_dl.shape, np.inf)
    np.divide(2.0 * k_dl, v_sum, out=dt, where=moving)
    dt[k_dl <= 0.0] = 0.0  # a zero-length interval takes no time
    k_t = np.concatenate(([0.0], np.cumsum(dt)))

    beyond = t >= k_t[-1]
    k = np.clip(np.searchsorted(k_t, t, side="right") - 1, 0, k_a.shape[0] - 1)
    tau = np.minimum(t - k_t[k], dt[k])
    tau = np.where(moving[k], tau, 0.0)
    ell_t = k_l[k] + k_v[k] * tau + 0.5 * k_a[k] * tau * tau
    ell_t = np.clip(ell_t, k_l[k], k_l[k + 1])
    v_lo = np.minimum(k_v[k], k_v[k + 1])
    v_hi = np.maximum(k_v[k], k_v[k + 1])
    v_t = np.clip(k_v[k] + k_a[k] * tau, v_lo, v_hi)
    st = _station_at(ell_t, ell, s)
    L_t = np.interp(st, s, L)
    # past the plan's end: its last point
    st = np.where(beyond, s[-1], st)
    L_t = np.where(beyond, L[-1], L_t)
    v_t = np.where(beyond, v[-1], v_t)
    return PlanPoints(t.copy(), st, L_t, v_t, beyond)


def _station_at(ell_t: np.ndarray, ell: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Station at arc length (the first point of a zero-length stretch of the path)."""
    idx = np.clip(np.searchsorted(ell, ell_t, side="right") - 1, 0, ell.shape[0] - 2)
    dl = ell[idx + 1] - ell[idx]
    frac = np.divide(ell_t - ell[idx], dl, out=np.zeros_like(ell_t), where=dl > 0.0)
    return s[idx] + np.clip(frac, 0.0, 1.0) * (s[idx + 1] - s[idx])


def plan_points(
    plan: Plan,
    start_station_m: float,
    count: int = POINT_COUNT,
    spacing_s: float = POINT_SPACING_S,
) -> PlanPoints:
    """The ``count`` points of ``plan`` (i x ``spacing_s`` after it takes effect with the host
    at ``start_station_m``), times from the path's arc length."""
    return sample_plan(
        plan.station_m,
        plan.offset_m,
        plan.speed_mps,
        start_station_m,
        spacing_s * np.arange(count),
        arc_length_m=plan.arc_length_m,
    )
