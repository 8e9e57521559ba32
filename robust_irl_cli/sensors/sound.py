"""Sound sensor math: the intensity curve of one epoch, its fit, and emissions.

Model (docs/design.md, "Sound"). Within one decision epoch the source moves at
constant velocity from ``p0`` to ``p1``; with the normalised time
``tau = (t - t_i) / D`` in ``[0, 1)`` and the listener at ``q``::

    r^2(tau) = a tau^2 + b tau + c,
    a = |p1 - p0|^2,  b = 2 (p1 - p0) . (p0 - q),  c = |p0 - q|^2,
    I(tau)   = k / r^2(tau)  (+ additive Gaussian noise of std sigma).

A turn or a hover is stationary: ``a = b = 0``.

Loudness. The source loudness ``k`` may differ by motion type, but the
per-epoch fit does not know the motion, so it is done with one reference
loudness ``k_ref``. Since ``k_m / r^2 = k_ref / ((k_ref / k_m) r^2)``, a motion
of loudness ``k_m`` has fitted-parameter mean
``(k_ref / k_m) * motion_curve(p0, p1, q)``: see :func:`expected_fit_params`.
The ``samples`` emission needs no such rescaling: it evaluates each candidate
motion's own curve ``k_m / r_m^2`` directly.

The per-epoch fit is ``sensors.sound_fit`` (one epoch) and ``sensors.sound_fit_batch``
(many epochs at once, the one ingest runs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import scipy.linalg

LOG_2PI = math.log(2.0 * math.pi)

REASON_TOO_FEW = "too few samples"
REASON_DEGENERATE = "degenerate"
REASON_NON_FINITE = "non-finite"
REASON_NO_SIGNAL = "no positive signal"
REASON_BELOW_NOISE = "signal below noise"
REASON_BAD_K = "non-positive loudness"
REASON_NO_CONVERGENCE = "no convergence"
# every reason, in the order of the batched fit's int8 codes (``""``: a fit was made)
REASONS = ("", REASON_TOO_FEW, REASON_DEGENERATE, REASON_NON_FINITE, REASON_NO_SIGNAL,
           REASON_BELOW_NOISE, REASON_BAD_K, REASON_NO_CONVERGENCE)

_NAN3 = np.full(3, np.nan)
_NAN33 = np.full((3, 3), np.nan)


class SoundFit(NamedTuple):
    """Least squares fit of ``I = k / (a tau^2 + b tau + c)`` to one epoch's samples.

    Attributes:
        params: ``(3,)`` fitted ``(a, b, c)`` in m^2 (for the loudness ``k`` of the fit);
            NaN when there is no fit.
        cov: ``(3, 3)`` parameter covariance ``sigma_hat^2 (J^T J)^-1``,
            ``sigma_hat^2 = rss / (n - 3)``; NaN when there is no fit.
        rmse: root mean square residual ``sqrt(rss / n)`` in intensity units
            (so ``rss = rmse^2 n``, see :attr:`rss`); NaN when there is no fit.
        n: number of finite samples used (NaN/inf samples are dropped).
        ok: whether a fit was made.
        reason: ``""`` when ok, else one of ``"too few samples"`` (fewer than
            ``max(min_samples, 4)`` finite samples), ``"degenerate"`` (fewer than
            3 distinct times, or a singular Jacobian), ``"non-finite"`` (the
            rescaled problem overflows, e.g. an absurd tau), ``"no positive
            signal"`` (no positive intensity at all: ``k / r^2 > 0`` cannot
            fit), ``"signal below noise"`` (the least squares optimum is the
            zero curve, ``r^2 -> inf``: the samples look like pure noise),
            ``"non-positive loudness"`` (``k <= 0`` or not finite),
            ``"no convergence"``.
    """

    params: np.ndarray
    cov: np.ndarray
    rmse: float
    n: int
    ok: bool
    reason: str

    @property
    def rss(self) -> float:
        """Residual sum of squares ``rmse^2 * n`` (intensity units squared)."""
        return float(self.rmse) ** 2 * int(self.n)


def motion_curve(p0: np.ndarray, p1: np.ndarray, listener: np.ndarray) -> np.ndarray:
    """Geometric truth ``(a, b, c)``, shape ``(..., 3)``, of the motion ``p0 -> p1``.

    ``p0``, ``p1``: ``(..., 2)`` metres; ``listener``: ``(2,)`` (or broadcastable).
    ``a = |p1-p0|^2``, ``b = 2 (p1-p0).(p0-q)``, ``c = |p0-q|^2``.
    """
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.asarray(p1, dtype=np.float64)
    q = np.asarray(listener, dtype=np.float64)
    d = p1 - p0
    e = p0 - q
    d, e = np.broadcast_arrays(d, e)
    return np.stack(
        [np.einsum("...i,...i->...", d, d), 2.0 * np.einsum("...i,...i->...", d, e),
         np.einsum("...i,...i->...", e, e)],
        axis=-1,
    )


def expected_fit_params(
    p0: np.ndarray, p1: np.ndarray, listener: np.ndarray, k_motion, k_ref: float
) -> np.ndarray:
    """Mean ``(..., 3)`` of the parameters fitted with loudness ``k_ref`` for a motion of
    loudness ``k_motion``.

    ``(k_ref / k_motion) * motion_curve(p0, p1, listener)``; ``k_motion`` is a
    scalar or broadcastable to the leading shape ``(...)``.
    """
    ratio = np.asarray(k_ref, dtype=np.float64) / np.asarray(k_motion, dtype=np.float64)
    return ratio[..., None] * motion_curve(p0, p1, listener)


def curve_intensity(tau: np.ndarray, params: np.ndarray, k) -> np.ndarray:
    """Intensity ``k / (a tau^2 + b tau + c)``, shape ``(..., n)``.

    ``tau``: ``(n,)``; ``params``: ``(..., 3)``; ``k``: scalar or broadcastable to
    the leading shape ``(...)`` of ``params``. Where ``r^2 <= 0`` the result is
    ``inf`` or negative, as the formula gives.
    """
    tau = np.asarray(tau, dtype=np.float64)
    p = np.asarray(params, dtype=np.float64)
    k = np.asarray(k, dtype=np.float64)
    r2 = (p[..., 0, None] * tau + p[..., 1, None]) * tau + p[..., 2, None]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return k[..., None] / r2


def no_fit(n: int, reason: str) -> SoundFit:
    return SoundFit(_NAN3.copy(), _NAN33.copy(), math.nan, int(n), False, reason)



def pooled_noise_std(fits: Sequence[SoundFit]) -> float:
    """Pooled residual std ``sqrt(sum_j rss_j / sum_j (n_j - 3))`` over the ok fits.

    ``rss_j = rmse_j^2 n_j``. NaN if no fit is ok.
    """
    num = 0.0
    den = 0
    for f in fits:
        if f.ok and f.n > 3 and math.isfinite(f.rmse):
            num += float(f.rmse) ** 2 * int(f.n)
            den += int(f.n) - 3
    return math.sqrt(num / den) if den > 0 else math.nan


def log_likelihood_samples(
    tau: np.ndarray, intensity: np.ndarray, params: np.ndarray, k, sigma: float
) -> np.ndarray:
    """Log-likelihood ``(M,)`` of one epoch's samples under M candidate curves.

    ``sum_j log N(I_j; k_m / r_m^2(tau_j), sigma^2)`` with ``tau``, ``intensity``
    ``(n,)`` (non-finite samples are skipped), ``params`` ``(M, 3)``, ``k``
    ``(M,)`` or scalar, ``sigma > 0``. No samples gives zeros (no information);
    a candidate with ``r^2 <= 0`` at a sample time gives ``-inf``.
    """
    tau = np.asarray(tau, dtype=np.float64).ravel()
    y = np.asarray(intensity, dtype=np.float64).ravel()
    keep = np.isfinite(tau) & np.isfinite(y)
    tau, y = tau[keep], y[keep]
    params = np.atleast_2d(np.asarray(params, dtype=np.float64))
    m_count = params.shape[0]
    k = np.broadcast_to(np.asarray(k, dtype=np.float64), (m_count,))
    sigma = float(sigma)
    if not sigma > 0.0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    n = tau.size
    out = np.empty(m_count)
    const = -0.5 * n * (LOG_2PI + 2.0 * math.log(sigma))
    # Chunk the (M, n) table of predicted intensities to bound memory.
    step = max(1, int(4_000_000 // max(n, 1)))
    for s in range(0, m_count, step):
        p = params[s:s + step]
        r2 = (p[:, 0, None] * tau + p[:, 1, None]) * tau + p[:, 2, None]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            mu = k[s:s + step, None] / r2
            sq = np.sum((y - mu) ** 2, axis=1)
        bad = np.any(r2 <= 0.0, axis=1) | ~np.isfinite(sq)
        sq[bad] = np.inf
        out[s:s + step] = const - 0.5 * sq / (sigma * sigma)
    return out


def log_likelihood_params(
    fit_params: np.ndarray, fit_cov: np.ndarray, mu: np.ndarray, model_cov: np.ndarray
) -> np.ndarray:
    """The paper's emission ``log N(fit_params; mu_m, fit_cov + model_cov)``, shape ``(M,)``.

    ``fit_params``: ``(3,)``; ``fit_cov``, ``model_cov``: ``(3, 3)``; ``mu``: ``(M, 3)``.
    An epoch without a fit (non-finite ``fit_params`` or ``fit_cov``) gives zeros
    (no information). A fitted covariance can be numerically indefinite: (a, b, c) of a
    short, far-away motion are almost collinear (correlations within 1e-9 of 1), and
    ``(J^T J)^-1`` then loses the sign of its smallest eigenvalue. Negative eigenvalues
    that small (within 1e-9 of the largest) are floored at ``1e-12`` times the largest;
    a covariance further from positive semi-definite raises ``ValueError``.
    """
    x = np.asarray(fit_params, dtype=np.float64).reshape(3)
    mu = np.atleast_2d(np.asarray(mu, dtype=np.float64))
    cov = np.asarray(fit_cov, dtype=np.float64).reshape(3, 3)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(cov))):
        return np.zeros(mu.shape[0])
    total = cov + np.asarray(model_cov, dtype=np.float64).reshape(3, 3)
    total = 0.5 * (total + total.T)
    try:
        chol = np.linalg.cholesky(total)
    except np.linalg.LinAlgError:
        vals, vecs = np.linalg.eigh(total)
        top = float(vals[-1])
        if not (top > 0.0 and vals[0] >= -1e-9 * top):
            raise ValueError("fit_cov + model_cov is not positive semi-definite") from None
        total = (vecs * np.maximum(vals, 1e-12 * top)) @ vecs.T
        chol = np.linalg.cholesky(0.5 * (total + total.T))
    diff = (x - mu).T  # (3, M)
    w = scipy.linalg.solve_triangular(chol, diff, lower=True)
    maha = np.sum(w * w, axis=0)
    logdet = 2.0 * float(np.sum(np.log(np.diag(chol))))
    return -0.5 * (3 * LOG_2PI + logdet + maha)
