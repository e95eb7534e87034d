"""Speed planning in free driving (paper sec. 2.2, eqs. 20-28), convex and fast.

Variable b = v² at the n + 1 path points (arc lengths ℓ_i along the *planned path*). With
constant acceleration on each interval, a_i = (b_{i+1} - b_i) / (2 Δℓ_i) exactly, and the
lateral acceleration at a point is a_y = κ b: both linear in b, so the friction circle of
eqs. 25-27, a_x² + a_y² ≤ (μ g)², is a second-order cone (convex), applied at both ends of each
interval. The curvature speed limit (eq. 22, corrected: v_max = sqrt(a_y,max / |κ|), the paper
writes μg/K, which has units of speed squared) caps b pointwise, together with the road's
speed limit and the scenario's maximum speed.

Formulation used (``method="envelope_qp"``, the default; see benchmarks/bench_planning.py for
the comparison with the alternatives):

1. Envelope: an exact backward pass (the fastest speed from which every later cap can still
   be met with the braking and friction limits) and a forward pass from the current speed
   (acceleration and friction limits) give b_env, the pointwise maximum of all feasible
   profiles. Each step solves the friction-circle quadratic in closed form. If the current
   speed is above the backward envelope the problem is infeasible with comfort braking: the
   envelope and the QP are then recomputed with ``emergency_decel_mps2`` (a smooth but harder
   braking plan, flagged ``infeasible_start``); if even that cannot meet the caps, the answer
   is the maximum-deceleration profile from the current speed until it meets the envelope,
   flagged ``infeasible_start`` and ``fallback`` (never solver output).
2. Smoothing QP (eq. 24: maximum-speed tracking + minimum jerk) in b with b ≤ b_env and the
   friction circle replaced by acceleration bounds evaluated on the envelope,
   |a_i| ≤ sqrt(r² - (κ b_env)²) (an inner approximation: since b ≤ b_env, a_y ≤ κ b_env, the
   exact circle holds at every point). The jerk term uses the natural-spline second
   derivative of b (Appendix 1) as an auxiliary variable with the tridiagonal constraint
   T m = R b, on the points' own arc-length intervals: a planned path's points are not evenly
   spaced in ℓ (an offset path is longer on the outside of a bend), and an evenly spaced
   spline there makes b smooth in the point index, so the physical acceleration
   (b_{i+1} - b_i) / (2 Δℓ_i) ripples with the spacing. OSQP is set up once per point count;
   each plan updates q, l, u and, when the intervals changed, the spline rows of A and the
   cell weights of P in place (a refactorisation, no new workspace), warm-started.

Tracking target: the paper tracks v_max; here the target is the envelope b_env (v_max made
dynamically reachable), so a step in the speed limit is approached smoothly. In following
mode the profile comes from the ACC MPC: pass it as ``external_speed_mps`` (used directly,
capped by the envelope) or as a cap (``speed_cap_mps``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import scipy.sparse as sp

from ecu.calib.osqp_settings import OsqpSettings
from ecu.calib.planning_config import SpeedConfig
from ecu.planning.spline import second_derivative_bands, second_derivative_system, tridiagonal
from ecu.solvers.qp import Blocks, Qp, QpStatus

__all__ = [
    "SpeedPlanner",
    "SpeedResult",
    "curvature_rate_cap_b",
    "jerk_base_m",
    "speed_envelope",
]

Method = Literal["envelope_qp", "envelope", "socp_clarabel"]


@dataclass(frozen=True)
class SpeedResult:
    """Speed plan on the path points."""

    speed_mps: np.ndarray
    accel_mps2: np.ndarray  # per point: acceleration of the interval that starts there
    envelope_mps: np.ndarray  # reachable maximum (forward/backward passes)
    cap_mps: np.ndarray  # pointwise cap: speed limits and curvature limit
    solved: bool
    fallback: bool
    infeasible_start: bool
    status: str
    method: str
    iterations: int = 0
    solve_time_s: float = 0.0
    lateral_jerk_relaxed: bool = False
    """The path's curvature rate asked for more than comfort braking from the start speed:
    the jerk cap was raised to the comfort-braking line there (the MPC, bounded by the same
    jerk limit, lags the path instead; the planner reports the course infeasible)."""


@dataclass(frozen=True)
class _Limits:
    h: list[float]  # interval arc lengths
    k: list[float]  # |curvature| at points
    r: list[float]  # friction-circle radius at points
    a_max: float
    d_max: float


def _root(b: float, k: float, r: float, h: float) -> float:
    """Largest a with a² + k² (b + 2 h a)² ≤ r² (friction circle at the far end of a step)."""
    kk = k * k
    c = 1.0 + 4.0 * h * h * kk
    disc = r * r * c - kk * b * b
    if disc < 0.0:
        return -math.inf
    return (-2.0 * h * kk * b + math.sqrt(disc)) / c


def _backward(cap: list[float], lim: _Limits, d_max: float) -> list[float]:
    """Fastest profile below ``cap`` from which every later point is reachable by braking."""
    b = list(cap)
    h, k, r = lim.h, lim.k, lim.r
    for i in range(len(b) - 2, -1, -1):
        nxt = b[i + 1]
        e1 = r[i + 1] * r[i + 1] - k[i + 1] * k[i + 1] * nxt * nxt
        e = min(d_max, math.sqrt(e1) if e1 > 0.0 else 0.0, _root(nxt, k[i], r[i], h[i]))
        bound = nxt + 2.0 * h[i] * max(e, 0.0)
        if bound < b[i]:
            b[i] = bound
    return b


def _forward(b0: float, cap: list[float], lim: _Limits) -> list[float]:
    """Fastest profile from b0 below ``cap`` with the acceleration and friction limits."""
    b = list(cap)
    b[0] = b0
    h, k, r = lim.h, lim.k, lim.r
    for i in range(len(b) - 1):
        cur = b[i]
        e1 = r[i] * r[i] - k[i] * k[i] * cur * cur
        a = min(lim.a_max, math.sqrt(e1) if e1 > 0.0 else 0.0, _root(cur, k[i + 1], r[i + 1], h[i]))
        if a == -math.inf:  # no admissible next value from here (infeasible start): keep cap
            continue
        bound = max(cur + 2.0 * h[i] * a, 0.0)
        if bound < b[i + 1]:
            b[i + 1] = bound
    return b


def speed_envelope(
    b0: float, cap_b: np.ndarray, lim: _Limits
) -> tuple[np.ndarray, np.ndarray, bool]:
    """(backward-only envelope, envelope from b0, start feasible) in b = v²."""
    free = _backward(cap_b.tolist(), lim, lim.d_max)
    feasible = b0 <= free[0] * (1.0 + 1e-9) + 1e-9
    env = _forward(min(b0, free[0]) if feasible else b0, free, lim)
    return np.asarray(free), np.asarray(env), feasible


def curvature_rate_cap_b(
    arc_length_m: np.ndarray,
    curvature_1pm: np.ndarray,
    lateral_jerk_max_mps3: float,
    base_m: np.ndarray | float,
) -> np.ndarray:
    """Cap on b = v^2 from ``v^3 |dkappa/ds| <= j`` at each point (inf where the curvature
    is constant). ``dkappa/ds`` is the change of the curvature over ``base_m`` centred on the
    point (shortened at the ends; per point or one for all): the distance driven in
    ``lateral_jerk_window_s`` (planning.yaml), short, as the MPC and the monitor bound the
    jerk per control cycle."""
    ell = np.asarray(arc_length_m, dtype=float)
    k = np.asarray(curvature_1pm, dtype=float)
    half = 0.5 * np.maximum(np.asarray(base_m, dtype=float), 1e-6)
    lo = np.maximum(ell - half, ell[0])
    hi = np.minimum(ell + half, ell[-1])
    rate = np.abs(np.interp(hi, ell, k) - np.interp(lo, ell, k)) / np.maximum(hi - lo, 1e-9)
    with np.errstate(divide="ignore"):
        return np.where(
            rate > 0.0, (lateral_jerk_max_mps3 / np.maximum(rate, 1e-300)) ** (2.0 / 3.0), np.inf
        )


def jerk_base_m(cap_b: np.ndarray, config: SpeedConfig) -> np.ndarray:
    """The distance driven in ``lateral_jerk_window_s`` at each point's speed cap (``cap_b``,
    b = v^2, without the jerk cap: the fastest the point may be passed), at least at
    ``lateral_jerk_base_speed_mps``: the base of :func:`curvature_rate_cap_b`."""
    v = np.sqrt(np.minimum(np.asarray(cap_b, dtype=float), 1e4))  # inf cap: 100 m/s
    return config.lateral_jerk_window_s * np.maximum(v, config.lateral_jerk_base_speed_mps)


def _cost_weights(
    h: np.ndarray, w_track: float, w_jerk: float, v_ref: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Eq. 24's cost as P's diagonal on the points' own intervals Δℓ_i.

    Returns (p_b, p_m, Δs̄): the weights of b_i and of m_i, and the mean interval Δs̄. The
    spline variable m is in grid units, m = Δs̄² b'' (well scaled for the solver), so the
    jerk weight carries 1/Δs̄⁴. Each point's quadrature weight is its cell, (Δℓ_{i-1} + Δℓ_i)/2
    (the end points: their one interval); equal intervals give Δs̄ everywhere.
    """
    ds = float(np.mean(h))
    cell = np.empty(h.size + 1)
    cell[1:-1] = 0.5 * (h[:-1] + h[1:])
    cell[0], cell[-1] = h[0], h[-1]
    p_b = 2.0 * w_track * cell / (4.0 * v_ref * v_ref)  # ∫ (v - v_tgt)² ds, linearised
    p_m = 2.0 * w_jerk * cell * v_ref / (4.0 * ds**4)  # ∫ jerk² dt = ∫ v (b''/2)² ds
    return p_b, p_m, ds


