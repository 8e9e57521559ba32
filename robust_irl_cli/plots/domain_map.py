"""The domain map: hallway or corridor, hiding spot and field of view, goal, the patrol route."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.patches import Rectangle
from matplotlib.transforms import Affine2D

from ..domains import Domain
from ..domains.grid import grid_to_map
from ..domains.occupancy import OccupancyGrid

HALL_OVER_IMAGE = "#bfdcff"  # hallway cells drawn over an occupancy grid


TRUE_ROUTE = "optimal patrol route (true reward)"


def plot_domain(domain: Domain, route: list[tuple[int, int]],
                occupancy: OccupancyGrid | None = None, route_label: str = TRUE_ROUTE,
                title: str | None = None):
    """Draw the map in metres (map frame) with the route (a list of (state, action)) as
    arrows labelled ``route_label``; a patrol map read from an occupancy grid
    (``occupancy``: a map_server map or a log's ``/map``) is drawn underneath its cells."""
    if domain.kind == "patrol":
        fig = _plot_patrol(domain, route, occupancy, route_label)
    else:
        fig = _plot_corridor(domain, route, route_label)
    if title is not None:
        fig.axes[0].set_title(title)
    return fig


def _route_arrows(ax, domain: Domain, route, offsets: np.ndarray, label: str) -> None:
    pos = domain.geometry.positions + offsets
    for s, a in route:
        s_next = domain.most_likely_successor(s, a)
        x0, y0 = pos[s]
        x1, y1 = pos[s_next]
        if (x0, y0) != (x1, y1):
            arrow = dict(arrowstyle="-|>", color="tab:blue", lw=1.6, shrinkA=2, shrinkB=2)
            ax.annotate("", xy=(x1, y1), xytext=(x0, y0), arrowprops=arrow)
    xs = [pos[s][0] for s, _ in route]
    ys = [pos[s][1] for s, _ in route]
    ax.plot(xs, ys, ".", color="tab:blue", ms=3, label=label)


def _frame(ax, origin) -> Affine2D:
    """The transform from a grid's own frame (metres) to the axes' map frame."""
    x0, y0, yaw = origin
    return Affine2D().rotate(yaw).translate(x0, y0) + ax.transData


def _occupancy_image(ax, occ: OccupancyGrid) -> None:
    """The occupancy grid in greys: free white, occupied black, unknown mid grey."""
    data = occ.data.astype(np.float64)
    shade = np.where(data < 0, 0.6, 1.0 - np.clip(data, 0, 100) / 100.0)
    h, w = data.shape
    extent = (0.0, w * occ.resolution, 0.0, h * occ.resolution)
    ax.imshow(shade, cmap="gray", vmin=0.0, vmax=1.0, origin="lower", extent=extent,
              interpolation="nearest", transform=_frame(ax, occ.origin), zorder=0)


def _cell_colours(domain: Domain, over_image: bool) -> tuple[list, list]:
    """Rectangles (grid frame) and face colours of the cells to draw: every cell of an ASCII
    map; over an occupancy image the hallway and the hiding spot only."""
    grid, cell = domain.grid, domain.cell_size
    rows, _ = grid.shape
    seen = np.zeros(grid.shape, dtype=bool)
    seen[domain.cells[domain.geometry.in_view, 0], domain.cells[domain.geometry.in_view, 1]] = True
    patches, faces = [], []
    for r, c in np.ndindex(grid.shape):
        if grid.walkable[r, c]:
            face = "#fff3b0" if seen[r, c] else (HALL_OVER_IMAGE if over_image else "white")
        elif (r, c) == grid.hide:
            face = "#d9f2d9"
        elif over_image:
            continue
        else:
            face = "#555555"
        patches.append(Rectangle((c * cell, (rows - 1 - r) * cell), cell, cell))
        faces.append(face)
    return patches, faces


def _plot_patrol(domain: Domain, route, occupancy: OccupancyGrid | None = None,
                 route_label: str = TRUE_ROUTE):
    grid = domain.grid
    cell = domain.cell_size
    rows, cols = grid.shape
    fig, ax = plt.subplots(figsize=(min(16, max(6, cols * 0.55)), min(12, max(3.5, rows * 0.6))))
    frame = _frame(ax, grid.origin)
    if occupancy is not None:
        _occupancy_image(ax, occupancy)
    patches, faces = _cell_colours(domain, occupancy is not None)
    edge = "#bbbbbb" if rows * cols <= 5000 else "none"
    alpha = 0.75 if occupancy is not None else 1.0
    ax.add_collection(PatchCollection(patches, facecolors=faces, edgecolors=edge, linewidths=0.5,
                                      alpha=alpha, transform=frame, zorder=1))
    hx, hy = domain.geometry.listener
    ax.plot(hx, hy, "^", color="tab:green", ms=12, label="learner's hiding spot (listener)")
    gr, gc = grid.goal
    goal = grid_to_map(np.array([(gc + 0.5) * cell, (rows - 1 - gr + 0.5) * cell]), grid.origin)
    ax.plot(goal[0], goal[1], "*", color="tab:red", ms=16, label="goal")
    ax.add_patch(Rectangle((0, 0), 0, 0, facecolor="#fff3b0", edgecolor="#bbbbbb",
                           label="range finder's field of view"))
    if occupancy is not None:
        ax.add_patch(Rectangle((0, 0), 0, 0, facecolor=HALL_OVER_IMAGE, edgecolor="#bbbbbb",
                               label="hallway cells (over the occupancy grid)"))
    # headings offset the two directions of travel so back-and-forth routes stay readable
    offsets = 0.15 * cell * np.stack([np.cos(domain.geometry.headings - np.pi / 2),
                                      np.sin(domain.geometry.headings - np.pi / 2)], axis=1)
    _route_arrows(ax, domain, route, offsets, route_label)
    _limits(ax, grid, cell, occupancy)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, map frame)")
    ax.set_ylabel("y (m, map frame)")
    ax.set_title(f"{domain.name}: hallway, learner, goal and the patroller's optimal route")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2, fontsize=8, frameon=False)
    return fig


