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

Fit (:func:`fit_sound_curve`). Samples are rescaled to ``z = I / (k Y)`` with
``Y = max |I / k|`` so that magnitudes from 1e-30 to 1e30 fit the same way;
the parameters are fitted in those units and scaled back (``p = p' / Y``,
``cov = cov' / Y^2``). The start is a weighted linear least squares fit of
``1 / z = a tau^2 + b tau + c`` on the positive samples only (rows weighted by
``z^2``, the first-order propagation of constant additive noise through
``1/z``); the refinement is Levenberg-Marquardt on ``z`` itself (all samples,
non-positive ones included) with every step kept inside the feasible set
``r^2(tau) > 0`` on ``[min(0, tau_min), max(1, tau_max)]``, so the fitted curve
never has a pole over the epoch. The cone constraints ``a >= 0`` and
``|b| <= 2 sqrt(a c)`` are *not* imposed: projecting onto them clips the
estimate at the boundary (every stationary motion lies on it: ``a = b = 0``),
which biases it and breaks the calibration of the linearised covariance that
the ``params`` emission relies on. The covariance is
``sigma_hat^2 (J^T J)^-1`` at the solution, ``sigma_hat^2 = rss / (n - 3)``.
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

# In the rescaled units (max |z| = 1) a parameter this large means a fitted
# intensity 1e-12 of the largest sample: the optimum is at infinity.
_DIVERGED = 1e12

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


def _min_on_interval(p: np.ndarray, lo: float, hi: float) -> float:
    """Minimum of ``a t^2 + b t + c`` over ``[lo, hi]``."""
    a, b, c = p
    vals = [(a * lo + b) * lo + c, (a * hi + b) * hi + c]
    if a > 0.0:
        t = -b / (2.0 * a)
        if lo < t < hi:
            vals.append(c - b * b / (4.0 * a))
    return min(vals)


def _no_fit(n: int, reason: str) -> SoundFit:
    return SoundFit(_NAN3.copy(), _NAN33.copy(), math.nan, int(n), False, reason)


def fit_sound_curve(
    tau: np.ndarray, intensity: np.ndarray, k: float, *, min_samples: int = 8
) -> SoundFit:
    """Fit ``I = k / (a tau^2 + b tau + c)`` to one epoch's samples (see the module docstring).

    ``tau``, ``intensity``: ``(n,)`` normalised times and intensities; samples
    where either is NaN/inf are dropped (``n`` counts those used). Needs at
    least ``max(min_samples, 4)`` samples at 3 or more distinct times. Never
    raises on finite input; returns ``ok=False`` with a reason instead.
    Deterministic, and independent of the order of the samples.
    """
    tau = np.asarray(tau, dtype=np.float64).ravel()
    y = np.asarray(intensity, dtype=np.float64).ravel()
    if tau.shape != y.shape:
        raise ValueError(f"tau and intensity differ in length: {tau.size} vs {y.size}")
    keep = np.isfinite(tau) & np.isfinite(y)
    tau, y = tau[keep], y[keep]
    n = int(tau.size)
    if n < max(int(min_samples), 4):
        return _no_fit(n, REASON_TOO_FEW)
    try:
        k = float(k)
    except (TypeError, ValueError):
        return _no_fit(n, REASON_BAD_K)
    if not (math.isfinite(k) and k > 0.0):
        return _no_fit(n, REASON_BAD_K)
    # A canonical order makes the result independent of the input order
    # (floating point sums depend on it).
    order = np.lexsort((y, tau))
    tau, y = tau[order], y[order]
    if np.unique(tau).size < 3:
        return _no_fit(n, REASON_DEGENERATE)
    with np.errstate(all="ignore"):
        return _fit(tau, y, k, n)


class _NoFit(Exception):
    """A step of the fit found that there is none; ``reason`` is one of the ``REASON_*``."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def _fit(tau: np.ndarray, y: np.ndarray, k: float, n: int) -> SoundFit:
    """The fit of sorted, finite samples (``tau``, ``y`` ``(n,)``, at least 3 distinct times)."""
    try:
        scale_y, z, x = _rescale(tau, y, k)
        p, rss = _solve_rescaled(tau, z, x)
        cov_scaled = _scaled_covariance(x, p, rss, n)
        return _unscaled_fit(p, cov_scaled, rss, scale_y, k, n)
    except _NoFit as exc:
        return _no_fit(n, exc.reason)


def _rescale(tau: np.ndarray, y: np.ndarray, k: float) -> tuple[float, np.ndarray, np.ndarray]:
    """``(Y, z, X)``: the scale ``Y = max |y / k|``, the samples ``z = y / (k Y)`` ``(n,)`` (so
    that max |z| = 1; the parameters become ``p' = Y p``) and the design ``X`` ``(n, 3)``, rows
    ``(tau^2, tau, 1)``."""
    scale_y = float(np.max(np.abs(y / k)))
    if not math.isfinite(scale_y):
        raise _NoFit(REASON_NON_FINITE)
    if not np.any(y > 0.0) or scale_y == 0.0:
        raise _NoFit(REASON_NO_SIGNAL)
    z = (y / k) / scale_y
    x = np.stack([tau * tau, tau, np.ones_like(tau)], axis=1)
    if not np.all(np.isfinite(x)):
        raise _NoFit(REASON_NON_FINITE)
    return scale_y, z, x


def _solve_rescaled(tau: np.ndarray, z: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, float]:
    """Least squares ``p'`` ``(3,)`` of ``z = 1 / (X p')`` and its residual sum of squares:
    Levenberg-Marquardt from the best feasible start, every step feasible (``r^2 > 0`` on
    ``[min(0, tau_min), max(1, tau_max)]``)."""
    lo, hi = min(0.0, float(tau[0])), max(1.0, float(tau[-1]))

    def rss_of(p: np.ndarray) -> float:
        m = x @ p
        return float(np.sum((z - 1.0 / m) ** 2))

    def feasible(p: np.ndarray) -> bool:
        return bool(np.all(np.isfinite(p))) and _min_on_interval(p, lo, hi) > 0.0

    starts = [p for p in _start_candidates(tau, z, x) if feasible(p)]
    if not starts:
        raise _NoFit(REASON_NO_CONVERGENCE)
    rss_starts = [rss_of(p) for p in starts]
    p = starts[int(np.argmin(rss_starts))]
    rss = min(rss_starts)

    p, rss = _levenberg_marquardt(p, rss, x, z, feasible, rss_of)
    if float(np.max(np.abs(p))) >= _DIVERGED:
        raise _NoFit(REASON_BELOW_NOISE)
    if not (feasible(p) and math.isfinite(rss)):
        raise _NoFit(REASON_NO_CONVERGENCE)
    return p, rss


def _start_candidates(tau: np.ndarray, z: np.ndarray, x: np.ndarray) -> list[np.ndarray]:
    """Starting points ``(3,)`` for the refinement, from the positive samples: the constant
    curve through their mean, and weighted linear fits of ``1/z`` (quadratic, then linear in
    ``tau``) where they have enough distinct times."""
    pos = z > 0.0
    zp = z[pos]
    mean_pos = float(np.mean(zp))
    candidates = [np.array([0.0, 0.0, 1.0 / mean_pos])]
    for cols in ([0, 1, 2], [1, 2]):
        if np.unique(tau[pos]).size >= len(cols):
            # Rows of 1/z = X p weighted by z^2: z^2 (X p) ~ z.
            a_mat = x[pos][:, cols] * (zp * zp)[:, None]
            sol, *_ = np.linalg.lstsq(a_mat, zp, rcond=None)
            p = np.zeros(3)
            p[cols] = sol
            candidates.append(p)
    return candidates


def _scaled_covariance(x: np.ndarray, p: np.ndarray, rss: float, n: int) -> np.ndarray:
    """``sigma_hat^2 (J^T J)^-1`` ``(3, 3)`` at ``p'`` in the rescaled units,
    ``sigma_hat^2 = rss / (n - 3)``."""
    m = x @ p
    jac = x / (m * m)[:, None]  # d(1/m)/dp up to sign; J^T J is the same
    col = np.sqrt(np.sum(jac * jac, axis=0))
    if not np.all(np.isfinite(col)) or np.any(col == 0.0):
        raise _NoFit(REASON_DEGENERATE)
    js = jac / col
    # Invert J^T J through the SVD of the column-scaled Jacobian (stable for the
    # ill-conditioned a/b/c columns of a short observed window).
    _, sv, vt = np.linalg.svd(js, full_matrices=False)
    if sv[-1] <= sv[0] * 1e-12:
        raise _NoFit(REASON_DEGENERATE)
    inv_scaled = (vt.T / (sv * sv)) @ vt
    sigma2 = rss / (n - 3)
    return sigma2 * inv_scaled / np.outer(col, col)


def _unscaled_fit(p: np.ndarray, cov_scaled: np.ndarray, rss: float, scale_y: float, k: float,
                  n: int) -> SoundFit:
    """The fit back in m^2 and intensity units (``p = p' / Y``, ``cov = cov' / Y^2``)."""
    params = p / scale_y
    cov = cov_scaled / (scale_y * scale_y)
    rmse = math.sqrt(rss / n) * k * scale_y
    if not (np.all(np.isfinite(params)) and np.all(np.isfinite(cov)) and math.isfinite(rmse)):
        raise _NoFit(REASON_NON_FINITE)
    cov = 0.5 * (cov + cov.T)
    return SoundFit(params, cov, rmse, n, True, "")


def _levenberg_marquardt(p, rss, x, z, feasible, rss_of, max_iter: int = 200):
    """Minimise ``sum (z - 1/(x p))^2`` from a feasible ``p``, every accepted step feasible."""
    lam = 1e-3
    for _ in range(max_iter):
        m = x @ p
        r = z - 1.0 / m
        jac = x / (m * m)[:, None]  # d r / d p
        jtj = jac.T @ jac
        g = jac.T @ r
        d = np.diag(jtj).copy()
        d[d == 0.0] = 1.0
        improved = False
        for _ in range(40):
            try:
                step = np.linalg.solve(jtj + lam * np.diag(d), -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            cand = p + step
            if feasible(cand):
                rss_new = rss_of(cand)
                if rss_new <= rss:
                    improved = True
                    break
            lam *= 4.0
        if not improved:
            break
        rel_step = float(np.max(np.abs(step) / np.maximum(np.abs(cand), 1e-300)))
        drop = rss - rss_new
        p, rss = cand, rss_new
        lam = max(lam / 5.0, 1e-12)
        # Relative decrease of the RSS: converged once it stalls (rss_new is
        # then at its noise or round-off floor).
        if drop <= 1e-12 * (rss + drop):
            break
        if rss == 0.0 or rel_step < 1e-15 or float(np.max(np.abs(p))) >= _DIVERGED:
            break
    return p, rss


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
