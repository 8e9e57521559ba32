"""The experiment configuration: YAML on disk, validated into frozen records.

``load_config(path, overrides)`` reads YAML safely (no object construction), applies
``--set key=value`` overrides (values parsed as YAML scalars or lists), and builds a
``Config``; any problem raises ``ConfigError`` naming the dotted key.

Sections: ``domain`` (the MDP and its geometry). Later stages add their own sections.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

from .errors import ConfigError
from .logs.settings import IngestConfig, RangeConfig, SimulateConfig, SoundConfig, TopicsConfig
from .schema import build, spec

DEFAULT_PATROL_MAP = """\
###############
#......G......#
#.###########.#
#.#         #.#
#.###########.#
#.............H
###############
"""


@dataclass(frozen=True)
class CorridorConfig:
    """The drone corridor: a straight line of cells along x at y = 0."""

    length: int = spec(20, help="number of cells in the corridor", min=2)
    listener: tuple[float, float] = spec(
        (-1.0, 1.0), help="listener position (x, y) in metres; cell i is centred at x=(i+0.5)*cell_size"
    )


@dataclass(frozen=True)
class PatrolConfig:
    """The hallway patrol: an ASCII map. Legend: '#' or ' ' wall, '.' hallway,
    'G' goal (a hallway cell), 'H' the learner's hiding spot (not walkable by the
    patroller). North is up; row 0 is the top line."""

    map: str = spec(DEFAULT_PATROL_MAP, help="ASCII map (see the legend above)")
    view_range: float = spec(
        5.0, help="range finder reach in metres from the hiding spot", min_exclusive=0
    )

    def check(self, path: str) -> None:
        from .domains.grid import parse_map

        parse_map(self.map, f"{path}.map")


@dataclass(frozen=True)
class DomainConfig:
    """The expert's MDP: kind, dynamics, true reward, evaluation discount."""

    kind: Literal["corridor", "patrol"] = spec(help="which domain to build")
    name: str = spec("", help="a label for tables and plots (defaults to kind)")
    cell_size: float = spec(1.0, help="cell edge length in metres", min_exclusive=0)
    slip: float = spec(
        0.1, help="probability that another action than the intended one happens, "
        "shared equally among the others", min=0, max=1,
    )
    discount: float = spec(0.95, help="discount gamma for evaluation (ILE, EVD)", min=0, max=0.999999)
    reward: dict[str, float] = spec(
        {}, help="true reward weights by feature name (features missing here weigh 0)"
    )
    start: Literal["uniform"] = spec("uniform", help="start distribution over states")
    corridor: CorridorConfig | None = spec(None, help="corridor geometry (kind: corridor)")
    patrol: PatrolConfig | None = spec(None, help="patrol map (kind: patrol)")

    def check(self, path: str) -> None:
        p = f"{path}." if path else ""
        if self.kind == "corridor" and self.corridor is None:
            object.__setattr__(self, "corridor", CorridorConfig())
        if self.kind == "patrol" and self.patrol is None:
            object.__setattr__(self, "patrol", PatrolConfig())
        other = "patrol" if self.kind == "corridor" else "corridor"
        if getattr(self, other) is not None:
            raise ConfigError(f"{p}{other}: given, but domain.kind is {self.kind!r}")

    @property
    def label(self) -> str:
        return self.name or self.kind


@dataclass(frozen=True)
class Config:
    """A whole rirl configuration."""

    domain: DomainConfig = spec(help="the expert's MDP")
    sound: SoundConfig = spec(help="the microphone: loudness, sampling, noise (logs/settings.py)")
    range: RangeConfig = spec(help="the range finder: sightings or LaserScan (logs/settings.py)")
    simulate: SimulateConfig = spec(help="rirl simulate: the expert's run")
    topics: TopicsConfig = spec(help="topic names in the logs")
    ingest: IngestConfig = spec(help="rirl ingest: epochs, windows, sources")
    learn: LearnConfig = spec(help="rirl learn: methods, E-step, M-step, observation model")
    run: RunConfig = spec(help="rirl run: the logs to learn from and the report directory")
    attack: AttackConfig = spec(help="rirl attack: the penetration experiment (patrol domain)")


def parse_override(item: str) -> tuple[list[str], Any]:
    """``"a.b=value"`` -> (["a", "b"], parsed value); the value is parsed as YAML."""
    if "=" not in item:
        raise ConfigError(f"--set {item}: expected key=value")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {item}: empty key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return key.split("."), value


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
                raise ConfigError(f"--set {item}: {'.'.join(keys[: i + 1])} is not a section")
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
        data = yaml.safe_load(text)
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


# Sections defined beside their stages; those modules do not import this one at load time.
from .attack_settings import AttackConfig  # noqa: E402
from .learn_settings import LearnConfig  # noqa: E402
from .run_stage import RunConfig  # noqa: E402
