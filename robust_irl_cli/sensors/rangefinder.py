"""Range finder math: a Kinect-like LaserScan in a grid map, and sightings from scans.

Coordinates. World metres, x east, y north. Grid row 0 is the TOP row, so cell
``(r, c)`` of a ``(rows, cols)`` map spans ``x in [c*cell, (c+1)*cell)`` and
``y in [(rows-1-r)*cell, (rows-r)*cell)``. Beam ``i`` points at the world angle
``yaw + angle_min + i * angle_increment`` (counter-clockwise from east).

Range values follow ROS REP 117: a finite value in ``[range_min, range_max]``
is a return; ``+inf`` means no return within ``range_max``; ``-inf`` a return
closer than ``range_min``; NaN (only ever in recorded data) an invalid reading.
Functions that consume scans use finite values only, except that
:func:`background_ranges` treats ``+inf`` as "far".
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def _beam_angles(n_beams: int, angle_min: float, angle_increment: float, yaw: float) -> np.ndarray:
    return float(yaw) + float(angle_min) + float(angle_increment) * np.arange(int(n_beams))


def cast_scan(
    opaque: np.ndarray,
    cell_size: float,
    origin_xy: Sequence[float],
    yaw: float,
    angle_min: float,
    angle_increment: float,
    n_beams: int,
    range_min: float,
    range_max: float,
    bodies: Sequence[Sequence[float]] | np.ndarray = (),
) -> np.ndarray:
    """Ranges ``(n_beams,)`` float32 of one scan from ``origin_xy`` against walls and bodies.

    Walls are the ``opaque`` cells (``(rows, cols)`` bool), traversed exactly
    (Amanatides-Woo, all beams at once); outside the map is empty space.
    ``bodies``: ``(B, 3)`` circles ``(x, y, radius)`` in metres. A beam returns
    the distance to the first wall face or body surface it meets: ``+inf`` if
    that is beyond ``range_max``, ``-inf`` if it is closer than ``range_min``
    (a sensor inside an opaque cell or a body returns 0, hence ``-inf`` when
    ``range_min > 0``). On a tie between two faces (a beam through a cell
    corner) the x face is crossed first.
    """
    grid = np.asarray(opaque, dtype=bool)
    cell = float(cell_size)
    ox, oy = (float(v) for v in origin_xy)
    ang = _beam_angles(n_beams, angle_min, angle_increment, yaw)
    dx, dy = np.cos(ang), np.sin(ang)
    hit = _wall_distances(grid, ox / cell, oy / cell, dx, dy, float(range_max) / cell) * cell
    b = np.asarray(bodies, dtype=np.float64).reshape(-1, 3)
    if b.size:
        hit = np.minimum(hit, _body_distances(b, ox, oy, dx, dy))
    out = np.where(hit > float(range_max), np.inf, hit)
    out = np.where(out < float(range_min), -np.inf, out)
    return out.astype(np.float32)


def _wall_distances(grid: np.ndarray, gx0: float, gy0: float, dx: np.ndarray, dy: np.ndarray,
                    t_max: float) -> np.ndarray:
    """Distance ``(n,)`` along each beam from ``(gx0, gy0)`` to the first face of an opaque
    cell of ``grid`` ``(rows, cols)``, ``inf`` if there is none within ``t_max``. Grid units
    (1 = one cell): x is the column, y the rows from the bottom; ``dx, dy`` ``(n,)`` are the
    beams' unit directions."""
    rows, cols = grid.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_x = np.where(dx != 0.0, 1.0 / dx, np.inf)
        inv_y = np.where(dy != 0.0, 1.0 / dy, np.inf)
    t_enter, t_exit = _map_entry(rows, cols, gx0, gy0, dx, dy, inv_x, inv_y)
    active = (t_enter < t_exit) & (t_enter <= t_max)
    t = np.where(active, t_enter, 0.0)
    ci, cj = _entry_cells(gx0 + t * dx, gy0 + t * dy, dx, dy, rows, cols)
    step_i = np.where(dx > 0, 1, -1)
    step_j = np.where(dy > 0, 1, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        next_x = np.where(dx > 0, ci + 1.0, ci.astype(np.float64))
        next_y = np.where(dy > 0, cj + 1.0, cj.astype(np.float64))
        t_next_x = np.where(dx != 0.0, (next_x - gx0) * inv_x, np.inf)
        t_next_y = np.where(dy != 0.0, (next_y - gy0) * inv_y, np.inf)
    t_delta_x = np.abs(inv_x)
    t_delta_y = np.abs(inv_y)
    wall_t = np.full(dx.size, np.inf)
    idx = np.flatnonzero(active)  # the beams still travelling
    for _ in range(rows + cols + 2):
        if idx.size == 0:
            break
        is_wall = grid[rows - 1 - cj[idx], ci[idx]]
        wall_t[idx[is_wall]] = t[idx[is_wall]]
        idx = idx[~is_wall]
        # Step to the next cell through the nearer face.
        go_x = t_next_x[idx] <= t_next_y[idx]
        ix, iy = idx[go_x], idx[~go_x]
        t[ix] = t_next_x[ix]
        ci[ix] += step_i[ix]
        t_next_x[ix] += t_delta_x[ix]
        t[iy] = t_next_y[iy]
        cj[iy] += step_j[iy]
        t_next_y[iy] += t_delta_y[iy]
        inside = (ci[idx] >= 0) & (ci[idx] < cols) & (cj[idx] >= 0) & (cj[idx] < rows)
        idx = idx[inside & (t[idx] <= t_max)]
    return wall_t


def _map_entry(rows: int, cols: int, gx0: float, gy0: float, dx: np.ndarray, dy: np.ndarray,
               inv_x: np.ndarray, inv_y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where each beam enters and leaves the map's box ``[0, cols] x [0, rows]`` (slab method),
    as distances ``(n,)`` along it; entry is 0 from inside, and entry >= exit for a beam that
    misses the box."""
    with np.errstate(divide="ignore", invalid="ignore"):
        tx1, tx2 = (0.0 - gx0) * inv_x, (cols - gx0) * inv_x
        ty1, ty2 = (0.0 - gy0) * inv_y, (rows - gy0) * inv_y
    # A beam parallel to an axis: the slab is everything or nothing.
    tx1 = np.where(dx == 0.0, np.where((gx0 >= 0) & (gx0 < cols), -np.inf, np.inf), tx1)
    tx2 = np.where(dx == 0.0, np.where((gx0 >= 0) & (gx0 < cols), np.inf, -np.inf), tx2)
    ty1 = np.where(dy == 0.0, np.where((gy0 >= 0) & (gy0 < rows), -np.inf, np.inf), ty1)
    ty2 = np.where(dy == 0.0, np.where((gy0 >= 0) & (gy0 < rows), np.inf, -np.inf), ty2)
    t_enter = np.maximum.reduce([np.minimum(tx1, tx2), np.minimum(ty1, ty2), np.zeros(dx.size)])
    t_exit = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
    return t_enter, t_exit


def _entry_cells(px: np.ndarray, py: np.ndarray, dx: np.ndarray, dy: np.ndarray, rows: int,
                 cols: int) -> tuple[np.ndarray, np.ndarray]:
    """The cell ``(column, row from the bottom)`` int64 ``(n,)`` each beam starts its
    traversal in, from its entry point ``(px, py)``: on a cell boundary, the cell it is
    moving into."""
    ci = np.floor(px)
    cj = np.floor(py)
    ci = np.where((dx < 0) & (px == ci), ci - 1, ci)
    cj = np.where((dy < 0) & (py == cj), cj - 1, cj)
    ci = np.clip(ci, 0, cols - 1).astype(np.int64)
    cj = np.clip(cj, 0, rows - 1).astype(np.int64)
    return ci, cj


def _body_distances(bodies: np.ndarray, ox: float, oy: float, dx: np.ndarray,
                    dy: np.ndarray) -> np.ndarray:
    """Distance ``(n,)`` in metres along each beam from ``(ox, oy)`` to the first surface of
    the circles ``bodies`` ``(B, 3)`` it meets (0 from inside one), ``inf`` if none."""
    ex, ey = bodies[:, 0] - ox, bodies[:, 1] - oy  # (B,)
    proj = dx[:, None] * ex + dy[:, None] * ey  # (n, B)
    perp2 = (ex * ex + ey * ey) - proj * proj
    disc = bodies[:, 2] ** 2 - perp2
    with np.errstate(invalid="ignore"):
        root = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
    near, far = proj - root, proj + root
    s = np.where(near >= 0.0, near, np.where(far >= 0.0, 0.0, np.inf))
    s = np.where(disc >= 0.0, s, np.inf)
    return s.min(axis=1)


def scan_to_points(
    ranges: np.ndarray,
    angle_min: float,
    angle_increment: float,
    origin_xy: Sequence[float],
    yaw: float,
) -> np.ndarray:
    """World coordinates ``(m, 2)`` of the finite returns of a scan, in beam order."""
    r = np.asarray(ranges, dtype=np.float64).ravel()
    ang = _beam_angles(r.size, angle_min, angle_increment, yaw)
    ok = np.isfinite(r)
    o = np.asarray(origin_xy, dtype=np.float64).reshape(2)
    return o + r[ok, None] * np.stack([np.cos(ang[ok]), np.sin(ang[ok])], axis=1)


def background_ranges(scans: np.ndarray, quantile: float = 0.9) -> np.ndarray:
    """Static background ``(n_beams,)`` per beam: a high quantile over ``(n_scans, n_beams)`` scans.

    ``+inf`` (no return) counts as the farthest value, so open space has an
    infinite background; NaN and ``-inf`` (invalid, too close) are ignored; a
    beam with no valid reading gets NaN. The quantile is an order statistic
    (no interpolation). Assumes a moving body covers each beam in fewer than
    ``1 - quantile`` of the scans.
    """
    x = np.asarray(scans, dtype=np.float64)
    x = np.atleast_2d(x)
    x = np.where(np.isnan(x) | (x == -np.inf), np.nan, x)
    if x.shape[0] == 0:
        return np.full(x.shape[1], np.nan)
    valid = ~np.isnan(x)
    out = np.full(x.shape[1], np.nan)
    cols = np.flatnonzero(valid.any(axis=0))
    if cols.size:
        out[cols] = np.nanquantile(x[:, cols], quantile, axis=0, method="higher")
    return out


def extract_sightings(
    ranges: np.ndarray,
    background: np.ndarray,
    angle_min: float,
    angle_increment: float,
    origin_xy: Sequence[float],
    yaw: float,
    *,
    min_gap: float = 0.3,
    min_beams: int = 2,
    max_cluster_gap: float = 0.3,
    body_radius: float = 0.0,
) -> np.ndarray:
    """Sightings ``(m, 2)`` in world coordinates: clusters of beams much shorter than the
    background.

    A beam is foreground when its range is finite and shorter than its
    (non-NaN) background by more than ``min_gap`` metres. Foreground beams
    form one cluster while they are adjacent (consecutive indices, wrapping
    round for a full 360 degree scan) and their return points are at most
    ``max_cluster_gap`` metres apart; each cluster of at least ``min_beams``
    beams gives one sighting.

    With ``body_radius = 0`` the sighting is the centroid of the cluster's
    points. The beams hit the body's near surface, so that centroid lies
    about ``(pi/4) R`` in front of the centre of a circular body of radius R
    (far field, dense beams); with ``body_radius = R > 0`` the sighting is
    instead the centre of a circle of radius R fitted to the points (least
    squares on ``|p - c| - R``, a few Gauss-Newton steps) started from the
    centroid moved ``(pi/4) R`` away from the sensor, keeping the start when
    the fit wanders more than R from it (too few or noisy points).
    """
    r = np.asarray(ranges, dtype=np.float64).ravel()
    bg = np.asarray(background, dtype=np.float64).ravel()
    if bg.shape != r.shape:
        raise ValueError(f"background has {bg.size} beams, the scan {r.size}")
    n = r.size
    o = np.asarray(origin_xy, dtype=np.float64).reshape(2)
    if n == 0:
        return np.zeros((0, 2))
    ang = _beam_angles(n, angle_min, angle_increment, yaw)
    with np.errstate(invalid="ignore"):
        fg = np.isfinite(r) & ~np.isnan(bg) & (r < bg - float(min_gap))
    pts = o + np.where(fg, r, 0.0)[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    full_circle = abs(angle_increment) * n >= 2.0 * math.pi - 1e-9
    # Break between consecutive beams i, i+1 unless both are foreground and close.
    nxt = np.roll(np.arange(n), -1)
    link = fg & fg[nxt] & (np.linalg.norm(pts[nxt] - pts, axis=1) <= float(max_cluster_gap))
    if not full_circle:
        link[-1] = False
    idx = np.flatnonzero(fg)
    if idx.size == 0:
        return np.zeros((0, 2))
    out = []
    for members in _clusters(idx, link, nxt):
        if len(members) < int(min_beams):
            continue
        p = pts[members]
        out.append(_body_centre(p, o, float(body_radius)) if body_radius > 0 else p.mean(axis=0))
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def _clusters(foreground: np.ndarray, link: np.ndarray, nxt: np.ndarray) -> list[list[int]]:
    """The beams of each cluster, in beam order: runs of ``foreground`` beam indices joined
    by ``link`` (``link[i]``: beam i and beam ``nxt[i]`` are one body)."""
    n = nxt.size
    # Clusters start at foreground beams not linked from their predecessor
    # (index -1 is the last beam: linked only on a full circle).
    starts = [int(i) for i in foreground if not link[i - 1]]
    if not starts:  # one cluster all round the circle
        starts = [int(foreground[0])]
        link = link.copy()
        link[starts[0] - 1] = False
    clusters = []
    for s in starts:
        members = [s]
        i = s
        while link[i] and len(members) < n:
            i = int(nxt[i])
            members.append(i)
        clusters.append(members)
    return clusters


def _body_centre(points: np.ndarray, origin: np.ndarray, radius: float) -> np.ndarray:
    """Centre of a circle of known radius through ``points`` on its side facing ``origin``."""
    centroid = points.mean(axis=0)
    u = centroid - origin
    norm = float(np.hypot(*u))
    if norm == 0.0:
        return centroid
    start = centroid + (math.pi / 4.0) * radius * u / norm
    c = start.copy()
    for _ in range(20):
        diff = c - points
        dist = np.hypot(diff[:, 0], diff[:, 1])
        if np.any(dist == 0.0):
            break
        res = dist - radius
        jac = diff / dist[:, None]
        step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        c = c + step
        if float(np.hypot(*step)) < 1e-12 * max(radius, 1.0):
            break
    if not np.all(np.isfinite(c)) or float(np.hypot(*(c - start))) > radius:
        return start
    # The mirror solution (behind the points, toward the sensor) is not a body.
    if float(np.dot(c - centroid, u)) < 0.0:
        return start
    return c


# ---------------------------------------------------------------------------------------
# The same extraction for a batch of scans at once.


def extract_sightings_batch(
    ranges: np.ndarray,
    background: np.ndarray,
    angle_min: np.ndarray,
    angle_increment: np.ndarray,
    origin_xy: Sequence[float],
    yaw: float,
    *,
    min_gap: float = 0.3,
    min_beams: int = 2,
    max_cluster_gap: float = 0.3,
    body_radius: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`extract_sightings` of every scan of a batch: ``ranges`` ``(B, n)``, the scans'
    ``angle_min`` and ``angle_increment`` ``(B,)``. Returns the scan index ``(m,)`` int64 and
    the sighting ``(m, 2)`` of every sighting, in scan order and, within a scan, in the order
    :func:`extract_sightings` gives them."""
    r = np.atleast_2d(np.asarray(ranges, dtype=np.float64))
    bg = np.asarray(background, dtype=np.float64).ravel()
    if bg.size != r.shape[1]:
        raise ValueError(f"background has {bg.size} beams, the scans {r.shape[1]}")
    b, n = r.shape
    o = np.asarray(origin_xy, dtype=np.float64).reshape(2)
    if n == 0 or b == 0:
        return np.zeros(0, np.int64), np.zeros((0, 2))
    amin = np.broadcast_to(np.asarray(angle_min, dtype=np.float64), (b,))
    inc = np.broadcast_to(np.asarray(angle_increment, dtype=np.float64), (b,))
    with np.errstate(invalid="ignore"):
        fg = np.isfinite(r) & ~np.isnan(bg) & (r < bg - float(min_gap))
    px, py = _batch_points(np.where(fg, r, 0.0), amin, inc, o, float(yaw))
    full_circle = np.abs(inc) * n >= 2.0 * math.pi - 1e-9
    dx, dy = np.roll(px, -1, axis=1) - px, np.roll(py, -1, axis=1) - py
    link = fg & np.roll(fg, -1, axis=1) & (np.sqrt(dx * dx + dy * dy) <= float(max_cluster_gap))
    link[:, -1] &= full_circle
    scan, members, first = _batch_clusters(fg, link, int(min_beams))
    if scan.size == 0:
        return scan, np.zeros((0, 2))
    pts = np.stack([px.ravel()[members], py.ravel()[members]], axis=1)
    if body_radius > 0:
        return scan, _body_centres(pts, first, o, float(body_radius))
    return scan, _centroids(pts, first)


def _batch_points(rr: np.ndarray, amin: np.ndarray, inc: np.ndarray, o: np.ndarray,
                  yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """World ``x``, ``y`` ``(B, n)`` of the ranges ``rr`` ``(B, n)`` (0 where not foreground)."""
    beams = np.arange(rr.shape[1])
    if np.all(amin == amin[0]) and np.all(inc == inc[0]):  # one geometry for the batch
        ang = yaw + float(amin[0]) + float(inc[0]) * beams
    else:
        ang = (yaw + amin)[:, None] + inc[:, None] * beams
    return o[0] + rr * np.cos(ang), o[1] + rr * np.sin(ang)


def _batch_clusters(fg: np.ndarray, link: np.ndarray, min_beams: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The clusters of at least ``min_beams`` beams of each scan (see :func:`_clusters`):
    their scan indices ``(K,)``, the flat beam indices (into ``fg.ravel()``) of their
    members ``(M,)``, cluster by cluster and each in :func:`_clusters`' order, and where each
    cluster's members begin ``(K+1,)``."""
    b, n = fg.shape
    starts = fg & ~np.roll(link, 1, axis=1)
    ring = fg.any(axis=1) & ~starts.any(axis=1)  # one cluster all round the circle
    starts[ring, 0] = True  # every beam is foreground there: it starts at beam 0
    cs = np.cumsum(starts, axis=1)
    per_scan = cs[:, -1]
    # Foreground beams before a scan's first start close its last cluster (round the seam).
    wraps = fg & (cs == 0)
    label = np.where(wraps, per_scan[:, None] - 1, cs - 1)
    base = np.concatenate([[0], np.cumsum(per_scan)])[:-1]
    cluster = (base[:, None] + label)[fg]
    beam = np.flatnonzero(fg)
    key = np.where(wraps[fg], beam % n + n, beam % n)  # seam beams after the cluster's start
    order = np.lexsort((key, cluster))
    cluster, beam = cluster[order], beam[order]
    size = np.bincount(cluster, minlength=int(base[-1] + per_scan[-1]) if b else 0)
    kept = size >= min_beams
    in_kept = kept[cluster]
    first = np.concatenate([[0], np.cumsum(size[kept])])
    scan_of = np.repeat(np.arange(b), per_scan)
    return scan_of[kept].astype(np.int64), beam[in_kept], first


def _centroids(pts: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Mean ``(K, 2)`` of each cluster's points (``pts`` ``(M, 2)``, clusters from
    ``first`` ``(K+1,)``), summed in member order."""
    counts = np.diff(first)
    ids = np.repeat(np.arange(counts.size), counts)
    sums = np.stack([np.bincount(ids, weights=pts[:, j], minlength=counts.size)
                     for j in range(2)], axis=1)
    return sums / counts[:, None]


def _body_centres(pts: np.ndarray, first: np.ndarray, origin: np.ndarray,
                  radius: float) -> np.ndarray:
    """:func:`_body_centre` of every cluster (``pts`` ``(M, 2)``, clusters from ``first``
    ``(K+1,)``): ``(K, 2)``."""
    centroid = _centroids(pts, first)
    u = centroid - origin
    norm = np.hypot(u[:, 0], u[:, 1])
    out = centroid.copy()
    go = np.flatnonzero(norm != 0.0)
    if go.size == 0:
        return out
    start = centroid[go] + (math.pi / 4.0) * radius * u[go] / norm[go, None]
    counts = np.diff(first)[go]
    c = start.copy()
    width = 1 << np.ceil(np.log2(counts)).astype(np.int64)  # padded per cluster size
    for w in np.unique(width):
        sel = np.flatnonzero(width == w)
        mask = np.arange(w) < counts[sel, None]
        src = (first[go[sel]][:, None] + np.arange(w))[mask]
        padded = np.zeros(mask.shape + (2,))
        padded[mask] = pts[src]
        c[sel] = _circle_gauss_newton(c[sel], padded, mask, radius)
    with np.errstate(invalid="ignore"):
        wander = np.hypot(c[:, 0] - start[:, 0], c[:, 1] - start[:, 1])
        behind = ((c - centroid[go]) * u[go]).sum(axis=1) < 0.0
        bad = ~np.all(np.isfinite(c), axis=1) | (wander > radius) | behind
    out[go] = np.where(bad[:, None], start, c)
    return out


def _circle_gauss_newton(c: np.ndarray, pts: np.ndarray, mask: np.ndarray,
                         radius: float) -> np.ndarray:
    """Up to 20 Gauss-Newton steps of each circle centre ``c`` ``(K, 2)`` toward least squares
    ``|p - c| - radius`` over its points ``pts`` ``(K, M, 2)`` (``mask`` ``(K, M)``), stopping
    each as :func:`_body_centre` does."""
    active = np.arange(c.shape[0])
    tol = 1e-12 * max(radius, 1.0)
    for _ in range(20):
        diff = c[active, None, :] - pts[active]
        dist = np.hypot(diff[..., 0], diff[..., 1])
        m = mask[active]
        touching = np.any(m & (dist == 0.0), axis=1)
        active, diff, dist, m = active[~touching], diff[~touching], dist[~touching], m[~touching]
        if active.size == 0:
            break
        with np.errstate(invalid="ignore", divide="ignore"):
            res = np.where(m, dist - radius, 0.0)
            jac = np.where(m[..., None], diff / dist[..., None], 0.0)
        step = _lstsq2(jac, -res, m)
        c[active] += step
        active = active[~(np.hypot(step[:, 0], step[:, 1]) < tol)]
        if active.size == 0:
            break
    return c


def _lstsq2(jac: np.ndarray, rhs: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``np.linalg.lstsq(jac[k], rhs[k])`` of each ``k``: ``jac`` ``(K, M, 2)``, ``rhs``
    ``(K, M)``, zero rows as padding. Through the normal equations where they are well
    conditioned, else by ``lstsq`` itself: ``(K, 2)``."""
    a = np.sum(jac[..., 0] * jac[..., 0], axis=1)
    b = np.sum(jac[..., 0] * jac[..., 1], axis=1)
    c = np.sum(jac[..., 1] * jac[..., 1], axis=1)
    g0 = np.sum(jac[..., 0] * rhs, axis=1)
    g1 = np.sum(jac[..., 1] * rhs, axis=1)
    det = a * c - b * b
    good = np.isfinite(det) & (det > 1e-8 * (a + c) ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        step = np.stack([(c * g0 - b * g1) / det, (a * g1 - b * g0) / det], axis=1)
    for k in np.flatnonzero(~good):
        rows = mask[k]
        step[k], *_ = np.linalg.lstsq(jac[k][rows], rhs[k][rows], rcond=None)
    return step
