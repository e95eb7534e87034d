"""Scenario sweeps: one base scenario, parameters mapped onto its fields, hundreds of cases.

A sweep file (``hil_tests/sweeps/*.yaml``, schema in ``docs/sweep_schema.md``)::

    name: ccr_lead_brakes
    base: acc_lead_brakes_to_stop          # a bundled scenario name, or a path (from this file)
    parameters:
      grid:                                # cartesian product of the lists
        - {name: host_speed, path: [host.speed_mps, traffic[0].speed_mps], values: [14, 20]}
        - {name: decel, path: "traffic[0].speed_profile[0].accel_mps2", values: [2, 4, 6]}
      zip:                                 # lists of one length, stepped together
        - {name: gap, path: "traffic[0].gap_m", values: [20, 40]}
        - {name: headway, path: "checks.min_time_headway_s.min", values: [0.5, 0.8]}
      random: {n: 10, seed: 1, params: [{name: mu, path: friction_override, uniform: [0.3, 1]}]}
    set: {duration_s: 30, "ecu.calibration": {"control.acc.accel_min_mps2": -3.5}}
    checks: {...}                          # replaces the base's checks (optional)
    summary: {rows: host_speed, columns: decel, value: status}

The cases are the product of the grid, the zip steps and the random samples (each kind
optional). A parameter's ``path`` is a dotted path into the scenario (list indices in
brackets), or a list of them (one value set at each); ``map.PATH`` and ``vehicle.PATH`` go into
the scenario's map or vehicle file (the case gets its own copy); ``ecu.calibration.DOTTED``
sets one ECU calibration value (``ecu --set DOTTED=VALUE``); ``base`` picks the base scenario
itself (a sweep over scenarios: ``hil_tests/sweeps/bundled_lockstep.yaml``). A path that is
neither in the base scenario nor a field of its schema is an error, as is an index past the
end of a list.

Every case is materialised before anything runs into ``OUT/cases/CASE_ID/`` (``scenario.yaml``
with its own ``map.yaml`` and ``vehicle.yaml`` beside it, so the folder is self-contained) and
validated by the scenario loader (:func:`hil_tests.runner.validate_scenario`): a bad value is
the loader's one-line error, prefixed with the sweep file, the case and its parameter values.
The cases then run as ordinary lockstep ``hil run``s (:mod:`hil_tests.sweep_run`) and are
reported by :mod:`hil_tests.sweep_report`.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import random
import re
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

import yaml

from ecu.calib.bundled import resource_dir
from ecu.calib.loader import ConfigError, from_mapping, load_yaml, rng

SWEEP_DIR = resource_dir("hil_tests", "sweeps")
MAX_CASES = 100_000
"""The most cases one sweep file may expand to (a typo in a grid should not start 10^9 runs)."""
STATUSES = ("passed", "known_failure", "failed", "error", "timeout")
"""A case's outcome: every check passed; only the base's declared known failures failed; a
check failed that is not declared; the bench could not run or judge it (a crash, a process
that died, no log); it ran out of wall time."""


class SweepError(ValueError):
    """A sweep file or one of its cases is invalid (one line, naming the file)."""


# ---------------------------------------------------------------------------------------------
# Schema
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ListParam:
    """A parameter of a ``grid`` or a ``zip``: its values, set at every path."""

    name: str
    """Short name: a column of the results and an axis of the summary grids."""
    path: str | list[str]
    """Dotted path(s) into the scenario: ``host.speed_mps``, ``traffic[0].gap_m``,
    ``map.segments[1].radius_m``, ``ecu.calibration.control.acc.accel_min_mps2``, ``base``."""
    values: list[Any]
    """The values (YAML scalars, lists or mappings), in the order the cases take them."""
    also: dict[str, list[Any]] = field(default_factory=dict)
    """Further paths, each with a list as long as ``values``, stepped with it (the value that
    goes with value i is entry i): what follows from the parameter, such as a bound that
    scales with it (``checks.max_abs_ay_mps2.max`` with the friction)."""

    def validate(self) -> None:
        _check_name(self.name)
        if not self.values:
            raise ConfigError("give at least one value", field_path="values")
        _paths_of(self.path)
        for path, vals in self.also.items():
            _paths_of(path)
            if len(vals) != len(self.values):
                raise ConfigError(
                    f"{len(vals)} value(s), but values has {len(self.values)}",
                    field_path=f"also.{path}",
                )


@dataclass(frozen=True)
class RandomParam:
    """A parameter of a ``random`` section: drawn uniformly from a range or from choices."""

    name: str
    """Short name: a column of the results and an axis of the summary grids."""
    path: str | list[str]
    """Dotted path(s) into the scenario, as for a grid parameter."""
    uniform: list[float] | None = None
    """``[low, high]``: a float drawn uniformly in it."""
    choices: list[Any] | None = None
    """One of these, each equally likely."""
    decimals: int | None = field(default=None, metadata=rng(ge=0, le=12))
    """Round a ``uniform`` draw to this many decimals (readable case ids and tables)."""

    def validate(self) -> None:
        _check_name(self.name)
        _paths_of(self.path)
        if (self.uniform is None) == (self.choices is None):
            raise ConfigError("give exactly one of uniform, choices", field_path="uniform")
        if self.uniform is not None and (
            len(self.uniform) != 2 or not self.uniform[0] < self.uniform[1]
        ):
            raise ConfigError(
                f"expected [low, high] with low < high, got {self.uniform}", field_path="uniform"
            )
        if self.choices is not None and not self.choices:
            raise ConfigError("give at least one choice", field_path="choices")


@dataclass(frozen=True)
class RandomSection:
    """``n`` seeded random samples of the parameters (the same seed, the same cases)."""

    n: int = field(default=0, metadata=rng(ge=0, le=MAX_CASES))
    """The number of samples (0: no random section)."""
    params: list[RandomParam] = field(default_factory=list)
    """The parameters drawn, each independently, in every sample."""
    seed: int = 0
    """The random generator's seed (Python's ``random.Random``)."""

    def validate(self) -> None:
        if self.params and self.n < 1:
            raise ConfigError("give n >= 1 samples of the parameters", field_path="n")
        if self.n and not self.params:
            raise ConfigError("give at least one parameter", field_path="params")


@dataclass(frozen=True)
class Parameters:
    """The parameters; the cases are grid x zip x random (each kind optional)."""

    grid: list[ListParam] = field(default_factory=list)
    """Cartesian product: every combination of the lists' values."""
    zip: list[ListParam] = field(default_factory=list)
    """Stepped together: the lists must have one length (case i takes value i of each)."""
    random: RandomSection = field(default_factory=RandomSection)
    """Seeded random samples (``n`` of them)."""

    def validate(self) -> None:
        lengths = {len(p.values) for p in self.zip}
        if len(lengths) > 1:
            shown = ", ".join(f"{p.name}: {len(p.values)}" for p in self.zip)
            raise ConfigError(f"zipped lists differ in length ({shown})", field_path="zip")

    @property
    def all_names(self) -> list[str]:
        rnd = self.random.params if self.random.n else []
        return [p.name for p in (*self.grid, *self.zip, *rnd)]


