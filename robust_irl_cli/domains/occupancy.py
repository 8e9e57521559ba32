"""Occupancy grids (a ROS ``nav_msgs/OccupancyGrid``, a map_server image) and the patrol's
cells made from them. Pure functions over arrays: reading files and logs is ``logs/``'s.

Conventions are ROS's. A value is ``-1`` (unknown) or an occupancy from ``0`` (free) to
``100`` (occupied). ``data[i, j]`` is the pixel ``i`` rows up from the origin's edge and
``j`` columns along (row-major from ``(0, 0)``, as the message stores it, so the image's
*last* row is ``data[0]``). ``origin = (x, y, yaw)`` is the pose in the map frame of the
outer lower-left corner of pixel ``(0, 0)``; ``resolution`` is metres per pixel.

Pixels to occupancy follow nav2_map_server's ``map_io.cpp`` exactly (see
:func:`occupancy_from_image`). Resampling to cells of ``cell_size`` metres
(:func:`resample`): the cells are laid from the origin along the image's axes, the pixel
whose centre falls in a cell belongs to it, and a cell is hallway when its free pixels cover
at least ``free_fraction`` of its area (pixels beyond the image count as unknown). The
grid keeps the map's origin, yaw included: cell centres are rotated into the map frame,
and the four headings turn with the image's axes. Cost: ``O(pixels)`` time, numpy over
strips of :data:`STRIP_PIXELS` pixels (no float or int32 copy of the whole image), memory of
the image plus one row of cells per pixel row; nothing is quadratic in the number of cells.
The resampled grid may have at most :data:`MAX_GRID_CELLS` cells (rows x columns, counted
before resampling); a finer one is refused naming ``domain.cell_size``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..errors import ConfigError
from .grid import GridMap, cell_of_point, grid_to_map

UNKNOWN, FREE, OCCUPIED = -1, 0, 100
MODES = ("trinary", "scale", "raw")
MAX_GRID_CELLS = 1_000_000
"""The most cells (rows x columns) a map's resampled grid may have: a patrol of a million
cells is four million states; an 8000 x 8000 pixel map in 0.05 m cells would be 64 million."""
STRIP_PIXELS = 1 << 20  # pixels converted at a time (float64 temporaries of 8 MiB)


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A map as ``nav_msgs/OccupancyGrid`` holds it.

    Attributes:
        data: ``(height, width)`` int8, see the module docstring for the order.
        resolution: metres per pixel.
        origin: ``(x, y, yaw)``: metres, metres, radians.
        frame_id: the frame the origin is given in.
    """

    data: np.ndarray
    resolution: float
    origin: tuple[float, float, float]
    frame_id: str = "map"

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape

    def same_map(self, other: OccupancyGrid) -> bool:
        """Same pixels, resolution, origin and frame (a republished map is the same map)."""
        return (self.data.shape == other.data.shape and bool(np.array_equal(self.data, other.data))
                and self.resolution == other.resolution
                and tuple(self.origin) == tuple(other.origin) and self.frame_id == other.frame_id)


