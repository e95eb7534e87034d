"""The digital road map shared by the ECU and the plant simulator (paper eqs. 1-3).

A map file (``ecu/calib/data/maps/*.yaml``, schema :class:`MapSpec`) gives a start pose, a chain of
segments and the lane layout. Segment types:

- ``straight``: ``length_m``;
- ``arc``: ``length_m`` or ``angle_deg``, and ``curvature_1pm`` (signed, positive = left) or
  ``radius_m`` + ``direction`` (``left``/``right``);
- ``clothoid``: ``length_m``, ``curvature_end_1pm`` and optionally ``curvature_start_1pm``
  (default: the end curvature of the previous segment, i.e. a G2-continuous joint);
- ``cubic``: ``coefficients`` [c0, c1, c2, c3] of y = c0 + c1 x + c2 x² + c3 x³ over
  ``x_start_m`` .. ``x_end_m`` (paper Test 1). The polynomial is written in a local frame that is
  placed so that the curve starts at the end pose of the previous segment with its heading
  (position and heading continuous). With c0 = c1 = 0 and ``x_start_m`` = 0 that frame is the
  segment's start frame itself.

Representation. The centreline is a function of station s (arc length). At load it is cut into
intervals of at most ``sample_step_m`` (0.5 m by default, shorter where the heading turns
faster than 0.02 rad per interval), with every segment boundary on an interval boundary. On each
interval the curvature is linear in s, which makes straight, arc and clothoid segments exact;
for a cubic the curvature is sampled exactly at the interval ends (arc-length
reparametrisation of the polynomial) and interpolated linearly between them (deviation from the
exact polynomial well below 0.1 mm, see the tests). Heading is the integral of curvature (exact)
and position the integral of (cos, sin) of heading, by 4-point Gauss-Legendre quadrature per
interval (error ~1e-12 m). Every query (``centre``, ``heading``, ``to_world``, ``to_road``)
uses this one representation, so the round trip ``to_road(to_world(s, L))`` is exact to solver
precision. Stations before 0 or after ``length_m`` lie on straight extensions of the end
tangents (curvature 0), so callers near the ends never receive NaN.

Reference path (optional ``reference_path`` section, schema :class:`ReferencePathSpec`): a
course laid out on the road as a chain of sections from ``start_station_m``, each either a cone
gate (``offset_m`` of its centre from the centre of ``lane``, and its width as
``vehicle_width_factor`` x vehicle width + ``extra_width_m``, the ISO 3888-1 way) or a free
transition between gates. The *original profile* is piecewise linear through the gate centres:
constant along each gate, a straight ramp across each transition, held beyond the ends
(:class:`ReferencePath`, resolved for a vehicle width). Paper Test 2 smooths it into a path
(Ld with the gate corridors as bounds, eq. 19) or tracks it raw.

Conventions: SI units, heading in rad measured from the world x axis and continuous along s
(not wrapped), curvature positive for a left turn, lateral offset L positive to the LEFT of the
reference line, lane 0 = rightmost lane. The reference line is the centre line of the road
(midway between the outer edges of the lanes).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
from scipy.spatial import cKDTree

from ecu.calib.loader import ConfigError, from_mapping, load_dataclass, rng

__all__ = [
    "CourseSectionSpec",
    "Gate",
    "GateSpec",
    "Lanes",
    "LaneSpec",
    "MapSpec",
    "ReferencePath",
    "ReferencePathSpec",
    "Road",
    "SegmentInfo",
    "SegmentSpec",
    "StartPose",
    "load_road",
]

# Largest heading change allowed over one sampling interval [rad] (keeps the Gauss-Legendre
# quadrature error of a position step below 1e-12 m).
_MAX_TURN_PER_INTERVAL_RAD = 0.02
# 4-point Gauss-Legendre nodes on [0, 1] and weights (sum 1).
_GL_NODES = (
    1.0
    + np.array([-0.8611363115940526, -0.3399810435848563, 0.3399810435848563, 0.8611363115940526])
) / 2.0
_GL_WEIGHTS = (
    np.array([0.3478548451374538, 0.6521451548625461, 0.6521451548625461, 0.3478548451374538]) / 2.0
)
_N1, _N2, _N3, _N4 = _GL_NODES.tolist()
# Longest segment a map may give [m], and most sampling intervals of a whole road (1000 km at
# 0.5 m): a map beyond these is a typing error, and must not exhaust the memory.
MAX_SEGMENT_LENGTH_M = 100_000.0
_MAX_INTERVALS = 2_000_000
_W1, _W2 = float(_GL_WEIGHTS[0]), float(_GL_WEIGHTS[1])


# --------------------------------------------------------------------------------------------
# Map file schema
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StartPose:
    """World pose of station 0 (give the heading either in rad or in deg)."""

    x_m: float = 0.0
    y_m: float = 0.0
    heading_rad: float | None = None
    heading_deg: float | None = None

    def validate(self) -> None:
        if self.heading_rad is not None and self.heading_deg is not None:
            raise ConfigError("give heading_rad or heading_deg, not both", field_path="heading_deg")

    @property
    def heading(self) -> float:
        if self.heading_deg is not None:
            return math.radians(self.heading_deg)
        return self.heading_rad if self.heading_rad is not None else 0.0


@dataclass(frozen=True)
class LaneSpec:
    count: int = field(metadata=rng(ge=1, le=8))
    width_m: float = field(metadata=rng(ge=2.0, le=6.0))


@dataclass(frozen=True)
class SegmentSpec:
    """One piece of the centreline; which keys apply depends on ``type`` (module docstring)."""

    type: Literal["straight", "arc", "clothoid", "cubic"]
    length_m: float | None = field(default=None, metadata=rng(gt=0, le=MAX_SEGMENT_LENGTH_M))
    curvature_1pm: float | None = field(default=None, metadata=rng(ge=-0.5, le=0.5))
    radius_m: float | None = field(default=None, metadata=rng(ge=2.0))
    direction: Literal["left", "right"] | None = None
    angle_deg: float | None = field(default=None, metadata=rng(gt=0, le=360))
    curvature_start_1pm: float | None = field(default=None, metadata=rng(ge=-0.5, le=0.5))
    curvature_end_1pm: float | None = field(default=None, metadata=rng(ge=-0.5, le=0.5))
    coefficients: list[float] | None = None
    x_start_m: float = field(
        default=0.0, metadata=rng(ge=-MAX_SEGMENT_LENGTH_M, le=MAX_SEGMENT_LENGTH_M)
    )
    x_end_m: float | None = field(
        default=None, metadata=rng(ge=-MAX_SEGMENT_LENGTH_M, le=MAX_SEGMENT_LENGTH_M)
    )
    speed_limit_mps: float | None = field(default=None, metadata=rng(gt=0, le=100))
    friction: float | None = field(default=None, metadata=rng(gt=0, le=1.5))
    label: str = ""

    _KEYS = {
        "straight": {"length_m"},
        "arc": {"length_m", "curvature_1pm", "radius_m", "direction", "angle_deg"},
        "clothoid": {"length_m", "curvature_start_1pm", "curvature_end_1pm"},
        "cubic": {"coefficients", "x_end_m"},
    }

    def validate(self) -> None:
        allowed = self._KEYS[self.type]
        for key in sorted(set().union(*self._KEYS.values()) - allowed):
            if getattr(self, key) is not None:
                raise ConfigError(f"does not apply to a {self.type} segment", field_path=key)
        if self.type != "cubic" and self.x_start_m != 0.0:
            raise ConfigError(f"does not apply to a {self.type} segment", field_path="x_start_m")
        if self.type == "straight":
            _require(self.length_m, "length_m")
        elif self.type == "arc":
            if (self.length_m is None) == (self.angle_deg is None):
                raise ConfigError(
                    "give exactly one of length_m or angle_deg", field_path="length_m"
                )
            if self.curvature_1pm is not None:
                if self.radius_m is not None or self.direction is not None:
                    raise ConfigError(
                        "give curvature_1pm or radius_m + direction, not both",
                        field_path="curvature_1pm",
                    )
                if self.curvature_1pm == 0.0:
                    raise ConfigError(
                        "an arc needs a non-zero curvature", field_path="curvature_1pm"
                    )
            else:
                _require(self.radius_m, "radius_m")
                _require(self.direction, "direction")
        elif self.type == "clothoid":
            _require(self.length_m, "length_m")
            _require(self.curvature_end_1pm, "curvature_end_1pm")
        else:
            c = _require(self.coefficients, "coefficients")
            if len(c) != 4:
                raise ConfigError("must be 4 numbers [c0, c1, c2, c3]", field_path="coefficients")
            x_end = _require(self.x_end_m, "x_end_m")
            if not x_end > self.x_start_m:
                raise ConfigError("must be greater than x_start_m", field_path="x_end_m")

    @property
    def arc_curvature_1pm(self) -> float:
        """Signed curvature of an arc segment [1/m]."""
        if self.curvature_1pm is not None:
            return self.curvature_1pm
        assert self.radius_m is not None
        return (1.0 if self.direction == "left" else -1.0) / self.radius_m


_T = TypeVar("_T")


def _require(value: _T | None, name: str) -> _T:
    if value is None:
        raise ConfigError("required for this segment type", field_path=name)
    return value


@dataclass(frozen=True)
class GateSpec:
    """Width of a cone gate: ``vehicle_width_factor`` x vehicle width + ``extra_width_m``
    (ISO 3888-1: 1.1 b + 0.25, 1.2 b + 0.25, 1.3 b + 0.25)."""

    vehicle_width_factor: float = field(metadata=rng(ge=0, le=5))
    extra_width_m: float = field(default=0.0, metadata=rng(ge=0, le=10))

    def validate(self) -> None:
        if self.vehicle_width_factor < 1.0 and self.extra_width_m == 0.0:
            raise ConfigError(
                "a gate narrower than the vehicle cannot be driven through",
                field_path="vehicle_width_factor",
            )


@dataclass(frozen=True)
class CourseSectionSpec:
    """One section of a reference course: a gate (``offset_m`` + ``gate``) or a transition."""

    length_m: float = field(metadata=rng(gt=0, le=10000))
    offset_m: float | None = field(default=None, metadata=rng(ge=-50, le=50))
    """Gate centre relative to the centre of the course's lane [m], positive left."""
    gate: GateSpec | None = None
    label: str = ""

    def validate(self) -> None:
        if self.gate is not None and self.offset_m is None:
            raise ConfigError("a gate needs the offset_m of its centre", field_path="offset_m")
        if self.offset_m is not None and self.gate is None:
            raise ConfigError(
                "a section with an offset is a gate: give its width", field_path="gate"
            )