@dataclass(frozen=True)
class SummarySpec:
    """The summary's grids: ``value`` over ``rows`` x ``columns`` (one grid per combination of
    the other parameters), as Euro NCAP lays out its test grids."""

    rows: str
    """A parameter name (the grid's rows)."""
    columns: str
    """Another parameter name (the grid's columns)."""
    value: str = "status"
    """``status`` or a KPI name (``min_gap_m``, ``impact_speed_mps``): the cell's content and
    the heat map's colour."""


DEFAULT_KPIS = (
    "min_gap_m", "min_ttc_s", "impact_speed_mps", "ax_min_mps2", "max_abs_ay_mps2",
    "lane_deviation_max_m", "plan_tracking_error_max_m", "cone_gates_hit",
)  # fmt: skip


@dataclass(frozen=True)
class SweepSpec:
    """A sweep file."""

    name: str
    """The sweep's name (reports, JUnit's test suite ``sweep.NAME``)."""
    base: str
    """The base scenario: a bundled name (``hil list``) or a YAML path relative to this file."""
    description: str = ""
    """One line for the summary."""
    parameters: Parameters = field(default_factory=Parameters)
    """What varies from case to case (none: one case, the base)."""
    set: dict[str, Any] = field(default_factory=dict)
    """Fixed values by dotted path, applied to every case before its parameters."""
    checks: dict[str, Any] | None = None
    """The cases' ``checks`` section (replaces the base's; absent: the base's own)."""
    summary: SummarySpec | None = None
    """The summary's grids and heat maps (absent: the table of cases only)."""
    kpis: list[str] = field(default_factory=lambda: list(DEFAULT_KPIS))
    """The KPIs shown in the summary table (results.csv/json hold every numeric KPI)."""
    timeout_s: float | None = field(default=None, metadata=rng(gt=0, le=1e6))
    """Wall-clock limit of one case (default: ``hil run``'s, 120 s + 20 x the duration)."""

    def validate(self) -> None:
        _check_name(self.name)
        names = self.parameters.all_names
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"parameter names must be unique: {', '.join(dup)}",
                              field_path="parameters")  # fmt: skip
        if self.summary is not None:
            for key in ("rows", "columns"):
                v = getattr(self.summary, key)
                if v not in names:
                    raise ConfigError(
                        f"{v!r} is not a parameter (parameters: {', '.join(names) or 'none'})",
                        field_path=f"summary.{key}",
                    )
            if self.summary.rows == self.summary.columns:
                raise ConfigError("rows and columns must differ", field_path="summary")
            if self.summary.value != "status":
                _check_kpis([self.summary.value], "summary.value")
        _check_kpis(self.kpis, "kpis")


