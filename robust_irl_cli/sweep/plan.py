"""From a grid's points to the tasks a cluster runs: each point's config, its simulated log,
its Dask keys (on the client, before anything is submitted).

Every point's config is loaded and validated here, so a bad ``--set`` value in a grid is
one line before any work starts. Points that simulate the same log (the same simulation
settings and seed) share one *prep* task (simulate it if it is missing, ingest it into the
cache); each point is then one task that learns with its methods. A log's file name holds
a hash of what it is simulated from (the simulation sections of the config, the seed, the
simulator's code version), so a log on disk is reused only when it is the one the point
would simulate.
"""

from __future__ import annotations

import copy
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError, cut
from ..settings import Config, config_from_mapping, read_yaml
from ..settings.schema import to_mapping
from ..stages.cache import canonical_json
from .grid import GridError, Point


@dataclass(frozen=True)
class PrepTask:
    """Simulate ``log`` from ``cfg`` at ``seed`` unless it exists, then ingest it into the
    cache at ``cache``. ``key`` is its Dask key."""

    key: str
    cfg: Config
    seed: int
    log: str
    cache: str


@dataclass(frozen=True)
class PointTask:
    """Learn one point: ``point.methods`` on ``log`` under ``cfg``, through the cache at
    ``cache``, after the prep task ``prep`` (a key). ``key`` is its Dask key."""

    key: str
    prep: str
    point: Point
    cfg: Config
    log: str
    cache: str


@dataclass(frozen=True)
class Plan:
    """Everything a sweep submits: the prep tasks (one per distinct log and ingest) and one
    task per point, in the grid's order; ``logs`` is the folder the logs go to."""

    preps: tuple[PrepTask, ...]
    tasks: tuple[PointTask, ...]
    logs: str
    cache: str

    def __post_init__(self):
        keys = {p.key for p in self.preps}
        if len(keys) < len(self.preps) or any(t.prep not in keys for t in self.tasks):
            raise ValueError("a plan's prep keys must be distinct and cover every task")


def with_overrides(data: dict, overrides) -> dict:
    """A copy of the config mapping ``data`` with each ``(dotted key, value)`` set, in order
    (sections are created as needed)."""
    data = copy.deepcopy(data)
    for key, value in overrides:
        parts = key.split(".")
        node = data
        for i, part in enumerate(parts[:-1]):
            if node.get(part) is None:
                node[part] = {}
            node = node[part]
            if not isinstance(node, dict):
                raise ConfigError(f"{'.'.join(parts[: i + 1])}: is not a section")
        node[parts[-1]] = copy.deepcopy(value)
    return data


class ConfigLoader:
    """Points' configs, each file read once and each domain built once (to check its map)."""

    def __init__(self):
        self._files: dict[str, dict] = {}
        self._domains: set[str] = set()

    def load(self, point: Point, source: str) -> Config:
        """The point's config (file, then its overrides), validated; a ``GridError`` naming
        the grid file ``source``, the point and the key otherwise."""
        from ..domains import build_domain
        from ..logs.mapfile import names_no_map, resolve_map_file

        try:
            if point.config not in self._files:
                self._files[point.config] = read_yaml(point.config)
            cfg = config_from_mapping(with_overrides(self._files[point.config],
                                                     point.overrides))
            cfg = resolve_map_file(cfg, Path(point.config).parent)
            domain = canonical_json(to_mapping(cfg.domain))
            if not names_no_map(cfg) and domain not in self._domains:
                build_domain(cfg.domain)
                self._domains.add(domain)
        except ConfigError as exc:
            raise GridError(f"{source}: point {point.name}: {point.config}: {exc}") from None
        return cfg


def log_name(cfg: Config, seed: int) -> str:
    """``<domain>-seed<S>-<hash>.mcap``: the hash covers the config's simulation sections
    (with the seed) and the simulator's code version."""
    from ..logs.simulate import SIMULATION_SECTIONS
    from ..stages.source import code_version

    full = to_mapping(cfg)
    sim = {k: full[k] for k in SIMULATION_SECTIONS}
    sim["simulate"]["seed"] = int(seed)
    what = {"simulation": sim, "code": code_version("robust_irl_cli.logs.simulate")}
    digest = hashlib.sha256(canonical_json(what).encode()).hexdigest()[:12]
    label = "".join(c if c.isalnum() else "-" for c in cfg.domain.label)
    return f"{label}-seed{int(seed)}-{digest}.mcap"