class _SpeedQp:
    """The speed QP for one point count: set up on the first plan, then updated in place.

    Variables x = (b, m), m the natural-spline second derivative of b on the plan's own
    (unevenly spaced) arc lengths. Only values change between plans: q, l, u always, P's
    diagonal and the spline rows of A when the intervals change (OSQP then refactorises).
    Rows: ``b`` bounds (N, b_0 pinned), ``accel`` (N - 1: 2Δℓ a_i), ``spline`` (N: T m = R b).
    """

    def __init__(self, N: int, settings: OsqpSettings) -> None:
        self.N = N
        self.rows = Blocks()
        self.rows.add("b", N)
        self.rows.add("accel", N - 1)
        self.rows.add("spline", N)
        self.cols = Blocks()
        self.cols.add("b", N)
        self.cols.add("m", N)
        unit = np.ones(N - 1)
        t, r = second_derivative_bands(unit)
        eye = sp.identity(N, format="csc")
        # scipy-stubs: a list of 1-D arrays (the diagonals) is valid input but matches no overload
        diff = sp.diags([-np.ones(N - 1), np.ones(N - 1)], [0, 1], shape=(N - 1, N), format="csc")  # type: ignore[call-overload]
        spline = _spline_rows(t, r)
        self.A = sp.vstack(
            [
                sp.hstack([eye, sp.csc_matrix((N, N))]),  # b bounds (b_0 pinned)
                sp.hstack([diff, sp.csc_matrix((N - 1, N))]),  # 2Δℓ a_i bounds
                spline,  # T m = R b (spline b'')
            ],
            format="csc",
        )
        self.A.sort_indices()
        # Where the spline rows' entries sit in A.data, and which band value each one takes:
        # entry (i, c) of T or R is band c - i + 1 (lower, main, upper), at index c of the
        # lower and main band and index i of the upper one (scipy.sparse.diags' layout).
        self._spline_at = np.flatnonzero(self.A.indices >= 2 * N - 1)
        row = self.A.indices[self._spline_at] - (2 * N - 1)
        col = np.repeat(np.arange(2 * N), np.diff(self.A.indptr))[self._spline_at]
        is_t, c = col >= N, col % N
        band = c - row + 1
        self._band_of = np.where(is_t, 3 * N, 0) + band * N + np.where(band == 2, row, c)
        probe = second_derivative_bands(np.linspace(0.5, 1.5, N - 1))  # all bands distinct
        if not np.array_equal(_flat_bands(*probe)[self._band_of], _spline_rows(*probe).data):
            raise AssertionError("speed QP: the spline rows' layout in A is not as expected")
        self.m = self.A.shape[0]
        self.l = np.zeros(self.m)
        """The working bounds (filled before the set-up, then the Qp's own vectors)."""
        self.u = np.zeros(self.m)
        self.settings = settings
        self.qp: Qp | None = None
        self.intervals: np.ndarray | None = None  # Δℓ / Δs̄ of the current A
        self.diag: np.ndarray | None = None
        self.p_b = np.zeros(N)
        self.prev_x: np.ndarray | None = None
        self.prev_y: np.ndarray | None = None

    def update_problem(self, h: np.ndarray, w_track: float, w_jerk: float, v_ref: float) -> Qp:
        """P and A for the intervals ``h``: set up the first time (with the bounds filled so
        far), later the changed values staged in place. Returns the QP."""
        p_b, p_m, ds = _cost_weights(h, w_track, w_jerk, v_ref)
        diag = np.concatenate((p_b, p_m))
        ratio = h / ds
        self.p_b = p_b
        if self.intervals is None or not np.array_equal(ratio, self.intervals):
            spline = _flat_bands(*second_derivative_bands(ratio))[self._band_of]
            self.A.data[self._spline_at] = spline
            if self.qp is not None:
                self.qp.set_A(spline, at=self._spline_at)
            self.intervals = ratio
        if self.diag is None or not np.array_equal(diag, self.diag):
            if self.qp is not None:
                self.qp.set_P(diag)
            self.diag = diag
        if self.qp is None:
            P = sp.diags(diag, format="csc")
            self.qp = Qp(
                P, self.A, self.settings, l=self.l, u=self.u, rows=self.rows, cols=self.cols
            )
        return self.qp


