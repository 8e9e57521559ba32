"""The vectorised ingest math against the per-epoch and per-scan reference code: the batched
sound fits (``fit_sound_curves``) against ``fit_sound_curve``, and the batched LaserScan
extraction (``extract_sightings_batch``) against ``extract_sightings``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robust_irl_cli.sensors.rangefinder import (
    cast_scan,
    extract_sightings,
    extract_sightings_batch,
)
from robust_irl_cli.sensors.sound import REASONS, curve_intensity, motion_curve
from robust_irl_cli.sensors.sound_fit import fit_sound_curve
from robust_irl_cli.sensors.sound_fit_batch import fit_sound_curves

LISTENER = np.array([0.5, -0.5])
MOVES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [0.0, 0.0]])


def _motion_epoch(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A one-cell move or hover 1-15 m away, seen over a random part of the epoch, noisy."""
    while True:
        p0 = rng.integers(-10, 11, size=2) + 0.5
        p1 = p0 + MOVES[rng.integers(len(MOVES))]
        if 1.0 <= min(np.linalg.norm(p0 - LISTENER), np.linalg.norm(p1 - LISTENER)) <= 15.0:
            break
    truth = motion_curve(p0, p1, LISTENER)
    tau = rng.uniform(0.0, 0.7) + rng.uniform(0.05, 0.3) * np.sort(rng.uniform(size=n))
    y = curve_intensity(tau, truth, 1.0)
    return tau, y + rng.uniform(0.0, 0.3) * y.max() * rng.normal(size=n)


