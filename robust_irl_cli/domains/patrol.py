"""The hallway patrol (paper, "Penetrating a Patrol").

The patroller walks the hallway cells of an ASCII map, heading N, E, S or W. Actions:
forward (blocked by walls: it stays), turn left 90 degrees, turn right 90 degrees,
stop. Features: ``moved_forward`` (forward into a hallway cell) and ``turned``
(either turn). State ``s = 4 j + h`` for the j-th hallway cell in row-major order
and heading h (0 N, 1 E, 2 S, 3 W). The learner listens and looks from its hiding
spot 'H'; its range finder sees the hallway cells within ``view_range`` metres in
line of sight.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..core.mdp import TabularMDP
from .base import Domain, Geometry, reward_vector, slip_transitions
from .grid import cell_centre, field_of_view, parse_map

if TYPE_CHECKING:
    from ..settings import DomainConfig

ACTIONS = ("forward", "turn_left", "turn_right", "stop")
FEATURES = ("moved_forward", "turned")
FORWARD, LEFT, RIGHT, STOP = 0, 1, 2, 3
HEADINGS = "NESW"
STEP = np.array([(-1, 0), (0, 1), (1, 0), (0, -1)])  # (d_row, d_col) for N, E, S, W
ANGLE = np.array([np.pi / 2, 0.0, -np.pi / 2, np.pi])


def build_patrol(cfg: DomainConfig) -> Domain:
    grid = parse_map(cfg.patrol.map, "domain.patrol.map")
    n_rows = grid.shape[0]
    cells = np.argwhere(grid.walkable)  # row-major order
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
    features = np.zeros((s_count, len(ACTIONS), len(FEATURES)))
    features[:, FORWARD, 0] = free_ahead
    features[:, LEFT, 1] = 1.0
    features[:, RIGHT, 1] = 1.0
    names = tuple(f"r{cells[jj, 0]}c{cells[jj, 1]}{HEADINGS[hh]}" for jj, hh in zip(j, h))
    mdp = TabularMDP(
        slip_transitions(next_state, cfg.slip),
        features,
        np.full(s_count, 1.0 / s_count),
        names,
        ACTIONS,
        FEATURES,
    )
    centres = np.array([cell_centre(r, c, n_rows, cfg.cell_size) for r, c in cells])
    seen = field_of_view(grid, cfg.patrol.view_range / cfg.cell_size)
    geometry = Geometry(
        positions=centres[j],
        headings=ANGLE[h],
        listener=np.array(cell_centre(*grid.hide, n_rows, cfg.cell_size)),
        in_view=seen[cells[j, 0], cells[j, 1]],
    )
    return Domain(
        name=cfg.label,
        kind="patrol",
        mdp=mdp,
        theta_true=reward_vector(cfg, FEATURES),
        discount=cfg.discount,
        geometry=geometry,
        grid=grid,
        cells=cells[j],
        cell_size=cfg.cell_size,
    )
