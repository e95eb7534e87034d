"""A second, independent implementation of the HIL judge's KPIs (issue #15).

Written from ``docs/kpis.md`` alone: it shares no code with ``hil_tests/kpi.py`` and imports
nothing from ``hil_tests``, ``ecu.calib.road``, ``dbc.log`` or ``dbc.codec``. It reads the
candump log with its own line parser, decodes the frames with its own bit extraction from the
DBC's signal definitions (cantools only loads the DBC), checks AUTOSAR E2E profile 2 itself
(CRC-8 H2F, poly 0x2F) and builds the road's geometry itself from the map YAML (straights,
arcs and clothoids: the segment types of the maps of T3, T4, T5 and cut_in).

Entry point: :func:`reference_kpis` (log, scenario) -> dict of KPIs, keyed as in
``report.json``. The whole run is the window (``window=None`` in the doc's terms).

Where the doc first left a choice open, the reading taken was marked ``AMBIGUITY``; the doc
now states each of those rules, and the notes below name the section that does (``§``).
"""

from __future__ import annotations

import gzip
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import cantools
import numpy as np
import yaml
from scipy import signal as sps

ROOT = Path(__file__).resolve().parents[1]
DBC_PATH = ROOT / "dbc" / "adas_bus.dbc"

US = 1_000_000  # microseconds per second: all times are held as integer microseconds
TRUTH_GAP_US = 50_000  # §1.2 G for the truth messages
TRAFFIC_GAP_US = 150_000  # §1.6 G for the traffic frames
HOLD_US = 100_000  # §1.3 STATUS_HOLD_S
LANE_SETTLE_US = 1_000_000  # §2.3 LANE_SETTLE_S
PLAN_AGE_US = 1_000_000  # §2.3 PLAN_AGE_S
PLAN_RUN_GAP_US = 500_000  # §2.3: frames of one plan are less than 0.5 s apart
MIN_CLOSING_SPEED_MPS = 0.01  # §2.4
SYNC_STEP_US = 20_000  # SIM_Sync step (old logs without SIM_Clock)

ENGAGED_CTRL = (1, 2, 3)  # ACTIVE, DEGRADED, SAFE_STOP
LANE_STATES = (0, 1, 3)  # LANE_KEEP, FOLLOW, LANE_KEEP_PASS
FOLLOW = 1
SHUTDOWN = 13

UNIT_TO_SI = {"deg": math.pi / 180.0, "deg/s": math.pi / 180.0, "ms": 1e-3}


# ------------------------------------------------------------------------------------------
# DBC, log lines, E2E, decoding
# ------------------------------------------------------------------------------------------


@dataclass
class Sig:
    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    raw_min: float | None
    raw_max: float | None
    to_si: float
    mux_ids: tuple[int, ...] | None
    is_mux: bool
    choices: dict[int, str]


@dataclass
class Msg:
    name: str
    frame_id: int
    length: int
    data_id: int | None
    signals: list[Sig]


def load_dbc(path: Path = DBC_PATH) -> dict[int, Msg]:
    db = cantools.database.load_file(str(path), strict=False)
    out: dict[int, Msg] = {}
    for m in db.messages:
        attrs = m.dbc.attributes if m.dbc is not None else {}
        profile = attrs.get("E2EProfile")
        e2e = profile is not None and profile.value in (1, "PROFILE_2")
        data_id = int(attrs["E2EDataID"].value) if e2e and "E2EDataID" in attrs else None
        sigs = []
        for s in m.signals:
            if s.byte_order != "little_endian":
                raise ValueError(f"{m.name}.{s.name}: only Intel signals are expected")
            scale, off = float(s.scale), float(s.offset)
            # §2.8: the range check allows half a raw step beyond the DBC's limits (in raw
            # units: the limits as raw values, +- 0.5)
            rmin = None if s.minimum is None else (s.minimum - off) / scale
            rmax = None if s.maximum is None else (s.maximum - off) / scale
            sigs.append(
                Sig(
                    s.name,
                    s.start,
                    s.length,
                    bool(s.is_signed),
                    scale,
                    off,
                    rmin,
                    rmax,
                    UNIT_TO_SI.get(s.unit or "", 1.0),
                    tuple(s.multiplexer_ids) if s.multiplexer_ids else None,
                    bool(s.is_multiplexer),
                    {int(k): str(v) for k, v in (s.choices or {}).items()},
                )
            )
        out[m.frame_id] = Msg(m.name, m.frame_id, m.length, data_id, sigs)
    return out


_LINE = re.compile(
    r"^\((\d+)\.(\d{6})\)\s+(\S+)\s+([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#([0-9A-Fa-f]*)\s*$"
)


def read_candump(path: Path) -> tuple[list[tuple[int, int, bytes]], list[int]]:
    """(stamp_us, can_id, data) per well-formed line, in log order; bad line numbers."""
    opener = gzip.open if str(path).endswith(".gz") else open
    frames: list[tuple[int, int, bytes]] = []
    bad: list[int] = []
    with opener(path, "rt", encoding="ascii", errors="replace") as f:
        for no, line in enumerate(f, start=1):
            if not line.strip():
                continue
            m = _LINE.match(line.strip())
            if m is None or len(m.group(5)) % 2 or len(m.group(5)) > 16:
                bad.append(no)
                continue
            stamp = int(m.group(1)) * US + int(m.group(2))
            frames.append((stamp, int(m.group(4), 16), bytes.fromhex(m.group(5))))
    return frames, bad


def crc8_h2f(data: bytes, crc: int = 0xFF) -> int:
    """AUTOSAR Crc_CalculateCRC8H2F: poly 0x2F, start 0xFF, final XOR 0xFF."""
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def e2e_p2_crc(data: bytes, data_id: int) -> int:
    """Profile 2: CRC over bytes 1..n-1, then over the data ID (one ID per message here)."""
    return crc8_h2f(bytes(data[1:]) + bytes([data_id & 0xFF]))