def _odd_epochs(rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """Epochs that test every way out of the fit: empty, too few, non-finite samples, two
    distinct times, flat, all negative, all zero, pure noise, duplicated times, unsorted."""
    tau = np.arange(20) / 20
    good = curve_intensity(tau, np.array([1.0, 2.0, 9.0]), 1.0)
    with_nan = good.copy()
    with_nan[[2, 5]] = [np.nan, np.inf]
    perm = rng.permutation(20)
    return [
        (np.array([]), np.array([])), (tau[:3], good[:3]), (tau[:7], good[:7]),
        (tau, np.full(20, np.nan)), (np.repeat([0.1, 0.2], 10), good), (tau, -good),
        (tau, np.zeros(20)), (tau, np.full(20, 0.04)), (tau, with_nan),
        (tau, 1e-3 * rng.normal(size=20)), (np.repeat(tau[:10], 2), np.repeat(good[:10], 2)),
        (tau[perm], good[perm]), (tau * 1e200, good), (tau, good * 1e-300), (tau, good * 1e300),
        (np.concatenate([tau, [np.nan] * 5]), np.concatenate([good, [1.0] * 5])),
    ]


def _flatten(epochs):
    tau = np.concatenate([e[0] for e in epochs])
    y = np.concatenate([e[1] for e in epochs])
    off = np.concatenate([[0], np.cumsum([e[0].size for e in epochs])]).astype(np.int64)
    return tau, y, off


@pytest.fixture(scope="module")
def sound_epochs():
    rng = np.random.default_rng(12)
    epochs = [_motion_epoch(rng, int(rng.integers(4, 400))) for _ in range(400)]
    odd = _odd_epochs(rng)
    return epochs[:150] + odd + epochs[150:] + odd


def test_batched_sound_fits_match_the_per_epoch_fits(sound_epochs):
    tau, y, off = _flatten(sound_epochs)
    batch = fit_sound_curves(tau, y, off, 1.0, min_samples=8)
    ref = [fit_sound_curve(t, i, 1.0, min_samples=8) for t, i in sound_epochs]
    assert [f.ok for f in ref] == batch.ok.tolist()
    assert [f.reason for f in ref] == [REASONS[r] for r in batch.reason]
    assert [f.n for f in ref] == batch.n.tolist()
    assert len({f.reason for f in ref}) >= 5  # the odd epochs reach the ways out
    close = 0
    for i, f in enumerate(ref):
        got = batch.fit(i)
        assert got.ok == f.ok and got.reason == f.reason and got.n == f.n
        if not f.ok:
            assert np.all(np.isnan(got.params)) and np.all(np.isnan(got.cov))
            continue
        sd = np.sqrt(np.diag(f.cov))
        scale = np.abs(f.params).max()
        # Both stop the same Levenberg-Marquardt within its tolerance; on ill-conditioned
        # epochs a change of one ulp in the samples moves the per-epoch fit by as much.
        assert np.all(np.abs(got.params - f.params) <= 1e-5 * sd + 1e-12 * scale)
        peak = np.nanmax(np.abs(sound_epochs[i][1][np.isfinite(sound_epochs[i][1])]))
        if f.rmse <= 1e-10 * peak:  # noise-free: rmse and cov are round-off, not comparable
            assert got.rmse <= 1e-10 * peak
            continue
        np.testing.assert_allclose(got.cov, f.cov, rtol=1e-4, atol=1e-9 * np.abs(f.cov).max())
        assert got.rmse == pytest.approx(f.rmse, rel=1e-7)
        close += bool(np.all(np.abs(got.params - f.params) <= 1e-10 * scale))
    assert close >= 0.9 * sum(f.ok for f in ref)  # most agree to rounding


def test_batched_sound_fit_of_an_epoch_does_not_depend_on_its_neighbours(sound_epochs):
    tau, y, off = _flatten(sound_epochs)
    whole = fit_sound_curves(tau, y, off, 1.0)
    lo, hi = 140, 190
    part = fit_sound_curves(tau[off[lo]:off[hi]], y[off[lo]:off[hi]], off[lo:hi + 1] - off[lo],
                            1.0)
    np.testing.assert_array_equal(whole.params[lo:hi], part.params)
    np.testing.assert_array_equal(whole.cov[lo:hi], part.cov)
    np.testing.assert_array_equal(whole.reason[lo:hi], part.reason)


def test_batched_sound_fits_bad_loudness_and_bad_offsets():
    tau, y, off = _flatten(_odd_epochs(np.random.default_rng(3)))
    bad = fit_sound_curves(tau, y, off, 0.0)
    ref = [fit_sound_curve(tau[a:b], y[a:b], 0.0).reason for a, b in zip(off[:-1], off[1:])]
    assert [REASONS[r] for r in bad.reason] == ref
    with pytest.raises(ValueError):
        fit_sound_curves(tau, y, off[:-1], 1.0)


def _scans(rng: np.random.Generator, n_scans: int, n: int, inc: float, amin: float):
    grid = np.zeros((14, 14), bool)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = True
    grid[6, 3:8] = True
    origin = np.array([3.3, 2.1])
    bg = cast_scan(grid, 0.5, origin, 0.0, amin, inc, n, 0.05, 5.0).astype(np.float64)
    scans = []
    for i in range(n_scans):
        bodies = [(origin[0] + rng.uniform(-2.5, 2.5), origin[1] + rng.uniform(-2.5, 2.5),
                   rng.uniform(0.1, 0.4)) for _ in range(rng.integers(0, 4))]
        s = cast_scan(grid, 0.5, origin, 0.0, amin, inc, n, 0.05, 5.0, bodies).astype(float)
        s = s + rng.normal(0, 0.01, n) * np.isfinite(s)
        if i % 40 == 0:
            s[:] = 0.4  # a body all round the scanner: one cluster round the circle
        if i % 13 == 0:
            s[rng.integers(0, n, 30)] = np.nan
        if i % 17 == 0:
            s[: n // 8] = 0.6  # a cluster on the seam (last beam -> first)
            s[-n // 8:] = 0.6
        scans.append(s)
    return np.stack(scans), bg, origin


@pytest.mark.parametrize("body_radius", [0.0, 0.2])
@pytest.mark.parametrize("geometry", ["full", "partial"])
def test_batched_scan_extraction_matches_per_scan(body_radius, geometry):
    rng = np.random.default_rng(7)
    n = 360 if geometry == "full" else 240
    inc = 2 * math.pi / 360
    amin = -math.pi if geometry == "full" else -2.0
    ranges, bg, origin = _scans(rng, 600, n, inc, amin)
    kw = dict(min_gap=0.3, min_beams=2, max_cluster_gap=0.3, body_radius=body_radius)
    amins = np.full(len(ranges), amin)
    amins[::5] += 1e-3  # scans of a batch need not share their geometry
    ref = [extract_sightings(r, bg, a, inc, origin, 0.0, **kw) for r, a in zip(ranges, amins)]
    scan, xy = extract_sightings_batch(ranges, bg, amins, np.full(len(ranges), inc), origin,
                                       0.0, **kw)
    want = np.concatenate(ref)
    assert len(want) > 400
    np.testing.assert_array_equal(scan, np.repeat(np.arange(len(ref)), [len(r) for r in ref]))
    if body_radius == 0.0:
        np.testing.assert_array_equal(xy, want)  # same sums in the same order
    else:
        np.testing.assert_allclose(xy, want, rtol=0, atol=1e-12)


def test_batched_scan_extraction_of_no_scans_and_empty_scans():
    scan, xy = extract_sightings_batch(np.zeros((0, 10)), np.ones(10), np.zeros(0), np.zeros(0),
                                       (0.0, 0.0), 0.0)
    assert scan.shape == (0,) and xy.shape == (0, 2)
    far = np.full((3, 10), np.inf)
    scan, xy = extract_sightings_batch(far, np.ones(10), np.zeros(3), np.full(3, 0.1),
                                       (0.0, 0.0), 0.0)
    assert scan.shape == (0,) and xy.shape == (0, 2)