def _flat_bands(t: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The spline rows' band values, -R's bands then T's, flattened (``_SpeedQp._band_of``
    indexes into this)."""
    return np.concatenate(((-r).ravel(), t.ravel()))


def _spline_rows(t: np.ndarray, r: np.ndarray) -> sp.csc_matrix:
    """[-R  T] from bands (``second_derivative_bands``' layout), structural zeros dropped."""
    out = sp.hstack([-tridiagonal(r), tridiagonal(t)], format="csc")
    out.sort_indices()
    return out


class SpeedPlanner:
    """Free-driving speed planner; one instance per ECU (holds OSQP workspaces)."""

    def __init__(
        self, config: SpeedConfig, gravity_mps2: float, method: Method = "envelope_qp"
    ) -> None:
        if method not in ("envelope_qp", "envelope", "socp_clarabel"):
            raise ValueError(f"unknown speed planning method {method!r}")
        if not 9.0 < gravity_mps2 < 10.5:
            raise ValueError(f"gravity {gravity_mps2!r} m/s² is implausible")
        self.config = config
        self.g = gravity_mps2
        self.method = method
        self._qps: dict[int, _SpeedQp] = {}
        self._settings = config.osqp
        self.lateral_jerk_relaxed = False
        """Whether the last :meth:`limits` raised the jerk cap (see there)."""

    def limits(
        self,
        arc_length_m: np.ndarray,
        curvature_1pm: np.ndarray,
        friction: np.ndarray | float,
        speed_limit_mps: np.ndarray | float,
        speed_cap_mps: np.ndarray | float,
        lateral_accel_max_mps2: float | None,
        lateral_jerk_max_mps3: float | None = None,
        end_speed_max_mps: float = math.inf,
        start_speed_mps: float | None = None,
    ) -> tuple[np.ndarray, _Limits, np.ndarray]:
        """Pointwise cap on b and the per-point friction radii.

        Besides the speed limits and ``v^2 |kappa| <= a_y,max`` (eq. 22, corrected),
        ``lateral_jerk_max_mps3`` caps the speed where the curvature changes: at steady state
        along the path the lateral jerk is ``d(v^2 kappa)/dt = v^3 dkappa/ds`` (+ ``2 v a
        kappa`` while the speed changes, which the comfort acceleration keeps small), so
        ``v <= (j / |dkappa/ds|)^(1/3)`` (ISO 11270, :mod:`ecu.calib.limits`), the curvature
        rate taken over the distance of ``lateral_jerk_window_s`` at the point's other caps
        (:func:`jerk_base_m`, :func:`curvature_rate_cap_b`).
        With ``start_speed_mps``, the jerk cap never asks for more than comfort braking from
        it (raised to ``v0^2 - 2 d_comfort l`` where it is below: an abort or a replan on a
        sharp path is not an emergency stop; :attr:`SpeedResult.lateral_jerk_relaxed`).
        ``end_speed_max_mps`` caps the last point: the course beyond the window (the look-ahead
        of :class:`ecu.planning.planner.Planner`), met by the backward pass in time."""
        cfg = self.config
        ell = np.asarray(arc_length_m, dtype=float)
        N = ell.size
        k_signed = np.broadcast_to(np.asarray(curvature_1pm, dtype=float), (N,))
        k = np.abs(k_signed)
        mu = np.broadcast_to(np.asarray(friction, dtype=float), (N,))
        vlim = np.broadcast_to(np.asarray(speed_limit_mps, dtype=float), (N,))
        vcap = np.broadcast_to(np.asarray(speed_cap_mps, dtype=float), (N,))
        h = np.diff(ell)
        for name, arr in (("curvature", k), ("friction", mu), ("speed limit", vlim)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"speed planning: {name} must be finite")
        if np.any(h <= 0) or not np.all(np.isfinite(ell)):
            raise ValueError("speed planning: arc lengths must be finite and increasing")
        if np.any(mu <= 0) or np.any(vlim < 0) or np.any(np.isnan(vcap)) or np.any(vcap < 0):
            raise ValueError("speed planning: friction > 0 and speed limits >= 0 required")
        r = cfg.friction_usage * mu * self.g
        a_lat_cfg = (
            cfg.lateral_accel_max_mps2
            if lateral_accel_max_mps2 is None
            else float(lateral_accel_max_mps2)
        )
        if not a_lat_cfg > 0:
            raise ValueError("lateral acceleration limit must be > 0")
        a_lat = np.minimum(a_lat_cfg, r)
        with np.errstate(divide="ignore"):
            b_curv = np.where(k > 0, a_lat / np.maximum(k, 1e-300), np.inf)
        cap_b = np.minimum(np.minimum(vlim, vcap) ** 2, b_curv)
        if lateral_jerk_max_mps3 is not None:
            if not lateral_jerk_max_mps3 > 0:
                raise ValueError("lateral jerk limit must be > 0")
            base = jerk_base_m(cap_b, cfg)
            cap_j = curvature_rate_cap_b(ell, k_signed, lateral_jerk_max_mps3, base)
            self.lateral_jerk_relaxed = False
            if start_speed_mps is not None:
                line = start_speed_mps**2 - 2.0 * cfg.decel_max_mps2 * (ell - ell[0])
                self.lateral_jerk_relaxed = bool(np.any(cap_j[1:] < line[1:]))
                cap_j = np.maximum(cap_j, line)
            cap_b = np.minimum(cap_b, cap_j)
        if not end_speed_max_mps >= 0:
            raise ValueError("end speed cap must be >= 0")
        cap_b[-1] = min(cap_b[-1], end_speed_max_mps * end_speed_max_mps)
        lim = _Limits(
            h=h.tolist(),
            k=k.tolist(),
            r=r.tolist(),
            a_max=cfg.accel_max_mps2,
            d_max=cfg.decel_max_mps2,
        )
        return cap_b, lim, r

    def plan(
        self,
        arc_length_m: np.ndarray,
        curvature_1pm: np.ndarray,
        friction: np.ndarray | float,
        speed_limit_mps: np.ndarray | float,
        *,
        start_speed_mps: float,
        speed_cap_mps: np.ndarray | float = math.inf,
        lateral_accel_max_mps2: float | None = None,
        external_speed_mps: np.ndarray | None = None,
        start_accel_mps2: float | None = None,
        lateral_jerk_max_mps3: float | None = None,
        end_speed_max_mps: float = math.inf,
    ) -> SpeedResult:
        """Plan speeds at the path points (cumulative path arc lengths ``arc_length_m``).

        ``start_accel_mps2`` (the previous plan's mean acceleration over the first interval)
        pins the first interval's acceleration (b_1), clipped into what is feasible, so that
        consecutive plans join without an acceleration step (no jerk spike at every replan).
        """
        v0 = float(start_speed_mps)
        if not math.isfinite(v0) or v0 < 0:
            raise ValueError(f"start speed must be finite and >= 0, got {start_speed_mps!r}")
        ell = np.asarray(arc_length_m, dtype=float)
        if ell.ndim != 1 or ell.size < 4:
            raise ValueError("speed planning needs at least 4 points")
        cap_b, lim, r = self.limits(
            ell,
            curvature_1pm,
            friction,
            speed_limit_mps,
            speed_cap_mps,
            lateral_accel_max_mps2,
            lateral_jerk_max_mps3,
            end_speed_max_mps,
            v0,
        )
        jerk_relaxed = self.lateral_jerk_relaxed if lateral_jerk_max_mps3 is not None else False
        b0 = v0 * v0
        cap_b[0] = max(cap_b[0], b0)  # the host is where it is: only later points are capped
        cap_v = np.sqrt(cap_b)
        free, env, feasible = speed_envelope(b0, cap_b, lim)
        over = False
        if not feasible:
            # above the comfort-braking envelope: brake harder (up to the emergency limit)
            # but still by the smooth QP; only if even that cannot work, the fallback profile
            lim = replace(lim, d_max=self.config.emergency_decel_mps2)
            free, env, feasible = speed_envelope(b0, cap_b, lim)
            over = True
            if not feasible:
                fb = self._fallback(b0, free, lim, env, cap_v)
                return replace(fb, lateral_jerk_relaxed=jerk_relaxed)
        env_v = np.sqrt(np.maximum(env, 0.0))
        if external_speed_mps is not None:
            ext = np.broadcast_to(np.asarray(external_speed_mps, dtype=float), ell.shape)
            if not np.all(np.isfinite(ext)) or np.any(ext < 0):
                raise ValueError("external speed profile must be finite and >= 0")
            b = np.minimum(ext * ext, env)
            b[0] = b0
            # The ACC profile is dynamically consistent with the ACC's own (ISO 15622) limits,
            # which may brake harder than this planner's comfort limit: re-limiting it with
            # the comfort decel would pull the later slow-down forward into a speed step at the
            # start of the plan. Only the friction circle and the emergency limit apply here.
            brake = max(lim.d_max, self.config.emergency_decel_mps2)
            b = np.minimum(b, _forward(b0, _backward(b.tolist(), lim, brake), lim))
            return self._result(b, ell, env_v, cap_v, True, False, False, "external", "external")
        if self.method == "envelope":
            res = self._result(env, ell, env_v, cap_v, True, False, False, "envelope", "envelope")
        elif self.method == "socp_clarabel":
            res = self._socp(b0, ell, cap_b, lim, env_v, cap_v)
        else:
            res = self._qp(b0, ell, env, lim, env_v, cap_v, start_accel_mps2)
        res = replace(res, infeasible_start=over) if over else res
        return replace(res, lateral_jerk_relaxed=True) if jerk_relaxed else res

    # ---- variants ------------------------------------------------------------------------
    def _accel_bounds(self, env: np.ndarray, lim: _Limits) -> tuple[np.ndarray, np.ndarray]:
        """Acceleration bounds per interval from the friction circle evaluated on b_env."""
        k = np.asarray(lim.k)
        r = np.asarray(lim.r)
        slack = np.sqrt(np.maximum(r * r - (k * env) ** 2, 0.0))
        both = np.minimum(slack[:-1], slack[1:])
        return np.minimum(lim.a_max, both), np.minimum(lim.d_max, both)

    def _qp(self, b0, ell, env, lim, env_v, cap_v, a_start=None) -> SpeedResult:
        N = ell.size
        cfg = self.config
        sq = self._qps.get(N)
        if sq is None:
            sq = self._qps[N] = _SpeedQp(N, self._settings)
        h = np.asarray(lim.h)
        up, dn = self._accel_bounds(env, lim)
        # the envelope satisfies these bounds by construction (checked: guards the QP)
        a_env = np.diff(env) / (2.0 * h)
        if np.any(a_env > up + 1e-6) or np.any(a_env < -dn - 1e-6):
            return self._result(env, ell, env_v, cap_v, False, True, False, "envelope_check", "qp")
        vmin2 = cfg.speed_min_mps**2
        rb, ra, rs = sq.rows["b"], sq.rows["accel"], sq.rows["spline"]
        l, u = sq.l, sq.u  # noqa: E741 - OSQP's names
        l[rb] = np.minimum(vmin2, env)
        u[rb] = env
        l[rb.start] = u[rb.start] = b0  # pinned: the host's own speed
        l[ra] = -2.0 * h * dn
        u[ra] = 2.0 * h * up
        l[rs] = u[rs] = 0.0
        qp = sq.update_problem(
            h, cfg.weights.speed_tracking, cfg.weights.jerk, cfg.reference_speed_mps
        )
        q = np.concatenate((-sq.p_b * env, np.zeros(N)))
        if a_start is not None and math.isfinite(a_start):
            # stitching: the first interval continues the previous plan's acceleration
            # (b_1 pinned), clipped into what the bounds allow
            lo1 = max(qp.l[1], b0 - 2.0 * h[0] * dn[0])
            hi1 = min(env[1], b0 + 2.0 * h[0] * up[0])
            if lo1 <= hi1:
                qp.fix("b", min(max(b0 + 2.0 * h[0] * a_start, lo1), hi1), at=1)
        qp.q[:] = q
        sol = qp.solve(sq.prev_x, sq.prev_y) if sq.prev_x is not None else qp.solve()
        x = sol.x
        if sol.status not in (QpStatus.SOLVED, QpStatus.SOLVED_INACCURATE):
            sq.prev_x = None
            r = self._result(env, ell, env_v, cap_v, False, True, False, "osqp_fail", "qp")
            return _with_status(r, f"osqp_{sol.status_text}")
        sq.prev_x, sq.prev_y = x, sol.y
        b = np.clip(qp.variables(x, "b"), qp.l[rb], env)
        b[0] = b0
        b = self._repair(b, h, up, dn)
        out = self._result(b, ell, env_v, cap_v, True, False, False, sol.status_text, "qp")
        return _with_solver(out, sol.iterations, sol.run_time_s)

    @staticmethod
    def _repair(b: np.ndarray, h: np.ndarray, up: np.ndarray, dn: np.ndarray) -> np.ndarray:
        """Enforce the acceleration bounds exactly on a solver answer; b_0 never moves.

        The solver's tolerance can leave |Δb| a hair over a bound. Braking steps are fixed by
        lowering the earlier point, from the end back to point 1; the host's own point 0 is
        fixed by raising point 1 instead (and so on forward). The bounds hold for the
        envelope, so raised points stay at or below it. Too-fast steps are then fixed by
        lowering the later point.
        """
        bl = b.tolist()
        hu = (2.0 * h * up).tolist()
        hd = (2.0 * h * dn).tolist()
        for i in range(len(bl) - 2, 0, -1):  # braking steps after the first
            if bl[i] > bl[i + 1] + hd[i]:
                bl[i] = bl[i + 1] + hd[i]
        for i in range(len(bl) - 1):  # braking steps from the pinned start
            if bl[i + 1] < bl[i] - hd[i]:
                bl[i + 1] = bl[i] - hd[i]
        for i in range(len(bl) - 1):  # accelerating steps
            if bl[i + 1] > bl[i] + hu[i]:
                bl[i + 1] = bl[i] + hu[i]
        return np.asarray(bl)

    def _socp(self, b0, ell, cap_b, lim, env_v, cap_v) -> SpeedResult:
        """Exact second-order-cone program with Clarabel (reference for the benchmark).

        Same cost as the QP; constraints: b_0 = v0², vmin² ≤ b ≤ cap, -d_max ≤ a_i ≤ a_max and
        the exact friction cones ||(a_i, κ_j b_j)|| ≤ r_j at both ends j of every interval.
        Clarabel has no in-place update: the problem is rebuilt every call.
        """
        import clarabel

        cfg = self.config
        N = ell.size
        h = np.asarray(lim.h)
        p_b, p_m, ds = _cost_weights(
            h, cfg.weights.speed_tracking, cfg.weights.jerk, cfg.reference_speed_mps
        )
        env2 = env_v**2
        P = sp.diags(np.concatenate((p_b, p_m)), format="csc")
        q = np.concatenate((-p_b * env2, np.zeros(N)))
        k = np.asarray(lim.k)
        r = np.asarray(lim.r)
        T, R = second_derivative_system(h / ds)
        zN = sp.csc_matrix((N, N))
        ones = np.ones(N - 1)
        diff: sp.dia_matrix = sp.diags(np.vstack((-ones, ones)), [0, 1], shape=(N - 1, N))
        acc = sp.diags(1.0 / (2.0 * h)) @ diff  # a_i as rows
        z1 = sp.csc_matrix((N - 1, N))
        eq = sp.vstack([sp.hstack([-R, T]), sp.hstack([sp.eye(1, N), sp.csc_matrix((1, N))])])
        ineq = sp.vstack(
            [
                sp.hstack([sp.eye(N), zN]),
                sp.hstack([-sp.eye(N), zN]),
                sp.hstack([acc, z1]),
                sp.hstack([-acc, z1]),
            ]
        )
        cap = np.where(np.isfinite(cap_b), cap_b, 1e6)
        b_ineq = np.concatenate(
            (
                cap,
                -np.full(N, cfg.speed_min_mps**2),
                np.full(N - 1, lim.a_max),
                np.full(N - 1, lim.d_max),
            )
        )
        # cones: rows (r_j, a_i, k_j b_j) for every interval i and end j in {i, i + 1}
        i = np.tile(np.arange(N - 1), 2)
        j = np.concatenate((np.arange(N - 1), np.arange(1, N)))
        c = np.arange(2 * (N - 1))
        rows = np.concatenate((3 * c + 1, 3 * c + 1, 3 * c + 2))
        cols = np.concatenate((i + 1, i, j))
        vals = np.concatenate((-1.0 / (2.0 * h[i]), 1.0 / (2.0 * h[i]), -k[j]))
        soc = sp.csc_matrix((vals, (rows, cols)), shape=(3 * c.size, 2 * N))
        b_soc = np.zeros(3 * c.size)
        b_soc[3 * c] = r[j]
        A = sp.vstack([eq, ineq, soc], format="csc")
        bvec = np.concatenate((np.zeros(N), [b0], b_ineq, b_soc))
        cones = [clarabel.ZeroConeT(N + 1), clarabel.NonnegativeConeT(ineq.shape[0])]
        cones += [clarabel.SecondOrderConeT(3)] * c.size
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        sol = clarabel.DefaultSolver(P, q, A, bvec, cones, settings).solve()
        if str(sol.status) not in ("Solved", "AlmostSolved"):
            return self._result(
                env2, ell, env_v, cap_v, False, True, False, str(sol.status), "socp"
            )
        b = np.clip(np.asarray(sol.x)[:N], 0.0, None)
        out = self._result(b, ell, env_v, cap_v, True, False, False, str(sol.status), "socp")
        return _with_solver(out, int(sol.iterations), float(sol.solve_time))

    def _fallback(self, b0, free, lim, env, cap_v) -> SpeedResult:
        """Infeasible start: maximum deceleration from v0 until below the envelope."""
        h = np.asarray(lim.h)
        ell = np.concatenate(([0.0], np.cumsum(h)))
        brake = np.maximum(b0 - 2.0 * self.config.emergency_decel_mps2 * ell, 0.0)
        b = np.maximum(brake, free)
        b = np.asarray(_forward(b0, b.tolist(), lim))
        env_v = np.sqrt(np.maximum(free, 0.0))
        return self._result(b, ell, env_v, cap_v, False, True, True, "infeasible_start", "fallback")

    def _result(self, b, ell, env_v, cap_v, solved, fallback, infeasible, status, method):
        b = np.maximum(np.asarray(b, dtype=float), 0.0)
        v = np.sqrt(b)
        a = np.diff(b) / (2.0 * np.diff(ell))
        a = np.concatenate((a, a[-1:]))
        return SpeedResult(
            speed_mps=v,
            accel_mps2=a,
            envelope_mps=np.asarray(env_v),
            cap_mps=np.asarray(cap_v),
            solved=solved,
            fallback=fallback,
            infeasible_start=infeasible,
            status=status,
            method=method,
        )


def _with_solver(r: SpeedResult, iterations: int, t: float) -> SpeedResult:
    return replace(r, iterations=iterations, solve_time_s=t)


def _with_status(r: SpeedResult, status: str) -> SpeedResult:
    return replace(r, status=status)
