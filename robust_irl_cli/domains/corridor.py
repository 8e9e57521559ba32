"""The drone corridor (paper, "Learning Drone Reconnaissance Routine").

A straight corridor of N cells along x; the drone's heading is +x or -x. Actions:
forward (blocked at the ends: the drone stays), turn around, hover. Features:
``moved_forward`` (forward with a free cell ahead) and ``turned_around``. State
``s = 2 i + h`` for cell i and heading h (0: +x, 1: -x).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..core.mdp import TabularMDP
from .base import Domain, Geometry, reward_vector, slip_transitions

if TYPE_CHECKING:
    from ..settings import DomainConfig

ACTIONS = ("forward", "turn_around", "hover")
FEATURES = ("moved_forward", "turned_around")
FORWARD, TURN, HOVER = 0, 1, 2


def build_corridor(cfg: DomainConfig) -> Domain:
    n = cfg.corridor.length
    s_count = 2 * n
    cell = np.repeat(np.arange(n), 2)
    heading = np.tile([0, 1], n)
    direction = np.where(heading == 0, 1, -1)
    ahead = cell + direction
    free_ahead = (ahead >= 0) & (ahead < n)
    states = np.arange(s_count)
    next_state = np.empty((s_count, len(ACTIONS)), dtype=np.int64)
    next_state[:, FORWARD] = np.where(free_ahead, 2 * np.clip(ahead, 0, n - 1) + heading, states)
    next_state[:, TURN] = 2 * cell + (1 - heading)
    next_state[:, HOVER] = states
    features = np.zeros((s_count, len(ACTIONS), len(FEATURES)))
    features[:, FORWARD, 0] = free_ahead
    features[:, TURN, 1] = 1.0
    names = tuple(f"c{i}{'+' if h == 0 else '-'}" for i, h in zip(cell, heading))
    mdp = TabularMDP(
        slip_transitions(next_state, cfg.slip),
        features,
        np.full(s_count, 1.0 / s_count),
        names,
        ACTIONS,
        FEATURES,
    )
    positions = np.stack([(cell + 0.5) * cfg.cell_size, np.zeros(s_count)], axis=1)
    geometry = Geometry(
        positions=positions,
        headings=np.where(heading == 0, 0.0, np.pi),
        listener=np.asarray(cfg.corridor.listener, dtype=np.float64),
        in_view=np.zeros(s_count, dtype=bool),
    )
    return Domain(
        name=cfg.label,
        kind="corridor",
        mdp=mdp,
        theta_true=reward_vector(cfg, FEATURES),
        discount=cfg.discount,
        geometry=geometry,
        grid=None,
        cells=np.stack([np.zeros(s_count, dtype=np.int64), cell], axis=1),
        cell_size=cfg.cell_size,
    )
