"""A sweep's grid: the configs, the ``--set`` axes, the seeds, the methods, a fast subset.

A grid file (YAML; ``pipelines/*.yaml`` are examples) is a mapping:

    name: noise_sweep                # optional: the file's stem
    description: ILE against noise   # optional, shown in the report page
    configs:                         # one block per config (paths from the grid's folder)
      - config: ../configs/corridor.yaml
        set: {learn.observation: sound}
      - {config: ../configs/patrol.yaml, name: patrol, set: {learn.observation: fused}}
    set: {learn.bootstrap: 0, simulate.epochs: 400}   # every point's --set
    axes:                            # their product; the first axis varies slowest
      sound.noise_std: [0.001, 0.5, 1.0]              # a config key and its values
      model:                         # a named axis: each value sets several keys
        - {learn.observation: sound, sound.likelihood: params, label: sound-params}
    seeds: 10                        # simulation seeds 0..9, or a list [0, 3, 7]
    methods: [robust, mlt, oracle]
    fast: {seeds: 2, set: {simulate.epochs: 60}, axes: {sound.noise_std: [0.001, 1.0]}}
    point_name: "{block}-noise{sound.noise_std}-seed{seed}"   # optional file-name pattern

A config block takes ``set``, ``axes``, ``seeds``, ``methods`` and ``fast`` too. A point's
overrides apply in this order (a later one wins): the grid's ``set``, the block's, with
``--fast`` the grid's ``fast.set`` and the block's, then the axis values. Axes merge by
name in the same order (a later axis of the same name replaces the earlier in its place);
``seeds`` and ``methods`` are the last one given. A point is (block, one value per axis,
seed) and is learned with every method. Or a grid includes others, ``include: [a.yaml,
b.yaml]``: their points, each grid's results in a folder of its name, one report.

A grid stands for at most :data:`MAX_POINTS` points (its fast subset too, and the grids
an ``include:`` names together): the count, the product of each block's axis lengths and
seeds, is checked before any point is made, so ``seeds: 1000000000`` or ten axes of ten
values is one line, not a machine out of memory.

This module is pure: it validates a mapping read from YAML (``gridfile`` reads the files)
and expands it to points. Every problem is a ``GridError`` (one line naming the file and
the key, values in it cut short; the CLI exits 2).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from itertools import product
from typing import Any

from ..errors import UserError
from ..settings import METHODS
from ..settings.loader import _MISSING, key_type  # the schema's "no such key" marker
from ..settings.safe_yaml import cut, short

GRID_KEYS = ("name", "description", "configs", "set", "axes", "seeds", "methods", "fast",
             "point_name")
INCLUDE_KEYS = ("name", "description", "include")
LAYER_KEYS = ("set", "axes", "seeds", "methods")
BLOCK_KEYS = ("config", "name", *LAYER_KEYS, "fast")
RESERVED = {"simulate.seed": "the simulation seed is a point's seed (give seeds:)",
            "learn.methods": "a point's methods are the grid's methods:"}
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")
_UNSAFE = re.compile(r"[^A-Za-z0-9._=,+-]")
_FIELD = re.compile(r"\{([^{}]*)\}")

Override = tuple[str, Any]  # (dotted config key, value as YAML gave it: read-only)

MAX_POINTS = 100_000
"""The most points a grid may have (each is a simulation, an ingest and a learn per method):
a grid beyond it is refused, saying its count, before it is expanded."""


class GridError(UserError):
    """A problem with a grid file: one line naming the file and the key."""


def value_label(value: Any) -> str:
    """A value as a point's name shows it: strings as they are, numbers as Python writes
    them (``0.001``, ``1.0``, ``1e-05``), ``true``/``false``/``null``, else compact JSON."""
    if isinstance(value, str):
        return value
    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, int):
        return str(value)
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def safe_name(text: str) -> str:
    """``text`` usable as a file name: characters but ``A-Za-z0-9._=,+-`` become ``_``, and a
    leading dot (a hidden file) too."""
    text = _UNSAFE.sub("_", text)
    return "_" + text[1:] if text.startswith(".") else text


@dataclass(frozen=True)
class Axis:
    """One axis of a grid.

    Attributes:
        name: a config key (``sound.noise_std``) or, for an axis whose values set several
            keys, a label of the grid's choosing (``model``).
        values: per value, the overrides it sets (``((key, value), ...)``).
        labels: per value, how point names show it (distinct).
    """

    name: str
    values: tuple[tuple[Override, ...], ...]
    labels: tuple[str, ...]

    def __post_init__(self):
        if not self.values or len(self.values) != len(self.labels):
            raise GridError(f"axis {self.name}: needs one label per value, and a value")
        seen = set()
        for label in self.labels:
            if label in seen:
                raise GridError(f"axis {short(self.name)}: the value {short(label)} is given "
                                "twice")
            seen.add(label)


@dataclass(frozen=True)
class Layer:
    """What the grid's top level, a config block and a ``fast`` section each may give:
    overrides, axes, seeds (None: not given here) and methods (None: not given here)."""

    set: tuple[Override, ...] = ()
    axes: tuple[Axis, ...] = ()
    seeds: tuple[int, ...] | range | None = None
    methods: tuple[str, ...] | None = None

    def __post_init__(self):
        if self.seeds is not None and not _distinct_seeds(self.seeds):
            raise GridError(f"seeds: expected distinct seeds >= 0, got {short(self.seeds)}")
        if self.methods is not None:
            bad = [m for m in self.methods if m not in METHODS]
            if bad or not self.methods or len(set(self.methods)) < len(self.methods):
                raise GridError(f"methods: expected distinct methods among "
                                f"{', '.join(METHODS)}, got {short(list(self.methods))}")


@dataclass(frozen=True)
class Block:
    """One config of a grid: ``name`` (unique in its grid; the config's stem by default),
    the config's path (joined to the grid file's folder) and its own layers."""

    name: str
    config: str
    layer: Layer = Layer()
    fast: Layer = Layer()


@dataclass(frozen=True)
class Point:
    """One experiment: simulate ``config`` with ``overrides`` at ``seed``, ingest, learn with
    each of ``methods``.

    Attributes:
        folder: the results' folder under the sweep's output ("" for a grid of its own, the
            grid's name for one included by another).
        name: unique within ``folder``; the point's results file is ``<name>.json``.
        block: the config block's name.
        config: the config file's path.
        overrides: ``((key, value), ...)`` applied in order over the config file.
        seed: the simulation seed.
        methods: the learn methods, in the grid's order.
        coords: ``((axis name, value label), ...)``, one per axis.
    """

    folder: str
    name: str
    block: str
    config: str
    overrides: tuple[Override, ...]
    seed: int
    methods: tuple[str, ...]
    coords: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class Part:
    """The points of one grid file: its blocks and layers, an optional ``point_name``
    pattern, the folder its results go to and where it was read (for messages). Checked
    whole on construction: both expansions (full and fast) must give points with distinct
    names, every field of ``point_name`` known, seeds and methods given for every block."""

    name: str
    blocks: tuple[Block, ...]
    layer: Layer = Layer()
    fast: Layer | None = None
    point_name: str | None = None
    folder: str = ""
    source: str = "grid"
    description: str = ""

    def __post_init__(self):
        if not self.blocks:
            raise GridError(f"{self.source}: configs: no configs given")
        for fast in (False, True):
            if not fast or self.fast is not None:
                _check_count(part_count(self, fast), self.source + (": fast" if fast else ""))
                _check_unique(self, part_points(self, fast))

    def layers(self, block: Block, fast: bool) -> list[Layer]:
        """The layers a block's points are made of, in the order they apply."""
        out = [self.layer, block.layer]
        return out + [self.fast or Layer(), block.fast] if fast else out


@dataclass(frozen=True)
class Grid:
    """A sweep: one part (a grid file) or several (a file that includes others), with
    distinct names and folders."""

    name: str
    parts: tuple[Part, ...] = field(default_factory=tuple)

    def __post_init__(self):
        names = [p.name for p in self.parts]
        if not names or len(set(names)) < len(names):
            raise GridError(f"grid {self.name}: its grids need distinct names, got "
                            f"{short(names)}")
        for fast in (False, True):
            with_fast = [p for p in self.parts if p.fast is not None] if fast else self.parts
            count = sum(part_count(p, fast) for p in with_fast)
            _check_count(count, f"grid {self.name}" + (": fast" if fast else ""))

    def points(self, fast: bool = False) -> list[Point]:
        """Every point, part by part, block by block, axes in order (the first slowest),
        seeds fastest. With ``fast`` each part's fast subset (a part without one: error)."""
        out = []
        for part in self.parts:
            if fast and part.fast is None:
                raise GridError(f"{part.source}: --fast: the grid has no fast: section")
            out += part_points(part, fast)
        return out


def part_count(part: Part, fast: bool) -> int:
    """How many points ``part_points`` would make, without making them: per block, the
    product of its axes' lengths times its seeds."""
    total = 0
    for index, block in enumerate(part.blocks):
        layers = part.layers(block, fast)
        seeds = _last(layers, "seeds", f"{part.source}: configs[{index}]")
        total += math.prod(len(a.values) for a in merged_axes(layers)) * len(seeds)
    return total


def _check_count(count: int, where: str) -> None:
    if count > MAX_POINTS:
        raise GridError(f"{where}: the grid has {count} points (each block's axis values times "
                        f"its seeds), and the limit is {MAX_POINTS} (sweep.grid.MAX_POINTS): "
                        "split it into smaller grids, or give fewer seeds or axis values")


def _distinct_seeds(seeds) -> bool:
    if isinstance(seeds, range):  # a count: 0 .. n-1
        return len(seeds) > 0 and seeds.start >= 0 and seeds.step == 1
    return bool(seeds) and len(set(seeds)) == len(seeds) and all(s >= 0 for s in seeds)


def part_points(part: Part, fast: bool) -> list[Point]:
    """The points of one part (see ``Grid.points``)."""
    out = []
    for index, block in enumerate(part.blocks):
        where = f"{part.source}: configs[{index}]"
        layers = part.layers(block, fast)
        seeds = _last(layers, "seeds", where)
        methods = _last(layers, "methods", where)
        sets = [o for layer in layers for o in layer.set]
        axes = merged_axes(layers)
        for combo in product(*(range(len(a.values)) for a in axes)):
            chosen = [o for a, k in zip(axes, combo) for o in a.values[k]]
            coords = tuple((a.name, a.labels[k]) for a, k in zip(axes, combo))
            overrides = tuple(sets + chosen)
            for seed in seeds:
                name = point_name(part.point_name, block.name, coords, dict(overrides), seed,
                                  where)
                out.append(Point(part.folder, name, block.name, block.config, overrides,
                                 seed, methods, coords))
    return out


def merged_axes(layers: list[Layer]) -> list[Axis]:
    """The axes of ``layers`` merged by name: a later axis replaces an earlier one of the
    same name in its place; new names are appended."""
    axes: dict[str, Axis] = {}
    for layer in layers:
        for axis in layer.axes:
            axes[axis.name] = axis
    return list(axes.values())


def point_name(pattern: str | None, block: str, coords, overrides: dict, seed: int,
               where: str = "grid") -> str:
    """A point's file-safe name: ``pattern`` with ``{block}``, ``{seed}`` and ``{KEY}`` (a
    config key the grid sets) filled in; without a pattern ``BLOCK-AXIS=VALUE-...-seedS``."""
    if pattern is None:
        parts = [block, *(f"{name}={label}" for name, label in coords), f"seed{seed}"]
        return safe_name("-".join(parts))

    def fill(m: re.Match) -> str:
        key = m.group(1).strip()
        if key == "block":
            return block
        if key == "seed":
            return str(seed)
        if key not in overrides:
            raise GridError(f"{where}: point_name: {{{cut(key)}}} is not a key this grid sets "
                            "(use {block}, {seed} or a key of set: or axes:)")
        return value_label(overrides[key])

    return safe_name(_FIELD.sub(fill, pattern))


def _last(layers: list[Layer], what: str, where: str):
    for layer in reversed(layers):
        if getattr(layer, what) is not None:
            return getattr(layer, what)
    raise GridError(f"{where}: no {what} given (give {what}: at the top level or in the "
                    "block)")


def _check_unique(part: Part, points: list[Point]) -> None:
    seen: dict[str, Point] = {}
    for p in points:
        if p.name in seen:
            raise GridError(f"{part.source}: two points are named {short(p.name)} (blocks "
                            f"{seen[p.name].block} and {p.block}): give the blocks distinct "
                            "names, or point_name more fields")
        seen[p.name] = p


# ---------------------------------------------------------------------- from a YAML mapping

def parse_part(data: Any, source: str, base: str, folder: str = "") -> Part:
    """A grid file's mapping (``GRID_KEYS``) as a ``Part``. ``source`` names the file in
    messages; ``base`` is its folder, which relative config paths are joined to."""
    if not isinstance(data, dict):
        raise GridError(f"{source}: a grid file is a mapping (configs:, axes:, seeds:, ...)")
    _check_keys(data, GRID_KEYS, source, "the grid")
    name = parse_name(data.get("name", _stem(source)), f"{source}: name")
    configs = data.get("configs")
    if not isinstance(configs, list) or not configs:
        raise GridError(f"{source}: configs: expected a list of configs (each a path, or a "
                        "mapping with config:)")
    blocks = tuple(_block(b, f"{source}: configs[{i}]", base) for i, b in enumerate(configs))
    names = [b.name for b in blocks]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise GridError(f"{source}: configs[{i}]: a second block named {short(n)} (give it "
                            "name:)")
    fast = data.get("fast")
    pattern = data.get("point_name")
    if pattern is not None and (not isinstance(pattern, str) or not pattern.strip()):
        raise GridError(f"{source}: point_name: expected a pattern such as "
                        "\"{block}-seed{seed}\"")
    return Part(name=name, blocks=blocks, layer=parse_layer(data, source, LAYER_KEYS),
                fast=None if fast is None else parse_layer(fast, f"{source}: fast",
                                                           LAYER_KEYS, strict=True),
                point_name=pattern, folder=folder, source=source,
                description=str(data.get("description") or ""))


def parse_name(value: Any, where: str) -> str:
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        raise GridError(f"{where}: expected a name of letters, digits, '_', '.', '+' or '-', "
                        f"got {short(value)}")
    return value


def parse_layer(data: Any, where: str, allowed=LAYER_KEYS, strict: bool = False) -> Layer:
    """``set``, ``axes``, ``seeds`` and ``methods`` of a mapping (others are the caller's to
    check, unless ``strict``)."""
    if not isinstance(data, dict):
        raise GridError(f"{where}: expected a mapping ({', '.join(allowed)})")
    if strict:
        _check_keys(data, allowed, where, "this section")
    try:
        return Layer(set=_overrides(data.get("set"), f"{where}: set"),
                     axes=_axes(data.get("axes"), f"{where}: axes"),
                     seeds=_seeds(data["seeds"], f"{where}: seeds") if "seeds" in data else None,
                     methods=_methods(data["methods"], f"{where}: methods")
                     if "methods" in data else None)
    except GridError as exc:
        text = str(exc)
        raise GridError(text if text.startswith(where) else f"{where}: {text}") from None


def _block(data: Any, where: str, base: str) -> Block:
    if isinstance(data, str):
        data = {"config": data}
    if not isinstance(data, dict):
        raise GridError(f"{where}: expected a config path or a mapping with config:")
    _check_keys(data, BLOCK_KEYS, where, "a config block")
    config = data.get("config")
    if not isinstance(config, str) or not config.strip():
        raise GridError(f"{where}: config: expected the path of a config file")
    path = os.path.normpath(os.path.join(base, os.path.expanduser(config)))
    name = parse_name(data.get("name", _stem(config)), f"{where}: name")
    fast = data.get("fast", {})
    return Block(name=name, config=path, layer=parse_layer(data, where),
                 fast=parse_layer(fast, f"{where}: fast", LAYER_KEYS, strict=True))


def _check_keys(data: dict, allowed, where: str, what: str) -> None:
    for key in data:
        if key not in allowed:
            raise GridError(f"{where}: unknown key {short(key)} in {what} (expected one of "
                            f"{', '.join(allowed)})")


def check_config_key(key: Any, where: str) -> str:
    """``key`` if it names a config key (``section.key``); else a ``GridError``."""
    if not isinstance(key, str) or "." not in key or any(not p for p in key.split(".")):
        raise GridError(f"{where}: {short(key)} is not a config key (section.key, e.g. "
                        "sound.noise_std)")
    if key in RESERVED:
        raise GridError(f"{where}: {key} cannot be set here: {RESERVED[key]}")
    if key_type(key.split(".")) is _MISSING:
        raise GridError(f"{where}: {key}: no such config key (docs/config.md lists them)")
    return key


def _overrides(data: Any, where: str) -> tuple[Override, ...]:
    if data is None:
        return ()
    if not isinstance(data, dict):
        raise GridError(f"{where}: expected a mapping of config keys to values")
    return tuple((check_config_key(k, f"{where}"), v) for k, v in data.items())


def _axes(data: Any, where: str) -> tuple[Axis, ...]:
    if data is None:
        return ()
    if not isinstance(data, dict):
        raise GridError(f"{where}: expected a mapping of axis names to lists of values")
    return tuple(_axis(name, values, f"{where}: {cut(name)}") for name, values in data.items())


def _axis(name: Any, values: Any, where: str) -> Axis:
    if not isinstance(values, list) or not values:
        raise GridError(f"{where}: an axis takes a non-empty list of values")
    is_key = isinstance(name, str) and "." in name
    if is_key:
        check_config_key(name, where.rsplit(": ", 1)[0])
        return Axis(name, tuple(((name, v),) for v in values),
                    tuple(value_label(v) for v in values))
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise GridError(f"{where}: an axis is named by a config key (section.key) or a label")
    sets, labels = [], []
    for i, v in enumerate(values):
        if not isinstance(v, dict) or not (set(v) - {"label"}):
            raise GridError(f"{where}[{i}]: {name} is not a config key, so each value is a "
                            "mapping of config keys to values (and an optional label:)")
        v = dict(v)
        label = v.pop("label", None)
        over = _overrides(v, f"{where}[{i}]")
        sets.append(over)
        labels.append(value_label(label) if label is not None
                      else "-".join(value_label(x) for _, x in over))
    return Axis(name, tuple(sets), tuple(labels))


def _seeds(data: Any, where: str) -> tuple[int, ...]:
    if isinstance(data, int) and not isinstance(data, bool):
        if data < 1:
            raise GridError(f"{where}: expected a count >= 1 or a list of seeds, got {data}")
        # a count beyond the limit stays a range: the grid's count refuses it, unexpanded
        return tuple(range(data)) if data <= MAX_POINTS else range(data)
    if isinstance(data, list) and data and all(
            isinstance(s, int) and not isinstance(s, bool) for s in data):
        return tuple(data)
    raise GridError(f"{where}: expected a count (10: seeds 0..9) or a list of integer seeds, "
                    f"got {short(data)}")


def _methods(data: Any, where: str) -> tuple[str, ...]:
    if isinstance(data, str):
        data = [data]
    if not isinstance(data, list) or not all(isinstance(m, str) for m in data):
        raise GridError(f"{where}: expected a list of methods ({', '.join(METHODS)})")
    return tuple(data)


def _stem(path: str) -> str:
    base = os.path.basename(path)
    stem = base.rsplit(".", 1)[0] if "." in base else base
    return safe_name(stem) or "grid"
