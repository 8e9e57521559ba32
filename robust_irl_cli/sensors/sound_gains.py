"""The microphone's loudness per motion kind, estimated in closed form (docs/design.md,
"Sensor gains learned with the reward").

Under the samples likelihood ``y_ij ~ N(k_m g_ij(u), sigma^2)``, with ``g_ij(u) =
1 / r_u^2(tau_ij)`` for a motion ``u`` of kind ``m(u)`` (move, turn, stop), an epoch's
log-likelihood depends on the samples only through four sums per motion::

    log e_i(u) = -n_i/2 log(2 pi sigma^2) - (Syy_i - 2 k Syg_i(u) + k^2 Sgg_i(u)) / (2 sigma^2)

with ``Syg_i(u) = sum_j y_ij g_ij(u)``, ``Sgg_i(u) = sum_j g_ij(u)^2`` and ``Syy_i = sum_j
y_ij^2``. So the emissions at any gains cost ``O(L M)`` once these are known, and EM's
M-step for the gains, given the pairwise posterior ``xi_i(u) = P(motion u at epoch i | o)``,
is closed form (``gain_step``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

LOG_2PI = math.log(2.0 * math.pi)
KINDS = 3  # domains.Motion: MOVE, TURN, STOP


class SoundStatistics(NamedTuple):
    """The sums of each epoch's samples against each motion's curve.

    Attributes:
        syg: ``(L, M)`` ``sum_j y_ij g_ij(u)``, 0 where ``feasible`` is False.
        sgg: ``(L, M)`` ``sum_j g_ij(u)^2``, 0 where ``feasible`` is False.
        syy: ``(L,)`` ``sum_j y_ij^2``.
        count: ``(L,)`` finite samples per epoch (0: the epoch carries no sound).
        feasible: ``(L, M)`` bool, ``r_u^2 > 0`` at every sample time (else the motion's
            likelihood is ``-inf``, as in ``sound.log_likelihood_samples``).
    """

    syg: np.ndarray
    sgg: np.ndarray
    syy: np.ndarray
    count: np.ndarray
    feasible: np.ndarray


def sound_statistics(curves: np.ndarray, taus: Sequence[np.ndarray],
                     intensities: Sequence[np.ndarray]) -> SoundStatistics:
    """``SoundStatistics`` of L epochs' samples against M motions' curves.

    Args:
        curves: ``(M, 3)`` each motion's ``r^2(tau) = a tau^2 + b tau + c`` (``motion_curve``).
        taus, intensities: per epoch, the samples' normalised times and values (non-finite
            samples are skipped, as the samples likelihood skips them).
    """
    curves = np.atleast_2d(np.asarray(curves, dtype=np.float64))
    m_count, l_count = curves.shape[0], len(taus)
    syg, sgg = np.zeros((l_count, m_count)), np.zeros((l_count, m_count))
    syy, count = np.zeros(l_count), np.zeros(l_count, dtype=np.int64)
    feasible = np.ones((l_count, m_count), dtype=bool)
    for i, (tau, y) in enumerate(zip(taus, intensities)):
        tau = np.asarray(tau, dtype=np.float64).ravel()
        y = np.asarray(y, dtype=np.float64).ravel()
        keep = np.isfinite(tau) & np.isfinite(y)
        tau, y = tau[keep], y[keep]
        count[i], syy[i] = tau.size, float(y @ y)
        if not tau.size:
            continue
        r2 = (curves[:, 0, None] * tau + curves[:, 1, None]) * tau + curves[:, 2, None]
        ok = np.all(r2 > 0.0, axis=1)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            g = np.where(ok[:, None], 1.0 / r2, 0.0)
        syg[i], sgg[i], feasible[i] = g @ y, np.einsum("mn,mn->m", g, g), ok
    return SoundStatistics(syg, sgg, syy, count, feasible)


def statistics_log_likelihood(stats: SoundStatistics, k: np.ndarray, sigma: float) -> np.ndarray:
    """``log e_i(u)`` ``(L, M)`` at loudness ``k (M,)`` per motion and noise ``sigma``
    (module docstring); epochs without samples are zeros, infeasible motions ``-inf``."""
    if not sigma > 0.0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    k = np.asarray(k, dtype=np.float64)
    sq = stats.syy[:, None] - 2.0 * k * stats.syg + k * k * stats.sgg
    out = -0.5 * stats.count[:, None] * (LOG_2PI + 2.0 * math.log(sigma)) - 0.5 * sq / sigma**2
    out = np.where(stats.feasible, out, -np.inf)
    return np.where(stats.count[:, None] > 0, out, 0.0)


class GainStep(NamedTuple):
    """One closed-form M-step of the gains and the noise.

    Attributes:
        gains: ``(3,)`` loudness per ``Motion`` (the kinds not updated keep theirs).
        sigma: the noise std, ``sqrt`` of the posterior-weighted mean squared residual.
        mass: ``(3,)`` posterior epochs with sound per kind, ``sum_i sum_{u: m(u)=m} xi_i(u)``.
        updated: ``(3,)`` bool, the kinds whose mass reached ``min_mass``.
    """

    gains: np.ndarray
    sigma: float
    mass: np.ndarray
    updated: np.ndarray


def gain_step(stats: SoundStatistics, kind: np.ndarray, motion_posterior: np.ndarray,
              gains: np.ndarray, min_mass: float = 2.0) -> GainStep:
    """Maximise EM's expected complete-data log-likelihood over the gains and ``sigma``.

    ``k_m = sum_i sum_{u: m(u)=m} xi_i(u) Syg_i(u) / sum_i sum_{u: m(u)=m} xi_i(u) Sgg_i(u)``;
    then ``sigma^2 = sum_i sum_u xi_i(u) (Syy_i - 2 k_u Syg_i(u) + k_u^2 Sgg_i(u)) / sum_i n_i``
    (the joint maximiser: ``k`` does not depend on ``sigma``). A kind with less than
    ``min_mass`` epochs of posterior mass keeps its gain from ``gains``.

    Args:
        stats: ``SoundStatistics`` ``(L, M)``.
        kind: ``(M,)`` each motion's ``Motion`` value.
        motion_posterior: ``(L, M)`` ``xi_i(u)``, each row summing to 1.
        gains: ``(3,)`` the current gains.
    """
    xi = np.where(stats.count[:, None] > 0, motion_posterior, 0.0)
    onehot = np.eye(KINDS)[np.asarray(kind, dtype=np.int64)]  # (M, 3)
    num = np.einsum("lm,lm,mk->k", xi, stats.syg, onehot)
    den = np.einsum("lm,lm,mk->k", xi, stats.sgg, onehot)
    mass = xi.sum(axis=0) @ onehot
    updated = (mass >= min_mass) & (den > 0)
    new = np.where(updated, num / np.where(den > 0, den, 1.0), np.asarray(gains, dtype=float))
    k = new[np.asarray(kind, dtype=np.int64)]
    resid = np.einsum("lm,lm->", xi, stats.syy[:, None] - 2 * k * stats.syg + k * k * stats.sgg)
    n = float(stats.count.sum())
    sigma = math.sqrt(max(resid, 0.0) / n) if n > 0 else math.nan
    return GainStep(new, sigma, mass, updated)
