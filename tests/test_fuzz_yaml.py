"""Fuzzing of every YAML loader (issue #9, item 5): bad files give a clear ConfigError.

Each bundled valid file (vehicle, plant section, every map, the ECU, control and planning
calibrations, every scenario) is mutated: a key deleted, a value of the wrong type or an absurd
value (string, list, null, NaN, inf, negative, huge), an unknown key, the text truncated, bytes
replaced or inserted, non-UTF-8 bytes, YAML bombs within reason (deep nesting, aliases).
Property: the loader returns an object whose every float is finite, or raises
:class:`ecu.calib.loader.ConfigError` whose message starts with the file name and names the dotted
field path it is about; never another exception type.

``CAO_FUZZ_EXAMPLES`` (set by ``tools/fuzz.py``) raises the number of examples per property.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from ecu.calib import bundled
from ecu.calib.control_config import load_control_config
from ecu.calib.ecu_config import load_ecu_config
from ecu.calib.loader import ConfigError
from ecu.calib.planning_config import load_planning_config
from ecu.calib.road import Road, load_road
from ecu.calib.vehicle import load_vehicle
from hil_tests.checks import parse_sections
from plant_sim.plant_config import load_plant
from plant_sim.scenario import load_scenario
from tests.fuzz_support import fuzz_settings, scratch_dir

# --------------------------------------------------------------------------------------------
# the bundled files and their loaders
# --------------------------------------------------------------------------------------------
_SCRATCH = scratch_dir("cao_fuzz_yaml_")


def _scenario_text(path: Path) -> str:
    """A scenario with its map and vehicle paths made absolute, so a mutated copy written
    elsewhere still finds them (the relative-path rule has its own example test)."""
    data = yaml.safe_load(path.read_text())
    for key in ("map", "vehicle"):
        data[key] = str((path.parent / data[key]).resolve())
    return yaml.safe_dump(data, sort_keys=False)


@dataclasses.dataclass(frozen=True)
class Target:
    label: str
    loader: Callable[[Path], Any]
    text: str
    """The valid text the mutations start from."""

    @property
    def doc(self) -> Any:
        return yaml.safe_load(self.text)


def _targets() -> list[Target]:
    vehicle = bundled.default_vehicle_file()
    ecu_dir = bundled.data_dir() / "ecu"
    out = [
        Target("vehicle", load_vehicle, vehicle.read_text()),
        Target("plant", load_plant, vehicle.read_text()),
        Target("ecu", load_ecu_config, (ecu_dir / "ecu.yaml").read_text()),
        Target("control", load_control_config, (ecu_dir / "control.yaml").read_text()),
        Target("planning", load_planning_config, (ecu_dir / "planning.yaml").read_text()),
    ]
    for p in sorted((bundled.data_dir() / "maps").glob("*.yaml")):
        out.append(Target(f"map/{p.stem}", load_road, p.read_text()))
    for p in sorted(bundled.resource_dir("hil_tests", "scenarios").glob("*.yaml")):
        out.append(Target(f"scenario/{p.stem}", load_scenario, _scenario_text(p)))
    return out


TARGETS = _targets()
BY_LABEL = {t.label: t for t in TARGETS}
# the plant section is Any to the vehicle loader: its mutations matter to load_plant only
_SKIP_SUBTREE = {"vehicle": ("plant",)}
# sections kept as parsed mappings by load_scenario (validated elsewhere, or, for ``faults``,
# by a schema being written): mutations there are checked by the sections test
_UNVALIDATED = ("ecu", "checks", "faults")


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key/index path of a parsed YAML document (the root is ``()``)."""
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


def _mutable_paths(t: Target) -> list[tuple]:
    skip: tuple[str, ...] = _SKIP_SUBTREE.get(t.label, ())
    if t.label.startswith("scenario/"):
        skip = _UNVALIDATED
    return [p for p in _paths(t.doc) if not (p and p[0] in skip)]


PATHS = {t.label: _mutable_paths(t) for t in TARGETS}


def _dotted(path: tuple) -> str:
    s = ""
    for k in path:
        s += f"[{k}]" if isinstance(k, int) else (f".{k}" if s else str(k))
    return s


