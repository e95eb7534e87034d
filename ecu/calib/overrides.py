"""Single calibration values by dotted path: ``ecu --set PATH=VALUE`` (repeatable).

The first part of PATH names the calibration file, the rest is the key path inside it:

- ``ecu.REST``: the ECU calibration itself (``ecu.yaml``, or the ``--config`` file), e.g.
  ``ecu.safe_stop.decel_mps2``;
- ``control.REST``: its control calibration (``control.yaml``), e.g. ``control.acc.time_headway_s``;
- ``planning.REST``: its planning calibration (``planning.yaml``, under the file's top-level
  ``planning`` key), e.g. ``planning.speed.lateral_accel_margin``.

VALUE is parsed as YAML (``1.8``, ``true``, ``ltv_mpc``, ``[0, 1]``). The values are applied to
the parsed YAML before the schema validates it, so an unknown path or a value out of its range
is the calibration loader's own one-line error, naming the file, the field and the ``--set``.
A scenario's ``ecu.calibration`` mapping (hil_tests/checks.py) is passed as ``--set`` options.

The ECU then runs from patched copies of the three files (:func:`materialise`, in a folder the
caller owns), so nothing downstream of the loaders knows about overrides.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from ecu.calib.loader import ConfigError, from_mapping, load_yaml

FILES = ("ecu", "control", "planning")
"""The first part of a path: which calibration file it sets."""
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def parse_set(text: str) -> tuple[str, Any]:
    """``PATH=VALUE`` -> (PATH, the YAML value); ``ValueError`` with one line if malformed."""
    path, sep, raw = text.partition("=")
    path = path.strip()
    if not sep or not path:
        raise ValueError(
            f"--set {text!r}: expected PATH=VALUE (e.g. control.acc.accel_min_mps2=-3.5)"
        )
    split_path(path)
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ValueError(f"--set {path}: the value {raw!r} is not YAML ({problem})") from None
    if value is None:
        raise ValueError(f"--set {path}: give a value (PATH=VALUE)")
    return path, value


def split_path(path: str) -> tuple[str, list[str]]:
    """``control.acc.time_headway_s`` -> ('control', ['acc', 'time_headway_s'])."""
    parts = path.split(".")
    if parts[0] not in FILES or len(parts) < 2:
        raise ValueError(
            f"--set {path}: a path starts with the file it sets, "
            f"{', '.join(f + '.' for f in FILES)} (e.g. control.acc.accel_min_mps2)"
        )
    if not all(_NAME.match(p) for p in parts[1:]):
        raise ValueError(f"--set {path}: the keys are names separated by dots")
    return parts[0], parts[1:]


def parse_sets(items: Iterable[str]) -> dict[str, Any]:
    """The ``--set`` options as {PATH: value} (a later one for the same path wins)."""
    out: dict[str, Any] = {}
    for text in items:
        path, value = parse_set(text)
        out[path] = value
    return out


def _patch(data: Any, keys: list[str], value: Any, path: str) -> Any:
    """A copy of ``data`` with ``value`` at ``keys`` (missing mappings created: the schema
    then names an unknown key)."""
    data = copy.deepcopy(data) if data is not None else {}
    if not isinstance(data, dict):
        raise ValueError(f"--set {path}: the file is not a mapping")
    node = data
    for i, k in enumerate(keys[:-1]):
        child = node.get(k)
        if child is None:
            child = node[k] = {}
        if not isinstance(child, dict):
            where = ".".join(keys[: i + 1])
            raise ValueError(f"--set {path}: {where} is {type(child).__name__}, not a mapping")
        node = child
    node[keys[-1]] = value
    return data


def _by_file(sets: Mapping[str, Any]) -> dict[str, list[tuple[str, list[str], Any]]]:
    out: dict[str, list[tuple[str, list[str], Any]]] = {f: [] for f in FILES}
    for path, value in sets.items():
        f, keys = split_path(path)
        out[f].append((path, keys, value))
    return out


def _patched(raw: Any, entries, top: str | None) -> Any:
    data = raw
    for path, keys, value in entries:
        data = _patch(data, [top, *keys] if top else keys, value, path)
    return data


def patched_documents(ecu_path: str | Path, sets: Mapping[str, Any]) -> dict[str, tuple[Path, Any]]:
    """{file: (its original path, its parsed YAML with the overrides applied)}, validated by
    the schemas: raises :class:`ConfigError` naming the original file, the field and the
    ``--set`` that set it (``ValueError`` for a malformed path)."""
    from ecu.calib.control_config import ControlConfig
    from ecu.calib.ecu_config import EcuConfig
    from ecu.calib.planning_config import PlanningConfig

    by_file = _by_file(sets)
    ecu_path = Path(ecu_path)
    out: dict[str, tuple[Path, Any]] = {}
    ecu_doc = _patched(load_yaml(ecu_path), by_file["ecu"], None)
    _validate(EcuConfig, ecu_doc, ecu_path, "", by_file["ecu"], "")
    out["ecu"] = (ecu_path, ecu_doc)
    for f, cls, top in (("control", ControlConfig, None), ("planning", PlanningConfig, "planning")):
        name = ecu_doc.get(f"{f}_config", f"{f}.yaml")
        path = (ecu_path.resolve().parent / str(name)).resolve()
        doc = _patched(load_yaml(path), by_file[f], top)
        if by_file[f]:  # the files without overrides are the ECU's own loaders' business
            _validate(cls, doc[top] if top else doc, path, top or "", by_file[f], f)
        out[f] = (path, doc)
    return out


def _validate(cls, data, path: Path, field_path: str, entries, prefix: str) -> None:
    try:
        from_mapping(cls, data, field_path)
    except ConfigError as exc:
        msg = str(exc)
        culprit = [p for p, keys, _ in entries if _related(exc.field_path, field_path, keys)]
        shown = culprit or [p for p, _, _ in entries]
        note = (
            f" (--set {', '.join(f'{p}={sets_value(entries, p)}' for p in shown)})" if shown else ""
        )
        raise ConfigError(msg + note, source=path) from None


def sets_value(entries, path: str) -> str:
    for p, _, v in entries:
        if p == path:
            return yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()
    return "?"


def _related(error_path: str, top: str, keys: list[str]) -> bool:
    """Whether an error at ``error_path`` concerns the override at ``keys`` (it names the
    key, one of its parents, or a field inside it)."""
    full = ".".join([top, *keys] if top else keys)
    return bool(error_path) and (error_path == full or full.startswith(error_path + ".")
                                 or error_path.startswith(full + "."))  # fmt: skip


def check_sets(ecu_path: str | Path, sets: Mapping[str, Any]) -> None:
    """Raise :class:`ConfigError` (one line) unless the overrides give valid calibrations."""
    if sets:
        try:
            patched_documents(ecu_path, sets)
        except ValueError as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(str(exc)) from None


def materialise(ecu_path: str | Path, sets: Mapping[str, Any], folder: Path) -> Path:
    """Write the three calibration files with the overrides applied into ``folder`` (the
    ECU calibration pointing at the other two there); returns the ECU calibration's path."""
    docs = patched_documents(ecu_path, sets)
    folder.mkdir(parents=True, exist_ok=True)
    ecu_doc = dict(docs["ecu"][1])
    for f in ("control", "planning"):
        target = folder / f"{f}.yaml"
        target.write_text(yaml.safe_dump(docs[f][1], sort_keys=False))
        ecu_doc[f"{f}_config"] = str(target)
    out = folder / "ecu.yaml"
    out.write_text(yaml.safe_dump(ecu_doc, sort_keys=False))
    return out
