"""KPIs of a run, computed from its candump log alone (decoded with the DBC).

The plant's ground-truth frames give the true pose and motion, its status frame collisions,
impact speed and road departures, the traffic-truth frame the other vehicles; the ECU's frames
give its states, its target lane, the plans it adopted (ADAS_PlanPoint), its diagnostic
counters, compute and QP times and deadline misses. Nothing here reads in-process state of
either process. docs/kpis.md defines every KPI (source frames, windows, filters, units).

The judge measures what an engineer means: the deviation from the lane centre and from a plan
made a second before (not from the newest plan, which restarts at the host), 2-D clearance
between body boxes placed where the plant puts them, time to collision, headway, jerk as the
standards filter it (ISO 15622 / ISO 22179, UN R79), the road-edge margin of the body's
corners, cone gates. Series functions (``*_series``: (t, values) on the host's truth samples)
serve the figures; :func:`compute_kpis` restricts them to a window.
"""

from __future__ import annotations

import math
from array import array
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.signal import butter, sosfiltfilt

from dbc.benchclock import BenchClock
from dbc.codec import CanDatabase, FrameParser
from dbc.enums import ControllerState, FaultCode, SyncMode, TacticalState
from dbc.log.reader import LogLineError, iter_log, open_log
from dbc.secoc import SecOcReceiver, load_key
from ecu.calib.road import ReferencePath, Road
from hil_tests.platform_monitor import Stall

_SERIES = {
    "SIM_TruthPose": ("TruthX", "TruthY"),
    "SIM_TruthMotion": ("TruthYaw", "TruthVx", "TruthVy", "TruthYawRate"),
    "SIM_TruthAccel": ("TruthAx", "TruthAy", "TruthStation", "TruthOffset"),
    "SIM_Status": (
        "Collision", "RoadDeparture", "CmdTimeout", "SimTime", "LockstepTimeouts", "ImpactSpeed",
    ),
    "ADAS_Status": (
        "TacticalState", "ControllerState", "FaultCode", "CycleComputeTime", "QpSolveTime",
        "DeadlineMissCount", "CmdSource", "PlanValid",
    ),
    "ADAS_Plan": (
        "TargetOffset", "TargetSpeed", "LeadGap", "LeadValid", "TargetLane", "FcwActive",
        "AebState",
    ),
    "ADAS_PlanPoint": ("PointIndex", "PlanSeq", "PointStation", "PointOffset", "PointSpeed"),
    "ADAS_SteerCmd": ("SteerWheelAngleReq", "SteerReqEnable"),
    "ADAS_TorqueCmd": ("DriveTorqueReq", "BrakeTorqueReq", "ThrottleReq", "TorqueReqEnable"),
    "EPS_Status": ("SteerWheelAngle",),
    "PCM_Powertrain": ("Gear", "EngineSpeed", "ThrottlePos"),
    "ESP_Brake": ("BrakeTorqueActual", "AbsActive"),
}  # fmt: skip


@dataclass
class Series:
    """Time series of one message: time stamps and one array per signal."""

    t: np.ndarray
    values: dict[str, np.ndarray]

    def __getitem__(self, key: str) -> np.ndarray:
        return self.values[key]

    def __len__(self) -> int:
        return int(self.t.size)


@dataclass
class RunLog:
    """Everything the KPIs and figures need, decoded from one candump log."""

    series: dict[str, Series]
    traffic: dict[int, Series]
    e2e: Counter[str]
    e2e_by_message: dict[str, int]
    line_errors: list[str]
    frames: int
    diag: dict[str, Series] = field(default_factory=dict)
    """ADAS_Diag counters (one series per counter signal, from the page that carries it)."""

    def get(self, name: str) -> Series:
        return self.series.get(name) or Series(np.zeros(0), {})


KEY_FILE_NAME = "secoc.key"
"""The run's SecOC key beside its log (written by the HIL runner, docs/secoc.md)."""


def key_beside(log: str | Path) -> bytes | None:
    """The SecOC key of the run whose log is ``log`` (``secoc.key`` beside it), if any."""
    path = Path(log).parent / KEY_FILE_NAME
    return load_key(path) if path.exists() else None


def read_run_log(
    path: str | Path, database: CanDatabase | None = None, key: bytes | None = None
) -> RunLog:
    """Decode the messages the KPIs use; scan every frame for E2E errors. With the run's SecOC
    ``key`` (docs/secoc.md) secured frames are verified too: a frame on the ECU's command IDs
    that fails authentication (another node's) is an E2E error and never judged as the
    ECU's."""
    db = database or CanDatabase()
    checker = FrameParser(db, secoc=SecOcReceiver(db.db, key) if key is not None else None)
    # per message: time and values, flat (8 bytes a number: the series a log of any length
    # leaves in memory, which the KPIs need whole)
    rows: dict[str, array[float]] = {k: array("d") for k in _SERIES}
    traffic_rows: dict[int, list[tuple[float, tuple[float, ...]]]] = {}
    diag_rows: dict[str, list[tuple[float, float]]] = {}
    ids = {
        db.specs[name].frame_id: name
        for name in (*_SERIES, "SIM_TrafficTruth", "SIM_Sync", "ADAS_Diag")
    }
    # Lockstep runs are judged on simulated time: each frame's simulated send time from the
    # plant's SIM_Clock frames (dbc/benchclock.py), whatever clock the logger stamped (can-utils
    # candump writes the wall clock); realtime runs on the stamps. Which of the two a log is,
    # the first SIM_Sync tells (its Mode); frames before it wait for it.
    clock = BenchClock(db)
    lockstep: bool | None = None
    before_sync: list[tuple[str, float, float, dict]] = []

    def add(name: str, t: float, v: dict) -> None:
        if name == "SIM_TrafficTruth":
            if int(v.get("TrafficValid", 0)):
                row = (v["TrafficStation"], v["TrafficOffset"], v["TrafficSpeed"])
                traffic_rows.setdefault(int(v["VehicleIndex"]), []).append((t, row))
            return
        if name == "ADAS_Diag":
            for k, x in v.items():
                if k not in ("DiagPage", "E2E_CRC", "E2E_Counter"):
                    diag_rows.setdefault(k, []).append((t, x))
            return
        buf = rows[name]
        buf.append(t)
        buf.extend([v[s] for s in _SERIES[name]])

    errors: list[LogLineError] = []
    frames = 0
    with open_log(path) as fh:
        for f in iter_log(fh, errors):
            frames += 1
            msg = f.to_message()  # with its flags: a CAN FD frame on a classic ID is malformed
            sim_t = clock.stamp_s(msg)
            checked = checker.decode(msg)
            name = ids.get(f.frame_id)
            if name is None or checked is None:
                continue
            v = checked.values
            if name == "SIM_Sync":
                if lockstep is None:
                    lockstep = int(v["Mode"]) == SyncMode.LOCKSTEP
                    for n, ts, st, vals in before_sync:
                        add(n, st if lockstep else ts, vals)
                    before_sync.clear()
                continue
            for p in (checked, *checked.authenticated):  # a SecOC carrier brings its partners
                pname = ids.get(db.specs[p.name].frame_id)
                if pname is None:
                    continue
                if lockstep is None:
                    before_sync.append((pname, f.timestamp, sim_t, p.values))
                    continue
                add(pname, sim_t if lockstep else f.timestamp, p.values)
    for n, ts, _, vals in before_sync:  # a log without any sync frame: its own stamps
        add(n, ts, vals)
    series = {}
    for name, flat in rows.items():
        m = np.array(flat, dtype=float).reshape(-1, 1 + len(_SERIES[name]))
        series[name] = Series(m[:, 0].copy(), {s: m[:, i + 1] for i, s in enumerate(_SERIES[name])})
    traffic = {}
    for idx, r in traffic_rows.items():
        t = np.array([a for a, _ in r])
        cols = np.array([b for _, b in r]).reshape(len(r), 3)
        traffic[idx] = Series(t, {"station": cols[:, 0], "offset": cols[:, 1], "speed": cols[:, 2]})
    e2e: Counter[str] = Counter()
    by_msg: Counter[str] = Counter()
    for (label, reason), count in checker.rejected.items():
        if reason.is_e2e_error:  # the one rule of dbc/codec.py, as canlog e2e counts
            e2e[str(reason)] += count
            by_msg[label] += count
    diag = {
        k: Series(np.array([a for a, _ in r]), {"value": np.array([b for _, b in r])})
        for k, r in diag_rows.items()
    }
    return RunLog(series, traffic, e2e, dict(by_msg), [str(e) for e in errors], frames, diag)


def _stats(x: np.ndarray) -> dict[str, float]:
    if x.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    return {
        "p50": float(np.percentile(x, 50)),
        "p99": float(np.percentile(x, 99)),
        "max": float(np.max(x)),
    }