@dataclass(frozen=True)
class ReferencePathSpec:
    """A course on the road (module docstring): gates and transitions from a start station.

    No ``sections`` (the default): the map has no course. (Not ``Optional``: the shared loader
    then names the exact field of an error inside the section.)
    """

    sections: list[CourseSectionSpec] = field(default_factory=list)
    start_station_m: float = field(default=0.0, metadata=rng(ge=0))
    lane: int = field(default=0, metadata=rng(ge=0))
    """Offsets of the gates are measured from this lane's centre."""
    label: str = ""
    gate_margin_m: float = field(default=0.0, metadata=rng(ge=0, le=1))
    """Path planning keeps the CoG this far inside a gate beyond half the vehicle width."""

    @property
    def present(self) -> bool:
        """Whether this describes a course (it has sections)."""
        return bool(self.sections)

    def validate(self) -> None:
        if not self.sections:
            return
        for i in (0, len(self.sections) - 1):
            if self.sections[i].gate is None:
                raise ConfigError(
                    "the first and the last section must be gates (the profile needs ends)",
                    field_path=f"sections[{i}]",
                )


@dataclass(frozen=True)
class MapSpec:
    """A road map file: start pose, lanes, map-wide defaults and the segment chain."""

    name: str
    lanes: LaneSpec
    speed_limit_mps: float = field(metadata=rng(gt=0, le=100, doc="default for every segment"))
    friction: float = field(metadata=rng(gt=0, le=1.5, doc="default road adhesion coefficient"))
    segments: list[SegmentSpec]
    description: str = ""
    start: StartPose = field(default_factory=StartPose)
    sample_step_m: float = field(default=0.5, metadata=rng(ge=0.05, le=5.0))
    reference_path: ReferencePathSpec = field(default_factory=ReferencePathSpec)

    def validate(self) -> None:
        if not self.segments:
            raise ConfigError("a road needs at least one segment", field_path="segments")
        ref = self.reference_path
        if ref.present and ref.lane >= self.lanes.count:
            raise ConfigError(
                f"lane {ref.lane} outside 0..{self.lanes.count - 1}",
                field_path="reference_path.lane",
            )


