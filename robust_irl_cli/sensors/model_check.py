"""Does the sound model explain the log? A posterior predictive check per reading (issue 26,
item 4).

With the learned reward and sound model, the smoother's posterior over motions ``xi_i(u)``
of epoch ``i`` makes each reading's predictive distribution a mixture of the motions'
marginals. Under ``sensors.sound_room``'s model a reading's marginal, given the motion, is::

    z_ij ~ N(m_ij(u), v_ij),  m_ij(u) = log mu_ij(u) (power) or mu_ij(u) (additive),
    v_ij = s^2 + tau^2 + kappa^2 c_ij^2

(``z = log y`` under the power law, ``y`` under the additive one; ``c_ij`` the reading's
time less its epoch's mean time: the epoch's model error and trend integrated out). The
ideal model of ``sensors.sound_gains`` (``y ~ N(k_u / r_u^2, sigma^2)``) is the room with
``rho = n0 = tau = kappa = 0``, exponent 2, no walls and the additive law
(:func:`ideal_room`). The probability integral transform of a reading::

    F_i(z_ij) = sum_u xi_i(u) Phi((z_ij - m_ij(u)) / sqrt(v_ij))

is exact for the mixture and uniform on [0, 1] when the model is right, so the share of
readings inside their central 95% band (``0.025 <= F <= 0.975``) is about 95%. Only the
motions with ``xi_i(u) >= min_mass`` enter (renormalised per epoch), which keeps it to a
few pairs per epoch. The standardised residual ``(z - E z) / sd z`` uses the mixture's
mean and variance; binned by the posterior mean distance to the listener it shows a
distance law the model lacks (a floor, a wrong exponent: a trend across the bins).

With an outlier share ``eps`` (``sensors.sound_outliers``) a reading's marginal given the
motion is the emission's own mixture, ``(1 - eps) N(m_ij(u), v_ij) + eps N(level, s_bg^2 +
spread^2 + slope^2 c_ij^2)``: the motions keep ``(1 - eps) xi_i(u)`` and the background
gets ``eps`` per epoch (not the background's responsibility for the readings, which would
use the readings to predict themselves a second time). Its distance, for the residuals'
bins only, is the epoch's first motion's (the background has none).

The readings of one epoch share its model error, so the share's spread over a log is
wider than a binomial's; and the posterior has seen the readings it predicts (a posterior,
not a prior, predictive), which makes the check lenient: a share well below 95% is strong
evidence of misfit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.special import ndtr

from .sound_outliers import Background
from .sound_room import (
    RoomPaths,
    RoomSound,
    SoundSamples,
    centred_times,
    law_values,
    pair_geometry,
    pair_mean,
)

BAND = 0.95  # the central predictive band checked
MIN_MASS = 1e-4  # motions with less posterior mass in an epoch are left out
MIN_INSIDE = 0.90  # below this share inside the band the log is not explained
MAX_BIN_RESIDUAL = 0.5  # a distance bin's mean standardised residual beyond this: a misfit
BINS = 10  # distance bins (deciles)


def ideal_room(gains, sigma: float) -> RoomSound:
    """The ideal model ``y ~ N(k_m / r^2, sigma^2)`` (``gains (3,)`` per ``Motion``) as a
    ``RoomSound``: additive, exponent 2, no floor, reverberation, walls nor epoch noise."""
    return RoomSound(tuple(float(g) for g in gains), noise=float(sigma), law="additive")


class PosteriorPairs(NamedTuple):
    """The (epoch, motion) pairs that carry posterior mass, sorted by epoch.

    Attributes:
        epoch: ``(P,)`` int, the epoch (row of the samples).
        motion: ``(P,)`` int, the motion.
        weight: ``(P,)`` ``xi_i(u)`` renormalised over the epoch's kept motions.
    """

    epoch: np.ndarray
    motion: np.ndarray
    weight: np.ndarray


def posterior_pairs(posterior: np.ndarray, min_mass: float = MIN_MASS,
                    allowed: np.ndarray | None = None) -> PosteriorPairs:
    """The pairs of ``posterior (L, M)`` (rows: ``xi_i``, each summing to 1) with mass at
    least ``min_mass`` (and ``allowed (L, M)`` bool, if given), renormalised per epoch.
    An epoch with no such motion has no pair."""
    xi = np.asarray(posterior, dtype=np.float64)
    keep = xi >= min_mass
    if allowed is not None:
        keep &= allowed
    epoch, motion = np.nonzero(keep)  # row-major: sorted by epoch
    w = xi[epoch, motion]
    total = np.zeros(xi.shape[0])
    np.add.at(total, epoch, w)
    return PosteriorPairs(epoch, motion, w / total[epoch])


class Predictive(NamedTuple):
    """Each pair's marginal of each reading (``(P, N)``, the samples' padding).

    Attributes:
        mean: ``m_ij(u)`` in the law's units (``log y`` or ``y``).
        sd: ``sqrt(v_ij)``.
        distance: ``d_ij(u)``, metres from the listener.
        ok: bool, a valid reading at a feasible point of the motion (``d^2 > 0``).
        epoch_sd: ``(P,)`` the sd of the epoch's mean reading ``sqrt(s^2 / n + tau^2)``
            (the trend's part cancels in the mean).
    """

    mean: np.ndarray
    sd: np.ndarray
    distance: np.ndarray
    ok: np.ndarray
    epoch_sd: np.ndarray


def room_predictive(samples: SoundSamples, paths: RoomPaths, room: RoomSound,
                    epoch: np.ndarray, motion: np.ndarray) -> Predictive:
    """``Predictive`` of the pairs ``(epoch[p], motion[p])`` under ``room`` (its law must be
    the samples')."""
    geom = pair_geometry(samples, paths, epoch, motion)
    mu = pair_mean(geom, room)[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = np.log(mu) if room.law == "power" else mu
        d2 = np.exp(geom.log_d2)
    var = (room.noise ** 2 + room.epoch_noise ** 2
           + room.trend_noise ** 2 * geom.centred * geom.centred)
    ok = geom.valid & geom.feasible[:, None] & np.isfinite(mean)
    epoch_var = room.noise ** 2 / np.maximum(geom.count, 1) + room.epoch_noise ** 2
    return Predictive(np.where(ok, mean, 0.0), np.sqrt(var), np.sqrt(d2), ok,
                      np.sqrt(epoch_var))


class ReadingCheck(NamedTuple):
    """The check of L epochs' padded readings ``(L, N)``.

    Attributes:
        pit: ``F_i(z_ij)`` in [0, 1], NaN where not ``checked``.
        residual: ``(z - E z) / sd z`` under the mixture, NaN where not ``checked``.
        distance: the posterior mean distance to the listener (metres), NaN likewise.
        checked: bool, a valid reading of an epoch with posterior pairs.
        epoch_pit: ``(L,)`` the PIT of each epoch's mean reading (``z``'s mean over its
            checked readings), NaN for an epoch without them: where the model's error
            across epochs is too small, the readings of an epoch stray together and these
            leave the band though single readings stay inside theirs.
    """

    pit: np.ndarray
    residual: np.ndarray
    distance: np.ndarray
    checked: np.ndarray
    epoch_pit: np.ndarray


def mixture_check(z: np.ndarray, valid: np.ndarray, pairs: PosteriorPairs,
                  pred: Predictive) -> ReadingCheck:
    """``ReadingCheck`` of readings ``z (L, N)`` (the law's units), ``valid (L, N)``, from the
    pairs (sorted by epoch) and their ``Predictive`` ``(P, N)``. A reading is checked when
    every pair of its epoch predicts it (``pred.ok``)."""
    l_count, n = z.shape
    out = [np.full((l_count, n), np.nan) for _ in range(3)]
    checked = np.zeros((l_count, n), dtype=bool)
    epoch_pit = np.full(l_count, np.nan)
    if not len(pairs.epoch):
        return ReadingCheck(*out, checked, epoch_pit)
    w = pairs.weight[:, None]
    zp = z[pairs.epoch]
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = ndtr((zp - pred.mean) / pred.sd)
    starts = np.flatnonzero(np.r_[True, pairs.epoch[1:] != pairs.epoch[:-1]])
    rows = pairs.epoch[starts]
    sums = [np.add.reduceat(np.where(pred.ok, x, 0.0), starts, axis=0)
            for x in (w * phi, w * pred.mean, w * (pred.sd ** 2 + pred.mean ** 2),
                      w * pred.distance)]
    bad = np.add.reduceat((~pred.ok).astype(np.int64), starts, axis=0) > 0
    pit, mean, second, dist = sums
    var = np.maximum(second - mean * mean, 0.0)
    good = valid[rows] & ~bad & (var > 0)
    checked[rows] = good
    with np.errstate(divide="ignore", invalid="ignore"):
        resid = (z[rows] - mean) / np.sqrt(var)
    for target, value in zip(out, (np.clip(pit, 0.0, 1.0), resid, dist)):
        target[rows] = np.where(good, value, np.nan)
    epoch_pit[rows] = _epoch_pit(z, valid, pairs, pred, starts,
                                 ~(bad & valid[rows]).any(axis=1))
    return ReadingCheck(*out, checked, epoch_pit)


def _epoch_pit(z: np.ndarray, valid: np.ndarray, pairs: PosteriorPairs, pred: Predictive,
               starts: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """``(E,)`` the PIT of the mean reading of each epoch with pairs (``starts``: each
    one's first pair; ``usable (E,)``: every pair predicts every valid reading), NaN for
    an epoch without valid readings or not usable."""
    count = valid.sum(axis=1)[pairs.epoch]
    zbar = np.where(valid, z, 0.0).sum(axis=1)[pairs.epoch] / np.maximum(count, 1)
    mbar = np.where(pred.ok, pred.mean, 0.0).sum(axis=1) / np.maximum(count, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = pairs.weight * ndtr((zbar - mbar) / pred.epoch_sd)
    out = np.clip(np.add.reduceat(phi, starts), 0.0, 1.0)
    return np.where(usable & (count[starts] > 0), out, np.nan)


def with_background(samples: SoundSamples, room: RoomSound, background: Background,
                    pairs: PosteriorPairs, pred: Predictive
                    ) -> tuple[PosteriorPairs, Predictive]:
    """The pairs and predictive with the background's component per epoch (module
    docstring) appended, sorted by epoch."""
    eps = room.outlier
    epochs = np.unique(pairs.epoch)
    first = np.searchsorted(pairs.epoch, epochs)  # the epoch's first pair lends its distance
    count = samples.count[epochs]
    c = centred_times(samples.tau[epochs], samples.valid[epochs], count)
    bg = Predictive(np.where(pred.ok[first], background.level, 0.0),
                    np.sqrt(background.noise ** 2 + background.spread ** 2
                            + background.slope ** 2 * c * c),
                    pred.distance[first], pred.ok[first],
                    np.sqrt(background.noise ** 2 / np.maximum(count, 1)
                            + background.spread ** 2))
    epoch = np.concatenate([pairs.epoch, epochs])
    order = np.argsort(epoch, kind="stable")
    joined = PosteriorPairs(epoch[order], np.concatenate([pairs.motion, np.full(len(epochs),
                                                                                -1)])[order],
                            np.concatenate([pairs.weight * (1 - eps),
                                            np.full(len(epochs), eps)])[order])
    return joined, Predictive(*(np.concatenate([a, b])[order] for a, b in zip(pred, bg)))


def predictive_check(samples: SoundSamples, paths: RoomPaths, room: RoomSound,
                     posterior: np.ndarray, min_mass: float = MIN_MASS,
                     background: Background | None = None) -> ReadingCheck:
    """The check of ``samples (L, N)`` under ``room`` and the motion posterior
    ``posterior (L, M)`` (rows summing to 1), with the motions of mass ``>= min_mass``;
    ``background``: the outlier component's model, used when ``room.outlier > 0``."""
    if room.law != samples.law:
        raise ValueError(f"the room's law {room.law} is not the samples' {samples.law}")
    pairs = posterior_pairs(posterior, min_mass)
    pred = room_predictive(samples, paths, room, pairs.epoch, pairs.motion)
    infeasible = ~np.all(pred.ok | ~samples.valid[pairs.epoch], axis=1)
    if infeasible.any():  # a motion that cannot make a reading: renormalise without it
        allowed = np.ones(posterior.shape, dtype=bool)
        allowed[pairs.epoch[infeasible], pairs.motion[infeasible]] = False
        pairs = posterior_pairs(posterior, min_mass, allowed)
        pred = room_predictive(samples, paths, room, pairs.epoch, pairs.motion)
    if room.outlier > 0:
        if background is None:
            raise ValueError("a room with an outlier share needs its background model")
        pairs, pred = with_background(samples, room, background, pairs, pred)
    return mixture_check(law_values(samples.y, samples.valid, samples.law), samples.valid,
                         pairs, pred)


class CheckSummary(NamedTuple):
    """A log's check in numbers.

    Attributes:
        readings: readings checked.
        inside: share with ``(1 - band) / 2 <= F <= (1 + band) / 2`` (NaN without readings).
        below, above: shares below and above the band (too quiet, too loud for the model).
        edges: ``(B + 1,)`` distance bin edges (metres; quantiles, so about equal counts).
        bin_residual: ``(B,)`` mean standardised residual per bin (NaN where empty).
        bin_count: ``(B,)`` readings per bin.
        trend: Spearman's correlation of the residual with the distance (NaN if undefined).
        epochs: epochs checked (their mean reading).
        epoch_inside: share of them whose mean reading is inside its band.
        explained: ``inside >= min_inside``, ``epoch_inside >= min_inside`` and every bin's
            mean within ``max_residual``.
        reasons: why not, in words (empty when explained).
    """

    readings: int
    inside: float
    below: float
    above: float
    edges: np.ndarray
    bin_residual: np.ndarray
    bin_count: np.ndarray
    trend: float
    epochs: int
    epoch_inside: float
    explained: bool
    reasons: tuple[str, ...]


def _ranks(x: np.ndarray) -> np.ndarray:
    r = np.empty(x.size)
    r[np.argsort(x, kind="stable")] = np.arange(x.size)
    return r


def summarise(check: ReadingCheck, mask: np.ndarray | None = None, band: float = BAND,
              bins: int = BINS, min_inside: float = MIN_INSIDE,
              max_residual: float = MAX_BIN_RESIDUAL) -> CheckSummary:
    """``CheckSummary`` of the readings ``check.checked`` (and ``mask (L, N)``, if given:
    one log's epochs, say)."""
    sel = check.checked if mask is None else check.checked & mask
    pit, res, dist = check.pit[sel], check.residual[sel], check.distance[sel]
    n = int(pit.size)
    lo, hi = (1.0 - band) / 2, (1.0 + band) / 2
    if n == 0:
        empty = np.full(bins, np.nan)
        return CheckSummary(0, np.nan, np.nan, np.nan, np.full(bins + 1, np.nan), empty,
                            np.zeros(bins, np.int64), np.nan, 0, np.nan, True, ())
    inside, below, above = (float(np.mean(x)) for x in
                            ((pit >= lo) & (pit <= hi), pit < lo, pit > hi))
    edges = np.quantile(dist, np.linspace(0.0, 1.0, bins + 1))
    which = np.clip(np.searchsorted(edges, dist, side="right") - 1, 0, bins - 1)
    count = np.bincount(which, minlength=bins)
    total = np.bincount(which, weights=res, minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    rd, rr = _ranks(dist), _ranks(res)
    trend = (float(np.corrcoef(rd, rr)[0, 1]) if n > 2 and np.ptp(dist) > 0 and np.ptp(res) > 0
             else np.nan)
    reasons = []
    epochs, epoch_inside = _epoch_share(check, mask, lo, hi)
    if inside < min_inside:
        reasons.append(f"{inside:.1%} of {n} readings inside their {band:.0%} predictive band "
                       f"(about {band:.0%} when the model is right; {below:.1%} below it, "
                       f"{above:.1%} above)")
    if epoch_inside < min_inside:
        reasons.append(f"{epoch_inside:.1%} of {epochs} epochs' mean readings inside their "
                       f"{band:.0%} band: an epoch's readings stray together more than the "
                       "model's error across epochs allows, so it weighs the sound too much")
    worst = int(np.nanargmax(np.abs(mean))) if np.any(np.isfinite(mean)) else -1
    if worst >= 0 and abs(mean[worst]) > max_residual:
        reasons.append(f"the residuals depend on the distance: mean standardised residual "
                       f"{mean[worst]:+.2f} at {edges[worst]:.3g}-{edges[worst + 1]:.3g} m "
                       f"(rank correlation with distance {trend:+.2f})")
    return CheckSummary(n, inside, below, above, edges, mean, count, trend, epochs,
                        epoch_inside, not reasons, tuple(reasons))


def _epoch_share(check: ReadingCheck, mask: np.ndarray | None, lo: float, hi: float
                 ) -> tuple[int, float]:
    """``(epochs checked, share of their mean readings inside [lo, hi])`` (in ``mask``'s
    epochs: those with a reading in it)."""
    pit = check.epoch_pit
    if mask is not None:
        pit = pit[np.broadcast_to(mask, check.checked.shape).any(axis=1)]
    pit = pit[np.isfinite(pit)]
    return int(pit.size), float(np.mean((pit >= lo) & (pit <= hi))) if pit.size else np.nan