def _raw(word: int, s: Sig) -> int:
    v = (word >> s.start) & ((1 << s.length) - 1)
    if s.signed and v >> (s.length - 1):
        v -= 1 << s.length
    return v


def decode(msg: Msg, data: bytes) -> tuple[dict[str, float] | None, str | None]:
    """Physical SI values of the signals present (mux-aware), or (None, error kind): the
    length, multiplexer and range checks of §2.8 (not the E2E ones: :func:`check_frame`)."""
    if len(data) != msg.length:
        return None, "length"
    word = int.from_bytes(data, "little")
    mux_val = None
    for s in msg.signals:
        if s.is_mux:
            mux_val = _raw(word, s)
    if mux_val is not None and not any(
        s.mux_ids is not None and mux_val in s.mux_ids for s in msg.signals
    ):
        return None, "malformed"  # a mux value that selects no signal
    values: dict[str, float] = {}
    for s in msg.signals:
        if s.mux_ids is not None and mux_val not in s.mux_ids:
            continue
        r = _raw(word, s)
        low = s.raw_min is not None and r < s.raw_min - 0.5
        if low or (s.raw_max is not None and r > s.raw_max + 0.5):
            return None, "range"
        values[s.name] = (r * s.scale + s.offset) * s.to_si
    return values, None


def check_frame(
    msg: Msg, data: bytes, last_counter: dict[int, int]
) -> tuple[dict[str, float] | None, str | None]:
    """§2.8: the checks in their order (length, CRC, counter, multiplexer, range), the first
    that fails being the frame's one error; a frame that fails is left out of every KPI.
    ``last_counter`` (per ID) is the counter of the last frame that passed the counter check;
    a skipped counter resynchronises on the frame, a repeated one leaves it."""
    if len(data) != msg.length:
        return None, "length"
    if msg.data_id is not None:
        if data[0] != e2e_p2_crc(data, msg.data_id):
            return None, "crc"
        ctr = data[1] & 0x0F
        prev = last_counter.get(msg.frame_id)
        if prev is not None and ctr != (prev + 1) % 16:
            if ctr != prev:
                last_counter[msg.frame_id] = ctr
            return None, "counter"
        last_counter[msg.frame_id] = ctr
    return decode(msg, data)


def patch_frame(msg: Msg, data: bytes, physical: dict[str, float]) -> bytes:
    """``data`` with the given signals set to physical (DBC-unit) values and a fresh E2E CRC
    (the counter is kept): for doctored-log tests of both implementations."""
    word = int.from_bytes(data, "little")
    by_name = {s.name: s for s in msg.signals}
    for name, value in physical.items():
        s = by_name[name]
        raw = round((value - s.offset) / s.scale)
        mask = (1 << s.length) - 1
        word = (word & ~(mask << s.start)) | ((raw & mask) << s.start)
    out = bytearray(word.to_bytes(msg.length, "little"))
    if msg.data_id is not None:
        out[0] = e2e_p2_crc(bytes(out), msg.data_id)
    return bytes(out)


def write_candump(path: Path, frames: list[tuple[int, int, bytes]], iface: str = "vcan0") -> None:
    """Write (stamp_us, can_id, data) frames as candump -L lines."""
    with open(path, "w", encoding="ascii") as f:
        for stamp, fid, data in frames:
            ident = f"{fid:03X}" if fid < 0x800 else f"{fid:08X}"
            f.write(f"({stamp // US:010d}.{stamp % US:06d}) {iface} {ident}#{data.hex().upper()}\n")


# ------------------------------------------------------------------------------------------
# The decoded run
# ------------------------------------------------------------------------------------------


@dataclass
class Series:
    """Frames of one message, in log order: times (µs) and one array per signal."""

    t: np.ndarray
    v: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class Run:
    series: dict[str, Series]
    e2e_errors: dict[str, int]
    line_errors: int
    lockstep: bool
    stamp_mismatch_us: int
    choices: dict[tuple[str, str], dict[int, str]] = field(default_factory=dict)

    def get(self, name: str) -> Series:
        return self.series.get(name, Series(np.zeros(0, dtype=np.int64), {}))


def load_run(log_path: Path, dbc: dict[int, Msg] | None = None) -> Run:
    dbc = dbc or load_dbc()
    frames, bad = read_candump(Path(log_path))
    by_name = {m.name: m for m in dbc.values()}
    clock_id = by_name["SIM_Clock"].frame_id
    sync_id = by_name["SIM_Sync"].frame_id

    decoded: list[tuple[int, str, dict[str, float]]] = []
    errors: dict[str, int] = {}
    last_counter: dict[int, int] = {}
    # §1.1 time base: the simulated send time from SIM_Clock (+1 µs per frame of the batch);
    # older benches: SIM_Sync step x 20 ms. A clock or sync frame failing a check is ignored.
    # Lockstep or realtime: the Mode of the first SIM_Sync that passes its checks.
    batch_us, index, seen_clock, first_mode = 0, 0, False, None
    sim_us: list[int] = []
    for _stamp, fid, data in frames:
        msg = dbc.get(fid)
        values = None
        if msg is not None:
            # §2.8: one error per failing frame, left out of the KPIs; a frame failing its
            # CRC or length leaves the counter state alone, so its successor is a counter
            # error too
            values, err = check_frame(msg, data, last_counter)
            if err is not None:
                errors[msg.name] = errors.get(msg.name, 0) + 1
        # §2.8: frames of IDs outside the DBC are not E2E errors (not counted here)
        if values is not None and fid == sync_id and first_mode is None:
            first_mode = int(values["Mode"])
        if values is not None and fid == clock_id:
            seen_clock = True
            batch_us, index = round(values["SimTime"] * US), 0
        elif values is not None and fid == sync_id and not seen_clock:
            if int(values["Mode"]) == 1:
                batch_us, index = round(values["Step"]) * SYNC_STEP_US, 0
        sim_us.append(batch_us + index)
        index += 1
        if values is not None:
            decoded.append((len(sim_us) - 1, msg.name, values))

    lockstep = first_mode == 1
    stamps = np.array([f[0] for f in frames], dtype=np.int64)
    sim = np.array(sim_us, dtype=np.int64)
    times = sim if lockstep else stamps
    mismatch = 0
    if lockstep and len(frames):
        d = stamps - sim
        mismatch = int(np.max(np.abs(d - d[0])))  # stamps = epoch + simulated time?

    rows: dict[str, list[tuple[int, dict[str, float]]]] = {}
    for i, name, values in decoded:
        rows.setdefault(name, []).append((int(times[i]), values))
    series: dict[str, Series] = {}
    for name, lst in rows.items():
        t = np.array([r[0] for r in lst], dtype=np.int64)
        keys = {k for _, v in lst for k in v}
        v = {k: np.array([r[1].get(k, np.nan) for r in lst], dtype=float) for k in keys}
        series[name] = Series(t, v)
    choices = {(m.name, s.name): s.choices for m in dbc.values() for s in m.signals if s.choices}
    return Run(series, errors, len(bad), lockstep, mismatch, choices)


