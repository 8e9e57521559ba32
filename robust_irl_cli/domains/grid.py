"""Hallway maps: parsing ASCII maps, the grid's place in the map frame, line of sight, the
range finder's field of view.

Frames: a grid's own frame has its origin at the outer lower-left corner of its lower-left
cell, x along the columns (east on the ASCII map), y up the rows; its ``origin``
``(x, y, yaw)`` is that corner's pose in the map frame (as map_server's ``origin``), so a
point ``q`` of the grid frame is ``origin_xy + R(yaw) q`` in the map frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

WALL, HALL, GOAL, HIDE = "#", ".", "G", "H"
LEGEND = {"#": WALL, " ": WALL, ".": HALL, "G": GOAL, "H": HIDE}


@dataclass(frozen=True, eq=False)
class GridMap:
    """A parsed map.

    Attributes:
        walkable: ``(rows, cols)`` bool, cells the patroller may occupy ('.' and 'G').
        hide: ``(row, col)`` of the learner's hiding spot 'H'.
        goal: ``(row, col)`` of the goal 'G'.
        text: the map as given, one line per row.
        origin: ``(x, y, yaw)``, metres and radians: the pose of the grid's outer lower-left
            corner in the map frame (``(0, 0, 0)``: the grid frame is the map frame).
    """

    walkable: np.ndarray
    hide: tuple[int, int]
    goal: tuple[int, int]
    text: tuple[str, ...]
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def shape(self) -> tuple[int, int]:
        return self.walkable.shape

    def opaque(self) -> np.ndarray:
        """Cells that block line of sight: everything but hallway, goal and hiding spot."""
        clear = self.walkable.copy()
        clear[self.hide] = True
        return ~clear


def parse_map(text: str, where: str = "map",
              origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> GridMap:
    """Parse an ASCII map placed at ``origin`` (see ``GridMap``); raises ``ConfigError``
    naming ``where`` on a bad map."""
    rows = _map_rows(text, where)
    walkable, hide, goal = _read_cells(rows, where)
    if len(hide) != 1:
        raise ConfigError(f"{where}: needs exactly one hiding spot 'H', found {len(hide)}")
    if len(goal) != 1:
        raise ConfigError(f"{where}: needs exactly one goal 'G', found {len(goal)}")
    _check_enclosed(walkable, where)
    _check_hiding_spot(walkable, hide[0], where)
    if not _connected(walkable):
        raise ConfigError(f"{where}: the hallway ('.' and 'G') is not one connected piece")
    return GridMap(walkable, hide[0], goal[0], tuple(rows), tuple(map(float, origin)))


def _map_rows(text: str, where: str) -> list[str]:
    """The map's lines without the blank ones around it, padded to one width."""
    lines = [line.rstrip("\n") for line in text.splitlines()]
    while lines and not lines[-1].strip():
        lines.pop()
    while lines and not lines[0].strip():
        lines.pop(0)
    if not lines:
        raise ConfigError(f"{where}: the map is empty")
    width = max(len(line) for line in lines)
    return [line.ljust(width) for line in lines]


def _read_cells(rows: list[str], where: str) -> tuple[np.ndarray, list, list]:
    """``walkable`` ``(rows, cols)`` bool and the ``(row, col)`` of every hiding spot and goal;
    raises on a character the legend does not know."""
    walkable = np.zeros((len(rows), len(rows[0])), dtype=bool)
    hide, goal = [], []
    for r, line in enumerate(rows):
        for c, ch in enumerate(line):
            if ch not in LEGEND:
                raise ConfigError(
                    f"{where}: unknown map character {ch!r} at row {r}, column {c} "
                    "(legend: '#' or ' ' wall, '.' hallway, 'G' goal, 'H' hiding spot)"
                )
            kind = LEGEND[ch]
            walkable[r, c] = kind in (HALL, GOAL)
            if kind == HIDE:
                hide.append((r, c))
            if kind == GOAL:
                goal.append((r, c))
    return walkable, hide, goal


def _check_enclosed(walkable: np.ndarray, where: str) -> None:
    """No hallway cell on the map's edge (the patroller must not walk off the map)."""
    n_rows, width = walkable.shape
    for r, c in zip(*np.nonzero(walkable)):
        if r in (0, n_rows - 1) or c in (0, width - 1):
            raise ConfigError(
                f"{where}: hallway cell at row {r}, column {c} lies on the map's edge; "
                "surround the hallway with walls"
            )


def _check_hiding_spot(walkable: np.ndarray, hide: tuple[int, int], where: str) -> None:
    """The hiding spot must touch a hallway cell."""
    n_rows, width = walkable.shape
    hr, hc = hide
    if not any(
        0 <= hr + dr < n_rows and 0 <= hc + dc < width and walkable[hr + dr, hc + dc]
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))
    ):
        raise ConfigError(f"{where}: the hiding spot 'H' must touch a hallway cell")