# --------------------------------------------------------------------------------------------
# Lanes
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Lanes:
    """Lane layout around the reference line (the road's centre line), L positive left.

    Lane 0 is the rightmost lane; lane ``count - 1`` the leftmost one.
    """

    count: int
    width_m: float

    @property
    def left_edge_offset_m(self) -> float:
        """Offset of the left road edge (outer edge of the leftmost lane) [m]."""
        return 0.5 * self.count * self.width_m

    @property
    def right_edge_offset_m(self) -> float:
        """Offset of the right road edge (outer edge of lane 0) [m], negative."""
        return -0.5 * self.count * self.width_m

    def _check_lane(self, lane: Any) -> np.ndarray:
        arr = np.asarray(lane)
        if arr.dtype.kind not in "iu" and not np.all(np.equal(np.mod(arr, 1), 0)):
            raise ValueError(f"lane index must be an integer, got {lane!r}")
        if np.any(arr < 0) or np.any(arr >= self.count):
            raise ValueError(f"lane index {lane!r} outside 0..{self.count - 1}")
        return arr

    def lane_centre_offset_m(self, lane: Any) -> Any:
        """Offset L of the centre of lane ``lane`` (int or int array) [m]."""
        arr = self._check_lane(lane)
        out = (arr + 0.5) * self.width_m + self.right_edge_offset_m
        return float(out) if out.ndim == 0 else out

    def lane_right_edge_offset_m(self, lane: int) -> float:
        """Offset of the right boundary of lane ``lane`` [m]."""
        self._check_lane(lane)
        return self.right_edge_offset_m + lane * self.width_m

    def lane_left_edge_offset_m(self, lane: int) -> float:
        """Offset of the left boundary of lane ``lane`` [m]."""
        return self.lane_right_edge_offset_m(lane) + self.width_m

    def lane_of_offset(self, offset_m: Any) -> Any:
        """Index of the lane containing offset L; offsets beyond an edge map to the outer lane.

        A point exactly on a lane boundary belongs to the lane on its left.
        """
        L = np.asarray(offset_m, dtype=float)
        if not np.all(np.isfinite(L)):
            raise ValueError(f"offset must be finite, got {offset_m!r}")
        idx = np.floor((L - self.right_edge_offset_m) / self.width_m).astype(int)
        idx = np.clip(idx, 0, self.count - 1)
        return int(idx) if idx.ndim == 0 else idx


# --------------------------------------------------------------------------------------------
# Road
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SegmentInfo:
    """A built segment: its station range and the specification it came from.

    For a cubic segment, ``frame_*`` give the world pose of the polynomial's local frame.
    """

    index: int
    spec: SegmentSpec
    s_start_m: float
    s_end_m: float
    speed_limit_mps: float
    friction: float
    frame_x_m: float = 0.0
    frame_y_m: float = 0.0
    frame_heading_rad: float = 0.0

    @property
    def length_m(self) -> float:
        return self.s_end_m - self.s_start_m


def _local_step(kappa0: np.ndarray, dkappa: np.ndarray, d: np.ndarray):
    """Displacement (along, across) in the start frame over distance d of a curve whose
    curvature is kappa0 + dkappa·t; Gauss-Legendre quadrature of (cos φ, sin φ)."""
    t = d[..., None] * _GL_NODES
    phi = t * (kappa0[..., None] + 0.5 * dkappa[..., None] * t)
    along = d * (np.cos(phi) @ _GL_WEIGHTS)
    across = d * (np.sin(phi) @ _GL_WEIGHTS)
    return along, across