# --------------------------------------------------------------------------------------------
# the property
# --------------------------------------------------------------------------------------------
def _finite_everywhere(obj: Any, where: str = "") -> None:
    """Every float of a loaded configuration is finite (a NaN must never load silently)."""
    if isinstance(obj, float):
        assert math.isfinite(obj), f"{where} = {obj!r} loaded"
    elif isinstance(obj, Road):
        assert math.isfinite(obj.length_m) and obj.length_m > 0, obj.length_m
        _finite_everywhere(obj.spec, "road")
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            if f.name in _UNVALIDATED or f.name == "plant":
                continue  # kept as parsed; validated by their own loaders
            _finite_everywhere(getattr(obj, f.name), f"{where}.{f.name}")
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            _finite_everywhere(v, f"{where}[{i}]")
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _finite_everywhere(v, f"{where}.{k}")


def load_and_check(target: Target, data: bytes, name: str = "fuzz.yaml") -> ConfigError | None:
    """Write ``data`` and load it: a valid object, or a ConfigError naming the file and (when
    it is about one) the field. Any other exception propagates and fails the caller."""
    path = _SCRATCH / name
    path.write_bytes(data)
    try:
        obj = target.loader(path)
    except ConfigError as exc:
        msg = str(exc)
        assert exc.source == str(path), (exc.source, msg)
        assert msg.startswith(f"{path}: "), msg
        if exc.field_path:
            assert msg.startswith(f"{path}: {exc.field_path}: "), msg
        assert len(msg) < 2000, f"unreadably long message ({len(msg)} chars)"
        return exc
    objs = obj if isinstance(obj, tuple) else (obj,)
    for o in objs:
        _finite_everywhere(o)
    return None


# --------------------------------------------------------------------------------------------
# mutation strategies
# --------------------------------------------------------------------------------------------
_BAD_SCALARS: list[Any] = [
    None, "", "fast", "1.5", "nan", True, False, 0, -1, 1, -1e-9, 0.5, float("nan"),
    float("inf"), float("-inf"), 1e308, -1e308, 10**30, -(10**30), 10**400, 2**63,
    [], [1, 2], [None], [[[]]], {}, {"a": 1}, {"value": {"nested": [1]}},
]  # fmt: skip
BAD_VALUES = st.one_of(
    st.sampled_from(_BAD_SCALARS),
    st.floats(),
    st.integers(),
    st.text(max_size=8),
    st.lists(st.floats(allow_nan=True) | st.integers(), max_size=4),
)