def _connected(walkable: np.ndarray) -> bool:
    cells = list(zip(*np.nonzero(walkable)))
    if not cells:
        return False
    seen = {cells[0]}
    stack = [cells[0]]
    while stack:
        r, c = stack.pop()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = (r + dr, c + dc)
            if 0 <= n[0] < walkable.shape[0] and 0 <= n[1] < walkable.shape[1]:
                if walkable[n] and n not in seen:
                    seen.add(n)
                    stack.append(n)
    return len(seen) == len(cells)


def line_of_sight(opaque: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Whether the segment between the centres of cells ``a`` and ``b`` crosses no opaque
    cell.

    Sampled densely (8 points per cell of length); the end cells themselves are not tested.
    """
    (r0, c0), (r1, c1) = a, b
    n = max(2, int(8 * max(abs(r1 - r0), abs(c1 - c0))) + 1)
    for t in np.linspace(0.0, 1.0, n)[1:-1]:
        r = int(np.floor(r0 + 0.5 + t * (r1 - r0)))
        c = int(np.floor(c0 + 0.5 + t * (c1 - c0)))
        if (r, c) not in (a, b) and opaque[r, c]:
            return False
    return True


def field_of_view(grid: GridMap, view_range_cells: float) -> np.ndarray:
    """Hallway cells seen from the hiding spot: within range and in line of sight,
    ``(rows, cols)`` bool."""
    seen = np.zeros(grid.shape, dtype=bool)
    opaque = grid.opaque()
    hr, hc = grid.hide
    for r, c in zip(*np.nonzero(grid.walkable)):
        in_range = np.hypot(r - hr, c - hc) <= view_range_cells
        if in_range and line_of_sight(opaque, grid.hide, (r, c)):
            seen[r, c] = True
    return seen


def cell_centre(row: int, col: int, n_rows: int, cell_size: float) -> tuple[float, float]:
    """Metres in the grid frame, x along columns, y up the rows (row 0 is the top)."""
    return ((col + 0.5) * cell_size, (n_rows - 1 - row + 0.5) * cell_size)


def grid_to_map(xy: np.ndarray, origin: tuple[float, float, float]) -> np.ndarray:
    """Points ``(..., 2)`` of the grid frame in the map frame (metres)."""
    x0, y0, yaw = origin
    c, s = np.cos(yaw), np.sin(yaw)
    xy = np.asarray(xy, dtype=np.float64)
    if yaw == 0.0:
        return xy + np.array([x0, y0])
    return np.stack([x0 + c * xy[..., 0] - s * xy[..., 1],
                     y0 + s * xy[..., 0] + c * xy[..., 1]], axis=-1)


def map_to_grid(xy: np.ndarray, origin: tuple[float, float, float]) -> np.ndarray:
    """Points ``(..., 2)`` of the map frame in the grid frame (metres)."""
    x0, y0, yaw = origin
    xy = np.asarray(xy, dtype=np.float64) - np.array([x0, y0])
    if yaw == 0.0:
        return xy
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * xy[..., 0] + s * xy[..., 1], -s * xy[..., 0] + c * xy[..., 1]],
                    axis=-1)


def cell_of_point(xy: np.ndarray, shape: tuple[int, int], cell_size: float,
                  origin: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """``(row, col)`` int arrays of the cells under map-frame points ``xy (..., 2)``, not
    clipped (a point off the grid gets an index outside ``shape``)."""
    q = map_to_grid(xy, origin) / cell_size
    col = np.floor(q[..., 0]).astype(np.int64)
    row = shape[0] - 1 - np.floor(q[..., 1]).astype(np.int64)
    return row, col


def grid_text(walkable: np.ndarray, hide: tuple[int, int], goal: tuple[int, int]) -> str:
    """The ASCII map of a grid: '#' wall, '.' hallway, 'G' goal, 'H' hiding spot."""
    chars = np.where(walkable, ".", "#").astype("<U1")
    chars[hide] = "H"
    chars[goal] = "G"
    return "".join("".join(row) + "\n" for row in chars)


def shortest_path(walkable: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list:
    """4-connected BFS path of cells from ``start`` to ``goal`` (both included), or []."""
    from collections import deque

    prev = {start: None}
    queue = deque([start])
    while queue:
        cur = queue.popleft()
        if cur == goal:
            path = []
            while cur is not None:
                path.append(cur)
                cur = prev[cur]
            return path[::-1]
        r, c = cur
        for n in ((r - 1, c), (r, c + 1), (r + 1, c), (r, c - 1)):
            if 0 <= n[0] < walkable.shape[0] and 0 <= n[1] < walkable.shape[1]:
                if walkable[n] and n not in prev:
                    prev[n] = cur
                    queue.append(n)
    return []
