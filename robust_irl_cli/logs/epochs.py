"""Pure epoch math of the ingest: cutting time-stamped streams into decision epochs,
cleaning them (counted, never silent), per-epoch sound fits and sighting summaries.

Times are integer nanoseconds; epoch ``i`` of a run that starts at ``t0`` covers
``[t0 + i D, t0 + (i+1) D)`` and ``tau = (t - t0 - i D) / D`` in ``[0, 1)``.
"""

from __future__ import annotations

from collections import Counter
from typing import NamedTuple

import numpy as np

from ..sensors.sound import SoundFit
from ..sensors.sound_fit_batch import fit_sound_curves


class Stream(NamedTuple):
    """A cleaned stream cut into epochs: rows sorted by (epoch, time).

    ``epoch (n,)`` int, ``tau (n,)``, ``values (n, k)``; ``counts`` says what was dropped.
    """

    epoch: np.ndarray
    tau: np.ndarray
    values: np.ndarray
    counts: dict


def clean_stream(times: np.ndarray, values: np.ndarray, t0: int, d_ns: int, n_epochs: int,
                 *, inplace: bool = False) -> Stream:
    """Sort by time, drop non-finite values and exact duplicates (same time and value), and
    cut into ``n_epochs`` epochs; samples outside the run are dropped. Counts each case:
    ``received``, ``non_finite``, ``duplicates`` (exact repeats, dropped),
    ``duplicate_times`` (same time, another value: kept), ``outside_run``, ``kept``.

    With ``inplace`` the caller's ``times`` buffer may be overwritten (saves a copy of a long
    stream)."""
    times = np.asarray(times, dtype=np.int64)
    owned = inplace and times.flags.writeable
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    counts = {"received": int(times.size)}
    finite = np.all(np.isfinite(values), axis=1)
    counts["non_finite"] = int(times.size - np.count_nonzero(finite))
    if counts["non_finite"]:
        times, values = times[finite], values[finite]
        owned = True
    del finite
    if times.size > 1 and np.any(times[1:] < times[:-1]):
        order = np.argsort(times, kind="stable")
        times, values = times[order], values[order]
        owned = True
        del order
    counts["duplicates"] = counts["duplicate_times"] = 0
    if times.size > 1:
        tie = times[1:] == times[:-1]
        if tie.any():
            # order tied times by value so that exact repeats are neighbours
            order = np.lexsort(tuple(values.T[::-1]) + (times,))
            times, values = times[order], values[order]
            owned = True
            tie = times[1:] == times[:-1]
            dup = np.concatenate([[False], tie & np.all(values[1:] == values[:-1], axis=1)])
            counts["duplicates"] = int(dup.sum())
            if counts["duplicates"]:
                times, values = times[~dup], values[~dup]
            counts["duplicate_times"] = int(np.count_nonzero(times[1:] == times[:-1]))
    if owned:
        rel = times
        rel -= int(t0)
    else:
        rel = times - int(t0)
    del times
    epoch = np.floor_divide(rel, int(d_ns))
    inside = (rel >= 0) & (epoch < n_epochs)
    counts["outside_run"] = int(inside.size - np.count_nonzero(inside))
    if counts["outside_run"]:
        epoch, rel, values = epoch[inside], rel[inside], values[inside]
    del inside
    np.remainder(rel, int(d_ns), out=rel)  # nanoseconds into the epoch (rel >= 0 here)
    tau = rel / float(d_ns)
    del rel
    counts["kept"] = int(epoch.size)
    return Stream(epoch.astype(np.int64, copy=False), tau, values, counts)


def offsets_of(epoch: np.ndarray, n_epochs: int) -> np.ndarray:
    """CSR-style offsets ``(n_epochs+1,)`` of rows sorted by epoch."""
    return np.searchsorted(epoch, np.arange(n_epochs + 1), side="left").astype(np.int64)


def fit_range(tau: np.ndarray, y: np.ndarray, off: np.ndarray, k: float,
              min_samples: int) -> list[SoundFit]:
    """Fits of consecutive epochs whose samples are ``tau[off[i]:off[i+1]]`` (rebased offsets,
    ``off[0] = 0``): :func:`fit_sound_curve` of each, computed for all at once
    (:func:`fit_sound_curves`)."""
    lo, hi = int(off[0]), int(off[-1])
    return fit_sound_curves(tau[lo:hi], y[lo:hi], np.asarray(off) - lo, k,
                            min_samples=min_samples).fits()