def _limits(ax, grid, cell: float, occupancy: OccupancyGrid | None) -> None:
    """Axis limits around the grid's (and the image's) corners in the map frame."""
    rows, cols = grid.shape
    corners = [grid_to_map(np.array([[0, 0], [cols * cell, 0], [0, rows * cell],
                                     [cols * cell, rows * cell]], dtype=float), grid.origin)]
    if occupancy is not None:
        h, w = occupancy.data.shape
        wm, hm = w * occupancy.resolution, h * occupancy.resolution
        corners.append(grid_to_map(np.array([[0, 0], [wm, 0], [0, hm], [wm, hm]]),
                                   occupancy.origin))
    pts = np.concatenate(corners)
    ax.set_xlim(pts[:, 0].min(), pts[:, 0].max())
    ax.set_ylim(pts[:, 1].min(), pts[:, 1].max())


def _plot_corridor(domain: Domain, route, route_label: str = TRUE_ROUTE):
    cell = domain.cell_size
    xs = domain.geometry.positions[:, 0]
    n = int(round(xs.max() / cell + 0.5))
    lx, ly = domain.geometry.listener
    fig, ax = plt.subplots(figsize=(max(7, n * 0.45), 3.2))
    for i in range(n):
        ax.add_patch(Rectangle((i * cell, -0.5 * cell), cell, cell, facecolor="white",
                               edgecolor="#888888"))
    ax.plot(lx, ly, "^", color="tab:green", ms=12, label="learner (listener)")
    offsets = np.stack([np.zeros_like(xs), 0.2 * cell * np.cos(domain.geometry.headings)], axis=1)
    _route_arrows(ax, domain, route, offsets, route_label)
    ax.set_xlim(min(0, lx) - cell, n * cell + cell)
    ax.set_ylim(min(-cell, ly - cell), max(cell, ly + cell))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{domain.name}: corridor, listener and the drone's optimal route")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.55), ncol=2, fontsize=8, frameon=False)
    return fig