def _check_kpis(names: list[str], where: str) -> None:
    from hil_tests.checks import KPI_NAMES

    bad = [k for k in names if k not in KPI_NAMES]
    if bad:
        raise ConfigError(f"unknown KPI(s) {', '.join(bad)} (known: {', '.join(KPI_NAMES)})",
                          field_path=where)  # fmt: skip


_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]{0,39}$")


def _check_name(name: str) -> None:
    if not _NAME.match(name):
        raise ConfigError(
            f"{name!r}: use letters, digits, '_', '.', '-' (at most 40, a letter first)",
            field_path="name",
        )


def _paths_of(path: str | list[str]) -> list[str]:
    paths = [path] if isinstance(path, str) else list(path)
    if not paths:
        raise ConfigError("give at least one path", field_path="path")
    for p in paths:
        try:
            parse_path(p)
        except ValueError as exc:
            raise ConfigError(str(exc), field_path="path") from None
    return paths


# ---------------------------------------------------------------------------------------------
# Dotted paths
# ---------------------------------------------------------------------------------------------

_SEGMENT = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")
CALIBRATION_PREFIX = ("ecu", "calibration")
"""``ecu.calibration.REST``: REST is one key of the scenario's calibration mapping (the ECU's
own dotted path, ``control.acc.accel_min_mps2``), not a path into the scenario."""

Key = str | int


def parse_path(path: str) -> list[Key]:
    """``traffic[0].speed_profile[1].accel_mps2`` -> ``['traffic', 0, 'speed_profile', 1,
    'accel_mps2']``; ``ecu.calibration.control.acc.accel_min_mps2`` -> ``['ecu', 'calibration',
    'control.acc.accel_min_mps2']``. Raises ``ValueError`` naming the path on bad syntax."""
    if not isinstance(path, str) or not path:
        raise ValueError(f"bad path {path!r}: expected a dotted path such as host.speed_mps")
    parts = path.split(".")
    if parts[:2] == list(CALIBRATION_PREFIX) and len(parts) > 2:
        rest = ".".join(parts[2:])
        if not all(_SEGMENT.fullmatch(p) and "[" not in p for p in parts[2:]):
            raise ValueError(f"bad path {path!r}: calibration keys are dotted names")
        return [*CALIBRATION_PREFIX, rest]
    out: list[Key] = []
    for part in parts:
        m = _SEGMENT.fullmatch(part)
        if m is None:
            raise ValueError(
                f"bad path {path!r}: {part!r} is not NAME or NAME[INDEX] (e.g. traffic[0].gap_m)"
            )
        out.append(m.group(1))
        out += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return out


