"""The ``domain`` config section: which MDP, its dynamics, the true reward, the geometry.

The map's contents (walls, hallway, ``G``, ``H``) are checked where the domain is built
(``domains.build_domain``), which names the key ``domain.patrol.map`` in its errors. A
``map_file`` is read (and resampled into the ASCII map it stands for) by
``robust_irl_cli.logs.mapfile.resolve_map_file``, a log's ``/map`` by
``robust_irl_cli.logs.occupancy``: this layer reads no files.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from ..errors import ConfigError, escape_key
from .schema import spec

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
        (-1.0, 1.0),
        help="listener position (x, y) in metres; cell i is centred at x=(i+0.5)*cell_size",
    )


ZONE_NAME = re.compile(r"[A-Za-z0-9_-]+")


@dataclass(frozen=True)
class PatrolConfig:
    """The hallway patrol: an ASCII map (`map`), or a ROS map_server map (`map_file`), or,
    for `rirl ingest` and `rirl learn` only, the map a log carries on `/map` (neither given,
    `hiding_spot` and `goal` given). ASCII legend: '#' or ' ' wall, '.' hallway, 'G' goal (a
    hallway cell), 'H' the learner's hiding spot (not walkable by the patroller); north is
    up, row 0 is the top line. A map_server map or a log's map is resampled to cells of
    `domain.cell_size` metres (see docs/maps.md). The patroller moves one cell per decision
    epoch, so `domain.cell_size` should be about its speed times `simulate.epoch_seconds`."""

    map: str = spec(DEFAULT_PATROL_MAP, help="ASCII map (see the legend above)")
    map_file: str = spec(
        "", help="a ROS map_server map: its YAML file (image, resolution, origin, negate, "
        "occupied_thresh, free_thresh, mode), relative to the config file; not with `map`. "
        "Needs `hiding_spot` and `goal`",
    )
    map_origin: tuple[float, float, float] = spec(
        (0.0, 0.0, 0.0), help="where the map's lower-left corner lies in the map frame: x, y "
        "(metres) and yaw (radians, counter-clockwise), as map_server's `origin`; for an ASCII "
        "map (a map_file's or a log's map brings its own)",
    )
    hiding_spot: tuple[float, float] | None = spec(
        None, help="the learner's hiding spot (x, y) in metres in the map frame, for a "
        "map_file's or a log's map: a non-hallway cell beside the hallway, as 'H'; the "
        "listener sits at its centre",
    )
    goal: tuple[float, float] | None = spec(
        None, help="the goal (x, y) in metres in the map frame, for a map_file's or a log's "
        "map: a hallway cell, as 'G'",
    )
    free_fraction: float = spec(
        0.5, help="a cell of a map_file's or a log's map is hallway when at least this "
        "fraction of its area is free pixels (unknown and occupied count as wall)",
        min_exclusive=0, max=1,
    )
    free_occupancy: int = spec(
        0, help="the highest occupancy value (0-100, as in nav_msgs/OccupancyGrid) of a free "
        "pixel; 0: only what map_server calls free (below free_thresh); raise it for grids "
        "that publish probabilities", min=0, max=99,
    )
    zones: dict[str, tuple[float, float, float, float]] = spec(
        {}, help="named rectangles [xmin, ymin, xmax, ymax] in metres in the map frame; each "
        "adds the feature `in_zone:<name>` (1 while the patroller's cell centre is inside), "
        "which `domain.reward` can weigh",
    )
    view_range: float | None = spec(
        None, help="range finder reach in metres from the hiding spot; empty: the `range_max` "
        "of the LaserScans `rirl ingest` reads (recorded in its meta.json, which learning "
        "uses), else 5.0. A value set here is used as is; ingest warns when it disagrees with "
        "the scanner's `range_max`", min_exclusive=0,
    )

    @property
    def map_source(self) -> Literal["ascii", "file", "log"]:
        """``"file"``: ``map_file``; ``"log"``: no map named but ``hiding_spot`` / ``goal``
        in metres (the map comes from a log's ``/map``); else ``"ascii"``."""
        if self.map_file:
            return "file"
        if self.hiding_spot is not None or self.goal is not None:
            return "log"
        return "ascii"

    def check(self, path: str) -> None:
        p = f"{path}." if path else ""
        ascii_given = self.map != DEFAULT_PATROL_MAP
        metric = self.hiding_spot is not None or self.goal is not None
        if self.map_file and ascii_given:
            raise ConfigError(f"{p}map_file: given with {p}map; name one map, not both")
        if metric and ascii_given:
            raise ConfigError(f"{p}hiding_spot: given with an ASCII {p}map, which marks 'H' and "
                              "'G' itself; hiding_spot and goal go with map_file or a log's map")
        if self.map_file or metric:
            for key in ("hiding_spot", "goal"):
                if getattr(self, key) is None:
                    what = "map_file" if self.map_file else "hiding_spot (a map from the log)"
                    raise ConfigError(f"{p}{key}: required with {what}: (x, y) in metres in "
                                      "the map frame")
            if self.map_origin != (0.0, 0.0, 0.0):
                raise ConfigError(f"{p}map_origin: only for an ASCII map (a map_file's or a "
                                  "log's map brings its own origin)")
        _check_zones(self.zones, p)


def _check_zones(zones: dict[str, tuple[float, float, float, float]], p: str) -> None:
    for name, (x0, y0, x1, y1) in zones.items():
        if not ZONE_NAME.fullmatch(name):
            raise ConfigError(f"{p}zones.{escape_key(name)}: a zone's name is letters, digits, "
                              "'_' and '-'")
        if not (x0 < x1 and y0 < y1):
            raise ConfigError(f"{p}zones.{name}: must be [xmin, ymin, xmax, ymax] with "
                              f"xmin < xmax and ymin < ymax, got {[x0, y0, x1, y1]}")


@dataclass(frozen=True)
class DomainConfig:
    """The expert's MDP: kind, dynamics, true reward, evaluation discount."""

    kind: Literal["corridor", "patrol"] = spec(help="which domain to build")
    name: str = spec("", help="a label for tables and plots (defaults to kind)")
    cell_size: float = spec(
        1.0, help="cell edge length in metres; the expert moves one cell per decision epoch, so "
        "this should be about its speed times the epoch length (`simulate.epoch_seconds`)",
        min_exclusive=0,
    )
    slip: float = spec(
        0.1, help="probability that another action than the intended one happens, "
        "shared equally among the others", min=0, max=1,
    )
    discount: float = spec(
        0.95, help="discount gamma for evaluation (ILE, EVD)", min=0, max=0.999999
    )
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
