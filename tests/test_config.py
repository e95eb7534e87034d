"""Validated YAML loading: clear errors that name the file and the field."""

from __future__ import annotations

import copy
import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Literal

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ecu.calib import bundled
from ecu.calib.control_config import ControlConfig, load_control_config
from ecu.calib.ecu_config import EcuConfig, load_ecu_config
from ecu.calib.loader import ConfigError, from_mapping, load_yaml, rng
from ecu.calib.planning_config import PlanningConfig, load_planning_config
from ecu.calib.vehicle import load_vehicle

VEHICLE = bundled.default_vehicle_file()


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


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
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


# ---------------------------------------------------------------- one calibration source
OPTIONAL = {
    "EcuConfig.source_dir",  # set by the loader, not a key
    "LoopParams.sched_fifo_priority",  # None: the default scheduler
    "LoopParams.stall_trace_s",  # None: no stall traces
    "PathConfig.lane_change_weights",  # None: the lane-keeping weights
}
"""The only calibration fields with a code default, each with a documented None."""


def _schema_fields(cls: type, path: str = ""):
    """(dotted path, owner class, field) of every field of a schema, nested ones too."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        p = f"{path}.{f.name}" if path else f.name
        yield p, cls, f
        for t in (hints[f.name], *typing.get_args(hints[f.name])):
            if isinstance(t, type) and dataclasses.is_dataclass(t):
                yield from _schema_fields(t, p)


SCHEMAS = [EcuConfig, ControlConfig, PlanningConfig]


@pytest.mark.parametrize("schema", SCHEMAS, ids=lambda c: c.__name__)
def test_calibration_fields_have_no_code_default(schema):
    defaulted = sorted(
        f"{owner.__name__}.{f.name}"
        for _, owner, f in _schema_fields(schema)
        if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
    )
    assert set(defaulted) <= OPTIONAL, set(defaulted) - OPTIONAL
    for name in defaulted:  # the optional ones default to None (or '' for the loader's own)
        owner, _, attr = name.partition(".")
        f = next(f for _, o, f in _schema_fields(schema) if o.__name__ == owner and f.name == attr)
        assert f.default in (None, ""), name


def _leaves(node, prefix=()):
    if isinstance(node, dict) and node:
        for k, v in node.items():
            yield from _leaves(v, (*prefix, k))
    else:
        yield prefix


ECU_DIR = bundled.data_dir() / "ecu"
FILES = [
    ("ecu.yaml", load_ecu_config, None),
    ("control.yaml", load_control_config, None),
    ("planning.yaml", load_planning_config, "planning"),
]


@pytest.mark.parametrize(("name", "loader", "top"), FILES, ids=[f[0] for f in FILES])
def test_a_missing_key_is_one_line_naming_file_and_field(tmp_path, name, loader, top):
    """Every leaf of the shipped file is needed (no code default stands in for it) but the
    documented optional ones; deleting it is one line naming the file and the dotted field."""
    base = yaml.safe_load((ECU_DIR / name).read_text())
    optional = {"loop.sched_fifo_priority", "loop.stall_trace_s"}
    checked = 0
    for leaf in _leaves(base[top] if top else base):
        dotted = ".".join(map(str, leaf))
        if dotted in optional or dotted.startswith("supervision.messages.") or "osqp" in leaf:
            continue
        data = copy.deepcopy(base)
        node = data[top] if top else data
        for k in leaf[:-1]:
            node = node[k]
        del node[leaf[-1]]
        for other in ("control.yaml", "planning.yaml"):
            (tmp_path / other).write_text((ECU_DIR / other).read_text())
        p = tmp_path / name
        p.write_text(yaml.safe_dump(data))
        with pytest.raises(ConfigError) as info:
            loader(p)
        msg = str(info.value)
        field_path = f"{top}.{dotted}" if top else dotted
        assert msg == f"{p}: {field_path}: required key is missing", msg
        checked += 1
    assert checked > 30


def test_the_yaml_sets_every_solver_setting():
    """The OSQP settings keep code defaults in ecu.solvers: the YAML must not rely on them."""
    n_settings = len(dataclasses.fields(bundled.load_default_control_config().osqp))
    control = yaml.safe_load((ECU_DIR / "control.yaml").read_text())
    planning = yaml.safe_load((ECU_DIR / "planning.yaml").read_text())["planning"]
    for where, section in [
        ("control.osqp", control["osqp"]),
        ("control.acc.osqp", control["acc"]["osqp"]),
        ("planning.path.osqp", planning["path"]["osqp"]),
        ("planning.speed.osqp", planning["speed"]["osqp"]),
    ]:
        assert len(section) == n_settings, where


def test_the_shipped_values_the_product_runs():
    """Values whose old code defaults differed from the YAML (issue #20): the YAML wins."""
    ecu = bundled.load_default_ecu_config()
    planning = bundled.load_default_planning_config()
    assert ecu.tactical.prepare_headway_s == 2.6
    assert planning.path.edge_margin_m == 0.3
    assert planning.lane_change.max_distance_m == 100.0
    assert (ecu.objects.length_m, ecu.objects.width_m) == (4.8, 1.9)


def test_bundled_files_are_package_data():
    assert bundled.default_ecu_config_file() == bundled.data_dir() / "ecu" / "ecu.yaml"
    assert bundled.bundled_map("t4_straight").is_file()
    assert "t4_straight" in bundled.bundled_names("maps")
    assert bundled.default_vehicle_file().name == "e_class_sedan.yaml"
    with pytest.raises(FileNotFoundError, match="t4_straight"):
        bundled.bundled_map("nope")
    assert bundled.load_bundled_map("t4_straight").length_m > 0
    assert bundled.load_default_vehicle().chassis.length_m > 0


def test_source_dir_is_the_loaders_not_the_files(tmp_path):
    for other in ("control.yaml", "planning.yaml"):
        (tmp_path / other).write_text((ECU_DIR / other).read_text())
    p = tmp_path / "ecu.yaml"
    p.write_text((ECU_DIR / "ecu.yaml").read_text() + "source_dir: /elsewhere\n")
    with pytest.raises(ConfigError, match="source_dir: set by the loader"):
        load_ecu_config(p)