def format_path(keys: list[Key]) -> str:
    """The inverse of :func:`parse_path`."""
    text = ""
    for k in keys:
        text += f"[{k}]" if isinstance(k, int) else (f".{k}" if text else k)
    return text


def _schema_child(tp: Any, key: Key) -> tuple[bool, Any]:
    """Whether schema type ``tp`` has child ``key``, and the child's type (Any: free form)."""
    if tp is Any or tp is None:
        return True, Any
    origin = get_origin(tp)
    if origin is Union or str(origin) == "<class 'types.UnionType'>":
        for a in get_args(tp):
            if a is type(None):
                continue
            ok, child = _schema_child(a, key)
            if ok:
                return True, child
        return False, None
    if origin in (list, tuple):
        return isinstance(key, int), (get_args(tp) or (Any,))[0]
    if origin is dict:
        return isinstance(key, str), (get_args(tp) or (str, Any))[-1]
    if is_dataclass(tp):
        if not isinstance(key, str):
            return False, None
        hints = get_type_hints(tp)
        names = {f.name for f in fields(tp) if f.init}
        if key not in names:
            return False, None
        return True, _SECTION_SCHEMAS.get((tp.__name__, key), hints[key])
    return False, None


def _section_schemas() -> dict[tuple[str, str], Any]:
    from hil_tests.checks import EcuSection

    return {("Scenario", "ecu"): EcuSection}


_SECTION_SCHEMAS: dict[tuple[str, str], Any] = {}


def set_path(doc: Any, keys: list[Key], value: Any, schema: Any, *, path: str) -> None:
    """Set ``value`` at ``keys`` in the parsed YAML ``doc`` (in place). A missing mapping key
    is created if ``schema`` (the document's dataclass) has that field (an optional field the
    base leaves out); otherwise, and for an index past a list's end, ``ValueError``."""
    if not _SECTION_SCHEMAS:
        _SECTION_SCHEMAS.update(_section_schemas())
    node, tp = doc, schema
    for i, key in enumerate(keys):
        last = i == len(keys) - 1
        where = format_path(keys[:i]) or "the scenario"
        ok, child_tp = _schema_child(tp, key)
        if isinstance(key, int):
            if not isinstance(node, list):
                raise ValueError(f"path {path!r}: {where} is not a list")
            if key >= len(node):
                raise ValueError(
                    f"path {path!r}: index {key} is past the end of {where} "
                    f"({len(node)} entr{'y' if len(node) == 1 else 'ies'})"
                )
        else:
            if not isinstance(node, dict):
                raise ValueError(f"path {path!r}: {where} is not a mapping")
            if key not in node:
                if not ok:
                    raise ValueError(
                        f"path {path!r}: {where} has no field {key!r}" + _known_fields(tp, node)
                    )
                if not last:
                    node[key] = [] if get_origin(_strip_optional(child_tp)) is list else {}
        if last:
            node[key] = copy.deepcopy(value)
            return
        node, tp = node[key], child_tp


def _strip_optional(tp: Any) -> Any:
    args = [a for a in get_args(tp) if a is not type(None)]
    return args[0] if get_origin(tp) in (Union,) and len(args) == 1 else tp


def _known_fields(tp: Any, node: dict) -> str:
    tp = _strip_optional(tp)
    if is_dataclass(tp):
        return f" (fields: {', '.join(f.name for f in fields(tp) if f.init)})"
    return f" (keys: {', '.join(map(str, node))})" if node else ""


