"""Typed, self-validating configuration records built from YAML mappings.

A config section is a frozen dataclass. ``build(cls, mapping, path)`` checks every key
against the dataclass's fields (unknown keys are errors), coerces and checks types from
the annotations (``int``, ``float``, ``str``, ``bool``, ``Literal``, ``tuple[float, ...]``,
``dict[str, float]``, nested sections, ``X | None``) and the bounds in each field's
metadata (``min``, ``max``, ``min_exclusive``), and raises ``ConfigError`` naming the
dotted key, e.g. ``domain.slip: must be <= 1, got 1.5``.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from typing import Any, Literal, Union, get_args, get_origin

from ..errors import ConfigError, escape_key


def spec(default: Any = dataclasses.MISSING, *, help: str = "", **bounds: float) -> Any:
    """A dataclass field with a help text and optional bounds (min, max, min_exclusive)."""
    meta = {"help": help, **bounds}
    if isinstance(default, (dict, list)):
        value = default
        return dataclasses.field(default_factory=lambda: type(value)(value), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _type_name(tp: Any) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is str:
        return "a string"
    if tp is bool:
        return "true or false"
    return getattr(tp, "__name__", str(tp))


def _coerce(tp: Any, value: Any, path: str) -> Any:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        return _coerce_optional(tp, value, path)
    if origin is Literal:
        return _coerce_literal(tp, value, path)
    if origin is tuple:
        return _coerce_tuple(tp, value, path)
    if origin is dict:
        return _coerce_dict(tp, value, path)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, path)
    scalar = _SCALARS.get(tp)
    if scalar is None:
        raise TypeError(f"unsupported config type {tp!r} at {path}")  # a bug in the schema
    return scalar(value, path)


def _coerce_optional(tp: Any, value: Any, path: str) -> Any:
    if value is None:
        return None
    args = [a for a in get_args(tp) if a is not type(None)]
    return _coerce(args[0], value, path)


def _coerce_literal(tp: Any, value: Any, path: str) -> Any:
    choices = get_args(tp)
    if value not in choices:
        names = ", ".join(repr(c) for c in choices)
        raise ConfigError(f"{path}: must be one of {names}, got {value!r}")
    return value


def _coerce_tuple(tp: Any, value: Any, path: str) -> tuple:
    args = get_args(tp)
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{path}: must be a list, got {value!r}")
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(_coerce(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
    if len(value) != len(args):
        raise ConfigError(f"{path}: must have {len(args)} entries, got {len(value)}")
    return tuple(_coerce(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))


def _coerce_dict(tp: Any, value: Any, path: str) -> dict:
    key_t, val_t = get_args(tp)
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: must be a mapping, got {value!r}")
    return {
        _coerce(key_t, k, path): _coerce(val_t, v, f"{path}.{escape_key(k)}")
        for k, v in value.items()
    }


def _coerce_bool(value: Any, path: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{path}: must be true or false, got {value!r}")
    return value


def _coerce_int(value: Any, path: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{path}: must be an integer, got {value!r}")
    return value


def _coerce_float(value: Any, path: str) -> float:
    if isinstance(value, str) and _YAML11_FLOAT.fullmatch(value.strip()):
        value = float(value)  # YAML 1.1 reads 1e-3 (no dot) as a string; it is a number
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{path}: must be a number, got {value!r}")
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise ConfigError(f"{path}: must be finite, got {value!r}")
    return value


def _coerce_str(value: Any, path: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{path}: must be a string, got {value!r}")
    return value


_SCALARS = {bool: _coerce_bool, int: _coerce_int, float: _coerce_float, str: _coerce_str}


def _check_bounds(meta: typing.Mapping[str, Any], value: Any, path: str) -> None:
    if value is None or isinstance(value, (bool, str, dict)):
        return
    items = value if isinstance(value, tuple) else (value,)
    for v in items:
        if not isinstance(v, (int, float)):
            continue
        if "min" in meta and v < meta["min"]:
            raise ConfigError(f"{path}: must be >= {meta['min']}, got {v}")
        if "min_exclusive" in meta and v <= meta["min_exclusive"]:
            raise ConfigError(f"{path}: must be > {meta['min_exclusive']}, got {v}")
        if "max" in meta and v > meta["max"]:
            raise ConfigError(f"{path}: must be <= {meta['max']}, got {v}")


_YAML11_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def build(cls: type, mapping: Any, path: str = "") -> Any:
    """Build the frozen dataclass ``cls`` from ``mapping``, validating every key."""
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, dict):
        where = path or "config"
        raise ConfigError(f"{where}: must be a mapping of keys to values, got {mapping!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    _check_known_keys(mapping, fields, path)
    kwargs = {name: _field_value(f, hints[name], mapping, _join(path, name))
              for name, f in fields.items()}
    obj = cls(**kwargs)
    check = getattr(obj, "check", None)
    if check is not None:
        check(path)
    return obj


def _check_known_keys(mapping: dict, fields: dict, path: str) -> None:
    for key in mapping:
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(f"{_join(path, escape_key(key))}: unknown key (known keys: {known})")


def _field_value(f: dataclasses.Field, tp: Any, mapping: dict, key_path: str) -> Any:
    """The field's value: from ``mapping``, else its default, else a default section."""
    if f.name in mapping:
        value = _coerce(tp, mapping[f.name], key_path)
    elif f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    elif dataclasses.is_dataclass(tp):
        value = build(tp, {}, key_path)
    else:
        raise ConfigError(f"{key_path}: required key is missing")
    _check_bounds(f.metadata, value, key_path)
    return value


def to_mapping(obj: Any) -> Any:
    """The plain (YAML/JSON-ready) form of a config record."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, tuple):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_mapping(v) for k, v in obj.items()}
    return obj


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def field_help(cls: type) -> dict[str, str]:
    """Help texts of a section's fields, for documentation."""
    return {f.name: f.metadata.get("help", "") for f in dataclasses.fields(cls)}