# ------------------------------------------------------------------------------------------
# Interpolation and holding
# ------------------------------------------------------------------------------------------


def time_ordered(s: Series) -> Series:
    """§1.1 time order: of a source of interpolation or holding, the frames later than every
    frame before them in log order (the first of equal times kept, a time going back left
    out). Only logs of older benches (SIM_Sync time base) lose frames to it, at their start."""
    t = np.asarray(s.t, dtype=np.int64)
    if len(t) < 2:
        return s
    keep = np.concatenate([[True], t[1:] > np.maximum.accumulate(t)[:-1]])
    return Series(t[keep], {k: np.asarray(v)[keep] for k, v in s.v.items()})


def interp_gap(t_src: np.ndarray, v_src: np.ndarray, t_q: np.ndarray, gap_us: int) -> np.ndarray:
    """§1.2: linear between the bracketing source samples; NaN when they are more than G
    apart, or t more than G before the first / after the last sample; an exact hit is valid.
    Within G before the first / after the last sample the value is that sample's (§1.2: held).
    The source's times increase (:func:`time_ordered`)."""
    t_src = np.asarray(t_src, dtype=np.int64)
    v_src = np.asarray(v_src, dtype=float)
    t_q = np.asarray(t_q, dtype=np.int64)
    if np.any(np.diff(t_src) <= 0):
        raise ValueError("an interpolation source must be time_ordered")
    out = np.full(len(t_q), np.nan)
    n = len(t_src)
    if n == 0:
        return out
    i = np.searchsorted(t_src, t_q, side="right") - 1  # last source at or before t
    exact = (i >= 0) & (t_src[np.clip(i, 0, n - 1)] == t_q)
    out[exact] = v_src[i[exact]]
    before = i < 0
    ok = before & (t_src[0] - t_q <= gap_us)
    out[ok] = v_src[0]
    after = (i == n - 1) & ~exact
    ok = after & (t_q - t_src[-1] <= gap_us)
    out[ok] = v_src[-1]
    mid = (i >= 0) & (i < n - 1) & ~exact
    j = i[mid]
    t0, t1 = t_src[j], t_src[j + 1]
    span = (t1 - t0).astype(float)
    w = np.where(span > 0, (t_q[mid] - t0) / np.where(span > 0, span, 1.0), 1.0)
    val = v_src[j] + w * (v_src[j + 1] - v_src[j])
    val[(t1 - t0) > gap_us] = np.nan
    out[mid] = val
    return out


def held_index(t_src: np.ndarray, t_q: np.ndarray, hold_us: int = HOLD_US) -> np.ndarray:
    """§1.3: index of the latest frame at or before t, at most ``hold_us`` old; else -1. The
    source's times increase (:func:`time_ordered`)."""
    t_src = np.asarray(t_src, dtype=np.int64)
    if len(t_src) == 0:
        return np.full(len(t_q), -1)
    if np.any(np.diff(t_src) <= 0):
        raise ValueError("a held source must be time_ordered")
    i = np.searchsorted(t_src, t_q, side="right") - 1
    ok = (i >= 0) & (t_q - t_src[np.clip(i, 0, None)] <= hold_us)
    return np.where(ok, i, -1)


def _take(arr: np.ndarray, idx: np.ndarray, fill: float = np.nan) -> np.ndarray:
    out = np.full(len(idx), fill, dtype=float)
    ok = idx >= 0
    out[ok] = arr[idx[ok]]
    return out


def wrap_pi(a: np.ndarray) -> np.ndarray:
    """Wrap to [-pi, pi) (§1.2)."""
    return np.mod(a + np.pi, 2 * np.pi) - np.pi


# ------------------------------------------------------------------------------------------
# The road: own geometry from the map YAML
# ------------------------------------------------------------------------------------------

_GL_X, _GL_W = np.polynomial.legendre.leggauss(10)


