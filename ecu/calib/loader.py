"""Validated YAML configuration: calibration, vehicle data, maps and scenarios.

Every YAML file of the project is loaded into frozen dataclasses through :func:`from_mapping`,
which checks required keys, unknown keys, types and numeric ranges, and raises
:class:`ConfigError` naming the file and the dotted field path (``chassis.mass_kg``) of the
first problem. Range limits live next to the field, in its metadata::

    @dataclass(frozen=True)
    class Chassis:
        mass_kg: float = field(metadata=rng(gt=0))

Supported field types: ``float``, ``int``, ``str``, ``bool``, ``Literal[...]``, nested
dataclasses, ``list[T]``/``tuple[T, ...]`` of those, ``dict[str, T]``, ``X | None`` and ``Any``
(kept as parsed). A key missing from the file is an error unless its field has a default; the
calibration schemas (ecu.calib.*_config) have none but a few documented ``None``: the YAML is
their only source.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file is unreadable or does not match its schema."""

    def __init__(self, message: str, *, source: str | Path | None = None, field_path: str = ""):
        self.source = str(source) if source is not None else None
        self.field_path = field_path
        where = ""
        if self.source:
            where += f"{self.source}: "
        if field_path:
            where += f"{field_path}: "
        super().__init__(where + message)


def rng(
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    doc: str = "",
) -> dict[str, Any]:
    """Field metadata giving a numeric range (applies to every element of a list field)."""
    return {"ge": ge, "gt": gt, "le": le, "lt": lt, "doc": doc}


def field_bounds(cls: type, name: str) -> dict[str, float | None]:
    """The numeric range (``gt``, ``ge``, ``le``, ``lt``) of field ``name`` of dataclass
    ``cls``: one place for a limit that a command-line option shares with a config key."""
    meta = next(f.metadata for f in dataclasses.fields(cls) if f.name == name)
    return {k: meta.get(k) for k in ("gt", "ge", "le", "lt")}


def load_yaml(path: str | Path) -> Any:
    """Read a YAML file, turning I/O and syntax problems into :class:`ConfigError`."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read file ({exc.strerror or exc})", source=p) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError(
            f"not UTF-8 (byte 0x{raw[exc.start]:02x} at offset {exc.start}, line {line})",
            source=p,
        ) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        loc = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"invalid YAML{loc}: {problem}", source=p) from None
    except RecursionError:  # PyYAML's composer recurses once per nesting level
        raise ConfigError("invalid YAML: nesting too deep", source=p) from None
    except ValueError as exc:  # a constructor's own check: 2020-02-30, a 5000-digit integer
        raise ConfigError(f"invalid YAML value: {exc}", source=p) from None


def load_dataclass(cls: type[T], path: str | Path, key: str | None = None) -> T:
    """Load ``path`` (optionally only its top-level ``key``) into dataclass ``cls``."""
    data = load_yaml(path)
    field_path = ""
    if key is not None:
        if not isinstance(data, dict) or key not in data:
            raise ConfigError(f"missing top-level section '{key}'", source=path)
        data = data[key]
        field_path = key
    try:
        return from_mapping(cls, data, field_path)
    except ConfigError as exc:
        raise ConfigError(_strip(exc), source=path, field_path=exc.field_path) from None


def _strip(exc: ConfigError) -> str:
    msg = str(exc)
    prefix = f"{exc.field_path}: " if exc.field_path else ""
    return msg[len(prefix) :] if prefix and msg.startswith(prefix) else msg


def _join(path: str, name: str | int) -> str:
    if isinstance(name, int):
        return f"{path}[{name}]"
    return f"{path}.{name}" if path else name


def from_mapping(cls: type[T], data: Any, path: str = "") -> T:
    """Build dataclass ``cls`` from parsed YAML ``data``, validating as described above."""
    if not isinstance(data, dict):
        raise ConfigError(
            f"expected a mapping for {cls.__name__}, got {_kind(data)}", field_path=path
        )
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(unknown)} (allowed: {', '.join(sorted(fields))})",
            field_path=path,
        )
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        fpath = _join(path, name)
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError("required key is missing", field_path=fpath)
            continue
        kwargs[name] = _convert(hints[name], data[name], fpath, f.metadata)
    obj = cls(**kwargs)
    check = getattr(obj, "validate", None)
    if callable(check):
        try:
            check()
        except ConfigError as exc:
            raise ConfigError(
                _strip(exc), field_path=_join(path, exc.field_path) if exc.field_path else path
            ) from None
        except ValueError as exc:
            raise ConfigError(str(exc), field_path=path) from None
    return obj


def _kind(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    return type(value).__name__


def _show(value: Any, limit: int = 80) -> str:
    """``repr`` of a bad value, shortened so that an error message stays readable."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def _convert(tp: Any, value: Any, path: str, meta: typing.Mapping[str, Any]) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        if len(non_none) == 1:  # ``X | None``: X's own error, with its own field path
            return _convert(non_none[0], value, path, meta)
        errors = []
        for a in non_none:
            try:
                return _convert(a, value, path, meta)
            except ConfigError as exc:
                errors.append(_strip(exc))
        raise ConfigError(" / ".join(errors), field_path=path)
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            raise ConfigError(
                f"must be one of {', '.join(map(repr, allowed))}, got {_show(value)}",
                field_path=path,
            )
        return value
    if origin in (list, tuple):
        args = get_args(tp)
        if not isinstance(value, list):
            raise ConfigError(f"expected a list, got {_kind(value)}", field_path=path)
        elem = args[0] if args else Any
        items = [_convert(elem, v, _join(path, i), meta) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        key_t, val_t = get_args(tp) or (str, Any)
        if not isinstance(value, dict):
            raise ConfigError(f"expected a mapping, got {_kind(value)}", field_path=path)
        return {str(k): _convert(val_t, v, _join(path, str(k)), meta) for k, v in value.items()}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return from_mapping(tp, value, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"expected true/false, got {_kind(value)}", field_path=path)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"expected an integer, got {_kind(value)}", field_path=path)
        try:
            _check_range(float(value), path, meta)
        except OverflowError:  # hundreds of digits
            raise ConfigError("integer too large for a float", field_path=path) from None
        if not -(2**63) <= value < 2**63:
            raise ConfigError(f"integer too large ({value.bit_length()} bits)", field_path=path)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"expected a number, got {_kind(value)}", field_path=path)
        try:
            v = float(value)
        except OverflowError:  # a YAML integer with hundreds of digits
            raise ConfigError(
                "must be finite, got a number too large for a float", field_path=path
            ) from None
        if not math.isfinite(v):
            raise ConfigError(f"must be finite, got {value!r}", field_path=path)
        _check_range(v, path, meta)
        return v
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"expected a string, got {_kind(value)}", field_path=path)
        return value
    raise TypeError(f"unsupported config field type {tp!r} at {path}")


def _check_range(v: float, path: str, meta: typing.Mapping[str, Any]) -> None:
    ge, gt, le, lt = (meta.get(k) for k in ("ge", "gt", "le", "lt"))
    if ge is not None and not v >= ge:
        raise ConfigError(f"must be >= {ge:g}, got {v:g}", field_path=path)
    if gt is not None and not v > gt:
        raise ConfigError(f"must be > {gt:g}, got {v:g}", field_path=path)
    if le is not None and not v <= le:
        raise ConfigError(f"must be <= {le:g}, got {v:g}", field_path=path)
    if lt is not None and not v < lt:
        raise ConfigError(f"must be < {lt:g}, got {v:g}", field_path=path)