def _collapse(values: Iterable[int]) -> list[int]:
    out: list[int] = []
    for v in values:
        if not out or out[-1] != v:
            out.append(v)
    return out


@dataclass(frozen=True)
class Geometry:
    """Body boxes of the run's vehicles, from the scenario and the vehicle file (never assumed).

    ``host_box_ahead_of_cog_m``: where the plant puts the host's body box, its centre this far
    ahead of the CoG along the body axis (the plant centres the box between the axles:
    ``0.5 (a - b)``, negative when the CoG is ahead of the axle midpoint). Traffic vehicle ``i``
    (``SIM_TrafficTruth.VehicleIndex``, the scenario's ``traffic`` order) has the box
    ``traffic_lengths_m[i]`` x ``traffic_widths_m[i]`` centred on its reference point."""

    host_length_m: float
    host_width_m: float
    traffic_lengths_m: tuple[float, ...] = ()
    traffic_widths_m: tuple[float, ...] = ()
    host_box_ahead_of_cog_m: float = 0.0


# ---------------------------------------------------------------------- time base, windows
Window = Sequence[tuple[float, float]] | None
"""Time intervals ``(t0, t1)`` (inclusive) on the RunLog's time base, or None (the whole run)."""

STATUS_HOLD_S = 0.1
"""An ECU frame (ADAS_Status, ADAS_Plan) stands for the ECU's state until its next frame, for at
most this long (5 cycles): after that the ECU is silent (stalled, killed) and not engaged."""
TRAFFIC_GAP_MAX_S = 0.15
"""Traffic truth (50 ms) is interpolated onto the host's samples only between frames at most
this far apart (3 periods); elsewhere the vehicle has no data."""
ENGAGED_STATES = (ControllerState.ACTIVE, ControllerState.DEGRADED, ControllerState.SAFE_STOP)
"""Controller states in which the ECU drives the car."""
LANE_STATES = (TacticalState.LANE_KEEP, TacticalState.FOLLOW, TacticalState.LANE_KEEP_PASS)
"""Tactical states that keep a lane (the lane deviation is judged in these only)."""
LANE_SETTLE_S = 1.0
"""The lane deviation is judged from this long after each engagement."""
PLAN_AGE_S = 1.0
"""Plan tracking: the truth is held against the newest plan made at least this long before."""
PLAN_POINT_STEP_S = 0.25
"""ADAS_PlanPoint i is the plan's predicted state i x this after the plan took effect."""
PLAN_GROUP_GAP_S = 0.5
"""PlanPoint frames of one plan (same PlanSeq, consecutive) lie closer together than this."""
LONG_JERK_AVERAGE_S = 1.0
"""Longitudinal jerk: centred average of d(ax)/dt over this long (ISO 15622 / ISO 22179 judge
the jerk of an ACC as an average over 1 s)."""
LAT_ACCEL_FILTER_HZ = 0.5
LAT_ACCEL_FILTER_ORDER = 4
LAT_JERK_AVERAGE_S = 0.5
"""Lateral jerk as UN R79 (03 series, Annex 8) measures it: the lateral acceleration low-pass
filtered by a 4th-order Butterworth at 0.5 Hz, then the 0.5 s moving average of its derivative
(here centred, and the filter run forward and backward: zero phase, no time shift)."""
MIN_HEADWAY_SPEED_MPS = 0.1
"""Time headway is undefined (NaN) at or below this host speed (standstill)."""
MIN_CLOSING_SPEED_MPS = 0.01
"""A vehicle is closed on (and has a time to collision) above this closing speed."""


def run_time_origin(run: RunLog) -> float:
    """The run's time origin: its first truth frame (``SIM_TruthPose/Motion/Accel``) on the
    RunLog's time base. ``time_s`` windows, ``collision_time_s``, the figures and the reports'
    ``t_s`` count from it. NaN for a log without truth frames."""
    firsts = [
        float(run.get(n).t[0])
        for n in ("SIM_TruthPose", "SIM_TruthMotion", "SIM_TruthAccel")
        if len(run.get(n))
    ]
    return min(firsts) if firsts else math.nan


def time_window(run: RunLog, t0_s: float, t1_s: float) -> tuple[tuple[float, float]]:
    """The window ``{time_s: [t0_s, t1_s]}``: times from :func:`run_time_origin`."""
    origin = run_time_origin(run)
    return ((origin + t0_s, origin + t1_s),)


