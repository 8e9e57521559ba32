"""What every domain is: the ``Domain`` record (MDP, true reward, geometry) and the pieces
the corridor and the patrol build it from."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from ..core.mdp import TabularMDP
from ..errors import ConfigError, escape_key
from .grid import GridMap, cell_of_point

if TYPE_CHECKING:
    from ..settings import DomainConfig


@dataclass(frozen=True, eq=False)
class Geometry:
    """Where each state is in the world, for the sensor models.

    Attributes:
        positions: ``(S, 2)`` metres (x east, y north) of each state's cell centre.
        headings: ``(S,)`` radians, 0 = east, pi/2 = north.
        listener: ``(2,)`` metres, where the learner's microphone and range finder sit.
        in_view: ``(S,)`` bool, states whose cell the range finder sees.
    """

    positions: np.ndarray
    headings: np.ndarray
    listener: np.ndarray
    in_view: np.ndarray


@dataclass(frozen=True, eq=False)
class Domain:
    """A built domain.

    Attributes:
        name: label for tables and plots.
        kind: ``"corridor"`` or ``"patrol"``.
        mdp: the expert's MDP (known to the learner).
        theta_true: the expert's reward weights ``(K,)``.
        discount: gamma for evaluation.
        geometry: positions and headings of states, the listener.
        grid: the parsed map (patrol) or ``None`` (corridor).
        cells: ``(S, 2)`` int, each state's (row, col) in the grid (corridor: row 0).
        cell_size: metres per cell.
    """

    name: str
    kind: str
    mdp: TabularMDP
    theta_true: np.ndarray
    discount: float
    geometry: Geometry
    grid: GridMap | None
    cells: np.ndarray
    cell_size: float

    @property
    def grid_shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the cell grid (corridor: one row of its cells)."""
        if self.grid is not None:
            return self.grid.shape
        return int(self.cells[:, 0].max()) + 1, int(self.cells[:, 1].max()) + 1

    def cell_at(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(row, col)`` int arrays of the cells under points ``xy (..., 2)`` (metres, map
        frame), clipped to the grid: the inverse of the cell centres of ``geometry``."""
        origin = self.grid.origin if self.grid is not None else (0.0, 0.0, 0.0)
        shape = self.grid_shape
        row, col = cell_of_point(xy, shape, self.cell_size, origin)
        return np.clip(row, 0, shape[0] - 1), np.clip(col, 0, shape[1] - 1)

    def most_likely_successor(self, state: int, action: int) -> int:
        """The state the intended action most likely leads to (ties: lowest index)."""
        t = self.mdp.transitions
        row = state * self.mdp.num_actions + action
        lo, hi = t.indptr[row], t.indptr[row + 1]
        return int(t.indices[lo + int(np.argmax(t.data[lo:hi]))])


class Motion(IntEnum):
    """What the expert did within an epoch: the one motion vocabulary of the simulator, the
    observation models and the config. It picks the sound's loudness (the config's
    ``sound.k_move``, ``k_turn``, ``k_stop``: ``Motion.gain_key``) and is written in the
    simulator's ground truth (``Motion.label``)."""

    MOVE = 0  # the position changed
    TURN = 1  # same place, another heading
    STOP = 2  # neither

    @property
    def label(self) -> str:
        """``"move"``, ``"turn"`` or ``"stop"``."""
        return self.name.lower()

    @property
    def gain_key(self) -> str:
        """The config key of its loudness, e.g. ``"k_move"``."""
        return f"k_{self.label}"


def motion_kinds(geometry: Geometry, s: np.ndarray, s_next: np.ndarray) -> np.ndarray:
    """The ``Motion`` of each ``s -> s'`` as int: MOVE (positions differ), TURN (same place,
    heading differs) or STOP. Same shape as ``s``."""
    moved = np.any(np.abs(geometry.positions[s_next] - geometry.positions[s]) > 1e-12, axis=-1)
    turn = np.angle(np.exp(1j * (geometry.headings[s_next] - geometry.headings[s])))
    return np.where(moved, Motion.MOVE, np.where(np.abs(turn) > 1e-9, Motion.TURN, Motion.STOP))


def slip_transitions(next_state: np.ndarray, slip: float) -> sp.csr_array:
    """``T (S*A, S)`` where the intended action happens with probability ``1 - slip`` and each
    other action with ``slip / (A - 1)``; ``next_state (S, A)`` is the deterministic
    outcome of executing each action."""
    s_count, a_count = next_state.shape
    if a_count == 1:
        probs = np.ones((1, 1))
    else:
        probs = np.full((a_count, a_count), slip / (a_count - 1))
        np.fill_diagonal(probs, 1.0 - slip)
    # (s, intended a) repeated per executed a'
    rows = np.repeat(np.arange(s_count * a_count), a_count)
    executed = np.tile(np.arange(a_count), s_count * a_count)
    intended = np.tile(np.repeat(np.arange(a_count), a_count), s_count)
    states = np.repeat(np.arange(s_count), a_count * a_count)
    cols = next_state[states, executed]
    data = probs[intended, executed]
    t = sp.csr_array((data, (rows, cols)), shape=(s_count * a_count, s_count))
    t.sum_duplicates()
    t.eliminate_zeros()
    return t


def reward_vector(cfg: DomainConfig, feature_names: tuple[str, ...]) -> np.ndarray:
    """The true weights in feature order; an unknown feature name is a config error."""
    unknown = sorted(set(cfg.reward) - set(feature_names))
    if unknown:
        raise ConfigError(
            f"domain.reward.{escape_key(unknown[0])}: unknown feature "
            f"(features: {', '.join(feature_names)})"
        )
    return np.array([cfg.reward.get(name, 0.0) for name in feature_names])


def greedy_route(domain: Domain, policy: np.ndarray, start: int | None = None,
                 max_steps: int = 100_000):
    """Follow a deterministic policy through most likely successors until a state repeats.

    Args:
        policy: action per state ``(S,)``.
        start: first state; defaults to the first state of highest start probability.
    Returns:
        ``(prefix, cycle)``: lists of ``(state, action)``; ``cycle`` is the route the
        expert then repeats forever (under no slip), ``prefix`` leads into it.
    """
    s = int(np.argmax(domain.mdp.initial)) if start is None else int(start)
    order: list[tuple[int, int]] = []
    first_seen: dict[int, int] = {}
    while s not in first_seen and len(order) < max_steps:
        first_seen[s] = len(order)
        a = int(policy[s])
        order.append((s, a))
        s = domain.most_likely_successor(s, a)
    k = first_seen.get(s, len(order))
    return order[:k], order[k:]