NAME_MAX = 255  # bytes in one path component (Linux, macOS; most file systems)
PATH_MAX = 4096  # bytes in a whole path, its terminating NUL included (Linux)
# what the temporaries written first add to a file's name: ``.<name>.<8 random>.tmp``
# (records.write_json) and ``.<name>.<8 random>.part`` (logs.simulate.write_log)
JSON_TEMPORARY = len("..12345678.tmp")
LOG_TEMPORARY = len("..12345678.part")


def check_path(path: str | Path, temporary: int, what: str) -> None:
    """A ``GridError`` (naming ``what``) unless the file ``path`` and the temporary written
    beside it first (``temporary`` more bytes in its name) fit the file system: every
    component within ``NAME_MAX`` bytes, the whole within ``PATH_MAX``. A sweep checks its
    paths when it is planned, not when a point's work is done and its results cannot be
    written."""
    path = os.path.abspath(path)
    parts = Path(path).parts
    for i, part in enumerate(parts):
        size = len(os.fsencode(part)) + (temporary if i == len(parts) - 1 else 0)
        if size > NAME_MAX:
            extra = f" with its temporary's {temporary}" if i == len(parts) - 1 else ""
            raise GridError(f"{what}: the name {cut(part, 80)!r} is too long for the file "
                            f"system: {size} bytes{extra}, over {NAME_MAX} (NAME_MAX)")
    size = len(os.fsencode(path)) + temporary + 1
    if size > PATH_MAX:
        raise GridError(f"{what}: the path {cut(path, 80)!r} is too long for the file system: "
                        f"{size} bytes with its temporary's {temporary}, over {PATH_MAX} "
                        "(PATH_MAX)")


def results_path(out: Path, point: Point) -> Path:
    """Where a point's results go: ``OUT[/FOLDER]/results/NAME.json``."""
    return out / point.folder / "results" / f"{point.name}.json"


def check_results_paths(point: Point, out: str | Path, source: str) -> None:
    """The point's results file (``OUT[/FOLDER]/results/NAME.json``) and its copy in the
    report (``OUT/report[/FOLDER]/results/NAME.json``) fit the file system."""
    what = f"{source}: point {cut(point.name, 80)}"
    out = Path(out)
    check_path(results_path(out, point), JSON_TEMPORARY, f"{what}: its results file")
    check_path(results_path(out / "report", point), JSON_TEMPORARY,
               f"{what}: its results' copy in the report")


def make_plan(points: list[Point], sources: dict[str, str], logs: str | Path,
              cache: str | Path, token: str, out: str | Path | None = None) -> Plan:
    """The plan for ``points`` (``sources``: each point's grid file by folder, for messages),
    logs under ``logs``, the cache at ``cache``; ``token`` makes this run's Dask keys its own.
    Every log's path, and with ``out`` (the sweep's folder) every point's results paths, are
    checked to fit the file system (``check_path``) before anything runs."""
    from ..stages.ingest import config_part as ingest_part

    loader = ConfigLoader()
    logs, cache = os.path.abspath(logs), os.path.abspath(cache)
    preps: dict[str, PrepTask] = {}
    tasks = []
    for point in points:
        source = sources.get(point.folder, "grid")
        cfg = loader.load(point, source)
        log = os.path.join(logs, log_name(cfg, point.seed))
        check_path(log, LOG_TEMPORARY, f"{source}: point {cut(point.name, 80)}: its log")
        if out is not None:
            check_results_paths(point, out, source)
        what = canonical_json({"log": log, "ingest": ingest_part(cfg)})
        prep = f"prep-{hashlib.sha256(what.encode()).hexdigest()[:16]}-{token}"
        if prep not in preps:
            preps[prep] = PrepTask(prep, cfg, point.seed, log, cache)
        where = f"{point.folder}/{point.name}" if point.folder else point.name
        tasks.append(PointTask(f"point-{where}-{token}", prep, point, cfg, log, cache))
    return Plan(tuple(preps.values()), tuple(tasks), logs, cache)