def _epoch_blocks(off: np.ndarray, samples: int = 1 << 15) -> list[tuple[int, int]]:
    """Consecutive epoch ranges ``[b, e)`` of about ``samples`` samples each (at least one
    epoch each), from the offsets ``off`` ``(n_epochs+1,)``."""
    n_epochs = off.size - 1
    out, b = [], 0
    while b < n_epochs:
        e = int(np.searchsorted(off, off[b] + samples, side="right")) - 1
        e = min(max(e, b + 1), n_epochs)
        out.append((b, e))
        b = e
    return out


def fit_epochs(stream: Stream, n_epochs: int, k: float, min_samples: int, executor=None,
               jobs: int = 1) -> tuple[list[SoundFit], Counter]:
    """One :class:`SoundFit` per epoch (epochs without samples get a ``too few samples`` no-fit).

    With a process pool the epochs are fitted in contiguous blocks; each fit depends only on
    its epoch's samples, so the result is the same whatever ``jobs`` is."""
    off = offsets_of(stream.epoch, n_epochs)
    y = stream.values[:, 0]
    if executor is None or n_epochs < 64:
        fits = []
        for b, e in _epoch_blocks(off):  # bounded working memory, whatever the log's length
            fits.extend(fit_range(stream.tau[off[b]:off[e]], y[off[b]:off[e]],
                                  off[b:e + 1] - off[b], k, min_samples))
    else:
        step = max(16, -(-n_epochs // (4 * max(jobs, 1))))
        futures = []
        for b in range(0, n_epochs, step):
            e = min(n_epochs, b + step)
            lo, hi = off[b], off[e]
            futures.append(executor.submit(fit_range, stream.tau[lo:hi], y[lo:hi],
                                           off[b:e + 1] - lo, k, min_samples))
        fits = [f for fut in futures for f in fut.result()]
    reasons = Counter()
    for i, f in enumerate(fits):
        if not f.ok:
            reasons["no samples" if off[i + 1] == off[i] else f.reason] += 1
    return fits, reasons


def fit_columns(fits: list[SoundFit]) -> dict[str, np.ndarray]:
    """Table columns ``a, b, c, cov_aa .. cov_cc, rmse`` (NaN where there is no fit)."""
    n = len(fits)
    p = np.full((n, 3), np.nan)
    cov = np.full((n, 3, 3), np.nan)
    rmse = np.full(n, np.nan)
    for i, f in enumerate(fits):
        if f.ok:
            p[i], cov[i], rmse[i] = f.params, f.cov, f.rmse
    cols = {"a": p[:, 0], "b": p[:, 1], "c": p[:, 2]}
    for (i, j), name in zip(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)),
                            ("aa", "ab", "ac", "bb", "bc", "cc")):
        cols[f"cov_{name}"] = cov[:, i, j]
    cols["rmse"] = rmse
    return cols


def sighting_columns(stream: Stream, n_epochs: int) -> dict[str, np.ndarray]:
    """Per epoch: ``n_range``, the mean sighting ``range_x, range_y`` and the mean sighting time
    ``range_tau`` (NaN when there is none). Under constant-velocity motion ``p0 -> p1`` the mean
    of the sightings estimates ``p0 + range_tau (p1 - p0)`` with noise std ``sigma / sqrt(n)``."""
    off = offsets_of(stream.epoch, n_epochs)
    n = np.diff(off)
    sums = np.zeros((n_epochs, 3))
    if stream.epoch.size:
        np.add.at(sums, stream.epoch, np.column_stack([stream.values[:, :2], stream.tau]))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = sums / n[:, None]
    mean[n == 0] = np.nan
    return {"n_range": n, "range_x": mean[:, 0], "range_y": mean[:, 1], "range_tau": mean[:, 2]}


def nonpositive(stream: Stream) -> int:
    return int((stream.values[:, 0] <= 0).sum()) if stream.values.size else 0