# ---------------------------------------------------------------------------------------------
# Loading and expansion
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sweep:
    spec: SweepSpec
    path: Path

    @property
    def name(self) -> str:
        return self.spec.name


def load_sweep(path: str | Path) -> Sweep:
    """Load and validate a sweep file (schema only; :func:`expand` checks the cases)."""
    p = Path(path)
    if not p.exists() and (SWEEP_DIR / f"{path}.yaml").exists():
        p = SWEEP_DIR / f"{path}.yaml"
    data = load_yaml(p)
    try:
        spec = from_mapping(SweepSpec, data)
    except ConfigError as exc:
        raise SweepError(f"{p}: {exc}") from None
    return Sweep(spec, p)


@dataclass(frozen=True)
class Case:
    """One case: its parameter values and its materialised files (YAML texts)."""

    index: int
    case_id: str
    params: dict[str, Any]
    scenario_yaml: str
    files: dict[str, str]
    """Other files of the case folder by name (``map.yaml``, ``vehicle.yaml``)."""
    case_hash: str
    """sha256 of everything the case runs from (scenario, map, vehicle texts, timeout)."""
    timeout_s: float | None = None
    base: str = ""

    def write(self, case_dir: Path) -> Path:
        """Write the case's files into ``case_dir``; returns the scenario file."""
        case_dir.mkdir(parents=True, exist_ok=True)
        for name, text in self.files.items():
            _write_if_changed(case_dir / name, text)
        scenario = case_dir / "scenario.yaml"
        _write_if_changed(scenario, self.scenario_yaml)
        return scenario

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index, "case_id": self.case_id, "params": self.params,
            "scenario_yaml": self.scenario_yaml, "files": self.files,
            "case_hash": self.case_hash, "timeout_s": self.timeout_s, "base": self.base,
        }  # fmt: skip


def _write_if_changed(path: Path, text: str) -> None:
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def case_points(params: Parameters) -> list[tuple[dict[str, Any], dict[str, int]]]:
    """Every case's parameter values and, for the grid and zip parameters, the index of each
    value in its list; in order: grid (last list fastest) x zip x random."""
    grid = [[(p.name, v, i) for i, v in enumerate(p.values)] for p in params.grid]
    combos: list[list[tuple[str, Any, int]]] = [list(c) for c in itertools.product(*grid)]
    if params.zip:
        steps = [
            [(p.name, p.values[i], i) for p in params.zip] for i in range(len(params.zip[0].values))
        ]
        combos = [a + b for a in combos for b in steps]
    if params.random.n:
        r = random.Random(params.random.seed)
        samples = []
        for _ in range(params.random.n):
            s = []
            for p in params.random.params:
                if p.uniform is not None:
                    v = r.uniform(p.uniform[0], p.uniform[1])
                    s.append((p.name, round(v, p.decimals) if p.decimals is not None else v, -1))
                else:
                    k = r.randrange(len(p.choices))
                    s.append((p.name, copy.deepcopy(p.choices[k]), k))
            samples.append(s)
        combos = [a + b for a in combos for b in samples]
    return [({n: v for n, v, _ in c}, {n: i for n, _, i in c}) for c in combos]


def param_values(params: Parameters) -> list[dict[str, Any]]:
    """Every case's parameter values, in order: grid (last list fastest) x zip x random."""
    return [v for v, _ in case_points(params)]


def count_cases(params: Parameters) -> int:
    n = 1
    for p in params.grid:
        n *= len(p.values)
    if params.zip:
        n *= len(params.zip[0].values)
    if params.random.n:
        n *= params.random.n
    return n


def _slug_value(v: Any) -> str:
    if isinstance(v, float):
        text = f"{v:g}"
    elif isinstance(v, str):
        text = Path(v).stem if v.endswith((".yaml", ".yml")) else v
    else:
        text = json.dumps(v, sort_keys=True, separators=(",", ":"))
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", text).strip("_")[:24] or "x"


