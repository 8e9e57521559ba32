"""The least squares fit of one epoch's sound curve ``I = k / (a tau^2 + b tau + c)``.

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

import numpy as np

from .sound import (
    REASON_BAD_K,
    REASON_BELOW_NOISE,
    REASON_DEGENERATE,
    REASON_NO_CONVERGENCE,
    REASON_NO_SIGNAL,
    REASON_NON_FINITE,
    REASON_TOO_FEW,
    SoundFit,
    no_fit,
)

# In the rescaled units (max |z| = 1) a parameter this large means a fitted
# intensity 1e-12 of the largest sample: the optimum is at infinity.
DIVERGED = 1e12


def _min_on_interval(p: np.ndarray, lo: float, hi: float) -> float:
    """Minimum of ``a t^2 + b t + c`` over ``[lo, hi]``."""
    a, b, c = p
    vals = [(a * lo + b) * lo + c, (a * hi + b) * hi + c]
    if a > 0.0:
        t = -b / (2.0 * a)
        if lo < t < hi:
            vals.append(c - b * b / (4.0 * a))
    return min(vals)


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
        return no_fit(n, REASON_TOO_FEW)
    try:
        k = float(k)
    except (TypeError, ValueError):
        return no_fit(n, REASON_BAD_K)
    if not (math.isfinite(k) and k > 0.0):
        return no_fit(n, REASON_BAD_K)
    # A canonical order makes the result independent of the input order
    # (floating point sums depend on it).
    order = np.lexsort((y, tau))
    tau, y = tau[order], y[order]
    if np.unique(tau).size < 3:
        return no_fit(n, REASON_DEGENERATE)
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
        return no_fit(n, exc.reason)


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
    if float(np.max(np.abs(p))) >= DIVERGED:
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
    mean_pos = float(np.mean(zp)) if zp.size else math.nan  # no positive sample: no start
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
        if rss == 0.0 or rel_step < 1e-15 or float(np.max(np.abs(p))) >= DIVERGED:
            break
    return p, rss


# ---------------------------------------------------------------------------------------