class RefRoad:
    """Reference line of straights, arcs and clothoids (curvature linear in s per segment),
    lanes numbered from the right from 0, the reference line the road's centre line (§1.7;
    the §3 T3 numbers, lane 0 centre at -1.875 m, and the logs' initial TruthOffset agree)."""

    NODE_M = 1.0

    def __init__(self, map_path: Path) -> None:
        cfg = yaml.safe_load(Path(map_path).read_text())
        st = cfg.get("start", {}) or {}
        self.x0 = float(st.get("x_m", 0.0))
        self.y0 = float(st.get("y_m", 0.0))
        self.h0 = float(st.get("heading_rad", 0.0))
        lanes = cfg["lanes"]
        self.lane_count = int(lanes["count"])
        self.lane_width = float(lanes["width_m"])
        self.has_course = cfg.get("reference_path") is not None
        s0s, lens, k0s, k1s = [], [], [], []
        s, k_prev = 0.0, 0.0
        for seg in cfg["segments"]:
            typ = seg["type"]
            if typ == "straight":
                length, k0, k1 = float(seg["length_m"]), 0.0, 0.0
            elif typ == "arc":
                r = float(seg["radius_m"])
                sign = 1.0 if seg.get("direction", "left") == "left" else -1.0
                if "angle_deg" in seg:
                    length = math.radians(float(seg["angle_deg"])) * r
                else:
                    length = float(seg["length_m"])
                k0 = k1 = sign / r
            elif typ == "clothoid":
                length = float(seg["length_m"])
                k0 = float(seg.get("curvature_start_1pm", k_prev))
                k1 = float(seg["curvature_end_1pm"])
            else:
                raise NotImplementedError(f"segment type {typ!r} is not re-implemented")
            s0s.append(s)
            lens.append(length)
            k0s.append(k0)
            k1s.append(k1)
            s += length
            k_prev = k1
        self.seg_s0 = np.array(s0s)
        self.seg_len = np.array(lens)
        self.seg_k0 = np.array(k0s)
        self.seg_k1 = np.array(k1s)
        self.length = s
        # heading at each segment start
        th = [self.h0]
        for ln, a, b in zip(lens, k0s, k1s, strict=True):
            th.append(th[-1] + 0.5 * (a + b) * ln)
        self.seg_th0 = np.array(th[:-1])
        self.th_end = th[-1]
        # position nodes every NODE_M (plus segment boundaries), integrated by Gauss-Legendre
        nodes = set(np.arange(0.0, self.length, self.NODE_M).tolist()) | set(s0s)
        nodes.add(self.length)
        self.node_s = np.array(sorted(nodes))
        xs, ys = [self.x0], [self.y0]
        for a, b in zip(self.node_s[:-1], self.node_s[1:], strict=True):
            dx, dy = self._integrate(np.array([a]), np.array([b]))
            xs.append(xs[-1] + dx[0])
            ys.append(ys[-1] + dy[0])
        self.node_x = np.array(xs)
        self.node_y = np.array(ys)

    # -- curvature and heading (analytic)
    def _seg(self, s: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self.seg_s0, s, side="right") - 1, 0, len(self.seg_s0) - 1)

    def curvature(self, s) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        i = self._seg(s)
        u = s - self.seg_s0[i]
        k = self.seg_k0[i] + (self.seg_k1[i] - self.seg_k0[i]) * u / self.seg_len[i]
        # §1.7: at a segment boundary the curvature of the segment that starts there; at the
        # road's end that of its last segment; beyond the ends the straight continuation
        return np.where((s < 0) | (s > self.length), 0.0, k)

    def heading(self, s) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        i = self._seg(s)
        u = np.clip(s - self.seg_s0[i], 0.0, self.seg_len[i])
        dk = (self.seg_k1[i] - self.seg_k0[i]) / self.seg_len[i]
        th = self.seg_th0[i] + self.seg_k0[i] * u + 0.5 * dk * u * u
        th = np.where(s < 0, self.h0, th)
        return np.where(s > self.length, self.th_end, th)

    def _integrate(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """∫_a^b (cos θ, sin θ) ds, elementwise, by 10-point Gauss-Legendre (|b-a| <= ~1 m
        within one segment of a quadratic θ: exact to rounding)."""
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        u = mid[:, None] + half[:, None] * _GL_X[None, :]
        th = self.heading(u)
        return (half * (np.cos(th) @ _GL_W), half * (np.sin(th) @ _GL_W))

    def ref_point(self, s) -> tuple[np.ndarray, np.ndarray]:
        s = np.atleast_1d(np.asarray(s, dtype=float))
        sc = np.clip(s, 0.0, self.length)
        j = np.clip(np.searchsorted(self.node_s, sc, side="right") - 1, 0, len(self.node_s) - 1)
        dx, dy = self._integrate(self.node_s[j], sc)
        x, y = self.node_x[j] + dx, self.node_y[j] + dy
        # straight continuation beyond the ends
        ext = s - sc
        th = np.where(s < 0, self.h0, self.th_end)
        return x + ext * np.cos(th), y + ext * np.sin(th)

    def to_world(self, s, offset) -> tuple[np.ndarray, np.ndarray]:
        x, y = self.ref_point(s)
        th = self.heading(s)
        offset = np.asarray(offset, dtype=float)
        return x - offset * np.sin(th), y + offset * np.cos(th)

    def to_road(self, x, y, s_hint) -> tuple[np.ndarray, np.ndarray]:
        """Projection onto the reference line near ``s_hint`` (Newton on the foot point)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        s = np.asarray(s_hint, dtype=float).copy()
        for _ in range(30):
            rx, ry = self.ref_point(s)
            th = self.heading(s)
            c, sn = np.cos(th), np.sin(th)
            ex, ey = x - rx, y - ry
            along = ex * c + ey * sn
            lat = -ex * sn + ey * c
            denom = 1.0 - self.curvature(s) * lat
            step = along / np.where(np.abs(denom) > 1e-6, denom, 1e-6)
            s = s + step
            if np.all(np.abs(step) < 1e-10):
                break
        rx, ry = self.ref_point(s)
        th = self.heading(s)
        lat = -(x - rx) * np.sin(th) + (y - ry) * np.cos(th)
        return s, lat

    # -- lanes
    def lane_centre_offset(self, lane: np.ndarray) -> np.ndarray:
        lane = np.asarray(lane, dtype=float)
        ok = np.isfinite(lane) & (lane >= 0) & (lane < self.lane_count)
        c = (lane + 0.5) * self.lane_width - 0.5 * self.lane_count * self.lane_width
        return np.where(ok, c, np.nan)

    @property
    def left_edge(self) -> float:
        return 0.5 * self.lane_count * self.lane_width

    @property
    def right_edge(self) -> float:
        return -0.5 * self.lane_count * self.lane_width


# ------------------------------------------------------------------------------------------
# Boxes
# ------------------------------------------------------------------------------------------


def box_corners(cx, cy, heading, length, width) -> np.ndarray:
    """(N, 4, 2) corners, counter-clockwise."""
    cx, cy, heading = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (cx, cy, heading))
    c, s = np.cos(heading), np.sin(heading)
    out = np.empty((len(cx), 4, 2))
    for k, (fx, fy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        dx, dy = fx * 0.5 * length, fy * 0.5 * width
        out[:, k, 0] = cx + dx * c - dy * s
        out[:, k, 1] = cy + dx * s + dy * c
    return out


def _point_segment_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    den = np.sum(ab * ab, axis=-1)
    u = np.clip(np.sum((p - a) * ab, axis=-1) / np.where(den > 0, den, 1.0), 0.0, 1.0)
    q = a + u[..., None] * ab
    return np.hypot(*(p - q).transpose(-1, *range(p.ndim - 1)))


def box_distance(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """§2.4: 0 when the boxes touch or overlap (no separating axis among the edge normals),
    else the smallest distance from a corner of either to an edge of the other."""
    n = A.shape[0]
    separated = np.zeros(n, dtype=bool)
    for P in (A, B):
        for e in (0, 1):
            edge = P[:, e + 1] - P[:, e]
            axis = np.stack([-edge[:, 1], edge[:, 0]], axis=1)
            pa = np.einsum("nkd,nd->nk", A, axis)
            pb = np.einsum("nkd,nd->nk", B, axis)
            separated |= (pa.max(1) < pb.min(1)) | (pb.max(1) < pa.min(1))
    best = np.full(n, np.inf)
    for P, Q in ((A, B), (B, A)):
        for k in range(4):
            for e in range(4):
                d = _point_segment_dist(P[:, k], Q[:, e], Q[:, (e + 1) % 4])
                best = np.minimum(best, d)
    return np.where(separated, best, 0.0)


# ------------------------------------------------------------------------------------------
# KPIs
# ------------------------------------------------------------------------------------------


def _nanmax(a) -> float:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.max(a)) if a.size else math.nan


def _nanmin(a) -> float:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.min(a)) if a.size else math.nan


def _collapse(names: list[str]) -> list[str]:
    out: list[str] = []
    for n in names:
        if not out or out[-1] != n:
            out.append(n)
    return out


def counter_rise(values: np.ndarray) -> int | float:
    """§2.6 over the whole log: the first frame counts its own value; then each rise, or the
    new value after a drop (a restarted ECU)."""
    v = [int(x) for x in values if np.isfinite(x)]
    if not v:
        return math.nan
    total = v[0]
    for a, b in zip(v[:-1], v[1:], strict=True):
        total += b - a if b - a >= 0 else b
    return total


def _resolve(base: Path, p: str) -> Path:
    q = (base / p).resolve()
    return q if q.exists() else (ROOT / p).resolve()


ALTERNATIVE_READINGS = {
    "in_path_offset": ("footprint", "cog"),
}
"""Where docs/kpis.md once left a choice open that a log can show, the other reading can be
computed (``reference_kpis(..., readings={...})``) to show that the judge takes the doc's; the
first of each is the doc's rule.

* ``in_path_offset``: "|L_i - L_host|" of §1.6 with the host footprint's centre offset
  L + d sin r ("footprint", the doc's) or the CoG's TruthOffset ("cog")."""


def reference_kpis(log_path, scenario_path, readings: dict[str, str] | None = None) -> dict:
    """The KPIs of ``log_path`` (a candump log of a run of ``scenario_path``), whole run."""
    readings = {k: v[0] for k, v in ALTERNATIVE_READINGS.items()} | (readings or {})
    for key, value in readings.items():
        if value not in ALTERNATIVE_READINGS[key]:
            raise ValueError(f"reading {key}={value!r}: one of {ALTERNATIVE_READINGS[key]}")
    scenario_path = Path(scenario_path)
    scn = yaml.safe_load(scenario_path.read_text())
    road = RefRoad(_resolve(scenario_path.parent, scn["map"]))
    veh = yaml.safe_load(_resolve(scenario_path.parent, scn["vehicle"]).read_text())
    ch = veh["chassis"]
    host_l, host_w = float(ch["length_m"]), float(ch["width_m"])
    d_box = 0.5 * (float(ch["cog_to_front_axle_m"]) - float(ch["cog_to_rear_axle_m"]))
    # §1.6: the scenario's i-th vehicle's length_m x width_m, the scenario format's defaults
    # 4.8 m x 1.85 m where it gives none (no bundled scenario does)
    traffic_dims = [
        (float(v.get("length_m", 4.8)), float(v.get("width_m", 1.85)))
        for v in (scn.get("traffic") or [])
    ]

    run = load_run(Path(log_path))
    k: dict = {}
    k["e2e_errors"] = int(sum(run.e2e_errors.values()))
    k["e2e_errors_by_message"] = dict(sorted(run.e2e_errors.items()))
    k["log_line_errors"] = run.line_errors

    pose, motion, acc = (
        run.get("SIM_TruthPose"),
        run.get("SIM_TruthMotion"),
        run.get("SIM_TruthAccel"),
    )
    status, plan, simst = run.get("ADAS_Status"), run.get("ADAS_Plan"), run.get("SIM_Status")
    # §1.1 time order: what is interpolated or held (the host samples too); the frames'
    # own lists (flags, states, the old lateral error's plan frames) keep every frame
    pose, motion, acc = time_ordered(pose), time_ordered(motion), time_ordered(acc)
    status_h, plan_h, simst_h = time_ordered(status), time_ordered(plan), time_ordered(simst)

    # §1.1 / §2.1: the earliest first frame and the latest last frame (log order)
    names = ("SIM_TruthPose", "SIM_TruthMotion", "SIM_TruthAccel")
    truth = [run.get(n).t for n in names if len(run.get(n))]
    origin = min(int(x[0]) for x in truth) if truth else 0
    k["duration_s"] = (max(int(x[-1]) for x in truth) - origin) / US if truth else 0.0

    # ---- §2.1 the plant's flags
    if len(simst):
        col = simst.v["Collision"] == 1
        k["collision"] = bool(col.any())
        k["road_departure"] = bool((simst.v["RoadDeparture"] == 1).any())
        k["plant_command_timeout"] = bool((simst.v["CmdTimeout"] == 1).any())
        if col.any():
            i = int(np.argmax(col))
            k["collision_time_s"] = (int(simst.t[i]) - origin) / US
            k["impact_speed_mps"] = float(simst.v["ImpactSpeed"][i])
        else:
            k["collision_time_s"] = math.nan
            k["impact_speed_mps"] = 0.0
        k["lockstep_timeouts"] = counter_rise(simst.v["LockstepTimeouts"])
    else:
        k["collision"] = k["road_departure"] = k["plant_command_timeout"] = None
        k["collision_time_s"] = k["impact_speed_mps"] = math.nan
        k["lockstep_timeouts"] = math.nan

    # ---- §1.2 the host track
    t = acc.t
    ts = t / US
    n = len(t)
    ax, ay = acc.v.get("TruthAx", np.zeros(0)), acc.v.get("TruthAy", np.zeros(0))
    s, L = acc.v.get("TruthStation", np.zeros(0)), acc.v.get("TruthOffset", np.zeros(0))
    X = interp_gap(pose.t, pose.v.get("TruthX", []), t, TRUTH_GAP_US)
    Y = interp_gap(pose.t, pose.v.get("TruthY", []), t, TRUTH_GAP_US)
    yaw_src = np.unwrap(motion.v["TruthYaw"]) if len(motion) else np.zeros(0)
    psi = interp_gap(motion.t, yaw_src, t, TRUTH_GAP_US)
    vx = interp_gap(motion.t, motion.v.get("TruthVx", []), t, TRUTH_GAP_US)
    vy = interp_gap(motion.t, motion.v.get("TruthVy", []), t, TRUTH_GAP_US)
    yr = interp_gap(motion.t, motion.v.get("TruthYawRate", []), t, TRUTH_GAP_US)
    speed = np.hypot(vx, vy)
    r = wrap_pi(psi - road.heading(s))
    kap = road.curvature(s)

    # ---- §1.3/1.4 held state, engagement
    hs = held_index(status_h.t, t)
    if len(status_h):
        ctrl_f = status_h.v["ControllerState"]
        fault_f = status_h.v["FaultCode"]
        eng_f = np.isin(ctrl_f, ENGAGED_CTRL) & (fault_f != SHUTDOWN)
        start_f = np.full(len(status_h), -1, dtype=np.int64)
        for i in range(len(status_h)):
            if not eng_f[i]:
                continue
            cont = i > 0 and eng_f[i - 1] and status_h.t[i] - status_h.t[i - 1] <= HOLD_US
            start_f[i] = start_f[i - 1] if cont else status_h.t[i]
        tact = _take(status_h.v["TacticalState"], hs)
        eng_start = np.where(hs >= 0, start_f[np.clip(hs, 0, None)], -1)
        engaged = (hs >= 0) & _take(eng_f.astype(float), hs, 0.0).astype(bool)
    else:
        tact = np.full(n, np.nan)
        eng_start = np.full(n, -1, dtype=np.int64)
        engaged = np.zeros(n, dtype=bool)
    hsim = held_index(simst_h.t, t)
    # §1.4: no SIM_Status held -> it does not show CmdTimeout (not a disengagement)
    timeout = _take(simst_h.v["CmdTimeout"], hsim, 0.0) == 1 if len(simst_h) else np.zeros(n, bool)
    engaged &= ~timeout

    # ---- §2.2 control KPIs over engaged samples
    e = engaged
    k["max_speed_mps"] = _nanmax(speed[e])
    k["min_speed_mps"] = _nanmin(speed[e])
    known = np.flatnonzero(np.isfinite(speed))  # §2.2: the last sample with a known speed
    k["final_speed_mps"] = float(speed[known[-1]]) if known.size else math.nan
    k["ax_min_mps2"] = _nanmin(ax[e])
    k["ax_max_mps2"] = _nanmax(ax[e])
    k["max_abs_ay_mps2"] = _nanmax(np.abs(ay[e]))
    k["max_abs_yaw_rate_dps"] = _nanmax(np.degrees(np.abs(yr[e])))

    jx = np.full(n, np.nan)
    if n >= 2:
        # §2.2: ax(t +- 0.5 s) by §1.2's rule with G = 50 ms (a gap is not bridged)
        okj = (t - US // 2 >= t[0]) & (t + US // 2 <= t[-1])
        hi = interp_gap(t, ax, t[okj] + US // 2, TRUTH_GAP_US)
        lo = interp_gap(t, ax, t[okj] - US // 2, TRUTH_GAP_US)
        jx[okj] = hi - lo
    k["jerk_long_max_mps3"] = _nanmax(np.abs(jx[e]))

    jy = np.full(n, np.nan)
    dt = float(np.median(np.diff(ts))) if n >= 2 else 0.0
    if dt > 0:
        # §2.2: M = round(span / Δ) + 1 grid points (the one nearest the last sample ends
        # it); ay linear between samples, held past the last one
        m_grid = round((ts[-1] - ts[0]) / dt) + 1
        grid = ts[0] + dt * np.arange(m_grid)
        ay_g = np.interp(grid, ts, ay)
        sos = sps.butter(4, 0.5, fs=1.0 / dt, output="sos")
        ay_f = sps.sosfiltfilt(sos, ay_g, padtype="odd", padlen=m_grid - 1)
        oky = (ts - 0.25 >= grid[0]) & (ts + 0.25 <= grid[-1])
        jy[oky] = (
            np.interp(ts[oky] + 0.25, grid, ay_f) - np.interp(ts[oky] - 0.25, grid, ay_f)
        ) / 0.5
    k["jerk_lat_max_mps3"] = _nanmax(np.abs(jy[e]))

    # ---- §2.3 lane deviation
    hp = held_index(plan_h.t, t)
    lane = _take(plan_h.v["TargetLane"], hp) if len(plan_h) else np.full(n, np.nan)
    centre = road.lane_centre_offset(lane)
    settled = (eng_start >= 0) & (t - eng_start >= LANE_SETTLE_US)
    mask = e & np.isin(tact, LANE_STATES) & settled & np.isfinite(centre)
    # (no course on these maps; on a course map the course's stations would be excluded)
    dev = (L - centre)[mask]
    k["lane_deviation_max_m"] = _nanmax(np.abs(dev))
    k["lane_deviation_rms_m"] = float(np.sqrt(np.mean(dev**2))) if dev.size else math.nan

    # ---- §2.3 plan tracking
    pp = run.get("ADAS_PlanPoint")
    plans: list[tuple[int, dict[int, tuple[float, float]]]] = []
    prev_seq, prev_t = None, None
    for i in range(len(pp)):
        seq, ti = pp.v["PlanSeq"][i], int(pp.t[i])
        if prev_seq is None or seq != prev_seq or ti - prev_t >= PLAN_RUN_GAP_US:
            plans.append((ti, {}))
        plans[-1][1][int(pp.v["PointIndex"][i])] = (
            float(pp.v["PointStation"][i]),
            float(pp.v["PointOffset"][i]),
        )
        prev_seq, prev_t = seq, ti
    ep = np.full(n, np.nan)
    if plans:
        ptimes = np.array([p[0] for p in plans], dtype=np.int64)
        j = np.searchsorted(ptimes, t - PLAN_AGE_US, side="right") - 1
        for q in np.nonzero(e & (j >= 0))[0]:
            pt, pts = plans[j[q]]
            if pt < eng_start[q] or len(pts) < 2:
                continue
            idx = sorted(pts)
            st = np.array([pts[i][0] for i in idx])
            of = np.array([pts[i][1] for i in idx])
            if np.any(np.diff(st) < 0) or not (st[0] <= s[q] <= st[-1]):
                continue
            # §2.3: the polyline in PointIndex order; where points share a station, the
            # last of them from that station on
            a = int(np.searchsorted(st, s[q], side="right")) - 1
            if a == len(st) - 1:
                ep[q] = L[q] - of[-1]
            else:
                w = (s[q] - st[a]) / (st[a + 1] - st[a])
                ep[q] = L[q] - (of[a] + w * (of[a + 1] - of[a]))
    k["plan_tracking_error_max_m"] = _nanmax(np.abs(ep[e]))

    # ---- §2.3 the old lateral error (ADAS_Plan frames)
    lat_err = []
    if len(plan):
        hst = held_index(status_h.t, plan.t)  # §2.3: the held ADAS_Status (§1.3, 0.1 s)
        for q in range(len(plan)):
            i = hst[q]
            if i < 0:
                continue
            ok = status_h.v["ControllerState"][i] in (1, 2) and status_h.v["PlanValid"][i] == 1
            if not ok or status_h.v["FaultCode"][i] == SHUTDOWN:
                continue
            Lq = interp_gap(acc.t, L, plan.t[q : q + 1], TRUTH_GAP_US)[0]
            lat_err.append(Lq - plan.v["TargetOffset"][q])
    le = np.array(lat_err, dtype=float)
    le = le[np.isfinite(le)]
    k["max_abs_lateral_error_m"] = float(np.max(np.abs(le))) if le.size else math.nan
    k["rms_lateral_error_m"] = float(np.sqrt(np.mean(le**2))) if le.size else math.nan

    # ---- course (none of these maps has one)
    if road.has_course:
        for name in ("course_deviation_max_m", "course_deviation_rms_m", "cone_gates_hit"):
            k[name] = None  # not re-implemented
        k["max_gate_excursion_m"] = None
    else:
        k["course_deviation_max_m"] = k["course_deviation_rms_m"] = math.nan
        k["cone_gates_hit"] = k["max_gate_excursion_m"] = math.nan

    # ---- §1.6/2.4 other vehicles
    hcx, hcy = X + d_box * np.cos(psi), Y + d_box * np.sin(psi)
    host_box = box_corners(hcx, hcy, psi, host_l, host_w)
    hs_h = 0.5 * (host_l * np.abs(np.cos(r)) + host_w * np.abs(np.sin(r)))
    hw_h = 0.5 * (host_l * np.abs(np.sin(r)) + host_w * np.abs(np.cos(r)))
    one_m = 1.0 - kap * L
    s_hc = s + d_box * np.cos(r) / one_m
    L_hc = L + d_box * np.sin(r)
    dsdt = (vx * np.cos(r) - vy * np.sin(r)) / one_m

    clear = np.full(n, np.inf)
    gap_all = np.full(n, np.inf)
    ttc = np.full(n, np.inf)
    gap_ahead = np.full(n, np.inf)
    tt = run.get("SIM_TrafficTruth")
    indices = sorted({int(x) for x in tt.v.get("VehicleIndex", [])}) if len(tt) else []
    for vi in indices:
        sel = (tt.v["VehicleIndex"] == vi) & (tt.v["TrafficValid"] == 1)
        if not sel.any():
            continue
        if vi >= len(traffic_dims):
            raise ValueError(f"log vehicle index {vi} is not in the scenario")
        # §1.1 time order (repeated stamps: the first kept)
        veh = time_ordered(Series(tt.t[sel], {k: v[sel] for k, v in tt.v.items()}))
        tv = veh.t
        si_src = veh.v["TrafficStation"]
        Li_src = veh.v["TrafficOffset"]
        vi_src = veh.v["TrafficSpeed"]
        dL_src = np.gradient(Li_src, tv / US) if len(tv) >= 2 else np.zeros(len(tv))
        si = interp_gap(tv, si_src, t, TRAFFIC_GAP_US)
        Li = interp_gap(tv, Li_src, t, TRAFFIC_GAP_US)
        vv = interp_gap(tv, vi_src, t, TRAFFIC_GAP_US)
        dLi = interp_gap(tv, dL_src, t, TRAFFIC_GAP_US)
        kap_i = road.curvature(np.nan_to_num(si))
        den = vv * (1.0 - kap_i * Li)
        ri = np.where(den > 1e-6, np.arctan2(dLi, np.where(den > 1e-6, den, 1.0)), 0.0)
        ri = np.where(np.isfinite(den), ri, np.nan)
        l_i, w_i = traffic_dims[vi]
        wx, wy = road.to_world(np.nan_to_num(si), np.nan_to_num(Li))
        hi = road.heading(np.nan_to_num(si)) + ri
        tbox = box_corners(wx, wy, hi, l_i, w_i)
        valid = np.isfinite(si) & np.isfinite(Li) & np.isfinite(ri)
        okc = valid & np.isfinite(X) & np.isfinite(Y) & np.isfinite(psi)
        dist = np.full(n, np.inf)
        if okc.any():
            dist[okc] = box_distance(host_box[okc], tbox[okc])
        clear = np.minimum(clear, dist)

        hs_i = 0.5 * (l_i * np.abs(np.cos(ri)) + w_i * np.abs(np.sin(ri)))
        hw_i = 0.5 * (l_i * np.abs(np.sin(ri)) + w_i * np.abs(np.cos(ri)))
        # §1.6: "|L_i - L_host|" with the host footprint's centre offset
        L_host = L_hc if readings["in_path_offset"] == "footprint" else L
        in_path = np.abs(Li - L_host) < hw_h + hw_i
        ahead = si > s_hc
        mid_s, mid_L = 0.5 * (si + s_hc), 0.5 * (Li + L_hc)
        mm = 1.0 - road.curvature(np.nan_to_num(mid_s)) * mid_L
        g = np.where(ahead, (si - s_hc) * mm, (s_hc - si) * mm) - (hs_h + hs_i)
        okg = in_path & np.isfinite(g)
        gap_all = np.where(okg, np.minimum(gap_all, g), gap_all)
        okahead = okg & ahead
        gap_ahead = np.where(okahead, np.minimum(gap_ahead, g), gap_ahead)
        closing = (dsdt - vv) * mm
        okt = okahead & (closing > MIN_CLOSING_SPEED_MPS)
        tti = np.full(n, np.inf)
        tti[okt] = np.maximum(g[okt], 0.0) / closing[okt]
        ttc = np.minimum(ttc, tti)

    def fin_min(a: np.ndarray) -> float:
        a = a[np.isfinite(a)]
        return float(a.min()) if a.size else math.nan

    k["min_clearance_m"] = fin_min(clear)
    k["min_gap_m"] = fin_min(gap_all)
    k["min_ttc_s"] = fin_min(ttc)
    hw_mask = e & (tact == FOLLOW) & (speed > 0.1) & np.isfinite(gap_ahead)
    k["min_time_headway_s"] = fin_min(gap_ahead[hw_mask] / speed[hw_mask])

    # ---- §2.5 road edge
    okp = np.isfinite(X) & np.isfinite(Y) & np.isfinite(psi) & np.isfinite(s)
    margin = math.nan
    if okp.any():
        corners = host_box[okp]
        hint = np.repeat(s[okp], 4)
        _, Lc = road.to_road(corners[:, :, 0].ravel(), corners[:, :, 1].ravel(), hint)
        mg = np.minimum(road.left_edge - Lc, Lc - road.right_edge)
        margin = float(np.min(mg))
    k["road_edge_margin_min_m"] = margin

    # ---- §2.6 counters
    diag = run.get("ADAS_Diag")

    def page(sig: str, pg: int):
        if not len(diag) or sig not in diag.v:
            return math.nan
        sel = diag.v["DiagPage"] == pg
        return counter_rise(diag.v[sig][sel]) if sel.any() else math.nan

    k["monitor_interventions"] = page("MonitorInterventions", 4)
    k["planner_failures"] = page("PlannerFailures", 3)
    k["aeb_activations"] = page("AebActivations", 8)

    # ---- §2.7 states
    tac_names = run.choices[("ADAS_Status", "TacticalState")]
    ctl_names = run.choices[("ADAS_Status", "ControllerState")]
    if len(status):
        last_sim = int(simst.t.max()) if len(simst) else None
        keep = status.v["FaultCode"] != SHUTDOWN
        if last_sim is not None:
            keep &= status.t <= last_sim
        c_arr, t_arr = status.v["ControllerState"][keep], status.v["TacticalState"][keep]
        k["controller_states"] = _collapse([ctl_names[int(c)] for c in c_arr])
        k["tactical_sequence"] = _collapse(
            [tac_names[int(tq)] for c, tq in zip(c_arr, t_arr, strict=True) if c in ENGAGED_CTRL]
        )
    else:
        k["controller_states"] = []
        k["tactical_sequence"] = []

    k["_meta"] = {
        "lockstep": run.lockstep,
        "stamp_vs_simclock_max_dev_us": run.stamp_mismatch_us,
        "has_sim_clock": len(run.get("SIM_Clock")) > 0,
        "samples": n,
        "engaged_samples": int(e.sum()),
        "lane_dev_samples": int(mask.sum()),
        "plan_tracking_samples": int(np.isfinite(ep[e]).sum()),
        "traffic_vehicles": indices,
        "plan_points_frames": len(pp),
        "diag_page4_frames": int(np.sum(diag.v["DiagPage"] == 4)) if len(diag) else 0,
    }
    return k