def case_id_of(values: dict[str, Any]) -> str:
    """A case's folder name: ``NAME=VALUE__NAME=VALUE-HASH8`` (HASH8: of the parameter
    values, so that two cases whose slugs collide still differ). Stable: the same values give
    the same id whatever else the sweep file holds, so a grown grid resumes its old cases."""
    canon = json.dumps(values, sort_keys=True, separators=(",", ":"), default=str)
    digest = hashlib.sha256(canon.encode()).hexdigest()[:8]
    slug = "__".join(f"{k}={_slug_value(v)}" for k, v in values.items())[:80]
    return f"{slug}-{digest}" if slug else f"base-{digest}"


def _scenario_schema() -> Any:
    from plant_sim.scenario import Scenario

    return Scenario


def _file_schema(kind: str) -> Any:
    if kind == "map":
        from ecu.calib.road import MapSpec

        return MapSpec
    from ecu.calib.vehicle import VehicleCalibration

    return VehicleCalibration


def _base_path(sweep: Sweep, base: Any) -> Path:
    from hil_tests.runner import SCENARIO_DIR

    if not isinstance(base, str) or not base:
        raise ValueError(f"base must be a scenario name or file, got {base!r}")
    p = Path(base)
    if not p.is_absolute():
        rel = sweep.path.parent / p
        if rel.exists():
            return rel.resolve()
    if p.is_absolute() and p.exists():
        return p
    cand = SCENARIO_DIR / f"{base}.yaml"
    if cand.exists():
        return cand.resolve()
    raise ValueError(f"no scenario {base!r} (neither a file next to the sweep nor bundled)")


def materialise(
    sweep: Sweep, index: int, values: dict[str, Any], positions: dict[str, int] | None = None
) -> Case:
    """The case with these parameter values: the base scenario's YAML with ``set``, the
    parameters and ``checks`` applied, its map and vehicle copied beside it. Raises
    :class:`SweepError` naming the sweep file, the case and the parameter on a bad path."""
    spec = sweep.spec
    case_id = case_id_of(values)
    where = f"{sweep.path}: case {case_id}"
    by_path = _assignments(spec, values, positions)
    base_value = next((v for _, k, v in by_path if k == ["base"]), spec.base)
    try:
        base = _base_path(sweep, base_value)
    except ValueError as exc:
        raise SweepError(f"{where}: {exc}") from None
    doc = load_yaml(base)
    if not isinstance(doc, dict):
        raise SweepError(f"{where}: base {base}: not a mapping")
    # the map and vehicle: their own documents (patched by map.* / vehicle.* paths)
    try:
        files = {
            kind: load_yaml((base.parent / str(doc.get(kind, ""))).resolve()) for kind in
            ("map", "vehicle")
        }  # fmt: skip
    except ConfigError as exc:
        raise SweepError(f"{where}: base {base}: {exc}") from None
    if spec.checks is not None:
        doc["checks"] = copy.deepcopy(spec.checks)
    for who, keys, value in by_path:
        if keys == ["base"]:
            continue
        path = format_path(keys)
        try:
            if keys[0] in ("map", "vehicle") and len(keys) > 1:
                set_path(files[keys[0]], keys[1:], value, _file_schema(str(keys[0])), path=path)
            else:
                set_path(doc, keys, value, _scenario_schema(), path=path)
        except ValueError as exc:
            raise SweepError(f"{where}: {who}: {exc}") from None
    ecu = doc.get("ecu")
    if isinstance(ecu, dict) and isinstance(ecu.get("config"), str):
        ecu["config"] = str((base.parent / ecu["config"]).resolve())
    doc["map"], doc["vehicle"] = "map.yaml", "vehicle.yaml"
    texts = {f"{k}.yaml": _dump(v) for k, v in files.items()}
    header = (
        f"# case {case_id} of sweep {spec.name} ({sweep.path.name}); base {base.name}\n"
        f"# parameters: {json.dumps(values, default=str)}\n"
    )
    scenario_yaml = header + _dump(doc)
    h = hashlib.sha256()
    for name in sorted(texts):
        h.update(name.encode() + b"\0" + texts[name].encode() + b"\0")
    h.update(_dump(doc).encode())
    h.update(repr(spec.timeout_s).encode())
    return Case(index, case_id, values, scenario_yaml, texts, h.hexdigest(), spec.timeout_s,
                base.stem)  # fmt: skip