def _set(doc: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return doc


def _delete(doc: Any, path: tuple) -> Any:
    if not path:
        return None
    node = doc
    for k in path[:-1]:
        node = node[k]
    del node[path[-1]]
    return doc


@st.composite
def structural_mutation(draw, target: Target) -> tuple[tuple, str, bytes]:
    """(path, kind, file bytes) of one tree-level mutation of ``target``'s valid file."""
    doc = copy.deepcopy(target.doc)
    path = draw(st.sampled_from(PATHS[target.label]))
    kind = draw(st.sampled_from(["delete", "wrong_value", "unknown_key", "wrong_value"]))
    if kind == "delete":
        doc = _delete(doc, path)
    elif kind == "unknown_key":
        node = doc
        for k in path:
            node = node[k]
        if isinstance(node, dict):
            node[draw(st.sampled_from(["colour", "mass_kgg", "x", "1", "null"]))] = 1
        else:
            kind = "wrong_value"
            doc = _set(doc, path, {"colour": 1})
    else:
        doc = _set(doc, path, draw(BAD_VALUES))
    return path, kind, yaml.safe_dump(doc, sort_keys=False, allow_unicode=True).encode()


@st.composite
def text_mutation(draw, target: Target) -> bytes:
    """The file's text truncated, with bytes replaced/inserted, or random bytes."""
    raw = target.text.encode()
    kind = draw(st.sampled_from(["truncate", "replace", "insert", "random"]))
    if kind == "random":
        return draw(st.binary(max_size=400))
    pos = draw(st.integers(0, len(raw)))
    if kind == "truncate":
        return raw[:pos]
    junk = draw(
        st.binary(min_size=1, max_size=6)
        | st.sampled_from([b"\xff", b"\x00", b"\t", b": ", b"- ", b"[", b"{", b"&a ", b"*a", b"!!"])
    )
    if kind == "replace":
        return raw[:pos] + junk + raw[pos + len(junk) :]
    return raw[:pos] + junk + raw[pos:]


def _field_named(exc: ConfigError) -> bool:
    """The error is about a field (dotted path), or about the whole file (syntax, root)."""
    msg = str(exc)
    whole_file = (
        "invalid YAML",  # syntax (with line and column), or a value YAML itself rejects
        "cannot read",
        "not UTF-8",
        "expected a mapping for",  # the root is not a mapping
        "missing top-level section",
        "unknown key(s)",  # at the root: names the keys
    )
    return bool(exc.field_path) or any(w in msg for w in whole_file)


# --------------------------------------------------------------------------------------------
# property tests
# --------------------------------------------------------------------------------------------
def test_every_bundled_file_loads():
    for t in TARGETS:
        assert load_and_check(t, t.text.encode()) is None, t.label


@pytest.mark.parametrize("label", sorted(BY_LABEL))
@fuzz_settings(25)
@given(data=st.data())
def test_structural_mutations_give_a_field_error_or_load(label, data):
    target = BY_LABEL[label]
    path, kind, blob = data.draw(structural_mutation(target))
    exc = load_and_check(target, blob)
    if exc is not None and path:
        assert _field_named(exc), (kind, _dotted(path), str(exc))


@pytest.mark.parametrize("label", sorted(BY_LABEL))
@fuzz_settings(15)
@given(data=st.data())
def test_text_mutations_give_a_config_error_or_load(label, data):
    target = BY_LABEL[label]
    exc = load_and_check(target, data.draw(text_mutation(target)))
    if exc is not None:
        assert _field_named(exc), str(exc)


@fuzz_settings(60)
@given(
    st.sampled_from([t for t in TARGETS if t.label.startswith("scenario/")]),
    st.sampled_from(["ecu", "checks"]),
    st.data(),
)
def test_scenario_ecu_and_checks_sections(target, section, data):
    """The sections the HIL runner validates (hil_tests.checks.parse_sections)."""
    doc = target.doc
    sub = {section: copy.deepcopy(doc.get(section) or {})}
    path = data.draw(st.sampled_from(_paths(sub)))
    if data.draw(st.booleans()) and path:
        sub = _delete(sub, path)
    else:
        sub = _set(sub, path, data.draw(BAD_VALUES))
    if not isinstance(sub, dict):
        return
    ecu, checks = doc.get("ecu"), doc.get("checks")
    if section == "ecu":
        ecu = sub.get("ecu")
    else:
        checks = sub.get("checks")
    try:
        parse_sections(ecu, checks)
    except ConfigError as exc:
        assert exc.field_path.split(".")[0].split("[")[0] == section, str(exc)
        assert str(exc).startswith(f"{exc.field_path}: "), str(exc)


# --------------------------------------------------------------------------------------------
# YAML bombs within reason, encodings, and targeted messages
# --------------------------------------------------------------------------------------------
def _alias_bomb(levels: int, width: int) -> str:
    lines = ["a0: &a0 [1.0, 1.0]"]
    for i in range(1, levels):
        refs = ", ".join([f"*a{i - 1}"] * width)
        lines.append(f"a{i}: &a{i} [{refs}]")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("label", ["vehicle", "plant", "map/t4_straight", "scenario/cut_in"])
@pytest.mark.parametrize(
    "text",
    [
        "name: " + "[" * 5000 + "]" * 5000,
        "name: " + "{a: " * 3000 + "1" + "}" * 3000,
        "- " * 3000 + "x",
        _alias_bomb(9, 9) + "name: *a8\n",  # 9**9 leaves if expanded
    ],
    ids=["deep_list", "deep_map", "deep_block_list", "billion_laughs"],
)
def test_yaml_bombs_give_a_config_error(label, text):
    exc = load_and_check(BY_LABEL[label], text.encode())
    assert exc is not None


def test_alias_bomb_in_a_list_field_fails_fast():
    """An alias bomb (9**9 leaves if expanded) where a list of numbers is expected is rejected
    at its first element; its anchors sit in the free-form ``plant`` section."""
    doc = {"plant": "__ANCHORS__", **BY_LABEL["vehicle"].doc}  # anchors before their use
    doc["plant"] = "__ANCHORS__"
    doc["powertrain"]["gear_ratios"] = "__BOMB__"
    anchors = "\n".join("  " + line for line in _alias_bomb(9, 9).splitlines())
    text = (
        yaml.safe_dump(doc, sort_keys=False)
        .replace("plant: __ANCHORS__", "plant:\n" + anchors)
        .replace("gear_ratios: __BOMB__", "gear_ratios: *a8")
    )
    exc = load_and_check(BY_LABEL["vehicle"], text.encode())
    assert exc is not None
    assert "powertrain.gear_ratios[0]: expected a number, got list" in str(exc), str(exc)


def _msg(label: str, mutate: Callable[[Any], Any] | None = None, text: str | None = None) -> str:
    t = BY_LABEL[label]
    if text is None:
        doc = copy.deepcopy(t.doc)
        doc = mutate(doc) if mutate else doc
        text = yaml.safe_dump(doc, sort_keys=False)
    exc = load_and_check(t, text.encode())
    assert exc is not None
    return str(exc).removeprefix(f"{_SCRATCH / 'fuzz.yaml'}: ")


def _put(path: tuple, value: Any) -> Callable[[Any], Any]:
    return lambda d: _set(d, path, value)


def _drop(path: tuple) -> Callable[[Any], Any]:
    return lambda d: _delete(d, path)


@pytest.mark.parametrize(
    ("label", "mutate", "expected"),
    [
        ("vehicle", _drop(("chassis", "mass_kg")), "chassis.mass_kg: required key is missing"),
        ("vehicle", _put(("chassis", "mass_kg"), "heavy"),
         "chassis.mass_kg: expected a number, got str"),
        ("vehicle", _put(("chassis", "mass_kg"), float("nan")),
         "chassis.mass_kg: must be finite, got nan"),
        ("vehicle", _put(("chassis", "mass_kg"), -1800),
         "chassis.mass_kg: must be > 0, got -1800"),
        ("vehicle", _put(("chassis", "mass_kg"), 10**400),
         "chassis.mass_kg: must be finite, got a number too large for a float"),
        ("vehicle", _put(("powertrain", "gear_ratios", 1), None),
         "powertrain.gear_ratios[1]: expected a number, got nothing (null)"),
        ("plant", _put(("plant", "step_s"), 0.01), "plant.step_s: must be <= 0.002, got 0.01"),
        ("plant", _put(("plant", "abs"), []),
         "plant.abs: expected a mapping for AbsParams, got list"),
        ("ecu", _put(("loop", "cycle_time_s"), 0.2), "loop.cycle_time_s: must be <= 0.1, got 0.2"),
        ("ecu", _put(("loop", "compute_budget_s"), 0.05),
         "loop: compute_budget_s must not exceed cycle_time_s"),
        ("ecu", _put(("supervision", "messages", "IMU_Data"), "panic"),
         "supervision.messages.IMU_Data: must be one of 'degrade', 'soft_disable', "),
        ("control", _put(("prediction_horizon",), 10**30),
         "prediction_horizon: must be <= 500, got 1e+30"),
        ("control", _put(("controller",), "pid"),
         "controller: must be one of 'ltv_mpc', 'linear_mpc_2dof', "),
        ("planning", _put(("planning", "path", "n_intervals"), 2.5),
         "planning.path.n_intervals: expected an integer, got float"),
        ("planning", lambda d: {"path": d["planning"]["path"]},
         "missing top-level section 'planning'"),
        ("map/t4_straight", _put(("segments", 0, "type"), "spiral"),
         "segments[0].type: must be one of 'straight', 'arc', 'clothoid', 'cubic', got 'spiral'"),
        ("map/t4_straight", _put(("segments", 1, "length_m"), 1e12),
         "segments[1].length_m: must be <= 100000, got 1e+12"),
        ("map/t4_straight", _put(("segments",), []),
         "segments: a road needs at least one segment"),
        ("map/t1_cubic", _put(("segments", 0, "coefficients"), [0, 0, 1e200, 0]),
         "segments[0]: the cubic's slope or curvature is not finite over x_start_m..x_end_m"),
        ("map/t3_bend90", _put(("lanes", "count"), 0), "lanes.count: must be >= 1, got 0"),
        ("scenario/t4_overtake_straight", _put(("host", "speed_mps"), "fast"),
         "host.speed_mps: expected a number, got str"),
        ("scenario/t4_overtake_straight", _put(("traffic", 0, "lane"), None),
         "traffic[0].lane: give exactly one of lane, offset_m"),
        ("scenario/t4_overtake_straight", _put(("map",), "/nonexistent/x.yaml"),
         "map: file not found: /nonexistent/x.yaml"),
    ],
)  # fmt: skip
def test_targeted_messages(label, mutate, expected):
    assert _msg(label, mutate).startswith(expected), _msg(label, mutate)


@pytest.mark.parametrize("label", ["vehicle", "control", "map/t2_straight", "scenario/cut_in"])
def test_whole_file_problems(label):
    t = BY_LABEL[label]
    assert _msg(label, text="").startswith("expected a mapping for ")
    assert _msg(label, text="- 1\n- 2\n").startswith("expected a mapping for ")
    assert _msg(label, text="a: [1, 2\n").startswith("invalid YAML at line 2, column 1")
    assert _msg(label, text=t.text + "\x07").startswith("invalid YAML: unacceptable character")
    assert _msg(label, text="a: 2020-02-30\n").startswith("invalid YAML value: day is out of")
    assert _msg(label, text="a: " + "1" * 5000).startswith("invalid YAML value: Exceeds the")
    bad = load_and_check(t, t.text.encode() + b"\n# caf\xe9\n")
    assert bad is not None and "not UTF-8 (byte 0xe9 at offset" in str(bad), str(bad)
    assert _msg(label, text="x: !!python/object:os.system {}\n").startswith("invalid YAML")


def test_missing_and_unreadable_files():
    with pytest.raises(ConfigError, match=r"nope\.yaml: cannot read file"):
        load_vehicle(_SCRATCH / "nope.yaml")
    with pytest.raises(ConfigError, match=r": cannot read file"):
        load_road(_SCRATCH)  # a directory


def test_scenario_path_too_long_for_the_file_system():
    msg = _msg("scenario/t4_overtake_straight", _put(("map",), "a" * 5000))
    assert re.fullmatch(r"map: file not found: /\S{1,200}\.\.\. \(File name too long\)", msg), msg


def test_scenario_paths_are_relative_to_the_scenario_file(tmp_path):
    src = bundled.resource_dir("hil_tests", "scenarios") / "t4_overtake_straight.yaml"
    (tmp_path / "s.yaml").write_text(src.read_text())
    with pytest.raises(ConfigError) as info:
        load_scenario(tmp_path / "s.yaml")
    assert info.value.field_path == "map"
    assert str(info.value).startswith(f"{tmp_path / 's.yaml'}: map: file not found: ")


@pytest.mark.parametrize(
    ("ecu", "checks", "expected"),
    [
        ({"controller": "pid"}, {}, "ecu.controller: must be one of"),
        ({"desired_speed_mps": "fast"}, {}, "ecu.desired_speed_mps: expected a number, got str"),
        ({}, {"max_speed_mps": {"max": "x"}}, "checks.limits.max_speed_mps.max: expected a number"),
        ({}, {"max_speed_mps": 25}, "checks.limits.max_speed_mps: expected a mapping for Bound"),
        ({}, {"warp_speed": {"max": 1}}, "checks: unknown key(s) warp_speed"),
        ({}, {"tactical_sequence": ["FLY"]}, "checks.tactical_sequence: unknown tactical state"),
        ({}, {"limits": {"max_speed_mps": {}}}, "checks.limits.max_speed_mps: give min, max"),
        ({}, {"limits": {"warp": {"max": 1}}}, "checks.limits: unknown KPI(s) warp"),
        ({}, {"limits": []}, "checks.limits: expected a mapping, got list"),
        ({}, {"limits": [1]}, "checks.limits: expected a mapping, got list"),
        ({}, ["max_speed_mps"], "checks: expected a mapping"),
    ],
)  # fmt: skip
def test_sections_messages(ecu, checks, expected):
    with pytest.raises(ConfigError) as info:
        parse_sections(ecu, checks)
    assert str(info.value).startswith(expected), str(info.value)
