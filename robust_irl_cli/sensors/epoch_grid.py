"""Does a log's epoch grid fit its sound? Pure math of the ingest's clock check.

An epoch grid ``(start, D)`` cuts the run into epochs ``[start + j D, start + (j+1) D)``.
Within the right grid's epochs the source moves at constant velocity, so each epoch's
samples fit one curve ``k / (a tau^2 + b tau + c)`` (:mod:`.sound`) down to the noise.
On a wrong grid an epoch holds the ends of two motions: where they differ (a turn, a stop,
another loudness) no single curve fits them and the residual rises; where the robot runs
straight at constant speed the two halves are one motion and fit as well as on the right
grid. So the comparison is made on the same samples for every grid, block by block, and
it counts only the blocks where two grids differ by more than the noise.

Times are seconds on any origin (the ingest uses the configured epoch 0's start).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import NamedTuple

import numpy as np

from .sound_fit_batch import fit_sound_curves

DOF_PER_FIT = 3  # a, b, c


class GridResiduals(NamedTuple):
    """Per grid ``g`` and block ``b``, over the block's samples cut by grid ``g``.

    Attributes:
        rss: ``(G, B)`` residual sum of squares of the epochs' fits (intensity^2).
        dof: ``(G, B)`` residual degrees of freedom, ``sum (n_j - 3)`` over those epochs.
        epochs: ``(G, B)`` int, epochs counted (those with at least ``min_samples``).
        fitted: ``(G, B)`` int, of which the curve fit succeeded (the others count the
            residual about their mean, a curve of the family or its limit).
    """

    rss: np.ndarray
    dof: np.ndarray
    epochs: np.ndarray
    fitted: np.ndarray


def loud_blocks(epoch: np.ndarray, values: np.ndarray, n_epochs: int, d: float, blocks: int,
                block_epochs: int) -> np.ndarray:
    """``(B, 2)`` ``[start, end)`` in seconds (origin: epoch 0's start), in time order, of the
    ``B <= blocks`` loudest of the run's tiles of ``block_epochs`` epochs of ``d`` seconds
    (by mean intensity; tiles without samples are never chosen). ``epoch`` ``(n,)`` is each
    sample's epoch, ``values`` ``(n,)`` its intensity.

    Where the source is loud its curve stands above the noise, so that is where a wrong grid
    shows; the choice looks at the intensities only, not at any grid's fits, so it favours
    no grid."""
    tiles = int(n_epochs) // int(block_epochs)
    if tiles <= 0:
        return np.zeros((0, 2))
    tile = np.asarray(epoch, dtype=np.int64) // int(block_epochs)
    keep = tile < tiles
    count = np.bincount(tile[keep], minlength=tiles)
    total = np.bincount(tile[keep], weights=np.asarray(values, dtype=np.float64)[keep],
                        minlength=tiles)
    with np.errstate(invalid="ignore", divide="ignore"):
        loudness = np.where(count > 0, total / count, -np.inf)
    order = np.argsort(-loudness, kind="stable")[:int(blocks)]
    chosen = np.sort(order[np.isfinite(loudness[order])])
    return np.column_stack([chosen, chosen + 1]) * (float(d) * int(block_epochs))


def noise_floor(times: np.ndarray, values: np.ndarray) -> float:
    """A grid-free estimate of the intensity noise std: the robust spread of the second
    differences ``y[i-1] - 2 y[i] + y[i+1]`` of evenly spaced neighbours (``times`` ``(n,)``
    sorted seconds, ``values`` ``(n,)``), ``1.4826 median|d| / sqrt(6)``. A smooth curve
    sampled finely contributes little to them; a jump (a motion boundary) is an outlier
    that the median ignores. NaN with fewer than 8 usable triples."""
    t = np.asarray(times, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    if t.size < 10:
        return math.nan
    dt = np.diff(t)
    step = float(np.median(dt))
    even = (np.abs(dt[1:] - step) <= 0.25 * step) & (np.abs(dt[:-1] - step) <= 0.25 * step)
    d2 = (y[:-2] - 2.0 * y[1:-1] + y[2:])[even]
    if d2.size < 8 or not step > 0:
        return math.nan
    return float(1.482602218505602 * np.median(np.abs(d2)) / math.sqrt(6.0))


def _cut(times: np.ndarray, block: np.ndarray, starts: np.ndarray, lengths: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray]:
    """Each grid's epochs over the samples: ``tau`` ``(G, M)`` and ``(G, M)`` whether a sample
    opens a new epoch (another epoch or block than the previous sample's), from the sorted
    ``times`` ``(M,)``, their ``block`` ``(M,)`` and the grids' ``starts``, ``lengths``
    ``(G,)``. An epoch that a block's edge cuts keeps its part inside the block."""
    x = (times[None, :] - starts[:, None]) / lengths[:, None]
    epoch = np.floor(x)
    opens = np.ones(x.shape, bool)
    opens[:, 1:] = (epoch[:, 1:] != epoch[:, :-1]) | (block[1:] != block[:-1])[None, :]
    return x - epoch, opens


def grid_residuals(times: np.ndarray, values: np.ndarray, spans: np.ndarray,
                   starts: np.ndarray, lengths: np.ndarray, k: float, *, min_samples: int = 8,
                   max_iter: int = 6) -> GridResiduals:
    """The residuals of the per-epoch sound-curve fits of each grid, per block.

    ``times`` ``(n,)`` seconds, sorted, and ``values`` ``(n,)`` intensities; ``spans``
    ``(B, 2)`` disjoint ``[start, end)`` blocks in time order; grid ``g`` has epochs
    ``[starts[g] + j lengths[g], ...)`` (``starts``, ``lengths`` ``(G,)`` seconds). Every
    grid cuts the same samples (those inside the blocks); an epoch that a block's edge cuts
    counts the part inside the block. Each epoch with at least ``min_samples`` samples is
    fitted with loudness ``k`` (:func:`.sound_fit_batch.fit_sound_curves`, at most ``max_iter``
    Levenberg-Marquardt steps: the residual is the optimum's or slightly above); one whose fit
    fails counts its residual about ``max(mean, 0)``."""
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    starts = np.asarray(starts, dtype=np.float64).ravel()
    lengths = np.asarray(lengths, dtype=np.float64).ravel()
    spans = np.asarray(spans, dtype=np.float64).reshape(-1, 2)
    g_count, b_count = starts.size, spans.shape[0]
    lo = np.searchsorted(times, spans[:, 0], side="left")
    hi = np.searchsorted(times, spans[:, 1], side="left")
    idx = np.concatenate([np.arange(a, b) for a, b in zip(lo, hi)] or [np.zeros(0, np.int64)])
    block = np.repeat(np.arange(b_count), hi - lo)
    t, y = times[idx], values[idx]
    tau, opens = _cut(t, block, starts, lengths)
    # the rows, grid-major, are in (grid, block, epoch) order: one segment per epoch
    seg_start = np.flatnonzero(opens.ravel())
    offsets = np.append(seg_start, opens.size)
    seg_grid, seg_block = seg_start // max(t.size, 1), block[seg_start % max(t.size, 1)]
    tau_flat, y_flat = tau.ravel(), np.tile(y, g_count)
    fits = fit_sound_curves(tau_flat, y_flat, offsets, k, min_samples=min_samples,
                            max_iter=max_iter)
    rss = _segment_rss(fits, y_flat, offsets)
    counted = fits.n >= max(int(min_samples), 4)
    cell = seg_grid * b_count + seg_block
    shape = (g_count, b_count)

    def total(w):
        return np.bincount(cell, weights=w, minlength=g_count * b_count).reshape(shape)

    return GridResiduals(total(np.where(counted, rss, 0.0)),
                         total(np.where(counted, fits.n - DOF_PER_FIT, 0)),
                         total(counted).astype(np.int64),
                         total(counted & fits.ok).astype(np.int64))


def _segment_rss(fits, y: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """``(E,)`` each segment's residual sum of squares: the fit's, else about ``max(mean, 0)``
    (the best constant curve, or the zero curve that a fit 'below noise' tends to)."""
    n = np.diff(offsets)
    seg = np.repeat(np.arange(n.size), n)
    mean = np.bincount(seg, weights=y, minlength=n.size) / np.maximum(n, 1)
    about = np.bincount(seg, weights=(y - np.maximum(mean, 0.0)[seg]) ** 2, minlength=n.size)
    return np.where(fits.ok, fits.rmse ** 2 * fits.n, about)


class Grids(NamedTuple):
    """Candidate epoch grids, row 0 the configured one: ``starts``, ``lengths`` ``(G,)``
    seconds (starts relative to the configured epoch 0's start), ``labels`` ``(G,)`` text."""

    starts: np.ndarray
    lengths: np.ndarray
    labels: tuple[str, ...]

    def joined(self, other: Grids) -> Grids:
        """These grids, then ``other``."""
        return Grids(np.concatenate([self.starts, other.starts]),
                     np.concatenate([self.lengths, other.lengths]), self.labels + other.labels)


# Starts tried, in epochs after the configured one: eighths of an epoch (+1/2 and -1/2 cut at
# the same times, an epoch apart, so the range is (-1/2, +1/2]).
OFFSETS = tuple(Fraction(k, 8) for k in (-3, -2, -1, 1, 2, 3, 4))
# Epoch lengths tried, relative to the configured one (3 s configured on a 2 s log: 2/3), each
# from the configured start and half an epoch (of its own) later.
# (Not 1/2: epochs that halve the right ones fit as well as the right ones, and on a wrong
# grid the shortest epochs straddle the fewest motions' boundaries.)
RATIOS = tuple(Fraction(a, b) for a, b in ((2, 3), (4, 5), (9, 10), (11, 10), (5, 4), (3, 2)))
RATIO_PHASES = (Fraction(0), Fraction(1, 2))
# Then, when the best is of another length: that length from the other eighths of its epoch.
PHASES = tuple(Fraction(k, 8) for k in (-3, -2, -1, 1, 2, 3))
# The start is then zoomed in on: 8 starts within +-1/16 epoch of the best, then within a
# quarter of that, ... until the step is below half the sampling interval (a grid's fit
# changes only where a boundary crosses a sample) or after ZOOMS rounds.
ZOOMS = 4


def _signed(f: Fraction) -> str:
    return f"{'+' if f > 0 else '-'}{abs(f)}"


def _shifted(start: float, length: float, label: str, shifts) -> Grids:
    """Grids of length ``length`` started ``shifts`` (fractions of an epoch: ``Fraction`` or
    float) after ``start``; ``label`` names the grid they shift."""
    shifts = list(shifts)

    def text(f) -> str:
        return _signed(f) if isinstance(f, Fraction) else f"{f:+.4g}"

    return Grids(np.array([start + length * float(f) for f in shifts]),
                 np.full(len(shifts), float(length)),
                 tuple(f"{label}{', then' if label else 'start'} {text(f)} epoch"
                       for f in shifts))


def nearby_grids(d: float) -> Grids:
    """``(20,)`` grids: the configured grid ``(0, d)``; the same length ``d`` started
    :data:`OFFSETS` epochs later; the lengths ``d`` times :data:`RATIOS`, each started at 0
    and half an epoch (of its own) later."""
    grids = Grids(np.zeros(1), np.full(1, float(d)), ("configured",))
    grids = grids.joined(_shifted(0.0, d, "", OFFSETS))
    for r in RATIOS:
        grids = grids.joined(Grids(
            np.array([d * float(r * ph) for ph in RATIO_PHASES]),
            np.full(len(RATIO_PHASES), d * float(r)),
            tuple(f"epochs x {r}" + (f", start {_signed(ph)} epoch" if ph else "")
                  for ph in RATIO_PHASES)))
    return grids


@dataclass(frozen=True)
class GridVerdict:
    """Whether another grid fits clearly better than the configured one (index 0).

    Attributes:
        variance: ``(G,)`` pooled residual variance ``sum rss / sum dof`` of each grid.
        ratio: ``(G,)`` ``variance / variance[0]``.
        excess: ``(G,)`` ``variance / floor^2`` (the grid-free noise floor; NaN unknown).
        wins, losses: ``(G,)`` blocks where grid ``g`` fits decisively better / worse than
            the configured grid (by more than the noise, see :func:`grid_verdict`).
        best: index of the best grid that passes both tests (0: none does).
    """

    variance: np.ndarray
    ratio: np.ndarray
    excess: np.ndarray
    wins: np.ndarray
    losses: np.ndarray
    best: int

    @property
    def better(self) -> bool:
        return self.best != 0

    def fits_noise(self, th: Thresholds) -> bool:
        """Whether the best grid fits down to the noise floor (within ``th.fit``)."""
        return bool(self.excess[self.best] <= th.fit)


class Thresholds(NamedTuple):
    """When another grid fits clearly better (see :func:`grid_verdict`)."""

    margin: float = 0.15  # relative drop of the pooled residual variance
    share: float = 0.75  # of the decisive blocks, the share it must win
    min_wins: int = 3  # decisive blocks it must win
    z: float = 2.0  # a block is decisive beyond z noise standard deviations
    gate: float = 1.10  # scan only if the configured grid's variance exceeds the floor's this much
    fit: float = 1.25  # a grid whose variance is within this of the floor's fits to the noise
    misfit: float = 1.5  # no grid better, the configured one this far above the floor: say so
    tie: float = 0.05  # passing grids this close to the best one's variance are as good


DEFAULT_THRESHOLDS = Thresholds()


def _block_tests(res: GridResiduals, z: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pooled variances ``(G,)`` and, per grid, the blocks it wins and loses decisively
    against grid 0 (``(G,)`` each): see :func:`grid_verdict`."""
    rss, dof = res.rss, res.dof
    with np.errstate(invalid="ignore", divide="ignore"):
        variance = rss.sum(axis=1) / dof.sum(axis=1)
    finite = variance[np.isfinite(variance)]
    s2 = float(finite.min()) if finite.size else math.nan
    if not s2 > 0:
        zero = np.zeros(rss.shape[0], np.int64)
        return variance, zero, zero
    diff = (rss[0] - rss) / s2 - (dof[0] - dof)
    noise = np.sqrt(2.0 * np.maximum(dof[0], dof))
    usable = (dof[0] > 0) & (dof > 0)
    return (variance, np.sum(usable & (diff > z * noise), axis=1),
            np.sum(usable & (diff < -z * noise), axis=1))


def grid_verdict(res: GridResiduals, grids: Grids, floor_var: float = math.nan,
                 th: Thresholds = DEFAULT_THRESHOLDS, prefer: float | None = None
                 ) -> GridVerdict:
    """Compare every grid of ``res`` (``(G, B)``) with grid 0, the configured one, of
    ``grids`` (``(G,)``); ``floor_var`` is the noise floor's variance (:func:`noise_floor`
    squared).

    Grid ``g`` fits clearly better when (1) its pooled residual variance is at least
    ``th.margin`` (relative) below grid 0's, and (2) it is consistently better: of the
    blocks where the two differ by more than ``th.z`` noise standard deviations it wins at
    least ``th.min_wins``, and at least a ``th.share`` of them. Per block the difference is
    ``(rss_0 - rss_g) / s2 - (dof_0 - dof_g)`` (> 0: grid g fits better), ``s2`` the least
    pooled variance of all grids (the noise estimate); its noise standard deviation is taken
    as ``sqrt(2 max(dof_0, dof_g))``, that of one chi-square residual: the two share their
    samples, so this overstates it, a conservative test.

    The best of those: the ones that fit down to the noise floor (``excess <= th.fit``) if
    any (shorter epochs straddle fewer of the true boundaries, so on a wrong grid they fit
    better without being right); of them, those within ``th.tie`` of the least variance fit
    equally well (epochs that divide the right ones fit as well as the right ones, and starts
    that move no boundary across a sample cut the same epochs), and the best is the one of
    the longest length (a divisor of the right length fits as well only because each right
    epoch is a few of its own; a longer wrong one straddles boundaries and does not tie), or
    when ``prefer`` (``cell_size / speed``) is given the one nearest it within a factor 1.3,
    then the first (the simplest: the grids tried first are whole fractions of an epoch
    away)."""
    variance, wins, losses = _block_tests(res, th.z)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = variance / variance[0]
        excess = variance / floor_var
    passes = ((ratio <= 1.0 - th.margin) & (wins >= th.min_wins)
              & (wins >= th.share * (wins + losses)))
    passes[0] = False
    best = 0
    if passes.any():
        pool = passes & (excess <= th.fit) if np.any(passes & (excess <= th.fit)) else passes
        good = np.flatnonzero(pool & (variance <= variance[pool].min() * (1.0 + th.tie)))
        best = int(good[_preferred(grids.lengths[good], prefer)])
    return GridVerdict(variance, ratio, excess, wins, losses, best)


def _preferred(lengths: np.ndarray, prefer: float | None) -> int:
    """Index of the length to name of equally good ``lengths``: the one nearest ``prefer``
    within a factor 1.3 if given, else the longest; the first of equal ones."""
    if prefer and prefer > 0:
        off = np.round(np.abs(np.log(lengths / prefer)), 9)
        if off.min() <= math.log(1.3):
            return int(np.argmin(off))
    return int(np.argmax(np.round(lengths, 9)))


class GridScan(NamedTuple):
    """The grids tried (row 0 the configured one), their residuals and the verdict."""

    grids: Grids
    residuals: GridResiduals
    verdict: GridVerdict


MULTIPLES = 8  # the best grid's length times 2 .. this (up to the longest searched) tried next


def multiples_of(start: float, length: float, longest: float) -> Grids:
    """The grids of ``m length`` (``m = 2 ..`` :data:`MULTIPLES`, at most ``longest``) through
    the boundaries of ``(start, length)``: each from ``start + j length``, ``j < m``. When the
    best grid is a divisor of the log's, one of them is the log's and fits as well."""
    starts, lengths, labels = [], [], []
    for m in range(2, MULTIPLES + 1):
        if m * length > longest * (1 + 1e-9):
            break
        for j in range(m):
            starts.append(start + j * length)
            lengths.append(m * length)
            labels.append(f"x {m} of the best, start +{j}")
    return Grids(np.array(starts, float), np.array(lengths, float), tuple(labels))


def extend_scan(out: GridScan, more: Grids, times: np.ndarray, values: np.ndarray,
                spans: np.ndarray, k: float, floor: float, *, min_samples: int = 8,
                th: Thresholds = DEFAULT_THRESHOLDS, prefer: float | None = None) -> GridScan:
    """``out`` with the grids ``more`` tried too, and the verdict taken again."""
    if not more.labels:
        return out
    new = grid_residuals(times, values, spans, more.starts, more.lengths, k,
                         min_samples=min_samples)
    res = GridResiduals(*(np.concatenate([a, e]) for a, e in zip(out.residuals, new)))
    grids = out.grids.joined(more)
    return GridScan(grids, res, grid_verdict(res, grids, floor ** 2, th, prefer))


def scan_grids(times: np.ndarray, values: np.ndarray, spans: np.ndarray, d: float, k: float,
               floor: float, *, min_samples: int = 8, th: Thresholds = DEFAULT_THRESHOLDS,
               extra: Grids | None = None, prefer: float | None = None) -> GridScan:
    """The clock check's scan: the configured grid ``(0, d)`` against :func:`nearby_grids`;
    if one fits clearly better, then around the best: its length from the other
    :data:`PHASES` of its epoch (when it is another length than ``d``: a log whose length
    and start are both off), then its start zoomed in on (:data:`ZOOMS`). ``times``
    ``(n,)`` seconds from the configured epoch 0's start, sorted; ``values`` ``(n,)``;
    ``spans`` ``(B, 2)`` the blocks (:func:`loud_blocks`); ``floor`` the noise floor's std
    (:func:`noise_floor`). ``extra`` grids (the search's: :mod:`.epoch_search`) are tried
    with the nearby ones; ``prefer`` is :func:`grid_verdict`'s."""
    def scan(grids: Grids, res: GridResiduals | None = None) -> GridScan:
        done = 0 if res is None else res.rss.shape[0]
        new = grid_residuals(times, values, spans, grids.starts[done:], grids.lengths[done:],
                             k, min_samples=min_samples)
        if res is not None:
            new = GridResiduals(*(np.concatenate([a, e]) for a, e in zip(res, new)))
        return GridScan(grids, new, grid_verdict(new, grids, floor ** 2, th, prefer))

    def around(out: GridScan, shifts) -> GridScan:
        g, b = out.grids, out.verdict.best
        more = _shifted(g.starts[b], g.lengths[b], g.labels[b], shifts)
        return scan(g.joined(more), out.residuals)

    out = scan(nearby_grids(d) if extra is None else nearby_grids(d).joined(extra))
    if out.verdict.better and abs(out.grids.lengths[out.verdict.best] - d) > 1e-9 * d:
        out = around(out, PHASES)
    spacing = float(np.median(np.diff(times))) if times.size > 1 else 0.0
    half_width = 1.0 / 16.0
    for _ in range(ZOOMS):
        if not out.verdict.better:
            break
        length = float(out.grids.lengths[out.verdict.best])
        out = around(out, [half_width * j / 4.0 for j in (-4, -3, -2, -1, 1, 2, 3, 4)])
        half_width /= 4.0
        if half_width * length / 4.0 < 0.5 * spacing:
            break
    return out
