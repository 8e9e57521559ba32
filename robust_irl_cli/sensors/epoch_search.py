"""The epoch length found from the sound, not guessed: the clock check's search.

A decision clock shows in the sound as **boundaries**: at the start of an epoch the motion
changes (a stop, a turn, another direction or loudness), and the samples on either side
are no longer one smooth curve. This module finds those boundaries without any grid
(:func:`boundary_times`: an F test of one local quadratic against two, at every sample) and
then the clock they keep (:func:`clock_search`): boundaries ``t0 + j D`` are a spike train of
period ``D``, whose spectrum peaks at ``1/D`` and its harmonics ``k/D``, the divisors
``D/k``. So the search covers every length from :data:`LENGTHS` at once (an FFT of the
spike train, then each peak refined), and of the lengths whose peak is significant the
**longest** is the clock: a divisor ``D/k`` fits the boundaries (and the sound, one curve
per epoch: every true epoch is ``k`` of its epochs) as well, but only because every boundary
of ``D`` is one of its own, while ``D`` is not a multiple of a shorter clock's other
lengths. Where the patroller's speed is known the one nearest ``cell_size / speed`` is
preferred among those. A robot that drives continuously has few boundaries and no period:
no length stands out (its peak is not significant), and the search says so.

Times are seconds on any origin.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .epoch_grid import grid_residuals

LENGTHS = (0.5, 10.0)  # seconds: the epoch lengths searched
WINDOW_S = 0.4  # each side of a candidate boundary: about this long ...
WINDOW_SAMPLES = (6, 20)  # ... in samples at least, at most
F_MIN = 20.0  # a boundary: the two-curve F statistic (3, 2m - 6 dof) at least this
Z_MIN = 5.0  # a significant period: Rayleigh z = n R^2 above ln(frequencies tried) + this
KEEP = 0.5  # lengths whose R is at least this share of the strongest's fit too
BIN_S = 0.05  # the spike train's time bins (the peaks are then refined on the exact times)
PAD = 4  # zero padding of the FFT (finer frequencies)
TOP = 16  # spectrum peaks refined
PROPOSALS = 4  # of them, the strongest proposed to the residual scan, significant or not
MAX_SAMPLES = 60_000  # denser (or longer) sound is thinned evenly for the search


def _even_windows(t: np.ndarray, m: int) -> np.ndarray:
    """Candidate indices ``i`` (a boundary just before sample ``i``) whose ``m`` samples on
    each side hold no gap (no step above 3 times the median)."""
    n = t.size
    i = np.arange(m, n - m + 1)
    dt = np.diff(t)
    step = float(np.median(dt)) if dt.size else 0.0
    gap = np.concatenate([dt > 3.0 * step, [False]])  # gap after sample j
    cum = np.concatenate([[0], np.cumsum(gap)])
    return i[cum[i + m - 1] - cum[i - m] == 0]


def _poly_rss(windows: np.ndarray, degree: int) -> np.ndarray:
    """``(C,)`` residual sums of squares of least-squares polynomials of ``degree`` fitted to
    each row of ``windows`` ``(C, w)``, over evenly spaced abscissae (the windows hold no
    gap, so the samples are about evenly spaced): one projection for every window."""
    w = windows.shape[1]
    x = np.linspace(-1.0, 1.0, w)
    q, _ = np.linalg.qr(np.vander(x, degree + 1))
    fitted = windows @ q
    return np.maximum(np.einsum("cw,cw->c", windows, windows)
                      - np.einsum("cp,cp->c", fitted, fitted), 0.0)


def boundary_scores(times: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Per candidate boundary (between two neighbouring samples): its time ``(C,)``, the F
    statistic of two local quadratics (``m`` samples each side, about :data:`WINDOW_S`)
    against one cubic over both ``(C,)``, and ``m``. Each window's own residual is its
    noise, so the statistic is scale-free; a low polynomial is the sound curve's local shape
    (quick: no iterative fit, one projection for all windows), so a loud peak's bend scores
    a little too, but at no period."""
    t = np.asarray(times, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    if t.size < 2 * WINDOW_SAMPLES[0] + 2:
        return np.zeros(0), np.zeros(0), WINDOW_SAMPLES[0]
    step = float(np.median(np.diff(t)))
    m = int(np.clip(round(WINDOW_S / step) if step > 0 else 0, *WINDOW_SAMPLES))
    i = _even_windows(t, m)
    if i.size == 0:
        return np.zeros(0), np.zeros(0), m
    win = np.lib.stride_tricks.sliding_window_view(y, 2 * m)[i - m]
    both = _poly_rss(win, 3)
    split = _poly_rss(win[:, :m], 2) + _poly_rss(win[:, m:], 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = ((both - split) / 2.0) / (split / (2 * m - 6))
    return 0.5 * (t[i - 1] + t[i]), np.where(np.isfinite(f), f, 0.0), m


def boundary_times(times: np.ndarray, values: np.ndarray, f_min: float | None = None) -> np.ndarray:
    """The times where the sound's curve breaks: the candidates of :func:`boundary_scores`
    whose F is at least ``f_min`` and the largest within ``m`` samples either side."""
    f_min = F_MIN if f_min is None else f_min
    centre, f, m = boundary_scores(times, values)
    if centre.size == 0:
        return centre
    pad = np.concatenate([np.zeros(m), f, np.zeros(m)])
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * m + 1)
    peak = (f >= f_min) & (f >= win.max(axis=1))
    return centre[peak]


def _resultant(b: np.ndarray, freqs: np.ndarray) -> np.ndarray:
    """``(F,)`` complex mean of ``exp(2 pi i f b)`` over the boundary times ``b``."""
    out = np.empty(freqs.size, complex)
    for s in range(0, freqs.size, 256):
        out[s:s + 256] = np.exp(2j * np.pi * np.outer(freqs[s:s + 256], b)).mean(axis=1)
    return out


class Period(NamedTuple):
    """A period the boundaries keep: ``length`` seconds, ``start`` (a boundary time of the
    grid, in ``[origin, origin + length)``), ``r`` the mean resultant length (1: every
    boundary on the grid), ``z`` the Rayleigh statistic ``n r^2``."""

    length: float
    start: float
    r: float
    z: float


class ClockSearch(NamedTuple):
    """What :func:`clock_search` found: ``boundaries`` (how many), ``span`` seconds they
    cover, ``z_min`` (the significance threshold), ``periods`` (the significant peaks,
    longest first), ``clock`` (the one chosen, or ``None``: no period stands out),
    ``proposals`` (the strongest peaks, significant or not, longest first: grids worth
    trying on the residuals) and ``times`` (the boundaries, seconds)."""

    boundaries: int
    span: float
    z_min: float
    periods: tuple[Period, ...]
    clock: Period | None
    proposals: tuple[Period, ...] = ()
    times: np.ndarray = np.zeros(0)

    def at(self, length: float) -> Period:
        """The boundaries' resultant at one length given beforehand (no search: its ``z``
        needs no allowance for the lengths tried), its grid fitted as the search's are."""
        b = self.times
        if b.size < 2:
            return Period(length, 0.0, 0.0, 0.0)
        res = complex(_resultant(b, np.array([1.0 / length]))[0])
        start = (math.atan2(res.imag, res.real) / (2 * math.pi)) * length
        return Period(length, float(start % length), abs(res), float(b.size * abs(res) ** 2))


def _peaks(b: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, int]:
    """Frequencies of the :data:`TOP` highest local maxima of the boundaries' spectrum
    between ``1/hi`` and ``1/lo``, and how many independent frequencies that range holds."""
    t = b - b.min()
    nbin = int(math.ceil((t.max() + BIN_S) / BIN_S))
    train = np.bincount(np.minimum((t / BIN_S).astype(np.int64), nbin - 1), minlength=nbin)
    size = 1 << int(math.ceil(math.log2(nbin * PAD)))
    power = np.abs(np.fft.rfft(train, size))
    freqs = np.fft.rfftfreq(size, BIN_S)
    band = (freqs >= 1.0 / hi) & (freqs <= 1.0 / lo)
    loc = np.flatnonzero(band[1:-1] & (power[1:-1] >= power[:-2]) & (power[1:-1] >= power[2:]))
    loc = loc[np.argsort(-power[loc + 1], kind="stable")[:TOP]]
    independent = max(1, int((1.0 / lo - 1.0 / hi) * (t.max() + BIN_S)))
    return freqs[loc + 1], independent


def _refine(b: np.ndarray, f: float, span: float) -> tuple[float, complex]:
    """The frequency near ``f`` (within an independent spacing) where the resultant is
    longest, on a grid of a hundredth of that spacing, and that resultant."""
    width = 1.0 / span
    grid = f + np.linspace(-width, width, 201)
    res = _resultant(b, grid)
    j = int(np.argmax(np.abs(res)))
    return float(grid[j]), complex(res[j])


def _fit_grid(b: np.ndarray, length: float, start: float) -> tuple[float, float, float]:
    """The grid ``start + j length`` fitted to the boundaries near it: for tolerances of 10%,
    5%, 2% and 1% of an epoch in turn, the boundaries that near a grid point are the
    inliers and ``b = start + j length`` is solved for by least squares. Returns
    ``(length, start, inlier share at 10%)``; a few stray boundaries (a loud curve's bend)
    then no longer pull the length."""
    share = math.nan
    for tol in (0.1, 0.05, 0.02, 0.01):
        j = np.rint((b - start) / length)
        near = np.abs(b - start - j * length) <= tol * length
        share = float(near.mean()) if math.isnan(share) else share
        if near.sum() < 3 or np.ptp(j[near]) < 2:
            break
        slope, icpt = np.polyfit(j[near], b[near], 1)
        length, start = float(slope), float(icpt)
    return length, start % length, share


def clock_search(times: np.ndarray, values: np.ndarray, implied: float | None = None,
                 lengths: tuple[float, float] = LENGTHS) -> ClockSearch:
    """The decision clock of the sound ``times`` ``(n,)`` seconds, sorted, ``values``
    ``(n,)``: the boundaries (:func:`boundary_times`), the significant periods of their
    spectrum between ``lengths`` seconds, and the clock: the longest period whose ``r`` is
    within :data:`KEEP` of the strongest's, or, when ``implied`` (``cell_size / speed``)
    is known, of those the one nearest it (within a factor 1.3; else the longest)."""
    t = np.asarray(times, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    if t.size > MAX_SAMPLES:
        keep = np.linspace(0, t.size - 1, MAX_SAMPLES).astype(np.int64)
        t, y = t[keep], y[keep]
    b = boundary_times(t, y)
    span = float(b.max() - b.min()) if b.size > 1 else 0.0
    if b.size < 8 or span < 2.0 * lengths[1]:
        return ClockSearch(int(b.size), span, math.nan, (), None, (), b)
    freqs, independent = _peaks(b, *lengths)
    z_min = math.log(independent) + Z_MIN
    every = []
    for f in freqs:
        f, res = _refine(b, float(f), span)
        r = abs(res)
        length = 1.0 / f
        start = (math.atan2(res.imag, res.real) / (2 * math.pi)) * length
        length, start, _ = _fit_grid(b, length, start)
        if lengths[0] <= length <= lengths[1]:
            every.append(Period(length, float(start % length), r, float(b.size * r * r)))
    found = [p for p in every if p.z >= z_min]
    best = max((p.r for p in found), default=0.0)
    periods = tuple(sorted((p for p in found if p.r >= KEEP * best), key=lambda p: -p.length))
    proposals = distinct_periods(tuple(sorted(every, key=lambda p: -p.z)[:PROPOSALS]))
    return ClockSearch(int(b.size), span, z_min, distinct_periods(periods),
                       _choose(periods, implied), proposals, b)


def distinct_periods(periods: tuple[Period, ...]) -> tuple[Period, ...]:
    """Of peaks within 1% of each other's length, the strongest."""
    out: list[Period] = []
    for p in sorted(periods, key=lambda p: -p.r):
        if all(abs(p.length / q.length - 1.0) > 0.01 for q in out):
            out.append(p)
    return tuple(sorted(out, key=lambda p: -p.length))


def _choose(periods: tuple[Period, ...], implied: float | None) -> Period | None:
    """The longest of ``periods``, or the one nearest ``implied`` within a factor 1.3."""
    if not periods:
        return None
    if implied and implied > 0:
        near = min(periods, key=lambda p: abs(math.log(p.length / implied)))
        if abs(math.log(near.length / implied)) <= math.log(1.3):
            return near
    return max(periods, key=lambda p: p.length)


def patroller_speed(times: np.ndarray, xy: np.ndarray, lag: float = 1.0) -> float | None:
    """The patroller's driving speed (m/s) from its sightings, ``times`` ``(n,)`` seconds
    sorted and positions ``xy`` ``(n, 2)`` metres: the displacement over about ``lag``
    seconds (``lag`` to ``1.5 lag``) of every sighting with a later one that far, and of
    those speeds the 75th percentile (a patroller that stops and turns in place drives the
    rest of the time). ``None`` with fewer than 20 such pairs."""
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if t.size < 21:
        return None
    j = np.searchsorted(t, t + lag)
    ok = j < t.size
    i, j = np.flatnonzero(ok), j[ok]
    dt = t[j] - t[i]
    keep = dt <= 1.5 * lag
    if keep.sum() < 20:
        return None
    v = np.linalg.norm(p[j[keep]] - p[i[keep]], axis=1) / dt[keep]
    speed = float(np.percentile(v, 75))
    return speed if speed > 0.05 else None


NEIGHBOUR = 0.06  # the dip test's neighbours: lengths this much (relative) shorter and longer
NEIGHBOUR_PHASES = 8  # ... each from this many starts, the best taken


def dip_ratio(times: np.ndarray, values: np.ndarray, spans: np.ndarray, start: float,
              length: float, k: float, *, min_samples: int = 8) -> float:
    """Whether the grid ``(start, length)`` fits markedly better than the lengths beside it:
    its pooled residual variance over the blocks ``spans`` divided by the least of the
    lengths ``length (1 -+ NEIGHBOUR)`` (each from :data:`NEIGHBOUR_PHASES` starts). A
    decision clock's length fits far better than its neighbours, whose boundaries drift
    across the true ones (a ratio well below 1); a robot that moves continuously fits about
    as well a little shorter or longer (a ratio near 1, or below 1 by the few parameters a
    shorter length adds)."""
    ph = np.arange(NEIGHBOUR_PHASES) / NEIGHBOUR_PHASES
    lengths = [length] + [length * (1.0 + s * NEIGHBOUR) for s in (-1, 1)
                          for _ in range(NEIGHBOUR_PHASES)]
    starts = [start] + [start + length * (1.0 + s * NEIGHBOUR) * p for s in (-1, 1)
                        for p in ph]
    res = grid_residuals(times, values, spans, np.array(starts), np.array(lengths), k,
                         min_samples=min_samples)
    with np.errstate(invalid="ignore", divide="ignore"):
        variance = res.rss.sum(axis=1) / res.dof.sum(axis=1)
    if not (np.isfinite(variance[0]) and np.any(np.isfinite(variance[1:]))):
        return math.nan
    return float(variance[0] / np.nanmin(variance[1:]))
