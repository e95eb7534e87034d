"""Road model: geometry exactness, projection round trips and robustness, map-file schema."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import fresnel

from ecu.calib.loader import ConfigError
from ecu.calib.road import Road, load_road

MAPS = sorted(
    (Path(__file__).resolve().parents[1] / "ecu" / "calib" / "data" / "maps").glob("*.yaml")
)
MAP_IDS = [p.stem for p in MAPS]


def bend90() -> Road:
    return load_road(MAPS[MAP_IDS.index("t3_bend90")])


def test_bundled_maps_exist():
    for name in (
        "t1_cubic",
        "t2_straight",
        "t3_bend90",
        "t4_straight",
        "t5_curved",
        "clothoid_loop",
        "bend_low_mu",
    ):
        assert name in MAP_IDS


@pytest.mark.parametrize("path", MAPS, ids=MAP_IDS)
def test_round_trip_every_map(path):
    road = load_road(path)
    rng = np.random.default_rng(1)
    s = np.concatenate((rng.uniform(0, road.length_m, 3000), road.stations_m[::7]))
    L = rng.uniform(road.right_edge_offset_m - 1.0, road.left_edge_offset_m + 1.0, s.size)
    x, y = road.to_world(s, L)
    # global search (no hint)
    s1, L1 = road.to_road(x, y)
    assert np.max(np.abs(s1 - s)) < 1e-6 and np.max(np.abs(L1 - L)) < 1e-6
    # local search from a hint a few metres off
    s2, L2 = road.to_road(x, y, s_hint=s + rng.uniform(-5, 5, s.size))
    assert np.max(np.abs(s2 - s)) < 1e-6 and np.max(np.abs(L2 - L)) < 1e-6
    # scalar path agrees with the vector path
    for i in range(0, s.size, 97):
        si, Li = road.to_road(float(x[i]), float(y[i]), s_hint=float(s[i]) + 2.0)
        assert isinstance(si, float) and isinstance(Li, float)
        assert abs(si - s[i]) < 1e-6 and abs(Li - L[i]) < 1e-6
        xs, ys = road.to_world(float(s[i]), float(L[i]))
        assert abs(xs - x[i]) < 1e-9 and abs(ys - y[i]) < 1e-9


@st.composite
def random_road(draw):
    n = draw(st.integers(1, 6))
    segs = []
    for _ in range(n):
        kind = draw(st.sampled_from(["straight", "arc", "clothoid"]))
        length = draw(st.floats(5.0, 120.0))
        if kind == "straight":
            segs.append({"type": kind, "length_m": length})
        elif kind == "arc":
            k = draw(st.floats(1 / 400, 1 / 30)) * draw(st.sampled_from([-1, 1]))
            segs.append({"type": kind, "length_m": length, "curvature_1pm": k})
        else:
            k = draw(st.floats(-1 / 30, 1 / 30))
            segs.append({"type": kind, "length_m": length, "curvature_end_1pm": k})
    return Road.from_segments(
        segs,
        start_heading_rad=draw(st.floats(-math.pi, math.pi)),
        start_x_m=draw(st.floats(-1e3, 1e3)),
    )


@settings(max_examples=40, deadline=None)
@given(road=random_road(), data=st.data())
def test_round_trip_random_roads(road, data):
    s = data.draw(st.floats(-3.0, road.length_m + 3.0))
    L = data.draw(st.floats(-8.0, 8.0))  # radius >= 30 m: well inside the validity range
    x, y = road.to_world(s, L)
    s1, L1 = road.to_road(x, y, s_hint=s + data.draw(st.floats(-4.0, 4.0)))
    assert abs(s1 - s) < 1e-6 and abs(L1 - L) < 1e-6


def test_march_around_bend_never_jumps():
    road = bend90()
    for L in (-5.0, -1.875, 0.0, 1.875, 5.0):
        s_true = np.arange(0.0, road.length_m, 0.05)
        x, y = road.to_world(s_true, np.full_like(s_true, L))
        s_prev, _ = road.to_road(float(x[0]), float(y[0]))
        out = []
        for xi, yi in zip(x, y, strict=True):
            s_prev, Li = road.to_road(float(xi), float(yi), s_hint=s_prev)
            out.append((s_prev, Li))
        out = np.array(out)
        assert np.all(np.diff(out[:, 0]) > 0), "station must increase monotonically"
        assert np.max(np.abs(np.diff(out[:, 0]) - 0.05)) < 1e-6
        assert np.max(np.abs(out[:, 0] - s_true)) < 1e-6
        assert np.max(np.abs(out[:, 1] - L)) < 1e-6


def test_hint_keeps_projection_on_its_leg_of_a_hairpin():
    # two parallel legs 16 m apart joined by a U-turn of radius 8 m
    road = Road.from_segments(
        [
            {"type": "straight", "length_m": 100.0},
            {"type": "arc", "angle_deg": 180.0, "radius_m": 8.0, "direction": "left"},
            {"type": "straight", "length_m": 100.0},
        ]
    )
    s_true, L_true = 50.0, 9.0  # 9 m left of leg 1: 7 m from leg 2's centreline
    x, y = road.to_world(s_true, L_true)
    s_glob, L_glob = road.to_road(x, y)
    assert s_glob > 125.0 and abs(L_glob - 7.0) < 1e-6  # globally nearest: the other leg
    s_loc, L_loc = road.to_road(x, y, s_hint=49.0)
    assert abs(s_loc - s_true) < 1e-9 and abs(L_loc - L_true) < 1e-9
    # a stale hint cannot make the answer leave its window
    s_w, _ = road.to_road(x, y, s_hint=10.0, window_m=20.0)
    assert 10.0 - 20.0 <= s_w <= 10.0 + 20.0 + 1e-9


def test_arc_heading_curvature_position_analytic():
    road = bend90()
    s = np.linspace(100.0, 100.0 + 25.0 * math.pi, 500)[:-1]
    phi = (s - 100.0) / 50.0
    x, y = road.centre(s)
    assert (
        np.max(np.hypot(x - (100.0 + 50.0 * np.sin(phi)), y - (50.0 - 50.0 * np.cos(phi)))) < 1e-9
    )
    assert np.max(np.abs(road.heading(s) - phi)) < 1e-12
    assert np.allclose(road.curvature(s), 1.0 / 50.0, rtol=0, atol=1e-15)
    nx, ny = road.normal(s)  # left normal points to the centre of the left turn
    assert np.allclose(nx, -np.sin(phi)) and np.allclose(ny, np.cos(phi))
    assert road.curvature(50.0) == 0.0 and road.curvature(200.0) == 0.0
    assert math.isclose(road.heading(road.length_m), math.pi / 2, abs_tol=1e-12)


def test_clothoid_matches_fresnel_integrals():
    rate = 1e-3  # 1/m², curvature 0 -> 0.12 1/m over 120 m
    road = Road.from_segments(
        [
            {
                "type": "clothoid",
                "length_m": 120.0,
                "curvature_start_1pm": 0.0,
                "curvature_end_1pm": 0.12,
            }
        ]
    )
    s = np.linspace(0.0, 120.0, 777)
    scale = math.sqrt(math.pi / rate)
    fs, fc = fresnel(s / scale)
    x, y = road.centre(s)
    assert np.max(np.hypot(x - scale * fc, y - scale * fs)) < 1e-8
    assert np.max(np.abs(road.heading(s) - 0.5 * rate * s**2)) < 1e-12
    assert np.max(np.abs(road.curvature(s) - rate * s)) < 1e-12


def test_clothoid_default_start_curvature_is_continuous():
    road = Road.from_segments(
        [
            {"type": "arc", "length_m": 30.0, "radius_m": 100.0, "direction": "right"},
            {"type": "clothoid", "length_m": 40.0, "curvature_end_1pm": 0.0},
        ]
    )
    assert math.isclose(road.curvature(30.0), -0.01, abs_tol=1e-15)
    assert math.isclose(road.curvature(50.0), -0.005, abs_tol=1e-15)


def test_cubic_matches_polynomial():
    road = load_road(MAPS[MAP_IDS.index("t1_cubic")])
    c0, c1, c2, c3 = road.segments[0].spec.coefficients
    xs = np.linspace(0.0, 300.0, 301)
    yp = c0 + c1 * xs + c2 * xs**2 + c3 * xs**3
    dp = c1 + 2 * c2 * xs + 3 * c3 * xs**2
    ddp = 2 * c2 + 6 * c3 * xs
    # project the exact polynomial points onto the road: they must lie on the centreline
    s, L = road.to_road(xs, yp, s_hint=xs * 1.0)
    assert np.max(np.abs(L)) < 1e-5  # measured 5e-6 m
    assert np.max(np.abs(road.heading(s) - np.arctan(dp))) < 1e-6
    # (the last point projects onto s = length + O(1e-9), on the straight extension: skip it)
    kappa = ddp / (1 + dp**2) ** 1.5
    assert np.max(np.abs(road.curvature(s[:-1]) - kappa[:-1])) < 1e-7
    # arc length of the whole segment
    from scipy.integrate import quad

    total = quad(lambda x: math.sqrt(1 + (c1 + 2 * c2 * x + 3 * c3 * x * x) ** 2), 0, 300)[0]
    assert abs(road.length_m - total) < 1e-6


def test_cubic_frame_joins_previous_segment():
    road = Road.from_segments(
        [
            {"type": "arc", "angle_deg": 30.0, "radius_m": 80.0, "direction": "left"},
            {
                "type": "cubic",
                "coefficients": [1.0, 0.2, 1e-3, 0.0],
                "x_start_m": 5.0,
                "x_end_m": 60.0,
            },
        ]
    )
    s_j = road.segments[1].s_start_m
    eps = 1e-7
    xa, ya = road.centre(s_j - eps)
    xb, yb = road.centre(s_j + eps)
    assert math.hypot(xb - xa, yb - ya) < 1e-6
    assert abs(road.heading(s_j - eps) - road.heading(s_j + eps)) < 1e-6
    # the polynomial is exact in its documented frame
    info = road.segments[1]
    xl = np.linspace(5.0, 60.0, 12)
    yl = 1.0 + 0.2 * xl + 1e-3 * xl**2
    c, sn = math.cos(info.frame_heading_rad), math.sin(info.frame_heading_rad)
    xw, yw = info.frame_x_m + c * xl - sn * yl, info.frame_y_m + sn * xl + c * yl
    _, L = road.to_road(xw, yw)
    assert np.max(np.abs(L)) < 1e-5


@pytest.mark.parametrize("path", MAPS, ids=MAP_IDS)
def test_centreline_continuous_and_arc_length_parametrised(path):
    road = load_road(path)
    nodes = road.stations_m[1:-1]
    for eps in (1e-7,):
        xa, ya = road.centre(nodes - eps)
        xb, yb = road.centre(nodes + eps)
        assert np.max(np.hypot(xb - xa, yb - ya)) < 3 * eps
    s = np.linspace(0.0, road.length_m, 20001)
    x, y = road.centre(s)
    chord = np.hypot(np.diff(x), np.diff(y))
    assert np.max(np.abs(chord - np.diff(s))) < 1e-6  # |dR/ds| = 1


def test_extensions_beyond_the_ends_are_straight():
    road = bend90()
    x, y = road.centre(-10.0)
    assert (x, y) == pytest.approx((-10.0, 0.0), abs=1e-12)
    xe, ye = road.centre(road.length_m)
    x2, y2 = road.centre(road.length_m + 7.0)
    assert (x2 - xe, y2 - ye) == pytest.approx((0.0, 7.0), abs=1e-9)
    assert road.curvature(-1.0) == 0.0 and road.curvature(road.length_m + 1.0) == 0.0
    s, L = road.to_road(-4.0, 1.0)
    assert (s, L) == pytest.approx((-4.0, 1.0), abs=1e-12)


def test_lanes_and_edges():
    road = bend90()
    assert road.lanes.count == 2 and road.lanes.width_m == 3.75
    assert road.lane_centre_offset_m(0) == pytest.approx(-1.875)
    assert road.lane_centre_offset_m(1) == pytest.approx(1.875)
    assert road.left_edge_offset_m == pytest.approx(3.75)
    assert road.right_edge_offset_m == pytest.approx(-3.75)
    assert road.lane_of_offset(-0.1) == 0 and road.lane_of_offset(0.0) == 1
    assert road.lane_of_offset(-10.0) == 0 and road.lane_of_offset(10.0) == 1
    assert list(road.lane_of_offset(np.array([-2.0, 2.0]))) == [0, 1]
    assert road.lanes.lane_left_edge_offset_m(0) == pytest.approx(0.0)
    with pytest.raises(ValueError):
        road.lane_centre_offset_m(2)
    three = Road.from_segments(
        [{"type": "straight", "length_m": 10}], lane_count=3, lane_width_m=3.5
    )
    assert three.lane_centre_offset_m(1) == pytest.approx(0.0)
    assert three.lane_centre_offset_m(0) == pytest.approx(-3.5)
    assert three.lane_of_offset(-3.0) == 0 and three.lane_of_offset(2.0) == 2


def test_speed_limit_and_friction_per_segment():
    road = load_road(MAPS[MAP_IDS.index("bend_low_mu")])
    assert road.friction(10.0) == 0.9 and road.friction(200.0) == 0.5
    assert road.friction(road.length_m - 1.0) == 0.9
    s = np.array([0.0, 149.9, 150.0, 300.0, 400.0])
    assert list(road.friction(s)) == [0.9, 0.9, 0.5, 0.5, 0.9]
    assert np.all(road.speed_limit_mps(s) == 25.0)
    loop = load_road(MAPS[MAP_IDS.index("clothoid_loop")])
    hairpin = next(seg for seg in loop.segments if seg.spec.angle_deg == 150.0)
    assert loop.speed_limit_mps(0.5 * (hairpin.s_start_m + hairpin.s_end_m)) == 16.0
    assert loop.speed_limit_mps(1.0) == 27.0


def test_bad_input_raises():
    road = bend90()
    with pytest.raises(ValueError, match="finite"):
        road.centre(float("nan"))
    with pytest.raises(ValueError, match="finite"):
        road.to_road(np.array([0.0, np.inf]), np.array([0.0, 0.0]))
    with pytest.raises(ValueError):
        road.to_road(0.0, 0.0, s_hint=0.0, window_m=0.0)


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "m.yaml"
    p.write_text(text)
    return p


HEAD = "name: m\nlanes: {count: 2, width_m: 3.75}\nspeed_limit_mps: 20\nfriction: 0.9\n"


@pytest.mark.parametrize(
    ("segments", "field"),
    [
        ("[{type: arc, length_m: 10, radius_m: 50}]", "segments[0].direction"),
        ("[{type: arc, radius_m: 50, direction: left}]", "segments[0].length_m"),
        ("[{type: straight, length_m: 10, radius_m: 5}]", "segments[0].radius_m"),
        ("[{type: straight, length_m: -1}]", "segments[0].length_m"),
        ("[{type: straight, length_m: 10}, {type: spiral, length_m: 3}]", "segments[1].type"),
        ("[{type: cubic, coefficients: [0, 0, 1], x_end_m: 5}]", "segments[0].coefficients"),
        ("[{type: cubic, coefficients: [0, 0, 0, 0], x_end_m: -5}]", "segments[0].x_end_m"),
        ("[{type: straight, length_m: 10, lenght_m: 3}]", "segments[0]"),
        ("[]", "segments"),
    ],
)
def test_map_errors_name_file_and_field(tmp_path, segments, field):
    p = _write(tmp_path, HEAD + f"segments: {segments}\n")
    with pytest.raises(ConfigError) as exc:
        load_road(p)
    assert str(p) in str(exc.value)
    assert exc.value.field_path == field


def test_start_pose_in_degrees(tmp_path):
    p = _write(
        tmp_path,
        HEAD
        + "start: {x_m: 5, y_m: -2, heading_deg: 90}\nsegments: [{type: straight, length_m: 10}]\n",
    )
    road = load_road(p)
    assert road.centre(10.0) == pytest.approx((5.0, 8.0), abs=1e-12)
    both = _write(
        tmp_path,
        HEAD
        + "start: {heading_deg: 90, heading_rad: 1}\nsegments: [{type: straight, length_m: 10}]\n",
    )
    with pytest.raises(ConfigError, match="heading_deg"):
        load_road(both)


def test_curvature_rate():
    road = load_road(MAPS[MAP_IDS.index("t5_curved")])
    assert road.curvature_rate(75.0) == pytest.approx(0.004 / 70.0, rel=1e-12)
    assert road.curvature_rate(200.0) == 0.0
    assert road.curvature_rate(np.array([20.0, 475.0]))[1] == pytest.approx(-0.004 / 70.0)
