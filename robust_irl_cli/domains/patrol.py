"""The hallway patrol (paper, "Penetrating a Patrol").

The patroller walks the hallway cells of an ASCII map, heading N, E, S or W (up, right,
down, left on the map; a map placed with a yaw turns them with it). Actions: forward
(blocked by walls: it stays), turn left 90 degrees, turn right 90 degrees, stop. Features:
``moved_forward`` (forward into a hallway cell), ``turned`` (either turn), and one
``in_zone:<name>`` per zone of the config (1, whatever the action, in a state whose cell
centre lies in the zone's rectangle, map frame). State ``s = 4 j + h`` for the j-th
hallway cell in row-major order and heading h (0 N, 1 E, 2 S, 3 W). The learner listens
and looks from its hiding spot 'H'; its range finder sees the hallway cells within
``view_range`` metres in line of sight (unset: :data:`DEFAULT_VIEW_RANGE`; ``rirl ingest``
sets it from the LaserScans' ``range_max``, see :func:`view_range_of`). Positions are metres
in the map frame: the grid's cell centres placed by ``domain.patrol.map_origin``.

A ``map_file`` or a log's ``/map`` is not read here (this layer reads no files): it is
first resolved into the ASCII map it stands for (``robust_irl_cli.logs.mapfile``,
``robust_irl_cli.logs.occupancy``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..core.mdp import TabularMDP
from ..errors import ConfigError
from .base import Domain, Geometry, reward_vector, slip_transitions
from .grid import GridMap, cell_centre, field_of_view, grid_to_map, parse_map

if TYPE_CHECKING:
    from ..settings import DomainConfig

ACTIONS = ("forward", "turn_left", "turn_right", "stop")
FEATURES = ("moved_forward", "turned")
ZONE_PREFIX = "in_zone:"
FORWARD, LEFT, RIGHT, STOP = 0, 1, 2, 3
HEADINGS = "NESW"
STEP = np.array([(-1, 0), (0, 1), (1, 0), (0, -1)])  # (d_row, d_col) for N, E, S, W
ANGLE = np.array([np.pi / 2, 0.0, -np.pi / 2, np.pi])
DEFAULT_VIEW_RANGE = 5.0  # metres: an unset domain.patrol.view_range without scans to follow


def view_range_of(cfg: DomainConfig) -> float:
    """The view range the patrol domain of ``cfg`` is built with: ``domain.patrol.view_range``,
    or :data:`DEFAULT_VIEW_RANGE` when unset (a config without an ingest: the simulator, the
    sweep, ``rirl domain``; ingest and learning set it from the scans' ``range_max`` first)."""
    vr = cfg.patrol.view_range
    return DEFAULT_VIEW_RANGE if vr is None else float(vr)


def patrol_grid(cfg: DomainConfig) -> GridMap:
    """The config's grid; a ``map_file`` or a log's map must have been resolved first."""
    p = cfg.patrol
    if p.map_source == "file":
        raise ConfigError("domain.patrol.map_file: not read yet: rirl's commands read it when "
                          "they load the config; from Python, call "
                          "robust_irl_cli.logs.mapfile.resolve_map_file(config) first")
    if p.map_source == "log":
        raise ConfigError("domain.patrol: the config names no map (map or map_file), so the map "
                          "comes from a log's /map, which only rirl ingest and rirl learn read; "
                          "this needs domain.patrol.map or domain.patrol.map_file")
    return parse_map(p.map, "domain.patrol.map", p.map_origin)


def zone_features(cfg: DomainConfig, centres: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """Names ``in_zone:<name>`` and ``(cells, Z)`` bool membership of each hallway cell's
    centre ``centres (cells, 2)`` (map frame, metres) in each zone's rectangle (edges
    included). A zone holding no hallway cell centre is a config error."""
    zones = cfg.patrol.zones
    inside = np.zeros((len(centres), len(zones)), dtype=bool)
    for z, (name, (x0, y0, x1, y1)) in enumerate(zones.items()):
        x, y = centres[:, 0], centres[:, 1]
        inside[:, z] = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        if not inside[:, z].any():
            raise ConfigError(f"domain.patrol.zones.{name}: holds no hallway cell's centre")
    return tuple(ZONE_PREFIX + name for name in zones), inside


def build_patrol(cfg: DomainConfig) -> Domain:
    grid = patrol_grid(cfg)
    cells = np.argwhere(grid.walkable)  # row-major order
    next_state, free_ahead = _moves(grid, cells)
    j = np.repeat(np.arange(len(cells)), 4)
    h = np.tile(np.arange(4), len(cells))
    n_rows = grid.shape[0]
    local = np.stack([(cells[:, 1] + 0.5) * cfg.cell_size,
                      (n_rows - 1 - cells[:, 0] + 0.5) * cfg.cell_size], axis=1)
    centres = grid_to_map(local, grid.origin).reshape(-1, 2)  # (cells, 2), map frame
    zone_names, inside = zone_features(cfg, centres)
    feature_names = FEATURES + zone_names
    features = np.zeros((len(j), len(ACTIONS), len(feature_names)))
    features[:, FORWARD, 0] = free_ahead
    features[:, LEFT, 1] = 1.0
    features[:, RIGHT, 1] = 1.0
    features[:, :, len(FEATURES):] = inside[j][:, None, :]
    names = tuple(f"r{cells[jj, 0]}c{cells[jj, 1]}{HEADINGS[hh]}" for jj, hh in zip(j, h))
    mdp = TabularMDP(
        slip_transitions(next_state, cfg.slip),
        features,
        np.full(len(j), 1.0 / len(j)),
        names,
        ACTIONS,
        feature_names,
    )
    seen = field_of_view(grid, view_range_of(cfg) / cfg.cell_size)
    yaw = grid.origin[2]
    geometry = Geometry(
        positions=centres[j],
        headings=np.angle(np.exp(1j * (ANGLE[h] + yaw))) if yaw else ANGLE[h],
        listener=grid_to_map(np.array(cell_centre(*grid.hide, n_rows, cfg.cell_size)),
                             grid.origin),
        in_view=seen[cells[j, 0], cells[j, 1]],
    )
    return Domain(
        name=cfg.label,
        kind="patrol",
        mdp=mdp,
        theta_true=reward_vector(cfg, feature_names),
        discount=cfg.discount,
        geometry=geometry,
        grid=grid,
        cells=cells[j],
        cell_size=cfg.cell_size,
    )


def _moves(grid: GridMap, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``next_state (S, A)``, each action's outcome without slip, and ``free_ahead (S,)``,
    for the hallway ``cells (n, 2)`` (row-major) with ``S = 4 n``."""
    index = -np.ones(grid.shape, dtype=np.int64)
    index[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
    s_count = 4 * len(cells)
    j = np.repeat(np.arange(len(cells)), 4)
    h = np.tile(np.arange(4), len(cells))
    ahead = cells[j] + STEP[h]
    ahead_index = index[ahead[:, 0], ahead[:, 1]]  # maps are walled in, so ahead is on the map
    free_ahead = ahead_index >= 0
    states = np.arange(s_count)
    next_state = np.empty((s_count, len(ACTIONS)), dtype=np.int64)
    next_state[:, FORWARD] = np.where(free_ahead, 4 * ahead_index + h, states)
    next_state[:, LEFT] = 4 * j + (h + 3) % 4
    next_state[:, RIGHT] = 4 * j + (h + 1) % 4
    next_state[:, STOP] = states
    return next_state, free_ahead