def in_window(t: np.ndarray, window: Window) -> np.ndarray:
    """Which of the times ``t`` lie in ``window`` (None: all); interval ends included."""
    t = np.asarray(t, dtype=float)
    if window is None:
        return np.ones(t.shape, bool)
    keep = np.zeros(t.shape, bool)
    for t0, t1 in window:
        keep |= (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
    return keep


def mask_to_window(t: np.ndarray, mask: np.ndarray) -> tuple[tuple[float, float], ...]:
    """The runs of consecutive True samples of ``mask`` as a window ``((t_first, t_last), ...)``."""
    m = np.asarray(mask, bool)
    if not m.any():
        return ()
    edges = np.diff(np.concatenate(([0], m.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return tuple((float(t[a]), float(t[b])) for a, b in zip(starts, ends, strict=True))


def tactical_window(run: RunLog, states: Iterable[str | int]) -> tuple[tuple[float, float], ...]:
    """The window ``{tactical: [...]}``: the truth samples at which the ECU was engaged
    (:func:`engagement`) in one of the tactical ``states`` (names or values)."""
    want = [int(TacticalState[s]) if isinstance(s, str) else int(s) for s in states]
    h = host_track(run)
    engaged, _ = engagement(run, h.t)
    tact = held_signal(run, "ADAS_Status", "TacticalState", h.t)
    return mask_to_window(h.t, engaged & np.isin(tact, want))


def station_window(run: RunLog, s0_m: float, s1_m: float) -> tuple[tuple[float, float], ...]:
    """The window ``{station_m: [s0_m, s1_m]}``: the truth samples with the CoG's station in
    ``[s0_m, s1_m]``."""
    h = host_track(run)
    return mask_to_window(h.t, (h.station >= s0_m) & (h.station <= s1_m))


def speed_window(run: RunLog, v0_mps: float, v1_mps: float) -> tuple[tuple[float, float], ...]:
    """The window ``{speed_mps: [v0_mps, v1_mps]}``: the truth samples with the host's speed
    over ground, hypot(vx, vy), in ``[v0_mps, v1_mps]`` (the speed bands of ISO 15622)."""
    h = host_track(run)
    v = np.hypot(h.vx, h.vy)
    return mask_to_window(h.t, (v >= v0_mps) & (v <= v1_mps))


def _resample(t: np.ndarray, tp: np.ndarray, fp: np.ndarray, max_gap_s: float) -> np.ndarray:
    """``fp`` (sampled at ``tp``, increasing) linearly interpolated at ``t``; NaN where the
    bracketing samples are more than ``max_gap_s`` apart or ``t`` is further than that outside
    (within that outside: the first or last sample's value). A time within 1e-9 s of a sample
    (float rounding of an exact hit) is that sample's, whatever the gap."""
    out = np.full(t.shape, math.nan)
    if tp.size == 0 or t.size == 0:
        return out
    n = tp.size
    j = np.searchsorted(tp, t, side="left")
    prev, nxt = tp[np.clip(j - 1, 0, n - 1)], tp[np.clip(j, 0, n - 1)]
    inside = (j > 0) & (j < n)
    gap = np.where(inside, nxt - prev, np.minimum(np.abs(t - prev), np.abs(nxt - t)))
    hit = np.minimum(np.abs(t - prev), np.abs(nxt - t)) <= 1e-9
    ok = (gap <= max_gap_s + 1e-9) | hit
    out[ok] = np.interp(t[ok], tp, fp)
    return out


def _hold(t: np.ndarray, tf: np.ndarray, max_age_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Index of the latest frame at or before each ``t`` and whether it is at most
    ``max_age_s`` old (zero-order hold of a frame's values)."""
    j = np.searchsorted(tf, t, side="right") - 1
    jc = np.clip(j, 0, max(tf.size - 1, 0))
    valid = (j >= 0) & (tf.size > 0)
    if tf.size:
        valid &= t - tf[jc] <= max_age_s + 1e-9
    return jc, valid


def _time_ordered(t: np.ndarray) -> np.ndarray:
    """Which frames (times ``t``, in log order) a source of interpolation or holding keeps:
    each frame later than every frame before it (docs/kpis.md §1.1). Of frames with equal
    times the first is kept; a frame whose time goes back is left out. Every frame of a
    lockstep log with SIM_Clock and of a realtime log is kept; logs of older benches (the
    SIM_Sync time base) repeat a time at their start."""
    t = np.asarray(t, float)
    keep = np.ones(t.shape, bool)
    if t.size > 1:
        keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    return keep


def _in_time_order(s: Series) -> Series:
    """``s`` restricted to :func:`_time_ordered` frames (itself when it keeps them all)."""
    keep = _time_ordered(s.t)
    if keep.all():
        return s
    return Series(s.t[keep], {k: v[keep] for k, v in s.values.items()})


def held_signal(
    run: RunLog, message: str, signal: str, t: np.ndarray, max_age_s: float = STATUS_HOLD_S
) -> np.ndarray:
    """``message.signal`` as it stood at the times ``t`` (the latest frame at or before each, at
    most ``max_age_s`` old); NaN where there is none."""
    s = _in_time_order(run.get(message))
    out = np.full(np.shape(t), math.nan)
    if not len(s) or signal not in s.values:
        return out
    j, valid = _hold(np.asarray(t, float), s.t, max_age_s)
    out[valid] = s[signal][j[valid]]
    return out


def engagement(run: RunLog, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whether the ECU drove the car at each time ``t``, and since when (NaN when not).

    Engaged: the latest ADAS_Status at or before ``t`` (at most :data:`STATUS_HOLD_S` old) shows
    a controller state of :data:`ENGAGED_STATES` and is not the ECU's shutdown frame (FaultCode
    SHUTDOWN), and the latest SIM_Status does not show the plant's command timeout (its gateway
    then drives). An engagement starts at the first of a run of engaged status frames, each at
    most :data:`STATUS_HOLD_S` after the one before."""
    t = np.asarray(t, float)
    st = _in_time_order(run.get("ADAS_Status"))
    if not len(st):
        return np.zeros(t.shape, bool), np.full(t.shape, math.nan)
    on = np.isin(st["ControllerState"], [int(x) for x in ENGAGED_STATES])
    on &= st["FaultCode"] != int(FaultCode.SHUTDOWN)
    cont = np.zeros(on.shape, bool)
    cont[1:] = on[:-1] & (np.diff(st.t) <= STATUS_HOLD_S + 1e-9)
    first = np.maximum.accumulate(np.where(on & ~cont, np.arange(on.size), 0))
    j, valid = _hold(t, st.t, STATUS_HOLD_S)
    engaged = valid & on[j]
    sim = _in_time_order(run.get("SIM_Status"))
    if len(sim):
        k, fresh = _hold(t, sim.t, STATUS_HOLD_S)
        engaged &= ~(fresh & (sim["CmdTimeout"][k] > 0))
    since = np.where(engaged, st.t[first[j]], math.nan)
    return engaged, since


# ---------------------------------------------------------------------- the host's motion
@dataclass(frozen=True)
class HostTrack:
    """The host's true motion, every signal on the SIM_TruthAccel samples (the frames of one
    plant step are interpolated onto them; yaw unwrapped). NaN where a truth message is
    missing."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    yaw_rate: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    station: np.ndarray
    offset: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def speed(self) -> np.ndarray:
        """Speed over ground, hypot(vx, vy) [m/s]."""
        return np.hypot(self.vx, self.vy)


_TRUTH_GAP_S = 0.05  # a truth frame missing for more than two steps: no data


def host_track(run: RunLog) -> HostTrack:
    """The host's truth on one time base (:class:`HostTrack`): the samples are the
    SIM_TruthAccel frames in time order (:func:`_time_ordered`), the other truth messages
    interpolated onto them (:func:`_resample`, gap limit 50 ms)."""
    acc, pose, mot = (
        _in_time_order(run.get(n)) for n in ("SIM_TruthAccel", "SIM_TruthPose", "SIM_TruthMotion")
    )
    t = acc.t.astype(float)

    def on(s: Series, name: str, unwrap: bool = False) -> np.ndarray:
        if not len(s) or name not in s.values:
            return np.full(t.shape, math.nan)
        v = np.unwrap(s[name]) if unwrap else s[name]
        return _resample(t, s.t, v, _TRUTH_GAP_S)

    def own(name: str) -> np.ndarray:
        return acc[name].astype(float) if len(acc) else np.zeros(0)

    return HostTrack(
        t=t,
        x=on(pose, "TruthX"),
        y=on(pose, "TruthY"),
        yaw=on(mot, "TruthYaw", unwrap=True),
        vx=on(mot, "TruthVx"),
        vy=on(mot, "TruthVy"),
        yaw_rate=on(mot, "TruthYawRate"),
        ax=own("TruthAx"),
        ay=own("TruthAy"),
        station=own("TruthStation"),
        offset=own("TruthOffset"),
    )


def _wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def _finite_eval(fn, x: np.ndarray) -> np.ndarray:
    """``fn(x)`` where x is finite, NaN elsewhere (road queries refuse NaN)."""
    out = np.full(x.shape, math.nan)
    ok = np.isfinite(x)
    if ok.any():
        out[ok] = fn(x[ok])
    return out


def _nanmin(a: np.ndarray, axis: int = 0) -> np.ndarray:
    """Minimum over ``axis`` ignoring NaN; NaN where every value is NaN (no warning)."""
    a = np.asarray(a, float)
    if a.shape[axis] == 0:
        return np.full(np.delete(a.shape, axis), math.nan)
    m = np.min(np.where(np.isnan(a), np.inf, a), axis=axis)
    return np.where(np.all(np.isnan(a), axis=axis), math.nan, m)


def _masked(x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    x = np.asarray(x, float)[mask]
    return x[np.isfinite(x)]


def _max(x: np.ndarray) -> float:
    return float(np.max(x)) if x.size else math.nan


def _min(x: np.ndarray) -> float:
    return float(np.min(x)) if x.size else math.nan


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else math.nan


# ---------------------------------------------------------------------- lane and plan
def lane_deviation_series(run: RunLog, road: Road) -> tuple[np.ndarray, np.ndarray]:
    """(t, offset of the CoG from the centre of the lane the tactical layer targets) [m].

    Truth offset (``SIM_TruthAccel.TruthOffset``) minus the centre offset of
    ``ADAS_Plan.TargetLane`` as it stood then (held at most :data:`STATUS_HOLD_S`); positive
    = left of the lane centre. NaN where no fresh ADAS_Plan frame gives a lane of this road.
    Every sample; ``lane_deviation_*`` judge it in the lane-keeping states only."""
    h = host_track(run)
    lane = held_signal(run, "ADAS_Plan", "TargetLane", h.t)
    ok = np.isfinite(lane) & (lane >= 0) & (lane < road.lanes.count)
    dev = np.full(h.t.shape, math.nan)
    if ok.any():
        dev[ok] = h.offset[ok] - road.lane_centre_offset_m(lane[ok].astype(int))
    return h.t, dev


@dataclass(frozen=True)
class PlanPoints:
    """The plans the ECU adopted (``ADAS_PlanPoint``): ``t`` the time of each plan's first
    frame, ``station_m``/``offset_m``/``speed_mps`` (plans x 8) by PointIndex, NaN for a point
    not received."""

    t: np.ndarray
    seq: np.ndarray
    station_m: np.ndarray
    offset_m: np.ndarray
    speed_mps: np.ndarray


def plan_points(run: RunLog, n_points: int = 8) -> PlanPoints:
    """Group the ADAS_PlanPoint frames into plans: consecutive frames with one PlanSeq, each
    less than :data:`PLAN_GROUP_GAP_S` after the one before, are one plan (a point sent twice:
    the later value)."""
    pp = run.get("ADAS_PlanPoint")
    if not len(pp):
        e = np.zeros((0, n_points))
        return PlanPoints(np.zeros(0), np.zeros(0, int), e, e.copy(), e.copy())
    seq = pp["PlanSeq"].astype(int)
    new = np.ones(seq.size, bool)
    new[1:] = (seq[1:] != seq[:-1]) | (np.diff(pp.t) >= PLAN_GROUP_GAP_S)
    plan = np.cumsum(new) - 1
    n = int(plan[-1]) + 1
    idx = pp["PointIndex"].astype(int)
    ok = (idx >= 0) & (idx < n_points)
    grid = {k: np.full((n, n_points), math.nan) for k in ("s", "L", "v")}
    for key, sig in (("s", "PointStation"), ("L", "PointOffset"), ("v", "PointSpeed")):
        grid[key][plan[ok], idx[ok]] = pp[sig][ok]  # later frames overwrite earlier ones
    first = np.flatnonzero(new)
    return PlanPoints(pp.t[first], seq[first], grid["s"], grid["L"], grid["v"])


def plan_tracking_series(
    run: RunLog, min_age_s: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(t, truth offset minus the offset that the newest plan made at least ``min_age_s``
    (default :data:`PLAN_AGE_S`) before t predicted at the host's true station) [m].

    The plan: the newest of :func:`plan_points` whose time (its first frame) is at or before
    ``t - min_age_s`` and not before the current engagement began. Its offset at the truth
    station: linear between its points in PointIndex order, only where the points cover the
    station (first to last received point; stations non-decreasing). NaN elsewhere. Replanning
    cannot hide a lag: the plan held against the truth is one the ECU committed to a second
    before."""
    h = host_track(run)
    err = np.full(h.t.shape, math.nan)
    plans = plan_points(run)
    if not plans.t.size or not len(h):
        return h.t, err
    age = PLAN_AGE_S if min_age_s is None else min_age_s
    _, since = engagement(run, h.t)
    k = np.searchsorted(plans.t, h.t - age + 1e-9, side="right") - 1
    use = (k >= 0) & np.isfinite(since)
    use[use] &= plans.t[k[use]] >= since[use] - 1e-9
    for p in np.unique(k[use]):
        s, L = plans.station_m[p], plans.offset_m[p]
        got = np.isfinite(s) & np.isfinite(L)
        if got.sum() < 2 or np.any(np.diff(s[got]) < 0):
            continue
        sp, lp = s[got], L[got]
        rows = np.flatnonzero(use & (k == p))
        sh = h.station[rows]
        cover = (sh >= sp[0]) & (sh <= sp[-1])
        err[rows[cover]] = h.offset[rows[cover]] - _polyline(sh[cover], sp, lp)
    return h.t, err


def _polyline(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """The polyline through the points (``xp``, ``fp``) in their order (``xp`` non-decreasing,
    ``xp[0] <= x <= xp[-1]``) at ``x``: linear between the last point with xp <= x and the
    next one. Where points share a station the polyline steps there, and at that station
    itself the last of them holds (right-continuous); at the last station, the last point."""
    j = np.searchsorted(xp, x, side="right") - 1
    last = j >= xp.size - 1
    jc = np.clip(j, 0, max(xp.size - 2, 0))
    x0, x1, f0, f1 = xp[jc], xp[jc + 1], fp[jc], fp[jc + 1]
    w = (x - x0) / np.where(x1 > x0, x1 - x0, 1.0)
    return np.where(last, fp[-1], f0 + w * (f1 - f0))


# ---------------------------------------------------------------------- other vehicles
@dataclass(frozen=True)
class _Scene:
    """The host and every other vehicle on the host's samples (vehicles x samples arrays)."""

    t: np.ndarray
    gap_ahead: np.ndarray
    gap_behind: np.ndarray
    closing_mps: np.ndarray
    clearance: np.ndarray
    host_speed: np.ndarray


def _box_corners(cx, cy, heading, length, width) -> np.ndarray:
    """Corners (..., 4, 2) of oriented rectangles, counter-clockwise: FL, RL, RR, FR."""
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    lx = 0.5 * np.asarray(length)[..., None] * np.array([1.0, -1.0, -1.0, 1.0])
    ly = 0.5 * np.asarray(width)[..., None] * np.array([1.0, 1.0, -1.0, -1.0])
    x = cx[..., None] + lx * c - ly * s
    y = cy[..., None] + lx * s + ly * c
    return np.stack((x, y), axis=-1)


def box_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2-D distance between convex quadrilaterals ``a`` and ``b`` (corners (..., 4, 2) in
    order); 0 where they touch or overlap (separating-axis test on the edge normals)."""
    overlap = np.ones(a.shape[:-2], bool)
    for poly in (a, b):
        edge = np.roll(poly, -1, axis=-2) - poly
        normal = np.stack((-edge[..., 1], edge[..., 0]), axis=-1)  # (..., 4, 2)
        pa = np.einsum("...ik,...jk->...ij", normal, a)  # (..., axis, corner)
        pb = np.einsum("...ik,...jk->...ij", normal, b)
        sep = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
        overlap &= ~sep.any(-1)

    def corner_to_edges(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        q0 = q[..., None, :, :]
        d = np.roll(q, -1, axis=-2)[..., None, :, :] - q0  # (..., 1, 4, 2)
        w = p[..., :, None, :] - q0  # (..., 4, 4, 2)
        u = np.clip(np.sum(w * d, -1) / np.maximum(np.sum(d * d, -1), 1e-12), 0.0, 1.0)
        return np.min(np.linalg.norm(w - u[..., None] * d, axis=-1), axis=(-2, -1))

    dist = np.minimum(corner_to_edges(a, b), corner_to_edges(b, a))
    return np.where(overlap, 0.0, dist)


def _scene(run: RunLog, geometry: Geometry, road: Road) -> _Scene:
    h = host_track(run)
    n_t = h.t.size
    g = geometry
    ids = sorted(run.traffic)
    for idx in ids:
        if idx >= len(g.traffic_lengths_m) or idx >= len(g.traffic_widths_m):
            raise ValueError(
                f"the log has traffic vehicle {idx}; the scenario's geometry has "
                f"{len(g.traffic_lengths_m)} (is it the scenario of this log?)"
            )
    shape = (len(ids), n_t)
    out = {k: np.full(shape, math.nan) for k in ("ahead", "behind", "closing", "clear")}
    if ids and n_t:
        host_ok = np.isfinite(h.station) & np.isfinite(h.offset) & np.isfinite(h.yaw)
        host_ok &= np.isfinite(h.vx) & np.isfinite(h.vy)
        pose_ok = np.isfinite(h.x) & np.isfinite(h.y)
        th_h = _finite_eval(road.heading, np.where(host_ok, h.station, math.nan))
        k_h = _finite_eval(road.curvature, np.where(host_ok, h.station, math.nan))
        rel_h = _wrap(h.yaw - th_h)
        ch, sh = np.cos(rel_h), np.sin(rel_h)
        dx = g.host_box_ahead_of_cog_m
        s_h = h.station + dx * ch / (1.0 - k_h * h.offset)  # the box centre, in stations
        L_h = h.offset + dx * sh
        hs_h = 0.5 * (g.host_length_m * np.abs(ch) + g.host_width_m * np.abs(sh))
        hl_h = 0.5 * (g.host_length_m * np.abs(sh) + g.host_width_m * np.abs(ch))
        v_s_h = (h.vx * ch - h.vy * sh) / (1.0 - k_h * h.offset)
        host_box = _box_corners(
            h.x + dx * np.cos(h.yaw), h.y + dx * np.sin(h.yaw), h.yaw,
            np.full(n_t, g.host_length_m), np.full(n_t, g.host_width_m),
        )  # fmt: skip
        for row, idx in enumerate(ids):
            tr = _in_time_order(run.traffic[idx])
            tt, st, lt, vt = tr.t, tr["station"], tr["offset"], tr["speed"]
            dldt = np.gradient(lt, tt) if tt.size > 1 else np.zeros(tt.size)
            S = _resample(h.t, tt, st, TRAFFIC_GAP_MAX_S)
            ok = np.isfinite(S) & host_ok
            if not ok.any():
                continue
            Lt = _resample(h.t, tt, lt, TRAFFIC_GAP_MAX_S)[ok]
            Vt = _resample(h.t, tt, vt, TRAFFIC_GAP_MAX_S)[ok]
            Dt = _resample(h.t, tt, dldt, TRAFFIC_GAP_MAX_S)[ok]
            St = S[ok]
            x_c, y_c, th_c, k_c = road.pose(St)
            v_along = Vt * (1.0 - k_c * Lt)
            moving = v_along > 1e-6
            rel_t = np.where(moving, np.arctan2(Dt, np.where(moving, v_along, 1.0)), 0.0)
            ct, stn = np.cos(rel_t), np.sin(rel_t)
            length, width = g.traffic_lengths_m[idx], g.traffic_widths_m[idx]
            hs_t = 0.5 * (length * np.abs(ct) + width * np.abs(stn))
            hl_t = 0.5 * (length * np.abs(stn) + width * np.abs(ct))
            lat = np.abs(Lt - L_h[ok]) < hl_h[ok] + hl_t
            mid_k = road.curvature(0.5 * (St + s_h[ok]))
            metric = 1.0 - mid_k * 0.5 * (Lt + L_h[ok])
            ahead = St > s_h[ok]
            front = (St - s_h[ok]) * metric - (hs_t + hs_h[ok])
            back = (s_h[ok] - St) * metric - (hs_t + hs_h[ok])
            out["ahead"][row, ok] = np.where(lat & ahead, front, math.nan)
            out["behind"][row, ok] = np.where(lat & ~ahead, back, math.nan)
            out["closing"][row, ok] = (v_s_h[ok] - Vt) * metric
            wx = x_c - Lt * np.sin(th_c)
            wy = y_c + Lt * np.cos(th_c)
            box = _box_corners(wx, wy, th_c + rel_t, np.full(wx.size, length),
                               np.full(wx.size, width))  # fmt: skip
            clear = box_distance(host_box[ok], box)
            out["clear"][row, ok] = np.where(pose_ok[ok], clear, math.nan)
    return _Scene(h.t, out["ahead"], out["behind"], out["closing"], out["clear"], h.speed)


def gap_series(
    run: RunLog, geometry: Geometry, road: Road, *, behind: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(t, along-road gap between the body boxes of the host and the nearest vehicle ahead in
    its path) [m]; ``behind``: the nearest vehicle behind instead.

    Each box is taken as its footprint along and across the road: the road-aligned rectangle
    around the oriented box, half-length 0.5 (l |cos r| + w |sin r|) and half-width
    0.5 (l |sin r| + w |cos r|) for its heading r relative to the road (the host's box centred
    ``host_box_ahead_of_cog_m`` ahead of the CoG, r from the truth yaw; the other's at its
    reference point, r its path angle, see :func:`clearance_series`). In the host's path: the
    footprints overlap across the road (|L_other - L_host| < the sum of the half-widths).
    Ahead: the other's centre station is greater. The gap: the centres' station difference
    times (1 - kappa L) at their mid-station and mid-offset (metres along the lane on a curve),
    less both half-lengths; <= 0: the footprints overlap. NaN where no vehicle is in the path
    on that side."""
    sc = _scene(run, geometry, road)
    return sc.t, _gap_of(sc, behind)


def _gap_of(sc: _Scene, behind: bool = False) -> np.ndarray:
    return _nanmin(sc.gap_behind if behind else sc.gap_ahead)


def ttc_series(run: RunLog, geometry: Geometry, road: Road) -> tuple[np.ndarray, np.ndarray]:
    """(t, time to collision) [s]: the smallest, over the vehicles ahead in the host's path
    (:func:`gap_series`) that it closes on (faster than :data:`MIN_CLOSING_SPEED_MPS`), of
    gap / closing speed. Closing speed: the host's
    ds/dt (from the truth velocities, (vx cos psi_rel - vy sin psi_rel) / (1 - kappa L)) minus
    the other's (``TrafficSpeed``), times the gap's (1 - kappa L). 0 where the footprints
    overlap; NaN where no vehicle ahead is closed on."""
    sc = _scene(run, geometry, road)
    return sc.t, _ttc_of(sc)


def _ttc_of(sc: _Scene) -> np.ndarray:
    gap, v = sc.gap_ahead, sc.closing_mps
    closing = np.isfinite(gap) & (v > MIN_CLOSING_SPEED_MPS)
    ttc = np.where(closing, np.maximum(gap, 0.0) / np.where(closing, v, 1.0), math.nan)
    return _nanmin(ttc)


def time_headway_series(
    run: RunLog, geometry: Geometry, road: Road
) -> tuple[np.ndarray, np.ndarray]:
    """(t, time headway) [s]: the gap to the nearest vehicle ahead in the host's path
    (:func:`gap_series`) over the host's speed over ground (ISO 15622 time gap). NaN where no
    vehicle is ahead or the host is at or below :data:`MIN_HEADWAY_SPEED_MPS`. Every sample;
    ``min_time_headway_s`` judges it while the tactical state is FOLLOW."""
    sc = _scene(run, geometry, road)
    return sc.t, _headway_of(sc)


def _headway_of(sc: _Scene) -> np.ndarray:
    gap = _nanmin(sc.gap_ahead)
    moving = sc.host_speed > MIN_HEADWAY_SPEED_MPS
    return np.where(moving, gap / np.where(moving, sc.host_speed, 1.0), math.nan)


def clearance_series(run: RunLog, geometry: Geometry, road: Road) -> tuple[np.ndarray, np.ndarray]:
    """(t, smallest 2-D distance between the host's body box and any other vehicle's) [m].

    Host: ``host_length_m`` x ``host_width_m`` centred ``host_box_ahead_of_cog_m`` ahead of the
    truth CoG (``TruthX/Y``) along the truth yaw. Other vehicle i: its box centred at
    ``road.to_world(TrafficStation, TrafficOffset)``, heading the road's at its station plus
    atan2(dL/dt, v (1 - kappa L)) (dL/dt by central differences of TrafficOffset; the plant's
    own placement). Any lane; 0 where the boxes touch or overlap; NaN where no vehicle has
    data."""
    sc = _scene(run, geometry, road)
    return sc.t, _nanmin(sc.clearance)


# ---------------------------------------------------------------------- comfort and road
def jerk_long_series(run: RunLog) -> tuple[np.ndarray, np.ndarray]:
    """(t, longitudinal jerk) [m/s^3]: the centred :data:`LONG_JERK_AVERAGE_S` average of
    d(TruthAx)/dt, i.e. (ax(t + 0.5 s) - ax(t - 0.5 s)) / 1 s (ISO 15622 / ISO 22179 average
    the ACC's jerk over 1 s), ax(t +- 0.5 s) by the host track's interpolation rule (linear
    between samples at most 50 ms apart: a gap in the truth gives no jerk, it is not bridged).
    NaN within 0.5 s of the ends."""
    h = host_track(run)
    return h.t, _centred_rate(h.t, LONG_JERK_AVERAGE_S, h.t, h.ax, max_gap_s=_TRUTH_GAP_S)


def jerk_lat_series(run: RunLog) -> tuple[np.ndarray, np.ndarray]:
    """(t, lateral jerk) [m/s^3] the UN R79 way: ``TruthAy`` resampled linearly (across any
    gap) onto a uniform grid of the truth period Δ (the median sample spacing) from the first
    sample, M = round((t_last - t_first) / Δ) + 1 points (the grid point nearest the last
    sample ends it; one past the last sample takes its value), low-pass filtered by a
    4th-order Butterworth at 0.5 Hz run forward and backward (``scipy.signal.sosfiltfilt``
    with odd padding by the whole series, ``padlen = M - 1``: the filter's start-up transient
    dies out in the padding), then the centred 0.5 s average of its derivative:
    (ay_f(t + 0.25 s) - ay_f(t - 0.25 s)) / 0.5 s, ay_f linear between grid points, at the
    truth samples t. NaN within 0.25 s of the grid's ends and for fewer than 2 samples."""
    h = host_track(run)
    out = np.full(h.t.shape, math.nan)
    if h.t.size < 2:
        return h.t, out
    dt = float(np.median(np.diff(h.t)))
    if not dt > 0:
        return h.t, out
    grid = h.t[0] + dt * np.arange(int(round((h.t[-1] - h.t[0]) / dt)) + 1)
    ay = np.interp(grid, h.t, h.ay)
    sos = butter(LAT_ACCEL_FILTER_ORDER, LAT_ACCEL_FILTER_HZ, fs=1.0 / dt, output="sos")
    ay_f = sosfiltfilt(sos, ay, padtype="odd", padlen=ay.size - 1)
    return h.t, _centred_rate(h.t, LAT_JERK_AVERAGE_S, grid, ay_f)


def _centred_rate(
    t: np.ndarray,
    span_s: float,
    tp: np.ndarray,
    xp: np.ndarray,
    max_gap_s: float | None = None,
) -> np.ndarray:
    """(x(t + span/2) - x(t - span/2)) / span at the times ``t``, x linear between its samples
    (``tp``, ``xp``; with ``max_gap_s`` only between samples at most that far apart,
    :func:`_resample`); NaN where t +- span/2 leaves the samples or falls in such a gap."""
    out = np.full(np.shape(t), math.nan)
    if np.size(tp) < 2:
        return out
    half = 0.5 * span_s
    ok = (t - half >= tp[0] - 1e-9) & (t + half <= tp[-1] + 1e-9)

    def at(x: np.ndarray) -> np.ndarray:
        return np.interp(x, tp, xp) if max_gap_s is None else _resample(x, tp, xp, max_gap_s)

    out[ok] = (at(t[ok] + half) - at(t[ok] - half)) / span_s
    return out


def road_edge_margin_series(
    run: RunLog, geometry: Geometry, road: Road
) -> tuple[np.ndarray, np.ndarray]:
    """(t, distance of the host's body corner nearest to a road edge, inside the road) [m].

    The four corners of the body box (:func:`clearance_series`) in world coordinates,
    projected onto the road (``Road.to_road``, hint: the truth station); each corner's margin
    is min(left edge - L, L - right edge), the sample's the smallest of its four. Negative:
    that corner is off the road (the plant's road departure)."""
    h = host_track(run)
    g = geometry
    out = np.full(h.t.shape, math.nan)
    ok = np.isfinite(h.x) & np.isfinite(h.y) & np.isfinite(h.yaw) & np.isfinite(h.station)
    if not ok.any():
        return h.t, out
    dx = g.host_box_ahead_of_cog_m
    yaw = h.yaw[ok]
    box = _box_corners(
        h.x[ok] + dx * np.cos(yaw), h.y[ok] + dx * np.sin(yaw), yaw,
        np.full(yaw.size, g.host_length_m), np.full(yaw.size, g.host_width_m),
    )  # fmt: skip
    hint = np.repeat(h.station[ok], 4)
    _, L = road.to_road(box[..., 0].ravel(), box[..., 1].ravel(), hint)
    L = np.asarray(L).reshape(-1, 4)
    margin = np.minimum(road.left_edge_offset_m - L, L - road.right_edge_offset_m)
    out[ok] = margin.min(axis=1)
    return h.t, out


def _time_when(t: np.ndarray, flag: np.ndarray, win: np.ndarray) -> float:
    """Seconds during which ``flag`` held, over the samples ``t`` inside the window ``win``
    (each sample stands until the next); NaN without a sample in the window."""
    if t.size < 2 or not win.any():
        return math.nan
    dt = np.diff(t, append=t[-1])
    return float(np.sum(dt[flag & win]))


def _counter_increase(s: Series | None, window: Window) -> int | float:
    """How much a cumulative ECU counter (``ADAS_Diag``) rose at the frames inside ``window``:
    the sum of the rises between consecutive frames, the first frame counting its own value
    (the ECU counts from its start); a fall (a restarted ECU counting from zero again) counts
    the new value. NaN when no frame of the counter lies in the window."""
    if s is None or not len(s):
        return math.nan
    v = s["value"].astype(float)
    rise = np.empty_like(v)
    rise[0] = v[0]
    d = np.diff(v)
    rise[1:] = np.where(d >= 0, d, v[1:])
    inside = in_window(s.t, window)
    return int(np.sum(rise[inside])) if inside.any() else math.nan


def compute_kpis(
    run: RunLog,
    geometry: Geometry,
    platform_stalls: Sequence[Stall] | None = None,
    *,
    road: Road,
    window: Window = None,
) -> dict[str, object]:
    """The report's KPIs; docs/kpis.md defines each (frames, windows, filters, units).

    Every series is computed over the whole log (derivatives, filters, interpolation) and
    then restricted to the samples inside ``window`` (None: the whole run; see
    :func:`in_window`, :func:`time_window`, :func:`tactical_window`, :func:`station_window`).
    A KPI with no sample in its window is NaN (a flag: None): it claims nothing without
    evidence. ``platform_stalls``: the stalls the bench's platform witnesses saw
    (:mod:`hil_tests.platform_monitor`), on the log's clock; each deadline miss is held against
    them (:func:`attribute_deadline_misses`). None: no witness ran, every miss is the ECU's."""
    h = host_track(run)
    status, ecu = run.get("SIM_Status"), run.get("ADAS_Status")
    plan_frame = run.get("ADAS_Plan")
    nan = math.nan
    out: dict[str, object] = {}
    origin = run_time_origin(run)
    truth_t = [run.get(n).t for n in ("SIM_TruthPose", "SIM_TruthMotion", "SIM_TruthAccel")]
    truth_t = [x for x in truth_t if x.size]
    out["duration_s"] = (
        float(max(x[-1] for x in truth_t) - origin) if truth_t else 0.0
    )  # first to last truth frame, whatever the window
    win = in_window(h.t, window)
    engaged, since = engagement(run, h.t)
    ctrl = win & engaged
    tact = held_signal(run, "ADAS_Status", "TacticalState", h.t)

    # ---- the plant's flags: None without a SIM_Status frame in the window (no evidence)
    sw = in_window(status.t, window) if len(status) else np.zeros(0, bool)
    if sw.any():
        hit = status["Collision"][sw] > 0
        out["collision"] = bool(hit.any())
        out["road_departure"] = bool(np.any(status["RoadDeparture"][sw] > 0))
        out["plant_command_timeout"] = bool(np.any(status["CmdTimeout"][sw] > 0))
        if hit.any():
            i = int(np.flatnonzero(sw)[np.argmax(hit)])
            out["collision_time_s"] = float(status.t[i] - origin)
            imp = status.values.get("ImpactSpeed")
            out["impact_speed_mps"] = float(imp[i]) if imp is not None else nan
        else:
            out["collision_time_s"] = nan
            out["impact_speed_mps"] = 0.0
        lt = Series(status.t, {"value": status["LockstepTimeouts"]})
        out["lockstep_timeouts"] = _counter_increase(lt, window)
    else:
        for k in ("collision", "road_departure", "plant_command_timeout"):
            out[k] = None
        out["collision_time_s"] = out["impact_speed_mps"] = out["lockstep_timeouts"] = nan

    # ---- the ECU's control: engaged samples in the window
    speed = h.speed
    out["max_speed_mps"] = _max(_masked(speed, ctrl))
    out["min_speed_mps"] = _min(_masked(speed, ctrl))
    last = np.flatnonzero(win & np.isfinite(speed))
    out["final_speed_mps"] = float(speed[last[-1]]) if last.size else nan
    out["ax_min_mps2"] = _min(_masked(h.ax, ctrl))
    out["ax_max_mps2"] = _max(_masked(h.ax, ctrl))
    out["max_abs_ay_mps2"] = _max(np.abs(_masked(h.ay, ctrl)))
    out["max_abs_yaw_rate_dps"] = _max(np.degrees(np.abs(_masked(h.yaw_rate, ctrl))))
    out["jerk_long_max_mps3"] = _max(np.abs(_masked(jerk_long_series(run)[1], ctrl)))
    out["jerk_lat_max_mps3"] = _max(np.abs(_masked(jerk_lat_series(run)[1], ctrl)))

    course = road.reference_path(geometry.host_width_m)
    in_course = (
        (h.station >= course.start_station_m) & (h.station <= course.end_station_m)
        if course is not None
        else np.zeros(h.t.shape, bool)
    )
    lane_mask = ctrl & np.isin(tact, [int(x) for x in LANE_STATES]) & ~in_course
    lane_mask &= h.t >= since + LANE_SETTLE_S - 1e-9
    dev = _masked(lane_deviation_series(run, road)[1], lane_mask)
    out["lane_deviation_max_m"] = _max(np.abs(dev))
    out["lane_deviation_rms_m"] = _rms(dev)
    out["plan_tracking_error_max_m"] = _max(np.abs(_masked(plan_tracking_series(run)[1], ctrl)))
    # the old error against the newest plan (docs/kpis.md: what it does and does not measure)
    err = _lateral_error(h, plan_frame, ecu, window)
    out["max_abs_lateral_error_m"] = _max(np.abs(err))
    out["rms_lateral_error_m"] = _rms(err)

    if course is not None:
        kw = {
            "host_length_m": geometry.host_length_m,
            "host_width_m": geometry.host_width_m,
            "body_centre_ahead_of_cog_m": geometry.host_box_ahead_of_cog_m,
        }
        on_course = course_kpis(run, road, course, samples=ctrl, **kw)
        gates = course_kpis(run, road, course, samples=win, **kw)
        out["course_deviation_max_m"] = on_course["course_max_abs_lateral_error_m"]
        out["course_deviation_rms_m"] = on_course["course_rms_lateral_error_m"]
        out["cone_gates_hit"] = gates["cone_gates_hit"]
        out["max_gate_excursion_m"] = gates["max_gate_excursion_m"]
    else:
        for k in ("course_deviation_max_m", "course_deviation_rms_m", "cone_gates_hit",
                  "max_gate_excursion_m"):  # fmt: skip
            out[k] = nan

    # ---- the outcome: every sample in the window, engaged or not
    sc = _scene(run, geometry, road)
    out["min_clearance_m"] = _min(_masked(_nanmin(sc.clearance), win))
    ahead, behind = _masked(_gap_of(sc), win), _masked(_gap_of(sc, behind=True), win)
    out["min_gap_m"] = _min(np.concatenate((ahead, behind)))
    out["min_ttc_s"] = _min(_masked(_ttc_of(sc), win))
    following = ctrl & (tact == int(TacticalState.FOLLOW))
    out["min_time_headway_s"] = _min(_masked(_headway_of(sc), following))
    out["road_edge_margin_min_m"] = _min(
        _masked(road_edge_margin_series(run, geometry, road)[1], win)
    )
    out["monitor_interventions"] = _counter_increase(run.diag.get("MonitorInterventions"), window)
    out["planner_failures"] = _counter_increase(run.diag.get("PlannerFailures"), window)
    # ---- collision mitigation (#17): AEB interventions (ADAS_Diag page 8), time warned
    out["aeb_activations"] = _counter_increase(run.diag.get("AebActivations"), window)
    out["fcw_time_s"] = _time_when(h.t, held_signal(run, "ADAS_Plan", "FcwActive", h.t) > 0, win)

    # ---- the ECU's states, from its status frames (not its shutdown frame; while the plant ran)
    st = ecu
    if len(st):
        keep = st["FaultCode"] != int(FaultCode.SHUTDOWN)
        keep &= in_window(st.t, window)
        if len(status):
            keep &= st.t <= status.t[-1] + 1e-9
        st = Series(st.t[keep], {k: v[keep] for k, v in st.values.items()})
    engaged_frames = (
        np.isin(st["ControllerState"], [int(x) for x in ENGAGED_STATES])
        if len(st)
        else np.zeros(0, bool)
    )
    tact_frames = [int(x) for x in st["TacticalState"][engaged_frames]] if len(st) else []
    out["tactical_sequence"] = [TacticalState(x).name for x in _collapse(tact_frames)]
    ctrl_frames = [int(x) for x in st["ControllerState"]] if len(st) else []
    out["controller_states"] = [ControllerState(x).name for x in _collapse(ctrl_frames)]

    # ---- the run as a whole (not windowed)
    out["e2e_errors"] = int(sum(run.e2e.values()))
    out["e2e_errors_by_message"] = run.e2e_by_message
    out["log_line_errors"] = len(run.line_errors)
    misses = int(np.max(ecu["DeadlineMissCount"])) if len(ecu) else 0
    out["deadline_misses"] = misses
    first = None if math.isnan(origin) else origin  # the figures' time origin
    out.update(deadline_miss_kpis(ecu, platform_stalls, misses, first))
    active = (ecu["ControllerState"] > 0) & in_window(ecu.t, window) if len(ecu) else None
    timed = len(ecu) and np.any(ecu["CycleComputeTime"] > 0)  # 0 throughout in lockstep
    none = {"p50": nan, "p99": nan, "max": nan}
    out["cycle_compute_ms"] = _stats(1e3 * ecu["CycleComputeTime"][active]) if timed else none
    out["qp_solve_ms"] = _stats(1e3 * ecu["QpSolveTime"][active]) if timed else none
    out["frames"] = run.frames
    return out


def _lateral_error(h: HostTrack, plan_frame: Series, status: Series, window: Window) -> np.ndarray:
    """Truth offset minus ``ADAS_Plan.TargetOffset`` (the newest plan's offset at the host's
    station) at each plan frame inside ``window`` sent while the ECU was ACTIVE or DEGRADED
    with a valid plan and not shutting down: the ADAS_Status held at the plan frame's time
    (the latest at or before it, at most :data:`STATUS_HOLD_S` old, as every held state).
    The truth offset at the frame's time by the host track's interpolation rule
    (:func:`_resample`, 50 ms): a plan frame a few µs after the last truth sample, as a
    lockstep ECU sends one answering the last step, takes that sample's offset. Plan frames
    where either is missing have no error."""
    if not len(h) or not len(plan_frame) or not len(status):
        return np.zeros(0)
    status = _in_time_order(status)
    tp = plan_frame.t
    j, held = _hold(tp, status.t, STATUS_HOLD_S)
    planning = (int(ControllerState.ACTIVE), int(ControllerState.DEGRADED))
    engaged = held & np.isin(status["ControllerState"][j], planning) & (status["PlanValid"][j] > 0)
    engaged &= (status["FaultCode"][j] != int(FaultCode.SHUTDOWN)) & in_window(tp, window)
    offs = _resample(tp, h.t, h.offset, _TRUTH_GAP_S)
    err = offs - plan_frame["TargetOffset"]
    return err[engaged & np.isfinite(err)]


# ---------------------------------------------------------------------- fault reactions
# Everything below is computed from the log alone, on the log's time base (simulated time in
# lockstep, the receive stamps in realtime); a fault scheduled at simulated time t is placed on
# that base through the plant's SIM_Status.SimTime.


def sim_to_log_time(run: RunLog, sim_t_s: float) -> float:
    """Log time at which the plant's simulated time was ``sim_t_s``."""
    st = run.get("SIM_Status")
    if not len(st):
        return sim_t_s
    return float(np.interp(sim_t_s, st["SimTime"], st.t))


def first_status_time(
    run: RunLog,
    after_t: float,
    *,
    states: Iterable[int] | None = None,
    fault_code: int | None = None,
    after_silence: bool = False,
) -> float:
    """Time of the first ADAS_Status frame at or after ``after_t`` whose controller state is in
    ``states`` and whose fault code is ``fault_code`` (either may be None: any); NaN if none.

    A reaction must follow its onset: NaN if the frame before ``after_t`` already showed it,
    unless ``after_silence`` (``after_t`` is the ECU's last frame before it fell silent: the
    first frames after the silence, e.g. of a restarted ECU, are a new showing)."""
    s = run.get("ADAS_Status")
    if not len(s):
        return math.nan
    ok = np.ones(len(s), bool)
    if states is not None:
        ok &= np.isin(s["ControllerState"], list(states))
    if fault_code is not None:
        ok &= s["FaultCode"] == fault_code
    if after_silence:
        idx = np.flatnonzero(ok & (s.t > after_t + 1e-9))
        return float(s.t[idx[0]]) if idx.size else math.nan
    return _first_new(s.t, ok, after_t)


def _first_new(t: np.ndarray, shows: np.ndarray, after_t: float) -> float:
    """First time at or after ``after_t`` where ``shows`` holds, NaN if none or if it already
    held at the last frame before ``after_t`` (a reaction must follow its onset)."""
    before = np.flatnonzero(t < after_t - 1e-9)
    if before.size and shows[before[-1]]:
        return math.nan
    idx = np.flatnonzero(shows & (t >= after_t - 1e-9))
    return float(t[idx[0]]) if idx.size else math.nan


def first_plant_timeout_time(run: RunLog, after_t: float) -> float:
    """First SIM_Status with CmdTimeout = 1 at or after ``after_t`` (the plant's gateway took
    over: holds steering, brakes); NaN if none or if it was already set before."""
    s = run.get("SIM_Status")
    if not len(s):
        return math.nan
    return _first_new(s.t, s["CmdTimeout"] > 0, after_t)


def ecu_silence_onset(
    run: RunLog, after_t: float, gap_s: float = 0.06, message: str = "ADAS_Status"
) -> float:
    """Time of the ECU's last ``message`` frame before its first silence longer than ``gap_s``
    after ``after_t`` (a stalled or killed ECU); NaN if it never fell silent."""
    s = run.get(message)
    t = s.t[s.t >= after_t - 1e-9] if len(s) else np.zeros(0)
    if t.size < 2:
        return math.nan
    gaps = np.flatnonzero(np.diff(t) > gap_s)
    return float(t[gaps[0]]) if gaps.size else math.nan


def ecu_command_silence_onset(run: RunLog, after_t: float, gap_s: float = 0.06) -> float:
    """When the plant's command timeout starts: the earlier of the ECU's last steering and last
    torque command before they fall silent (the plant needs both fresh). A stall can stop the
    ECU between its commands and its status frame of one cycle: its last commands then come a
    cycle after its last status frame."""
    return min(
        ecu_silence_onset(run, after_t, gap_s, "ADAS_SteerCmd"),
        ecu_silence_onset(run, after_t, gap_s, "ADAS_TorqueCmd"),
    )


def steer_command_kpis(run: RunLog) -> dict[str, float]:
    """Steering commands as the output monitor must keep them, from the command frames.

    ``max_steer_cmd_step_rad``: largest change between consecutive enabled command frames (the
    monitor allows its rate limit x one cycle); ``engage_steer_jump_rad``: largest difference
    between the first enabled command after a disabled stretch (engagement, also by a restarted
    ECU) and the measured steering-wheel angle at that time; ``max_abs_steer_cmd_rad``.
    """
    cmd, eps = run.get("ADAS_SteerCmd"), run.get("EPS_Status")
    out = dict.fromkeys(
        ("max_steer_cmd_step_rad", "engage_steer_jump_rad", "max_abs_steer_cmd_rad"), 0.0
    )
    if not len(cmd):
        return out
    a, en = cmd["SteerWheelAngleReq"], cmd["SteerReqEnable"] > 0
    if np.any(en):
        out["max_abs_steer_cmd_rad"] = float(np.max(np.abs(a[en])))
    both = en[1:] & en[:-1]
    if np.any(both):
        out["max_steer_cmd_step_rad"] = float(np.max(np.abs(np.diff(a))[both]))
    rising = np.flatnonzero(en & ~np.concatenate(([False], en[:-1])))
    if rising.size and len(eps):
        meas = np.interp(cmd.t[rising], eps.t, eps["SteerWheelAngle"])
        out["engage_steer_jump_rad"] = float(np.max(np.abs(a[rising] - meas)))
    return out


def max_status_frames_per_cycle(run: RunLog, cycle_s: float = 0.02) -> int:
    """Most ADAS_Status frames within any one cycle time (a stalled ECU must not send a burst
    of catch-up cycles when it resumes: at most 2)."""
    t = run.get("ADAS_Status").t
    if t.size == 0:
        return 0
    ends = np.searchsorted(t, t + cycle_s - 1e-6, side="left")
    return int(np.max(ends - np.arange(t.size)))


def diag_counter_max(run: RunLog) -> dict[str, float]:
    """Highest value of each ADAS_Diag counter seen in the run."""
    return {k: float(np.max(s["value"])) for k, s in run.diag.items() if len(s)}


# ---------------------------------------------------------------------- reference course
# Paper Test 2: tracking judged against the map's reference course (the original ISO 3888-1
# profile through the gate centres), the same yardstick for every controller whatever path it
# was given; and the cone gates, judged on the vehicle's body box.


def course_kpis(
    run: RunLog,
    road: Road,
    course: ReferencePath,
    *,
    host_length_m: float,
    host_width_m: float,
    body_centre_ahead_of_cog_m: float = 0.0,
    samples: np.ndarray | None = None,
) -> dict[str, float | int]:
    """Lateral error against the course's original profile and cone-gate violations.

    ``samples``: which host samples (:func:`host_track`: the SIM_TruthAccel frames in time
    order) to judge (a mask over them; default all).
    Over those with the CoG station inside the course: ``course_max_abs_lateral_error_m``
    and ``course_rms_lateral_error_m`` (truth offset minus the original profile at the truth
    station), ``course_max_abs_ay_mps2``, ``course_rms_ay_mps2`` (NaN without such a sample).
    Cone gates: the four corners of the body box (``host_length_m`` x ``host_width_m``, centred
    ``body_centre_ahead_of_cog_m`` ahead of the CoG) in road coordinates at every sample
    (heading relative to the road from the host track's yaw, wrapped to +-pi; corners placed
    along the road's tangent at the CoG, exact on the straight courses of ISO 3888); a corner
    inside a gate's station range and outside its cone lines is a violation. ``cone_gates_hit``:
    gates with at least one; ``max_gate_excursion_m``: the largest distance of a corner beyond a
    cone line (0 if none).
    Both NaN when no corner of any sample lay inside a gate's station range (nothing judged).
    """
    h = host_track(run)
    nan = math.nan
    out: dict[str, float | int] = {
        "course_max_abs_lateral_error_m": nan,
        "course_rms_lateral_error_m": nan,
        "course_max_abs_ay_mps2": nan,
        "course_rms_ay_mps2": nan,
        "cone_gates_hit": nan,
        "max_gate_excursion_m": nan,
    }
    if not len(h) or not len(run.get("SIM_TruthMotion")):
        return out
    use = np.ones(len(h), bool) if samples is None else np.asarray(samples, bool)
    s, L, ay = h.station, h.offset, h.ay
    inside = (s >= course.start_station_m) & (s <= course.end_station_m) & use
    if np.any(inside):
        err = (L - course.offset_m(s))[inside]
        out["course_max_abs_lateral_error_m"] = float(np.max(np.abs(err)))
        out["course_rms_lateral_error_m"] = float(np.sqrt(np.mean(err**2)))
        out["course_max_abs_ay_mps2"] = float(np.max(np.abs(ay[inside])))
        out["course_rms_ay_mps2"] = float(np.sqrt(np.mean(ay[inside] ** 2)))
    # the heading relative to the road as everywhere (host track: yaw unwrapped, 50 ms gaps)
    rel = _wrap(h.yaw - _finite_eval(road.heading, s))
    c, sn = np.cos(rel), np.sin(rel)
    dx = body_centre_ahead_of_cog_m + 0.5 * host_length_m * np.array([1.0, 1.0, -1.0, -1.0])
    dy = 0.5 * host_width_m * np.array([1.0, -1.0, 1.0, -1.0])
    s_c = (s[:, None] + c[:, None] * dx - sn[:, None] * dy)[use]
    L_c = (L[:, None] + sn[:, None] * dx + c[:, None] * dy)[use]
    worst, hits, judged = 0.0, 0, False
    for g in course.gates:
        m = (s_c >= g.s_start_m) & (s_c <= g.s_end_m)
        if not np.any(m):
            continue
        judged = True
        exc = np.maximum(L_c - g.left_m, g.right_m - L_c)[m]
        if np.max(exc) > 0.0:
            hits += 1
            worst = max(worst, float(np.max(exc)))
    if judged:
        out["cone_gates_hit"] = hits
        out["max_gate_excursion_m"] = worst
    return out


STATUS_PERIOD_S = 0.02
"""The ECU's cycle (ADAS_Status is sent once per cycle)."""
MIN_STALL_OVERLAP_S = 0.005
"""A deadline miss is the platform's when the witness was not run for at least this long within
the miss's window (the witness's own detection threshold)."""


def attribute_deadline_misses(
    status: Series,
    stalls: Sequence[Stall],
    *,
    period_s: float = STATUS_PERIOD_S,
    min_overlap_s: float = MIN_STALL_OVERLAP_S,
    origin_s: float | None = None,
) -> list[dict[str, object]]:
    """Each rise of the ECU's DeadlineMissCount, held against the platform's stalls.

    A miss is counted in the first status frame after the overrun cycle; the overrun (and a
    late start before it) lies in the two frame gaps before that frame, or at least in the
    period before the previous frame: that window is searched for the witnesses' stalls
    ``(start_s, end_s, stall_s)`` (:data:`hil_tests.platform_monitor.Stall`), each credited in
    proportion to its interval's overlap. The miss is the platform's when the credit is at
    least ``min_overlap_s`` and at least half of the frames' lateness (the longer gap's excess
    over one period): a CPU of the machine was not run, for about as long. The ECU's own
    otherwise. A restarted ECU counts from zero again; its first value is its rise. Each
    miss's ``t_s`` is from ``origin_s`` (the run's first truth frame, as in the report's
    figures and ``bench_disturbances``; default: the first status frame).
    """
    if not len(status):
        return []
    count = status["DeadlineMissCount"]
    t = status.t
    t_origin = float(t[0]) if origin_s is None else float(origin_s)
    iv = np.asarray(stalls, dtype=float).reshape(-1, 3)
    starts, ends, amount = iv[:, 0], iv[:, 1], iv[:, 2]
    span = np.maximum(ends - starts, 1e-9)
    out: list[dict[str, object]] = []
    for i in range(1, count.size):
        rise = count[i] - count[i - 1] if count[i] >= count[i - 1] else count[i]
        if rise <= 0:
            continue
        w0 = t[i - 1] - period_s if i < 2 else min(t[i - 1] - period_s, t[i - 2])
        w1 = t[i]
        gap = t[i] - t[i - 1] if i < 2 else max(t[i] - t[i - 1], t[i - 1] - t[i - 2])
        inside = np.clip(np.minimum(ends, w1) - np.maximum(starts, w0), 0, None)
        credit = float(np.sum(amount * inside / span))
        need = max(min_overlap_s, 0.5 * (gap - period_s))
        out.append({
            "t_s": float(t[i] - t_origin),
            "misses": int(rise),
            "window_ms": round(float(w1 - w0) * 1e3, 2),
            "stall_overlap_ms": round(credit * 1e3, 2),
            "platform": bool(credit >= need),
        })  # fmt: skip
    return out


def deadline_miss_kpis(
    status: Series,
    stalls: Sequence[Stall] | None,
    deadline_misses: int,
    origin_s: float | None = None,
) -> dict[str, object]:
    """``deadline_misses_ecu`` (the ECU's own: the check), ``deadline_misses_platform`` and the
    attribution of every miss; with no witness every miss is the ECU's."""
    if stalls is None:
        return {
            "deadline_misses_ecu": deadline_misses,
            "deadline_misses_platform": 0,
            "deadline_miss_attribution": None,
        }
    windows = attribute_deadline_misses(status, stalls, origin_s=origin_s)
    platform = int(sum(w["misses"] for w in windows if w["platform"]))  # type: ignore[misc]
    return {
        "deadline_misses_ecu": max(deadline_misses - platform, 0),
        "deadline_misses_platform": platform,
        "deadline_miss_attribution": windows,
    }


def bench_disturbances(
    run: RunLog,
    stalls: Sequence[Stall] | None,
    input_timeout_s: float,
) -> list[dict[str, float]]:
    """The witnessed stalls of the machine during the run that were at least as long as the
    ECU's shortest input timeout ``input_timeout_s``.

    A CPU not run that long can starve the plant (the ECU then sees its inputs time out and
    disables, as it must) or the ECU itself. A run that fails with such a stall does not judge
    the ECU: the bench, which stands in for the vehicle, stopped. Each is given as ``t_s``
    (from the first truth frame) and ``stall_ms``. An empty list when no witness ran.
    """
    mot = run.get("SIM_TruthMotion")
    if stalls is None or not len(mot):
        return []
    t0, t1 = float(mot.t[0]), float(mot.t[-1])
    return [
        {"t_s": round(start - t0, 3), "stall_ms": round(stall * 1e3, 1)}
        for start, end, stall in stalls
        if stall >= input_timeout_s and end >= t0 and start <= t1
    ]
