"""Range finder math: exact ray casting in a grid, scan points, background, sightings."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from robust_irl_cli.sensors.rangefinder import (
    background_ranges,
    cast_scan,
    extract_sightings,
    scan_to_points,
)

KINECT = {
    "angle_min": -0.5, "angle_increment": 1.0 / 640, "n_beams": 640, "range_min": 0.45,
    "range_max": 8.0,
}


def room(rows: int = 10, cols: int = 12) -> np.ndarray:
    g = np.zeros((rows, cols), dtype=bool)
    g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = True
    return g


def march(opaque, cell, origin, angle, range_max, bodies=(), step=1e-3):
    """Reference: walk the ray in small steps, first point inside a wall or a body."""
    rows, cols = opaque.shape
    s = np.arange(0.0, range_max + step, step)
    x = origin[0] + s * math.cos(angle)
    y = origin[1] + s * math.sin(angle)
    c = np.floor(x / cell).astype(int)
    r = rows - 1 - np.floor(y / cell).astype(int)
    inside = (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
    blocked = np.zeros(s.size, dtype=bool)
    blocked[inside] = opaque[r[inside], c[inside]]
    for bx, by, br in bodies:
        blocked |= (x - bx) ** 2 + (y - by) ** 2 <= br * br
    hits = np.flatnonzero(blocked)
    return s[hits[0]] if hits.size else np.inf


# ---------------------------------------------------------------- cast_scan


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, math.pi, -math.pi / 2, 2.0])
def test_axis_aligned_beams_match_analytic_walls(yaw):
    g = room(10, 12)  # free interior x in [1, 11), y in [1, 9)
    for origin in [(3.5, 4.5), (1.25, 8.9), (10.99, 1.01), (6.0, 5.0)]:
        ranges = cast_scan(g, 1.0, origin, yaw, -yaw, math.pi / 2, 4, 0.0, 30.0)
        x, y = origin
        expected = [11.0 - x, 9.0 - y, x - 1.0, y - 1.0]  # east, north, west, south
        np.testing.assert_allclose(ranges, expected, rtol=0, atol=1e-6)
        assert ranges.dtype == np.float32


def test_cell_size_and_row_orientation():
    # One opaque cell in the top row's middle; 0.5 m cells. Row 0 is the top.
    g = np.zeros((4, 6), dtype=bool)
    g[0, 3] = True  # x in [1.5, 2.0), y in [1.5, 2.0)
    north = cast_scan(g, 0.5, (1.75, 0.1), 0.0, math.pi / 2, 1.0, 1, 0.0, 10.0)
    assert north[0] == pytest.approx(1.4, abs=1e-6)
    g2 = np.zeros((4, 6), dtype=bool)
    g2[3, 3] = True  # bottom row: y in [0, 0.5)
    assert cast_scan(g2, 0.5, (1.75, 1.9), 0.0, -math.pi / 2, 1.0, 1, 0.0,
                     10.0)[0] == pytest.approx(1.4, abs=1e-6)
    assert np.isinf(cast_scan(g, 0.5, (0.25, 0.1), 0.0, math.pi / 2, 1.0, 1, 0.0, 10.0)[0])


def test_oblique_beams_match_a_fine_ray_march():
    rng = np.random.default_rng(0)
    for trial in range(6):
        g = rng.random((15, 20)) < 0.15
        cell = [1.0, 0.5, 0.25][trial % 3]
        rows, cols = g.shape
        origin = np.array([rng.uniform(0, cols * cell), rng.uniform(0, rows * cell)])
        if trial == 5:
            origin = np.array([-2.0, rows * cell / 2])  # outside the map: beams enter it
        g[rows - 1 - int(origin[1] // cell) % rows, int(origin[0] // cell) % cols] = False
        bodies = [(origin[0] + 1.0, origin[1] + 0.5, 0.2)]
        n = 90
        ranges = cast_scan(g, cell, origin, 0.0, -math.pi, 2 * math.pi / n, n, 0.0, 12.0, bodies)
        for i in range(n):
            want = march(g, cell, origin, -math.pi + i * 2 * math.pi / n, 12.0, bodies)
            if np.isinf(want):
                assert np.isinf(ranges[i]), (trial, i)
            else:
                assert abs(ranges[i] - want) <= 1.5e-3, (trial, i, ranges[i], want)


def test_body_distance_and_range_limits():
    g = np.zeros((20, 20), dtype=bool)
    origin = (5.0, 5.0)
    # Beam straight at a body 3 m east, radius 0.25: hits at 2.75.
    r = cast_scan(g, 1.0, origin, 0.0, 0.0, 0.1, 1, 0.0, 10.0, bodies=[(8.0, 5.0, 0.25)])
    assert r[0] == pytest.approx(2.75, abs=1e-6)
    # A beam 0.1 m off the centre line (beam at angle phi): D cos phi - sqrt(R^2 - D^2 sin^2 phi).
    phi = 0.03
    r = cast_scan(g, 1.0, origin, phi, 0.0, 0.1, 1, 0.0, 10.0, bodies=[(8.0, 5.0, 0.25)])
    assert r[0] == pytest.approx(3 * math.cos(phi) - math.sqrt(0.0625 - 9 * math.sin(phi) ** 2),
                                 abs=1e-6)
    # Nothing within range_max: +inf; closer than range_min: -inf.
    assert np.isposinf(cast_scan(g, 1.0, origin, 0.0, 0.0, 0.1, 1, 0.0, 2.0,
                                 bodies=[(8.0, 5.0, 0.25)])[0])
    assert np.isneginf(cast_scan(g, 1.0, origin, 0.0, 0.0, 0.1, 1, 3.0, 8.0,
                                 bodies=[(8.0, 5.0, 0.25)])[0])
    # The nearer of wall and body wins.
    g[:, 7] = True
    assert cast_scan(g, 1.0, origin, 0.0, 0.0, 0.1, 1, 0.0, 10.0,
                     bodies=[(8.0, 5.0, 0.25)])[0] == pytest.approx(2.0)


def test_640_beams_well_under_10_ms():
    g = room(30, 40)
    args = (g, 1.0, (20.3, 15.7), 0.4, -0.5, 1.0 / 640, 640, 0.45, 30.0, [(24.0, 16.0, 0.2)])
    cast_scan(*args)
    best = min(_timed(cast_scan, *args) for _ in range(20))
    assert best < 5e-3, best


def _timed(f, *args):
    t0 = time.perf_counter()
    f(*args)
    return time.perf_counter() - t0


# ---------------------------------------------------------------- scan_to_points


def test_scan_to_points_lands_on_wall_faces():
    g = room(10, 12)
    origin, yaw = (4.2, 5.0), 0.0
    ranges = cast_scan(g, 1.0, origin, yaw, **KINECT)
    ranges[5] = np.inf
    ranges[7] = np.nan
    pts = scan_to_points(ranges, KINECT["angle_min"], KINECT["angle_increment"], origin, yaw)
    assert pts.shape == (int(np.isfinite(ranges).sum()), 2)
    # Facing east-ish: every return is on the east wall's face x = 11 (beams stay within y in
    # [1, 9)).
    np.testing.assert_allclose(pts[:, 0], 11.0, atol=1e-5)
    ang = np.arctan2(pts[:, 1] - origin[1], pts[:, 0] - origin[0])
    keep = np.isfinite(ranges)
    want = yaw + KINECT["angle_min"] + KINECT["angle_increment"] * np.arange(640)[keep]
    np.testing.assert_allclose(ang, want, atol=1e-9)


# ---------------------------------------------------------------- background


def test_background_ignores_a_passing_body_and_invalid_readings():
    g = room(10, 12)
    g[4, 6:] = False  # an opening: some beams see nothing within range
    origin = (2.5, 5.5)
    static = cast_scan(g, 1.0, origin, 0.0, **KINECT)
    assert np.any(np.isposinf(static)) and np.all(np.isfinite(static) | np.isposinf(static))
    rng = np.random.default_rng(1)
    scans = []
    for i in range(50):
        bodies = [(rng.uniform(4, 10), rng.uniform(2, 8), 0.2)] if i % 10 < 3 else []
        s = cast_scan(g, 1.0, origin, 0.0, **KINECT, bodies=bodies)
        s[rng.integers(640, size=20)] = np.nan
        scans.append(s)
    bg = background_ranges(np.asarray(scans))
    assert bg.shape == (640,)
    np.testing.assert_array_equal(bg, static.astype(np.float64))
    # A beam with no valid reading has no background.
    scans = np.asarray(scans)
    scans[:, 3] = np.nan
    assert np.isnan(background_ranges(scans)[3])


# ---------------------------------------------------------------- sightings


def _scan_with(bodies, origin=(2.5, 5.0), yaw=0.0, g=None):
    g = room(10, 14) if g is None else g
    bg = cast_scan(g, 1.0, origin, yaw, **KINECT)
    r = cast_scan(g, 1.0, origin, yaw, **KINECT, bodies=bodies)
    return r, bg


def _in_view(rng, origin=(2.5, 5.0)):
    """A body centre 1.5-7 m from the sensor, well inside the +-0.5 rad field of view."""
    d, bearing = rng.uniform(1.5, 7.0), rng.uniform(-0.4, 0.4)
    return np.asarray(origin) + d * np.array([math.cos(bearing), math.sin(bearing)])


def _sight(r, bg, origin=(2.5, 5.0), yaw=0.0, **kw):
    return extract_sightings(r, bg, KINECT["angle_min"], KINECT["angle_increment"], origin, yaw,
                             **kw)


def test_one_body_one_sighting_near_its_centre():
    rng = np.random.default_rng(2)
    radius = 0.2
    raw_err, corrected_err = [], []
    for _ in range(40):
        centre = _in_view(rng)
        r, bg = _scan_with([(*centre, radius)])
        raw = _sight(r, bg)
        fixed = _sight(r, bg, body_radius=radius)
        assert raw.shape == (1, 2) and fixed.shape == (1, 2)
        raw_err.append(np.linalg.norm(raw[0] - centre))
        corrected_err.append(np.linalg.norm(fixed[0] - centre))
    raw_err, corrected_err = np.asarray(raw_err), np.asarray(corrected_err)
    # The raw centroid sits on the near surface, about (pi/4) R in front of the centre.
    assert np.all(raw_err < radius)
    np.testing.assert_allclose(raw_err, math.pi / 4 * radius, rtol=0.1)
    # Corrected: exact points give the centre.
    assert np.all(corrected_err < 0.01 * radius), corrected_err.max()


def test_corrected_sighting_with_noisy_ranges():
    rng = np.random.default_rng(3)
    radius = 0.2
    errs = []
    for _ in range(40):
        centre = _in_view(rng)
        r, bg = _scan_with([(*centre, radius)])
        r = r + rng.normal(0.0, 0.01, size=r.size).astype(np.float32)
        s = _sight(r, bg, body_radius=radius)
        assert s.shape == (1, 2)
        errs.append(np.linalg.norm(s[0] - centre))
    assert max(errs) < 0.5 * radius, max(errs)


def test_two_bodies_two_sightings_none_without():
    centres = np.array([[6.0, 4.0], [7.0, 6.5]])
    r, bg = _scan_with([(*c, 0.2) for c in centres])
    s = _sight(r, bg, body_radius=0.2)
    assert s.shape == (2, 2)
    d = np.linalg.norm(s[:, None, :] - centres[None], axis=2)
    assert np.all(d.min(axis=0) < 0.1)  # each body has its sighting
    r, bg = _scan_with([])
    assert _sight(r, bg).shape == (0, 2)


def test_single_beam_blips_and_small_gaps_are_not_sightings():
    r, bg = _scan_with([])
    r = r.copy()
    r[100] = 3.0  # one beam: below min_beams
    r[300:304] = r[300:304] - 0.1  # shorter than the background by less than min_gap
    assert _sight(r, bg).shape == (0, 2)
    assert _sight(r, bg, min_beams=1).shape == (1, 2)


def test_full_circle_scan_wraps_round():
    g = np.zeros((20, 20), dtype=bool)
    origin = (10.0, 10.0)
    n = 360
    kw = {
        "angle_min": -math.pi, "angle_increment": 2 * math.pi / n, "n_beams": n,
        "range_min": 0.0, "range_max": 8.0,
    }
    centre = (7.0, 10.0)  # due west: straddles beam 0 and beam n-1
    bg = cast_scan(g, 1.0, origin, 0.0, **kw)
    r = cast_scan(g, 1.0, origin, 0.0, **kw, bodies=[(*centre, 0.3)])
    assert np.isfinite(r[0]) and np.isfinite(r[-1])
    s = extract_sightings(r, bg, kw["angle_min"], kw["angle_increment"], origin, 0.0,
                          body_radius=0.3)
    assert s.shape == (1, 2)
    np.testing.assert_allclose(s[0], centre, atol=0.01)
