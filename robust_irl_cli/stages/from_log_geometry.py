"""``rirl init --from LOG``'s geometry: where the listener is, which cell size the map asks
for, a goal, and the patroller's typical speed. Pure functions over a log's survey, its map
and its sightings (:mod:`stages.from_log` reads them).

* The listener is the range finder's frame (the LaserScans', else the sightings'), else the
  microphone's (the audio's ``header.frame_id``), else ``base_link``: the first of them the
  log's ``/tf_static`` chain places in the map frame, as the ingest places them.
* The cell size is the map's resolution when its hallways are one pixel wide (a map drawn at
  the model's scale), else the hallways' typical width (:func:`hallway_width`), rounded to
  0.1 m (or to the resolution, when that is coarser); the nearest candidate
  whose grid has the listener in a non-hallway cell beside the hallway is taken.
* The goal (only ``rirl attack`` uses it) is a placeholder: the hallway cell farthest, by
  steps, from the hiding spot.
* The typical speed is the median of the patroller's speeds over 1 s between its sightings,
  among those above 0.7 of the 90th percentile (the moving ones: turns and stops in place,
  and pairs that span one, are slower); None with fewer than :data:`MIN_PAIRS` pairs.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..domains.grid import cell_centre, cell_of_point, grid_to_map
from ..domains.occupancy import FREE, OccupancyGrid, resample
from ..errors import ConfigError
from ..logs.frames import Placement, resolve

SPEED_WINDOW_S = 1.0  # seconds between the two sightings of a speed
MIN_PAIRS = 20  # fewer speed pairs: no speed estimate
MOVING_SHARE = 0.7  # a pair faster than this share of the 90th percentile is moving
NEIGHBOURS = ((1, 0), (-1, 0), (0, 1), (0, -1))


@dataclass(frozen=True)
class Listener:
    """The listener's position ``xy`` (metres, map frame), the frame it is the origin of, what
    that frame is (``"the scanner's frame"``, ...) and how it was placed."""

    xy: tuple[float, float]
    frame: str
    what: str
    placement: Placement


def find_listener(candidates: list[tuple[str, str]], static, cfg) -> Listener | None:
    """The first of ``candidates`` ``(frame, what)`` that ``static`` (the log's /tf_static
    transforms) places in ``cfg.frames.map_frame``; None when none is."""
    for frame, what in candidates:
        if not frame or frame == cfg.frames.map_frame:
            continue
        placement, _root = resolve(frame, static, cfg)
        if placement is not None:
            x, y, _yaw = placement.transform.planar()
            return Listener((round(x, 4), round(y, 4)), frame, what, placement)
    return None


def hallway_width(occ: OccupancyGrid) -> float:
    """The hallways' typical width in pixels: the median, over the free space's medial ridge
    (the local maxima of its distance to the nearest pixel that is not free), of the shorter
    of the row and the column of free pixels through it (exact for hallways along the map's
    axes; a diagonal one reads up to 1.4 times wider). Raises ``ConfigError`` for a map with
    no free pixel."""
    free = occ.data == FREE
    if not free.any():
        raise ConfigError("the map has no free pixel (no hallway)")
    edt = ndimage.distance_transform_edt(free)
    ridge = free & (edt >= ndimage.maximum_filter(edt, size=3))
    runs = []
    for structure in ([[0, 0, 0], [1, 1, 1], [0, 0, 0]], [[0, 1, 0], [0, 1, 0], [0, 1, 0]]):
        labels, _ = ndimage.label(free, structure=structure)
        runs.append(np.bincount(labels.ravel())[labels[ridge]])
    return float(np.median(np.minimum(*runs)))


def cell_candidates(occ: OccupancyGrid) -> tuple[list[float], str]:
    """Cell sizes to try, the preferred first, and why it is preferred."""
    res = float(occ.resolution)
    width = hallway_width(occ)
    if width <= 1.5:
        first, why = res, f"the map's resolution ({res:g} m per pixel; its hallways are " \
                          "about one pixel wide)"
        step = res
    else:
        step = res * max(1, round(0.1 / res)) if res < 0.1 else res
        first = max(res, step * math.floor(width * res / step + 0.5))
        why = f"the map's hallways are about {width * res:.2g} m wide"
    k0 = round(first / step)
    ks = sorted({k for k in range(max(1, k0 // 2), 2 * k0 + 1)}, key=lambda k: (abs(k - k0), k))
    return [round(k * step, 9) for k in ks[:24]], why


def hallway_grid(occ: OccupancyGrid, cell: float, xy) -> tuple[np.ndarray, tuple[int, int]]:
    """The hallway cells ``(rows, cols)`` bool (the piece beside the hiding spot) and the
    hiding spot's cell, at ``cell`` metres. Raises ``ConfigError`` when the listener at
    ``xy`` is off the map, in a hallway cell, or not beside the hallway."""
    walkable = resample(occ, cell, 0.5, 0)
    row, col = cell_of_point(np.asarray(xy, dtype=np.float64), walkable.shape, cell,
                             tuple(occ.origin))
    r, c = int(row), int(col)
    where = f"({xy[0]:g}, {xy[1]:g})"
    if not (0 <= r < walkable.shape[0] and 0 <= c < walkable.shape[1]):
        raise ConfigError(f"the listener {where} lies outside the map")
    if walkable[r, c]:
        raise ConfigError(f"the listener {where} falls in a hallway cell of {cell:g} m; the "
                          "model's hiding spot is a non-hallway cell beside the hallway (a "
                          "robot standing in the hallway: mark its spot occupied in a copy of "
                          "the map and give it with --map)")
    labels, _ = ndimage.label(walkable)
    beside = [labels[r + dr, c + dc] for dr, dc in NEIGHBOURS
              if 0 <= r + dr < walkable.shape[0] and 0 <= c + dc < walkable.shape[1]
              and walkable[r + dr, c + dc]]
    if not beside:
        raise ConfigError(f"the listener {where} is not beside a hallway cell of {cell:g} m")
    sizes = {lab: int(np.count_nonzero(labels == lab)) for lab in set(beside)}
    return labels == max(sizes, key=lambda lab: (sizes[lab], -lab)), (r, c)


def pick_cell(occ: OccupancyGrid, xy) -> tuple[float, str, np.ndarray, tuple[int, int]]:
    """The cell size (with why, the hallway and the hiding spot's cell) nearest the preferred
    one whose grid places the listener at ``xy`` as the model needs. Raises ``ConfigError``
    (the preferred size's reason) when none does."""
    candidates, why = cell_candidates(occ)
    first_error = None
    for cell in candidates:
        try:
            walk, hide = hallway_grid(occ, cell, xy)
        except ConfigError as exc:
            first_error = first_error or exc
            continue
        if cell != candidates[0]:
            why += f"; {candidates[0]:g} m would not place the listener ({first_error}), " \
                   f"{cell:g} m is the nearest that does"
        return cell, why, walk, hide
    raise first_error


def farthest_cell(occ: OccupancyGrid, cell: float, walk: np.ndarray,
                  hide: tuple[int, int]) -> tuple[float, float]:
    """The centre (map frame, metres) of the hallway cell the most steps from ``hide``."""
    dist = np.full(walk.shape, -1, dtype=np.int64)
    queue = deque()
    for dr, dc in NEIGHBOURS:
        r, c = hide[0] + dr, hide[1] + dc
        if 0 <= r < walk.shape[0] and 0 <= c < walk.shape[1] and walk[r, c]:
            dist[r, c] = 0
            queue.append((r, c))
    while queue:
        r, c = queue.popleft()
        for dr, dc in NEIGHBOURS:
            a, b = r + dr, c + dc
            if 0 <= a < walk.shape[0] and 0 <= b < walk.shape[1] and walk[a, b] \
                    and dist[a, b] < 0:
                dist[a, b] = dist[r, c] + 1
                queue.append((a, b))
    r, c = np.unravel_index(int(np.argmax(dist)), dist.shape)
    centre = cell_centre(int(r), int(c), walk.shape[0], cell)
    x, y = grid_to_map(np.array(centre), tuple(occ.origin))
    return round(float(x), 4), round(float(y), 4)


@dataclass(frozen=True)
class Speed:
    """The typical speed (m/s) and what it was estimated from."""

    metres_per_second: float
    pairs: int
    moving: int


def typical_speed(t: np.ndarray, xy: np.ndarray) -> Speed | None:
    """The patroller's typical speed from its sightings at times ``t`` ``(m,)`` seconds and
    positions ``xy`` ``(m, 2)`` metres (see the module docstring)."""
    if t.size < 2:
        return None
    order = np.argsort(t, kind="stable")
    t, xy = t[order], xy[order]
    j = np.searchsorted(t, t + SPEED_WINDOW_S)
    i = np.flatnonzero(j < t.size)
    j = j[i]
    dt = t[j] - t[i]
    keep = dt < SPEED_WINDOW_S + 0.5  # no gap in between: the same pass through the view
    i, j, dt = i[keep], j[keep], dt[keep]
    if i.size < MIN_PAIRS:
        return None
    speed = np.linalg.norm(xy[j] - xy[i], axis=1) / dt
    top = float(np.percentile(speed, 90))
    if not top > 0.02:  # never moves in view
        return None
    moving = speed[speed > MOVING_SHARE * top]
    return Speed(float(np.median(moving)), int(i.size), int(moving.size))


def epoch_from_speed(cell: float, speed: Speed) -> float:
    """``cell / speed`` rounded to 0.1 s (at least 0.1 s)."""
    return max(0.1, round(cell / speed.metres_per_second, 1))


def f32(x: float) -> float:
    """A float32 message field as the number it was written as (5.6, not 5.599999904...)."""
    return float(f"{x:.7g}") if math.isfinite(x) else x