def _assignments(
    spec: SweepSpec, values: dict[str, Any], positions: dict[str, int] | None = None
) -> list[tuple[str, list[Key], Any]]:
    """(who, keys, value) in the order they apply: ``set`` first, then the parameters (and
    their ``also`` paths, which need the value's position in its list)."""
    out: list[tuple[str, list[Key], Any]] = []
    for path, value in spec.set.items():
        out.append((f"set.{path}", parse_path(path), value))
    rnd = spec.parameters.random.params if spec.parameters.random.n else []
    for p in (*spec.parameters.grid, *spec.parameters.zip, *rnd):
        for path in _paths_of(p.path):
            out.append((f"parameter {p.name} ({path})", parse_path(path), values[p.name]))
        for path, vals in getattr(p, "also", {}).items():
            i = (positions or {}).get(p.name)
            if i is None:
                i = p.values.index(values[p.name])
            out.append((f"parameter {p.name} (also {path})", parse_path(path), vals[i]))
    return out


def _dump(doc: Any) -> str:
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)


def expand(sweep: Sweep, out_dir: Path | None = None, *, check: bool = True) -> list[Case]:
    """Every case of the sweep, materialised and (``check``) validated by the scenario loader
    and the runner's checks (in a folder of ``out_dir``, or a temporary one): raises
    :class:`SweepError` on the first bad case, before anything runs."""
    import tempfile

    n = count_cases(sweep.spec.parameters)
    if n > MAX_CASES:
        raise SweepError(f"{sweep.path}: parameters: {n} cases, more than {MAX_CASES}")
    points = case_points(sweep.spec.parameters)
    cases = [materialise(sweep, i, v, pos) for i, (v, pos) in enumerate(points)]
    ids = [c.case_id for c in cases]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise SweepError(f"{sweep.path}: parameters: cases repeat ({', '.join(dup[:3])})")
    if check:
        with tempfile.TemporaryDirectory(prefix="sweep-check-") as tmp:
            for c in cases:
                validate_case(sweep, c, Path(tmp) / c.case_id)
    return cases


def validate_case(sweep: Sweep, case: Case, case_dir: Path) -> None:
    """The case's scenario as ``hil run`` checks it (schema, map, vehicle, ecu, checks) and
    in lockstep (a sweep's cases run in parallel: a realtime case would judge the machine)."""
    from hil_tests.runner import run_mode, validate_scenario

    scenario = case.write(case_dir)
    shown = ", ".join(f"{k}={v}" for k, v in case.params.items())
    where = f"{sweep.path}: case {case.case_id}" + (f" ({shown})" if shown else "")
    try:
        sc = validate_scenario(scenario)
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        msg = str(exc).replace(f"{scenario}: ", "").replace(str(case_dir) + "/", "")
        raise SweepError(f"{where}: {msg}") from None
    if run_mode(sc, None, quiet=True) != "lockstep":
        raise SweepError(
            f"{where}: its faults run in realtime; a sweep runs lockstep cases only "
            "(parallel realtime runs would judge the machine, not the ECU)"
        )


__all__ = [
    "Case",
    "ListParam",
    "Parameters",
    "RandomParam",
    "RandomSection",
    "STATUSES",
    "SummarySpec",
    "Sweep",
    "SweepError",
    "SweepSpec",
    "case_id_of",
    "case_points",
    "count_cases",
    "expand",
    "format_path",
    "load_sweep",
    "materialise",
    "param_values",
    "parse_path",
    "set_path",
    "validate_case",
]
