"""Validated YAML loading: clear errors that name the file and the field."""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Literal

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ecu.calib.loader import ConfigError, from_mapping, load_yaml, rng
from ecu.calib.vehicle import load_vehicle
from tests.conftest import REPO

VEHICLE = REPO / "ecu" / "calib" / "data" / "vehicles" / "e_class_sedan.yaml"


@dataclass(frozen=True)
class Inner:
    gain: float = field(metadata=rng(gt=0))
    mode: Literal["a", "b"] = "a"


@dataclass(frozen=True)
class Outer:
    name: str
    inner: Inner
    points: list[float] = field(default_factory=list, metadata=rng(ge=0))
    count: int = field(default=1, metadata=rng(ge=1, le=10))


def test_valid_mapping_with_defaults():
    o = from_mapping(Outer, {"name": "x", "inner": {"gain": 2}})
    assert o == Outer("x", Inner(2.0, "a"), [], 1)


@pytest.mark.parametrize(
    ("data", "path", "words"),
    [
        ({"inner": {"gain": 1}}, "name", "required"),
        ({"name": "x", "inner": {"gain": -1}}, "inner.gain", "> 0"),
        ({"name": "x", "inner": {"gain": "fast"}}, "inner.gain", "number"),
        ({"name": "x", "inner": {"gain": 1, "mode": "c"}}, "inner.mode", "one of"),
        ({"name": "x", "inner": {"gain": 1}, "points": [1, -2]}, "points[1]", ">= 0"),
        ({"name": "x", "inner": {"gain": 1}, "count": 2.5}, "count", "integer"),
        ({"name": "x", "inner": {"gain": 1}, "colour": 1}, "", "unknown key(s) colour"),
        ({"name": "x", "inner": {"gain": float("nan")}}, "inner.gain", "finite"),
        ({"name": "x", "inner": {"gain": True}}, "inner.gain", "number"),
    ],
)
def test_errors_name_the_field(data, path, words):
    with pytest.raises(ConfigError) as info:
        from_mapping(Outer, data)
    assert info.value.field_path == path
    assert words in str(info.value)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_yaml(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\nb: 3\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: invalid YAML at line \d+"):
        load_yaml(bad)


def test_bundled_vehicle_loads_with_table_a1_values():
    v = load_vehicle(VEHICLE)
    assert v.chassis.mass_kg == 1800 and v.chassis.yaw_inertia_kgm2 == 3200
    assert (v.chassis.cog_to_front_axle_m, v.chassis.cog_to_rear_axle_m) == (1.40, 1.65)
    assert v.wheels.effective_radius_m == 0.36 and v.steering.ratio == 18
    assert (v.tyre_single_track.Bx, v.tyre_single_track.Cx) == (16.48, 1.217)
    assert (v.tyre_single_track.By, v.tyre_single_track.Cy) == (-11.27, 1.452)
    assert v.powertrain.differential_ratio == 4.1 and v.powertrain.driveline_efficiency == 0.95
    assert v.brakes.front_share == 0.5 and v.aero.downforce_front_share == 0.4
    assert v.powertrain.engine.idle_rpm == 750
    tab = v.powertrain.engine.map.table()
    rpm = v.powertrain.engine.map.rpm
    power_kw = [tab[-1][i] * r * 2 * 3.14159265 / 60 / 1000 for i, r in enumerate(rpm)]
    assert 145 <= max(power_kw) <= 155  # Table A2: 150 kW


def test_engine_map_must_rise_with_throttle(tmp_path):
    data = yaml.safe_load(VEHICLE.read_text())
    data["powertrain"]["engine"]["map"]["torque_nm"][3][4] = -100.0
    p = tmp_path / "v.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="powertrain.engine.map.torque_nm: torque must rise"):
        load_vehicle(p)


def _paths(d, prefix=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(d, list) and d and not isinstance(d[0], list):
        yield prefix
    else:
        yield prefix


BASE = yaml.safe_load(VEHICLE.read_text())
LEAVES = [p for p in _paths(BASE) if p and p[0] != "plant"]


@settings(max_examples=200, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.sampled_from(LEAVES),
    st.one_of(st.none(), st.text(max_size=5), st.floats(), st.integers(), st.lists(st.floats())),
)
def test_fuzzed_vehicle_file_gives_config_error_or_loads(tmp_path_factory, path, value):
    data = copy.deepcopy(BASE)
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    p = tmp_path_factory.mktemp("v") / "v.yaml"
    p.write_text(yaml.safe_dump(data))
    try:
        load_vehicle(p)
    except ConfigError as exc:
        assert str(p) in str(exc)
