"""The domain map: hallway or corridor, hiding spot and field of view, goal, the patrol route."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

from ..domains import Domain


def plot_domain(domain: Domain, route: list[tuple[int, int]]):
    """Draw the map in metres with the route (a list of (state, action)) as arrows."""
    if domain.kind == "patrol":
        return _plot_patrol(domain, route)
    return _plot_corridor(domain, route)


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


def _plot_patrol(domain: Domain, route):
    grid = domain.grid
    cell = domain.cell_size
    rows, cols = grid.shape
    fig, ax = plt.subplots(figsize=(max(6, cols * 0.55), max(3.5, rows * 0.6)))
    seen_cells = {tuple(c) for c, v in zip(domain.cells, domain.geometry.in_view) if v}
    for r in range(rows):
        for c in range(cols):
            x, y = c * cell, (rows - 1 - r) * cell
            if grid.walkable[r, c]:
                face = "#fff3b0" if (r, c) in seen_cells else "white"
            elif (r, c) == grid.hide:
                face = "#d9f2d9"
            else:
                face = "#555555"
            ax.add_patch(Rectangle((x, y), cell, cell, facecolor=face, edgecolor="#bbbbbb", lw=0.5))
    hx, hy = domain.geometry.listener
    ax.plot(hx, hy, "^", color="tab:green", ms=12, label="learner's hiding spot (listener)")
    gr, gc = grid.goal
    ax.plot((gc + 0.5) * cell, (rows - 1 - gr + 0.5) * cell, "*", color="tab:red", ms=16,
            label="goal")
    ax.add_patch(Rectangle((0, 0), 0, 0, facecolor="#fff3b0", edgecolor="#bbbbbb",
                           label="range finder's field of view"))
    # headings offset the two directions of travel so back-and-forth routes stay readable
    offsets = 0.15 * cell * np.stack([np.cos(domain.geometry.headings - np.pi / 2),
                                      np.sin(domain.geometry.headings - np.pi / 2)], axis=1)
    _route_arrows(ax, domain, route, offsets, "optimal patrol route (true reward)")
    ax.set_xlim(0, cols * cell)
    ax.set_ylim(0, rows * cell)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{domain.name}: hallway, learner, goal and the patroller's optimal route")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2, fontsize=8, frameon=False)
    return fig


def _plot_corridor(domain: Domain, route):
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
    _route_arrows(ax, domain, route, offsets, "optimal patrol route (true reward)")
    ax.set_xlim(min(0, lx) - cell, n * cell + cell)
    ax.set_ylim(min(-cell, ly - cell), max(cell, ly + cell))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{domain.name}: corridor, listener and the drone's optimal route")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.55), ncol=2, fontsize=8, frameon=False)
    return fig