class Road:
    """The road centreline as a function of station s, with lanes, speed limits and friction.

    Build with :func:`load_road` (map file) or :meth:`Road.from_segments` (tests). Methods
    accept a scalar (returning floats) or an array of stations (returning arrays).
    """

    def __init__(self, spec: MapSpec) -> None:
        self.spec = spec
        self.name = spec.name
        self.lanes = Lanes(spec.lanes.count, spec.lanes.width_m)
        self._segment_index = 0
        try:
            self._build(spec)
        except ConfigError as exc:  # a segment that cannot be built: name it
            where = f"segments[{self._segment_index}]"
            path = f"{where}.{exc.field_path}" if exc.field_path else where
            msg = str(exc).removeprefix(f"{exc.field_path}: " if exc.field_path else "")
            raise ConfigError(msg, field_path=path) from None
        ref = spec.reference_path
        if ref.present:
            end = ref.start_station_m + sum(sec.length_m for sec in ref.sections)
            if end > self.length_m + 1e-9:
                raise ConfigError(
                    f"the course ends at s = {end:g} m, beyond the road's {self.length_m:g} m",
                    field_path="reference_path.sections",
                )

    def reference_path(self, vehicle_width_m: float) -> ReferencePath | None:
        """The map's reference course resolved for a vehicle width (None if it has none)."""
        if not self.spec.reference_path.present:
            return None
        return ReferencePath(self.spec.reference_path, self.lanes, vehicle_width_m)

    # ---- construction --------------------------------------------------------------------
    @classmethod
    def from_segments(
        cls,
        segments: Iterable[SegmentSpec | Mapping[str, Any]],
        *,
        lane_count: int = 2,
        lane_width_m: float = 3.75,
        speed_limit_mps: float = 25.0,
        friction: float = 0.9,
        start_x_m: float = 0.0,
        start_y_m: float = 0.0,
        start_heading_rad: float = 0.0,
        sample_step_m: float = 0.5,
        name: str = "road",
    ) -> Road:
        """Build a road in code; segments as :class:`SegmentSpec` or map-file mappings."""
        # mappings are validated by from_mapping, with the same messages as a map file
        data = {
            "name": name,
            "lanes": {"count": lane_count, "width_m": lane_width_m},
            "speed_limit_mps": speed_limit_mps,
            "friction": friction,
            "start": {"x_m": start_x_m, "y_m": start_y_m, "heading_rad": start_heading_rad},
            "sample_step_m": sample_step_m,
            "segments": [
                _spec_to_mapping(s) if isinstance(s, SegmentSpec) else dict(s) for s in segments
            ],
        }
        return cls(from_mapping(MapSpec, data, "road"))

    def _build(self, spec: MapSpec) -> None:
        x0, y0, th0 = spec.start.x_m, spec.start.y_m, spec.start.heading
        h_all: list[np.ndarray] = []
        k0_all: list[np.ndarray] = []
        dk_all: list[np.ndarray] = []
        infos: list[SegmentInfo] = []
        s_cursor = 0.0
        kappa_prev = 0.0
        # pose at the current segment start, needed to place a cubic's frame
        x_cur, y_cur, th_cur = x0, y0, th0
        n_total = 0
        for i, seg in enumerate(spec.segments):
            self._segment_index = i
            frame = (0.0, 0.0, 0.0)
            if seg.type == "straight":
                k_nodes, length = _const_curvature(
                    _require(seg.length_m, "length_m"), 0.0, spec.sample_step_m
                )
            elif seg.type == "arc":
                kappa = seg.arc_curvature_1pm
                length = (
                    seg.length_m
                    if seg.length_m is not None
                    else math.radians(_require(seg.angle_deg, "angle_deg")) / abs(kappa)
                )
                k_nodes, length = _const_curvature(length, kappa, spec.sample_step_m)
            elif seg.type == "clothoid":
                ks = seg.curvature_start_1pm if seg.curvature_start_1pm is not None else kappa_prev
                ke = _require(seg.curvature_end_1pm, "curvature_end_1pm")
                length = _require(seg.length_m, "length_m")
                n = _n_intervals(length, max(abs(ks), abs(ke)), spec.sample_step_m)
                k_nodes = np.linspace(ks, ke, n + 1)
            else:
                k_nodes, length, frame_local = _cubic_nodes(seg, spec.sample_step_m)
                # frame placement: curve start (x_s, p(x_s)) with slope angle a0 -> current pose
                xs, ys, a0 = frame_local
                fth = th_cur - a0
                fx = x_cur - (math.cos(fth) * xs - math.sin(fth) * ys)
                fy = y_cur - (math.sin(fth) * xs + math.cos(fth) * ys)
                frame = (fx, fy, fth)
            n = k_nodes.size - 1
            n_total += n
            if n_total > _MAX_INTERVALS:
                raise ConfigError(
                    f"the road needs more than {_MAX_INTERVALS} sampling intervals up to here: "
                    "too long for its sample_step_m"
                )
            h = np.full(n, length / n)
            h_all.append(h)
            k0_all.append(k_nodes[:-1])
            dk_all.append(np.diff(k_nodes) / h)
            infos.append(
                SegmentInfo(
                    index=i,
                    spec=seg,
                    s_start_m=s_cursor,
                    s_end_m=s_cursor + length,
                    speed_limit_mps=(
                        seg.speed_limit_mps
                        if seg.speed_limit_mps is not None
                        else spec.speed_limit_mps
                    ),
                    friction=seg.friction if seg.friction is not None else spec.friction,
                    frame_x_m=frame[0],
                    frame_y_m=frame[1],
                    frame_heading_rad=frame[2],
                )
            )
            s_cursor += length
            kappa_prev = float(k_nodes[-1])
            # advance the running pose to the segment end (for the next cubic frame)
            xe, ye, the = _chain(x_cur, y_cur, th_cur, h, k_nodes[:-1], dk_all[-1])
            x_cur, y_cur, th_cur = float(xe[-1]), float(ye[-1]), float(the[-1])

        h = np.concatenate(h_all)
        self._int_k0 = np.concatenate(k0_all)
        self._int_dk = np.concatenate(dk_all)
        self._node_s = np.concatenate(([0.0], np.cumsum(h)))
        # exact segment boundaries (cumsum rounding): snap node stations at boundaries
        bounds = np.array([0.0] + [inf.s_end_m for inf in infos])
        n_per = np.cumsum([0] + [a.size for a in h_all])
        self._node_s[n_per] = bounds
        self._int_h = np.diff(self._node_s)
        xs, ys, ths = _chain(x0, y0, th0, self._int_h, self._int_k0, self._int_dk)
        self._node_x, self._node_y, self._node_th = xs, ys, ths
        self._seg_s = bounds
        self._lseg = bounds.tolist()
        self._seg_speed = np.array([inf.speed_limit_mps for inf in infos])
        self._seg_mu = np.array([inf.friction for inf in infos])
        self.segments: tuple[SegmentInfo, ...] = tuple(infos)
        self.length_m = float(bounds[-1])
        self._n_int = h.size
        # python lists for the scalar fast path
        self._ls = self._node_s.tolist()
        self._lx = self._node_x.tolist()
        self._ly = self._node_y.tolist()
        self._lth = self._node_th.tolist()
        self._lk0 = self._int_k0.tolist()
        self._ldk = self._int_dk.tolist()
        self._kdtree = cKDTree(np.column_stack((self._node_x, self._node_y)))
        self._max_h = float(self._int_h.max())

    # ---- geometry (eqs. 1-3) -------------------------------------------------------------
    @property
    def stations_m(self) -> np.ndarray:
        """Stations of the internal sampling grid [m] (includes every segment boundary)."""
        return self._node_s.copy()

    def pose(self, s: Any) -> tuple[Any, Any, Any, Any]:
        """(x, y, heading, curvature) of the centreline at station(s) s."""
        if _is_scalar(s):
            return self._pose_scalar(_finite_float(s, "s"))
        return self._pose_array(_finite_array(s, "s"))

    def centre(self, s: Any) -> tuple[Any, Any]:
        """World position (x_c, y_c) of the centreline at station s (eq. 1)."""
        x, y, _, _ = self.pose(s)
        return x, y

    def heading(self, s: Any) -> Any:
        """Centreline heading [rad], continuous along s."""
        return self.pose(s)[2]

    def curvature(self, s: Any) -> Any:
        """Signed centreline curvature [1/m] (positive = left turn)."""
        return self.pose(s)[3]

    def curvature_rate(self, s: Any) -> Any:
        """dκ/ds [1/m²] (constant per sampling interval; 0 on the end extensions)."""
        scalar = _is_scalar(s)
        s_arr = _finite_array(s, "s")
        idx = np.clip(np.searchsorted(self._node_s, s_arr, side="right") - 1, 0, self._n_int - 1)
        out = np.where((s_arr < 0.0) | (s_arr > self.length_m), 0.0, self._int_dk[idx])
        return float(out) if scalar else out

    def tangent(self, s: Any) -> tuple[Any, Any]:
        """Unit tangent e_t = (x_c', y_c') (eq. 2)."""
        th = self.heading(s)
        if _is_scalar(s):
            return math.cos(th), math.sin(th)
        return np.cos(th), np.sin(th)

    def normal(self, s: Any) -> tuple[Any, Any]:
        """Unit left normal e_n = (-y_c', x_c') = (χ, ϑ) of eqs. 2-3."""
        th = self.heading(s)
        if _is_scalar(s):
            return -math.sin(th), math.cos(th)
        return -np.sin(th), np.cos(th)

    def to_world(self, s: Any, offset_m: Any) -> tuple[Any, Any]:
        """World position of road point (s, L): R = R_c(s) + L e_n(s) (eq. 3)."""
        if _is_scalar(s) and _is_scalar(offset_m):
            L = _finite_float(offset_m, "L")
            x, y, th, _ = self._pose_scalar(_finite_float(s, "s"))
            return x - L * math.sin(th), y + L * math.cos(th)
        s_arr, L_arr = np.broadcast_arrays(_finite_array(s, "s"), _finite_array(offset_m, "L"))
        x, y, th, _ = self._pose_array(s_arr)
        return x - L_arr * np.sin(th), y + L_arr * np.cos(th)

    def to_road(
        self,
        x: Any,
        y: Any,
        s_hint: Any = None,
        *,
        window_m: float = 30.0,
    ) -> tuple[Any, Any]:
        """Project world point(s) onto the centreline: (s, L) with x = to_world(s, L).

        With ``s_hint`` (the station of the previous projection of the same point), the search
        is local: it walks from the hint along s and never leaves [s_hint - window_m,
        s_hint + window_m], so it cannot jump to another part of a winding road. Without a hint
        it starts from the globally nearest sample (use only to initialise). Points are
        assumed closer to the centreline than its smallest radius of curvature.
        """
        if not window_m > 0:
            raise ValueError(f"window_m must be > 0, got {window_m!r}")
        if _is_scalar(x) and _is_scalar(y) and (s_hint is None or _is_scalar(s_hint)):
            sx, sy = _finite_float(x, "x"), _finite_float(y, "y")
            hint = None if s_hint is None else _finite_float(s_hint, "s_hint")
            return self._to_road_scalar(sx, sy, hint, window_m)
        ax, ay = np.broadcast_arrays(_finite_array(x, "x"), _finite_array(y, "y"))
        shape = ax.shape
        px, py = ax.ravel(), ay.ravel()
        if s_hint is None:
            hints: np.ndarray | None = None
        else:
            hints = np.broadcast_to(_finite_array(s_hint, "s_hint"), shape).ravel()
        if px.size <= 16:  # a few points (vehicle corners): the scalar path is faster
            out = [
                self._to_road_scalar(
                    float(px[i]), float(py[i]), None if hints is None else float(hints[i]), window_m
                )
                for i in range(px.size)
            ]
            arr = np.array(out, dtype=float).reshape(px.size, 2)
            return arr[:, 0].reshape(shape), arr[:, 1].reshape(shape)
        s_out, L_out = self._to_road_array(px, py, hints, window_m)
        return s_out.reshape(shape), L_out.reshape(shape)

    # ---- attributes along s --------------------------------------------------------------
    def segment_index(self, s: Any) -> Any:
        """Index of the segment containing station s (end segments for s outside the road)."""
        if _is_scalar(s):
            v = _finite_float(s, "s")
            return min(max(bisect.bisect_right(self._lseg, v) - 1, 0), len(self.segments) - 1)
        idx = np.searchsorted(self._seg_s, _finite_array(s, "s"), side="right") - 1
        return np.clip(idx, 0, len(self.segments) - 1)

    def speed_limit_mps(self, s: Any) -> Any:
        """Legal speed limit at station s [m/s] (piecewise constant per segment)."""
        v = self._seg_speed[self.segment_index(s)]
        return float(v) if np.ndim(v) == 0 else v

    def friction(self, s: Any) -> Any:
        """Road adhesion coefficient μ at station s (piecewise constant per segment)."""
        v = self._seg_mu[self.segment_index(s)]
        return float(v) if np.ndim(v) == 0 else v

    # lane helpers on the road itself (delegating to :attr:`lanes`)
    def lane_centre_offset_m(self, lane: Any) -> Any:
        return self.lanes.lane_centre_offset_m(lane)

    def lane_of_offset(self, offset_m: Any) -> Any:
        return self.lanes.lane_of_offset(offset_m)

    @property
    def left_edge_offset_m(self) -> float:
        return self.lanes.left_edge_offset_m

    @property
    def right_edge_offset_m(self) -> float:
        return self.lanes.right_edge_offset_m

    def __repr__(self) -> str:
        return (
            f"Road({self.name!r}, length_m={self.length_m:.3f}, segments={len(self.segments)}, "
            f"lanes={self.lanes.count}x{self.lanes.width_m:g} m)"
        )

    # ---- evaluation internals ------------------------------------------------------------
    def _pose_array(self, s: np.ndarray):
        s = np.asarray(s, dtype=float)
        idx = np.clip(np.searchsorted(self._node_s, s, side="right") - 1, 0, self._n_int - 1)
        d = s - self._node_s[idx]
        k0 = self._int_k0[idx]
        dk = self._int_dk[idx]
        # straight extensions outside [0, length]
        before = s < 0.0
        after = s > self.length_m
        if before.any() or after.any():
            idx = np.where(after, self._n_int, idx)
            d = np.where(after, s - self.length_m, d)
            k0 = np.where(before | after, 0.0, k0)
            dk = np.where(before | after, 0.0, dk)
        th_i = self._node_th[idx]
        along, across = _local_step(k0, dk, d)
        c, sn = np.cos(th_i), np.sin(th_i)
        x = self._node_x[idx] + c * along - sn * across
        y = self._node_y[idx] + sn * along + c * across
        th = th_i + d * (k0 + 0.5 * dk * d)
        kappa = k0 + dk * d
        return x, y, th, kappa

    def _pose_scalar(self, s: float) -> tuple[float, float, float, float]:
        if s < 0.0:
            th = self._lth[0]
            return self._lx[0] + s * math.cos(th), self._ly[0] + s * math.sin(th), th, 0.0
        if s > self.length_m:
            th = self._lth[-1]
            d = s - self.length_m
            return self._lx[-1] + d * math.cos(th), self._ly[-1] + d * math.sin(th), th, 0.0
        i = bisect.bisect_right(self._ls, s) - 1
        if i >= self._n_int:
            i = self._n_int - 1
        d = s - self._ls[i]
        k0 = self._lk0[i]
        dk = self._ldk[i]
        # 4-point Gauss-Legendre, unrolled (same nodes/weights as _local_step)
        a = 0.5 * dk
        t1, t2, t3, t4 = d * _N1, d * _N2, d * _N3, d * _N4
        p1, p2, p3, p4 = (
            t1 * (k0 + a * t1),
            t2 * (k0 + a * t2),
            t3 * (k0 + a * t3),
            t4 * (k0 + a * t4),
        )
        cos, sin = math.cos, math.sin
        along = d * (_W1 * (cos(p1) + cos(p4)) + _W2 * (cos(p2) + cos(p3)))
        across = d * (_W1 * (sin(p1) + sin(p4)) + _W2 * (sin(p2) + sin(p3)))
        th_i = self._lth[i]
        c, sn = math.cos(th_i), math.sin(th_i)
        return (
            self._lx[i] + c * along - sn * across,
            self._ly[i] + sn * along + c * across,
            th_i + d * (k0 + 0.5 * dk * d),
            k0 + dk * d,
        )

    def _newton_scalar(
        self, px: float, py: float, s: float, lo: float, hi: float, max_iter: int
    ) -> tuple[float, float, bool]:
        """Foot point by safeguarded Newton on f(s) = (P - C(s))·e_t(s) = 0, s kept in [lo, hi]."""
        max_step = 4.0 * self._max_h + 5.0
        L = 0.0
        for _ in range(max_iter):
            x, y, th, k = self._pose_scalar(s)
            c, sn = math.cos(th), math.sin(th)
            dx, dy = px - x, py - y
            f = dx * c + dy * sn
            L = dy * c - dx * sn
            den = 1.0 - k * L
            step = f / den if den > 0.2 else f  # gradient step where the Newton model is poor
            if abs(step) < 1e-9:  # foot point found (L changes by O(step²) only)
                return s + step, L, lo <= s + step <= hi
            step = max(-max_step, min(max_step, step))
            s_new = max(lo, min(hi, s + step))
            if s_new == s:  # pinned at the window edge
                return s, L, False
            s = s_new
        return s, L, False

    def _to_road_scalar(
        self, px: float, py: float, hint: float | None, window_m: float
    ) -> tuple[float, float]:
        if hint is None:  # start from the globally nearest sample
            j = int(self._kdtree.query((px, py))[1])
            s0 = self._ls[j]
            lo = -math.inf if j == 0 else s0 - window_m
            hi = math.inf if j == self._n_int else s0 + window_m
        else:
            s0, lo, hi = hint, hint - window_m, hint + window_m
        s, L, ok = self._newton_scalar(px, py, s0, lo, hi, 12)
        if ok:
            return s, L
        # a window open towards an end (the nearest sample is an end node) reaches along the
        # straight extension, where Newton's clipped steps cover only ~80 m in their
        # iterations: the foot point there in closed form
        ext = self._extension_foot(px, py, lo, hi)
        if ext is not None:
            return ext
        # fall back: nearest sample inside the window, then Newton from it
        s0 = self._nearest_sample_in_window(px, py, lo, hi)
        s, L, _ = self._newton_scalar(px, py, s0, lo, hi, 30)
        return s, L

    def _extension_foot(
        self, px: float, py: float, lo: float, hi: float
    ) -> tuple[float, float] | None:
        """(s, L) of a point beside the straight extension beyond an end that the window
        ``[lo, hi]`` leaves open (infinite), or None if the point is not beyond that end."""
        for end, open_side, sign in ((-1, hi == math.inf, 1.0), (0, lo == -math.inf, -1.0)):
            if not open_side:
                continue
            th = self._lth[end]
            c, sn = math.cos(th), math.sin(th)
            dx, dy = px - self._lx[end], py - self._ly[end]
            along = dx * c + dy * sn
            if sign * along > 0.0:
                return self._ls[end] + along, dy * c - dx * sn
        return None

    def _nearest_sample_in_window(self, px: float, py: float, lo: float, hi: float) -> float:
        a = max(bisect.bisect_left(self._ls, lo), 0)
        b = min(bisect.bisect_right(self._ls, hi), self._n_int + 1)
        ends = [v for v in (lo, hi) if math.isfinite(v)]
        cand = np.concatenate((ends, self._node_s[a:b]))
        xs, ys, _, _ = self._pose_array(np.clip(cand, lo, hi))
        return float(cand[int(np.argmin((xs - px) ** 2 + (ys - py) ** 2))])

    def _to_road_array(
        self, px: np.ndarray, py: np.ndarray, hints: np.ndarray | None, window_m: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised twin of :meth:`_to_road_scalar` (same iteration, same tolerances)."""
        if hints is None:
            j = self._kdtree.query(np.column_stack((px, py)))[1]
            s = self._node_s[j].copy()
            lo = np.where(j == 0, -np.inf, s - window_m)
            hi = np.where(j == self._n_int, np.inf, s + window_m)
        else:
            s = hints.astype(float).copy()
            lo, hi = s - window_m, s + window_m
        max_step = 4.0 * self._max_h + 5.0
        L = np.zeros_like(s)
        done = np.zeros(s.shape, dtype=bool)
        for _ in range(12):
            x, y, th, k = self._pose_array(s)
            c, sn = np.cos(th), np.sin(th)
            dx, dy = px - x, py - y
            f = dx * c + dy * sn
            L = np.where(done, L, dy * c - dx * sn)
            den = 1.0 - k * L
            good = den > 0.2
            step = np.where(good, f / np.where(good, den, 1.0), f)
            step = np.where(done, 0.0, step)
            conv = np.abs(step) < 1e-9
            s = np.where(conv, s + step, np.clip(s + np.clip(step, -max_step, max_step), lo, hi))
            done |= conv
            if done.all():
                break
        done &= (s >= lo) & (s <= hi)
        for i in np.flatnonzero(~done):  # rare: redo with the scalar path and its fallback
            hint = None if hints is None else float(hints[i])
            s[i], L[i] = self._to_road_scalar(float(px[i]), float(py[i]), hint, window_m)
        return s, L


# --------------------------------------------------------------------------------------------
# Builders
# --------------------------------------------------------------------------------------------
def _n_intervals(length: float, kappa_max: float, step: float) -> int:
    h = step if kappa_max == 0 else min(step, _MAX_TURN_PER_INTERVAL_RAD / kappa_max)
    n = length / h
    if not n <= _MAX_INTERVALS:  # also NaN
        raise ConfigError(
            f"{length:g} m needs {n:.3g} sampling intervals (at most {_MAX_INTERVALS}): "
            "too long for sample_step_m and its curvature"
        )
    return max(1, math.ceil(n - 1e-9))


def _const_curvature(length: float, kappa: float, step: float) -> tuple[np.ndarray, float]:
    n = _n_intervals(length, abs(kappa), step)
    return np.full(n + 1, kappa), length


def _chain(x0: float, y0: float, th0: float, h: np.ndarray, k0: np.ndarray, dk: np.ndarray):
    """Node poses of consecutive intervals starting at (x0, y0, th0)."""
    dth = h * (k0 + 0.5 * dk * h)
    th = th0 + np.concatenate(([0.0], np.cumsum(dth)))
    along, across = _local_step(k0, dk, h)
    c, sn = np.cos(th[:-1]), np.sin(th[:-1])
    x = x0 + np.concatenate(([0.0], np.cumsum(c * along - sn * across)))
    y = y0 + np.concatenate(([0.0], np.cumsum(sn * along + c * across)))
    return x, y, th


def _cubic_nodes(seg: SegmentSpec, step: float):
    """Exact curvature of y = p(x) at equally spaced arc lengths (arc-length reparametrisation).

    Returns (curvatures at nodes, arc length, (x_start, p(x_start), start slope angle)).
    """
    c0, c1, c2, c3 = _require(seg.coefficients, "coefficients")
    xa, xb = seg.x_start_m, _require(seg.x_end_m, "x_end_m")

    def dp(x):
        return c1 + 2 * c2 * x + 3 * c3 * x * x

    def ddp(x):
        return 2 * c2 + 6 * c3 * x

    def speed(x):
        with np.errstate(over="ignore", invalid="ignore"):  # absurd coefficients: checked below
            return np.sqrt(1.0 + dp(x) ** 2)

    # cumulative arc length at breakpoints (composite 8-point Gauss-Legendre, 1 m panels)
    gx, gw = np.polynomial.legendre.leggauss(8)
    n_panels = max(8, math.ceil(xb - xa))
    xp = np.linspace(xa, xb, n_panels + 1)

    def panel_integral(a, b):
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        xq = mid[..., None] + half[..., None] * gx
        return half * (speed(xq) @ gw)

    s_bp = np.concatenate(([0.0], np.cumsum(panel_integral(xp[:-1], xp[1:]))))
    total = float(s_bp[-1])

    def arclen(x):
        j = np.clip(np.searchsorted(xp, x, side="right") - 1, 0, n_panels - 1)
        return s_bp[j] + panel_integral(xp[j], x)

    with np.errstate(over="ignore", invalid="ignore"):
        kappa_max = float(np.max(np.abs(ddp(xp)) / speed(xp) ** 3))
    if not (math.isfinite(total) and math.isfinite(kappa_max)):
        raise ConfigError("the cubic's slope or curvature is not finite over x_start_m..x_end_m")
    n = _n_intervals(total, kappa_max, step)
    s_target = np.linspace(0.0, total, n + 1)
    x = np.interp(s_target, s_bp, xp)
    for _ in range(50):  # Newton on arclen(x) = s_target
        dx = (arclen(x) - s_target) / speed(x)
        x = np.clip(x - dx, xa, xb)
        if np.max(np.abs(dx)) < 1e-12:
            break
    else:  # pragma: no cover - smooth monotone function, converges in a few steps
        raise ConfigError("cubic segment: arc-length inversion did not converge")
    kappa = ddp(x) / speed(x) ** 3
    y_start = c0 + c1 * xa + c2 * xa**2 + c3 * xa**3
    return kappa, total, (xa, y_start, math.atan(dp(xa)))


def _spec_to_mapping(seg: SegmentSpec) -> dict[str, Any]:
    out: dict[str, Any] = {"type": seg.type}
    for key in (
        "length_m",
        "curvature_1pm",
        "radius_m",
        "direction",
        "angle_deg",
        "curvature_start_1pm",
        "curvature_end_1pm",
        "coefficients",
        "x_end_m",
        "speed_limit_mps",
        "friction",
    ):
        v = getattr(seg, key)
        if v is not None:
            out[key] = list(v) if key == "coefficients" else v
    if seg.type == "cubic":
        out["x_start_m"] = seg.x_start_m
    if seg.label:
        out["label"] = seg.label
    return out


def _is_scalar(v: Any) -> bool:
    return isinstance(v, float | int) or np.ndim(v) == 0


def _finite_float(v: Any, name: str) -> float:
    f = v if type(v) is float else float(v)
    if not math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return f


def _finite_array(v: Any, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (got NaN or inf)")
    return a


# --------------------------------------------------------------------------------------------
# Reference course (cone gates)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Gate:
    """A resolved cone gate: station range, centre offset from the road reference line and
    width between the cone lines [m]."""

    index: int
    s_start_m: float
    s_end_m: float
    centre_offset_m: float
    width_m: float
    label: str = ""

    @property
    def left_m(self) -> float:
        return self.centre_offset_m + 0.5 * self.width_m

    @property
    def right_m(self) -> float:
        return self.centre_offset_m - 0.5 * self.width_m


class ReferencePath:
    """A reference course resolved for one vehicle width (module docstring).

    ``offset_m(s)`` is the original profile: piecewise linear through the gate centres
    (constant along a gate, a straight ramp across a transition, held beyond the ends).
    """

    def __init__(self, spec: ReferencePathSpec, lanes: Lanes, vehicle_width_m: float) -> None:
        if not (math.isfinite(vehicle_width_m) and vehicle_width_m > 0):
            raise ValueError(f"vehicle width must be > 0, got {vehicle_width_m!r}")
        self.spec = spec
        self.lane = spec.lane
        self.label = spec.label
        self.vehicle_width_m = float(vehicle_width_m)
        self.gate_margin_m = spec.gate_margin_m
        base = float(lanes.lane_centre_offset_m(spec.lane))
        gates: list[Gate] = []
        s = spec.start_station_m
        for sec in spec.sections:
            if sec.gate is not None:
                assert sec.offset_m is not None
                width = sec.gate.vehicle_width_factor * vehicle_width_m + sec.gate.extra_width_m
                gates.append(
                    Gate(len(gates), s, s + sec.length_m, base + sec.offset_m, width, sec.label)
                )
            s += sec.length_m
        self.gates: tuple[Gate, ...] = tuple(gates)
        self.start_station_m = float(spec.start_station_m)
        self.end_station_m = float(s)
        self.base_offset_m = base
        # vertices of the original profile: both ends of every gate
        self.vertex_station_m = np.array([x for g in gates for x in (g.s_start_m, g.s_end_m)])
        self.vertex_offset_m = np.repeat([g.centre_offset_m for g in gates], 2)

    @property
    def length_m(self) -> float:
        return self.end_station_m - self.start_station_m

    def offset_m(self, station_m: Any) -> Any:
        """Original profile L(s) [m] (piecewise linear through the gate centres)."""
        out = np.interp(station_m, self.vertex_station_m, self.vertex_offset_m)
        return float(out) if np.ndim(out) == 0 else out

    def slope(self, station_m: Any) -> Any:
        """dL/ds of the original profile (right-continuous at the vertices)."""
        s = np.asarray(station_m, dtype=float)
        vs, vl = self.vertex_station_m, self.vertex_offset_m
        k = np.clip(np.searchsorted(vs, s, side="right") - 1, 0, vs.size - 2)
        ds = np.diff(vs)
        seg = np.where(ds > 0, np.diff(vl) / np.where(ds > 0, ds, 1.0), 0.0)[k]
        out = np.where((s < vs[0]) | (s >= vs[-1]), 0.0, seg)
        return float(out) if out.ndim == 0 else out

    def overlaps(self, s_from_m: float, s_to_m: float) -> bool:
        """Whether the station interval [s_from_m, s_to_m] meets the course."""
        return s_to_m >= self.start_station_m and s_from_m <= self.end_station_m

    def gate_index(self, station_m: Any) -> Any:
        """Index of the gate containing station s (-1 outside every gate)."""
        s = np.asarray(station_m, dtype=float)
        out = np.full(s.shape, -1, dtype=int)
        for g in self.gates:
            out[(s >= g.s_start_m) & (s <= g.s_end_m)] = g.index
        return int(out) if out.ndim == 0 else out

    def gate_bounds(
        self, station_m: np.ndarray, margin_m: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on the CoG offset inside the gates (eq. 19 Dr, Dl): the cone lines less half
        the vehicle width and ``margin_m`` (default ``gate_margin_m``); -inf / +inf outside
        every gate."""
        s = np.asarray(station_m, dtype=float)
        lo = np.full(s.shape, -np.inf)
        hi = np.full(s.shape, np.inf)
        margin = self.gate_margin_m if margin_m is None else float(margin_m)
        shrink = 0.5 * self.vehicle_width_m + margin
        for g in self.gates:
            m = (s >= g.s_start_m) & (s <= g.s_end_m)
            lo[m] = g.right_m + shrink
            hi[m] = g.left_m - shrink
        return lo, hi


def load_road(path: str | Path) -> Road:
    """Load and validate a map file and build its :class:`Road`."""
    spec = load_dataclass(MapSpec, path)
    try:
        return Road(spec)
    except ConfigError as exc:
        msg = str(exc).removeprefix(f"{exc.field_path}: " if exc.field_path else "")
        raise ConfigError(msg, source=path, field_path=exc.field_path) from None