def occupancy_from_image(pixels: np.ndarray, max_value: float, *, mode: str, negate: bool,
                         free_thresh: float, occupied_thresh: float) -> np.ndarray:
    """Occupancy ``(height, width)`` int8 (message order: the image's last row first) of an
    image's pixels, as nav2_map_server loads them.

    Args:
        pixels: ``(height, width)`` grey, or ``(height, width, C)`` with ``C`` 2 (grey,
            alpha), 3 (RGB) or 4 (RGBA); the image's first row is its top.
        max_value: a full channel (255 for 8 bits, 65535 for 16).

    With ``shade`` the mean of R, G and B over ``max_value`` (a grey channel stands for all
    three) and ``occ = shade`` if ``negate`` else ``1 - shade``: ``trinary``: ``100`` where
    ``occ > occupied_thresh``, ``0`` where ``occ < free_thresh``, else ``-1``; an image with
    alpha averages the alpha in with R, G and B first. ``scale``: a pixel that is not
    opaque is ``-1``, then as trinary but in between ``rint(100 (occ - free_thresh) /
    (occupied_thresh - free_thresh))``. ``raw``: ``round(255 shade)`` where that is 0..100,
    else ``-1`` (``negate`` does not apply, as in nav2).
    """
    pixels = np.asarray(pixels)
    h = pixels.shape[0]
    out = np.empty(pixels.shape[:2], dtype=np.int8)
    step = max(1, STRIP_PIXELS // max(1, int(np.prod(pixels.shape[1:]))))
    for y0 in range(0, h, step):
        y1 = min(h, y0 + step)
        out[h - y1:h - y0] = _occupancy_rows(pixels[y0:y1], max_value, mode, negate,
                                             free_thresh, occupied_thresh)[::-1]
    return out


def _occupancy_rows(pixels: np.ndarray, max_value: float, mode: str, negate: bool,
                    free_thresh: float, occupied_thresh: float) -> np.ndarray:
    """:func:`occupancy_from_image` of a strip of rows, in the image's order (top first)."""
    p = np.asarray(pixels, dtype=np.float64)
    if p.ndim == 2:
        p = p[..., None]
    n_channels = p.shape[-1]
    has_alpha = n_channels in (2, 4)
    colour = p[..., :-1] if has_alpha else p
    rgb_sum = colour.sum(axis=-1) * (3.0 / colour.shape[-1])
    alpha = p[..., -1] if has_alpha else None
    if mode == "trinary" and has_alpha:
        shade = (rgb_sum + alpha) / 4.0 / max_value
    else:
        shade = rgb_sum / 3.0 / max_value
    if mode == "raw":
        value = np.floor(shade * 255.0 + 0.5)  # std::round, on non-negative values
        out = np.where((value >= FREE) & (value <= OCCUPIED), value, UNKNOWN)
        return out.astype(np.int8)
    occ = shade if negate else 1.0 - shade
    out = np.full(occ.shape, UNKNOWN, dtype=np.float64)
    if mode == "scale":
        out = np.rint((occ - free_thresh) / (occupied_thresh - free_thresh) * 100.0)
    out = np.where(occ < free_thresh, FREE, out)
    out = np.where(occupied_thresh < occ, OCCUPIED, out)
    if mode == "scale" and alpha is not None:
        out = np.where(alpha != max_value, UNKNOWN, out)
    return out.astype(np.int8)


def _run_starts(index: np.ndarray) -> np.ndarray:
    """Where each run of equal values of a non-decreasing ``index`` starts."""
    return np.flatnonzero(np.r_[True, index[1:] != index[:-1]])


def free_fractions(occ: OccupancyGrid, cell_size: float, free_occupancy: int = 0) -> np.ndarray:
    """``(rows, cols)`` float: the fraction of each cell's area covered by free pixels (value
    ``0 .. free_occupancy``), rows top first (the ASCII order). Needs ``cell_size`` no
    smaller than the map's resolution."""
    res = float(occ.resolution)
    if cell_size < res * (1 - 1e-9):
        raise ConfigError(f"domain.cell_size: {cell_size:g} m is finer than the map's "
                          f"resolution ({res:g} m per pixel); use cells of at least one pixel")
    h, w = occ.data.shape
    if not h or not w:
        raise ConfigError(f"the map is empty ({w} x {h} cells)")
    col_of = np.floor((np.arange(w) + 0.5) * res / cell_size).astype(np.int64)
    row_of = np.floor((np.arange(h) + 0.5) * res / cell_size).astype(np.int64)
    rows, cols = int(row_of[-1]) + 1, int(col_of[-1]) + 1
    if rows * cols > MAX_GRID_CELLS:
        raise ConfigError(f"domain.cell_size: {cell_size:g} m cells make the map's "
                          f"{w} x {h} pixels a grid of {cols} x {rows} cells ({rows * cols}), "
                          f"more than the {MAX_GRID_CELLS} a patrol map may have "
                          "(domains.occupancy.MAX_GRID_CELLS): give larger cells "
                          "(domain.cell_size)")
    col_starts = _run_starts(col_of)
    by_row = np.empty((h, col_starts.size), dtype=np.int32)
    step = max(1, STRIP_PIXELS // w)
    for y0 in range(0, h, step):  # the free mask a strip at a time
        strip = occ.data[y0:y0 + step]
        free = (strip >= FREE) & (strip <= free_occupancy)
        by_row[y0:y0 + step] = np.add.reduceat(free, col_starts, axis=1, dtype=np.int32)
    counts = np.add.reduceat(by_row, _run_starts(row_of), axis=0)
    return (counts * (res / cell_size) ** 2)[::-1]


def resample(occ: OccupancyGrid, cell_size: float, free_fraction: float,
             free_occupancy: int = 0) -> np.ndarray:
    """``(rows, cols)`` bool, the hallway cells (top row first): free area >= ``free_fraction``
    of the cell. Cell ``(rows - 1, 0)`` has its lower-left corner at the map's origin."""
    return free_fractions(occ, cell_size, free_occupancy) >= free_fraction - 1e-9


def _locate(xy, shape, cell_size, origin, key: str) -> tuple[int, int]:
    with np.errstate(all="ignore"):  # a point 1e300 m away: outside, not a numpy warning
        row, col = cell_of_point(np.asarray(xy, dtype=np.float64), shape, cell_size, origin)
    r, c = int(row), int(col)
    if not (0 <= r < shape[0] and 0 <= c < shape[1]):
        raise ConfigError(f"{key}: ({xy[0]:g}, {xy[1]:g}) lies outside the map")
    return r, c


def metric_grid(occ: OccupancyGrid, cell_size: float, *, free_fraction: float,
                free_occupancy: int, hiding_spot, goal, where: str = "domain.patrol",
                source: str = "the map") -> GridMap:
    """The patrol's grid from an occupancy grid, with the hiding spot and goal given in
    metres in the map frame (``where``: the config section the errors name; ``source``:
    what the map is, for the errors).

    The hallway is the connected piece (4-neighbours) that holds the goal: free islands
    elsewhere (behind windows, mapping noise) are dropped. The hiding spot must be a
    non-hallway cell beside it. A hallway that reaches the image's edge gets a ring of wall
    cells around the grid (its origin moves out by one cell).
    """
    walkable = resample(occ, cell_size, free_fraction, free_occupancy)
    origin = tuple(float(v) for v in occ.origin)
    hide = _locate(hiding_spot, walkable.shape, cell_size, origin, f"{where}.hiding_spot")
    g = _locate(goal, walkable.shape, cell_size, origin, f"{where}.goal")
    if not walkable[g]:
        raise ConfigError(f"{where}.goal: ({goal[0]:g}, {goal[1]:g}) falls in cell (row {g[0]}, "
                          f"column {g[1]}) of {source}, which is not hallway (less than "
                          f"{free_fraction:g} of it is free)")
    if walkable[hide]:
        raise ConfigError(f"{where}.hiding_spot: ({hiding_spot[0]:g}, {hiding_spot[1]:g}) falls "
                          f"in a hallway cell (row {hide[0]}, column {hide[1]}) of {source}; the "
                          "hiding spot must be a non-hallway cell beside the hallway")
    labels, _ = ndimage.label(walkable)
    walkable = labels == labels[g]
    r, c = hide
    beside = [(r + dr, c + dc) for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))]
    if not any(0 <= a < walkable.shape[0] and 0 <= b < walkable.shape[1] and walkable[a, b]
               for a, b in beside):
        raise ConfigError(f"{where}.hiding_spot: ({hiding_spot[0]:g}, {hiding_spot[1]:g}) is not "
                          f"beside the hallway that holds the goal in {source}")
    if walkable[[0, -1], :].any() or walkable[:, [0, -1]].any():
        walkable = np.pad(walkable, 1)
        hide, g = (hide[0] + 1, hide[1] + 1), (g[0] + 1, g[1] + 1)
        x, y = grid_to_map(np.array([-cell_size, -cell_size]), origin)
        origin = (float(x), float(y), origin[2])
    return GridMap(walkable, hide, g, ascii_rows(walkable, hide, g), origin)


def ascii_rows(walkable: np.ndarray, hide: tuple[int, int], goal: tuple[int, int]
               ) -> tuple[str, ...]:
    """``grid.grid_text``'s rows ('#' wall, '.' hallway, 'H', 'G'), made as one byte array
    (a string per row, not per cell)."""
    chars = np.where(walkable, ord("."), ord("#")).astype(np.uint8)
    chars[hide], chars[goal] = ord("H"), ord("G")
    lines = np.concatenate([chars, np.full((chars.shape[0], 1), ord("\n"), np.uint8)], axis=1)
    return tuple(lines.tobytes().decode("ascii").splitlines())


def grid_occupancy(grid: GridMap, cell_size: float, frame_id: str = "map") -> OccupancyGrid:
    """The occupancy grid of a patrol grid, one pixel per cell: hallway free (0), everything
    else occupied (100), the hiding spot too (the learner stands there, and so resampling
    it at ``cell_size`` gives the grid back)."""
    data = np.where(grid.walkable, FREE, OCCUPIED).astype(np.int8)
    return OccupancyGrid(data[::-1].copy(), float(cell_size), tuple(grid.origin), frame_id)
