"""Reading a configuration: YAML on disk, ``--set`` overrides, validation into ``Config``.

``load_config(path, overrides)`` reads YAML safely (no object construction), applies
``--set key=value`` overrides and builds a ``Config``; any problem raises ``ConfigError``
naming the dotted key. An override's value is read by the key's type in the schema: for a
string key (``str``, a choice among strings) it is the text after ``=`` verbatim, so
``--set 'domain.patrol.map=##X##'`` gives the map text (for ``str | None`` keys, ``null``
or ``~`` still mean None); for any other key it is parsed as YAML (numbers, booleans,
lists such as ``[a, b]``). YAML is read by ``safe_yaml.load``: its aliases may stand for at
most ``safe_yaml.MAX_YAML_NODES`` values (a "billion laughs" file or ``--set`` value is one
line, not a hang), and messages quote at most ~200 characters of an override.
"""

from __future__ import annotations

import copy
import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin

import yaml

from ..errors import ConfigError, escape_key
from .config import Config
from .safe_yaml import YAMLBombError, cut
from .safe_yaml import load as load_yaml
from .schema import build


def parse_override(item: str) -> tuple[list[str], Any]:
    """``"a.b=value"`` -> (["a", "b"], parsed value); the value is parsed as YAML."""
    if "=" not in item:
        raise ConfigError(f"--set {escape_key(cut(item))}: expected key=value")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {escape_key(cut(item))}: empty key")
    keys = key.split(".")
    tp = key_type(keys)
    kind = _string_kind(tp)
    if get_origin(_strip_optional(tp)) is Literal:
        raw = raw.strip()  # a choice: surrounding blanks are no part of it
    if kind == "str" or (kind == "optional str" and raw.strip() not in _NULLS):
        return keys, raw
    try:
        value = load_yaml(raw) if raw.strip() else ""
    except YAMLBombError as exc:
        raise ConfigError(f"--set {escape_key(cut(key))}: {exc.problem}") from None
    except yaml.YAMLError:
        value = raw
    return keys, value


_MISSING = object()
_NULLS = ("null", "Null", "NULL", "~")


def key_type(keys: list[str], cls: type = Config) -> Any:
    """The schema's type of the dotted key ``keys`` (``_MISSING`` if the schema has none)."""
    tp: Any = cls
    for k in keys:
        tp = _strip_optional(tp)
        if dataclasses.is_dataclass(tp):
            hints = typing.get_type_hints(tp)
            if k not in hints:
                return _MISSING
            tp = hints[k]
        elif get_origin(tp) is dict:
            tp = get_args(tp)[1]
        else:
            return _MISSING
    return tp


def _strip_optional(tp: Any) -> Any:
    if get_origin(tp) in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else tp
    return tp


def _string_kind(tp: Any) -> str | None:
    """"str" for a string key, "optional str" for ``str | None``, else None."""
    optional = get_origin(tp) in (Union, types.UnionType) and type(None) in get_args(tp)
    base = _strip_optional(tp)
    is_str = base is str or (get_origin(base) is Literal
                             and all(isinstance(c, str) for c in get_args(base)))
    if not is_str:
        return None
    return "optional str" if optional else "str"


def apply_overrides(data: dict, overrides: list[str] | tuple[str, ...]) -> dict:
    """A copy of ``data`` with each ``key=value`` override set (creating sections)."""
    data = copy.deepcopy(data)
    for item in overrides:
        keys, value = parse_override(item)
        node = data
        for i, k in enumerate(keys[:-1]):
            nxt = node.get(k)
            if nxt is None:
                nxt = node[k] = {}
            if not isinstance(nxt, dict):
                raise ConfigError(f"--set {escape_key(cut(item))}: "
                                  f"{escape_key(cut('.'.join(keys[: i + 1])))} is not a section")
            node = nxt
        node[keys[-1]] = value
    return data


def read_yaml(path: str | Path) -> dict:
    """Load a YAML mapping safely; one-line errors for missing files and bad YAML."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a config file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read config ({exc})") from None
    try:
        data = load_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{path}: invalid YAML{where}: {problem}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of sections")
    return data


def config_from_mapping(data: dict, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Validate a plain mapping (plus overrides) into a ``Config``."""
    return build(Config, apply_overrides(data, overrides))


def load_config(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Read, override and validate a config file. Raises ``ConfigError``."""
    data = read_yaml(path)  # its errors already name the file
    try:
        return config_from_mapping(data, overrides)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
