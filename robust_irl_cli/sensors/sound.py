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
        if rss == 0.0 or rel_step < 1e-15 or float(np.max(np.abs(p))) >= _DIVERGED:
            break
    return p, rss


# ---------------------------------------------------------------------------------------
# The same fit for many epochs at once.
#
# :func:`fit_sound_curves` runs :func:`fit_sound_curve`'s algorithm (the same checks, starts,
# Levenberg-Marquardt steps with the same damping schedule, acceptance and stopping rules, and
# covariance) on a block of epochs in padded ``(E, N)`` arrays: every epoch keeps its own state
# and the block steps in lockstep, one damped solve per epoch and round. The 3 x 3 solves are
# LAPACK's, as in the per-epoch code; sums and products are taken in another order, so results
# agree to rounding, not bit for bit.

_REASONS = ("", REASON_TOO_FEW, REASON_DEGENERATE, REASON_NON_FINITE, REASON_NO_SIGNAL,
            REASON_BELOW_NOISE, REASON_BAD_K, REASON_NO_CONVERGENCE)
_OK, _TOO_FEW, _DEGEN, _NONFIN, _NOSIG, _BELOW, _BADK, _NOCONV = range(len(_REASONS))
_BLOCK_ELEMENTS = 1 << 18  # padded samples per block: bounds the fit's working memory


class SoundFits(NamedTuple):
    """Fits of ``E`` epochs (see :class:`SoundFit` for the meaning of each field).

    Attributes:
        params: ``(E, 3)``; cov: ``(E, 3, 3)``; rmse: ``(E,)``; n: ``(E,)`` int64;
        ok: ``(E,)`` bool; reason: ``(E,)`` int8 codes, ``REASONS[code]`` the reason text.
    """

    params: np.ndarray
    cov: np.ndarray
    rmse: np.ndarray
    n: np.ndarray
    ok: np.ndarray
    reason: np.ndarray

    def fit(self, i: int) -> SoundFit:
        """Epoch ``i`` as a :class:`SoundFit`."""
        if not self.ok[i]:
            return _no_fit(int(self.n[i]), _REASONS[self.reason[i]])
        return SoundFit(self.params[i].copy(), self.cov[i].copy(), float(self.rmse[i]),
                        int(self.n[i]), True, "")

    def fits(self) -> list[SoundFit]:
        return [self.fit(i) for i in range(self.n.size)]


REASONS = _REASONS


def fit_sound_curves(tau: np.ndarray, intensity: np.ndarray, offsets: np.ndarray, k: float, *,
                     min_samples: int = 8, max_iter: int = 200) -> SoundFits:
    """:func:`fit_sound_curve` of each epoch ``i``, whose samples are
    ``tau[offsets[i]:offsets[i+1]]`` and ``intensity[...]`` (``tau``, ``intensity``: ``(n,)``;
    ``offsets``: ``(E+1,)`` nondecreasing, from 0 to n), computed for many epochs at once.
    Equal to the per-epoch fits up to rounding. A ``max_iter`` below the default 200 stops
    the refinement earlier (a quicker, slightly higher residual: the clock check's use)."""
    tau = np.asarray(tau, dtype=np.float64).ravel()
    y = np.asarray(intensity, dtype=np.float64).ravel()
    off = np.asarray(offsets, dtype=np.int64).ravel()
    if tau.shape != y.shape or off.size < 1 or off[0] != 0 or off[-1] != tau.size:
        raise ValueError("tau, intensity and offsets do not describe the same samples")
    n_epochs = off.size - 1
    seg = np.repeat(np.arange(n_epochs), np.diff(off))
    keep = np.isfinite(tau) & np.isfinite(y)
    seg, tau, y = seg[keep], tau[keep], y[keep]
    n = np.bincount(seg, minlength=n_epochs).astype(np.int64)
    out = SoundFits(np.full((n_epochs, 3), np.nan), np.full((n_epochs, 3, 3), np.nan),
                    np.full(n_epochs, np.nan), n, np.zeros(n_epochs, bool),
                    np.full(n_epochs, _OK, np.int8))
    out.reason[n < max(int(min_samples), 4)] = _TOO_FEW
    try:
        k = float(k)
    except (TypeError, ValueError):
        k = math.nan
    if not (math.isfinite(k) and k > 0.0):
        out.reason[out.reason == _OK] = _BADK
        return out
    if not _is_sorted(seg, tau, y):  # per epoch by (tau, y), as fit_sound_curve sorts
        order = np.lexsort((y, tau, seg))
        seg, tau, y = seg[order], tau[order], y[order]
    new_time = np.ones(seg.size, bool)
    new_time[1:] = (tau[1:] != tau[:-1]) | (seg[1:] != seg[:-1])
    distinct = np.bincount(seg, weights=new_time, minlength=n_epochs)
    out.reason[(out.reason == _OK) & (distinct < 3)] = _DEGEN
    starts = np.concatenate([[0], np.cumsum(n)])
    with np.errstate(all="ignore"):
        for rows in _blocks(np.flatnonzero(out.reason == _OK), n):
            t_pad, y_pad, mask = _padded(tau, y, starts, n, rows)
            _fit_block(t_pad, y_pad, mask, n[rows], k, rows, out, max_iter)
    out.ok[:] = out.reason == _OK
    return out


def _is_sorted(seg: np.ndarray, tau: np.ndarray, y: np.ndarray) -> bool:
    """Whether the rows ``(seg, tau, y)`` (each ``(n,)``) are in lexicographic order."""
    if seg.size < 2:
        return True
    ds, dt, dy = np.diff(seg), np.diff(tau), np.diff(y)
    return bool(np.all((ds > 0) | ((ds == 0) & ((dt > 0) | ((dt == 0) & (dy >= 0))))))


def _pad_width(n: np.ndarray) -> np.ndarray:
    """The padded width of epochs of ``n`` samples: the next multiple of 16. It depends on
    the epoch alone, and so does every row's arithmetic, so an epoch's fit is the same
    whichever epochs share its block (and whatever ``jobs`` is)."""
    return -(-np.asarray(n, dtype=np.int64) // 16) * 16


def _blocks(rows: np.ndarray, n: np.ndarray) -> list[np.ndarray]:
    """``rows`` grouped into blocks of one padded width, each with at most about
    ``_BLOCK_ELEMENTS`` padded samples."""
    width = _pad_width(n[rows])
    order = np.argsort(width, kind="stable")
    rows, width = rows[order], width[order]
    out = []
    for w in np.unique(width):
        group = rows[width == w]
        per = max(1, _BLOCK_ELEMENTS // int(w))
        out.extend(group[i:i + per] for i in range(0, group.size, per))
    return out


def _padded(tau, y, starts, n, rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The samples of ``rows`` (``(B,)`` epoch indices, one padded width ``N``) as ``(B, N)``
    arrays and the ``(B, N)`` mask of real samples (padding: tau 0, y 0)."""
    counts = n[rows]
    width = int(_pad_width(counts).max())
    mask = np.arange(width) < counts[:, None]
    src = (starts[rows][:, None] + np.arange(width))[mask]
    t_pad = np.zeros(mask.shape)
    y_pad = np.zeros(mask.shape)
    t_pad[mask], y_pad[mask] = tau[src], y[src]
    return t_pad, y_pad, mask


def _fail(out: SoundFits, rows: np.ndarray, bad: np.ndarray, code: int) -> np.ndarray:
    """Mark ``rows[bad]`` as failed with ``code``; the mask of the rows still alive."""
    out.reason[rows[bad]] = code
    return ~bad


def _fit_block(t_pad, y_pad, mask, n, k, rows, out: SoundFits, max_iter: int = 200) -> None:
    """Fit the block's epochs (``(B, N)`` padded samples, ``n`` ``(B,)`` counts, ``rows`` their
    indices into ``out``) and write the results into ``out``."""
    yk = y_pad / k
    scale = np.max(np.where(mask, np.abs(yk), 0.0), axis=1)
    alive = _fail(out, rows, ~np.isfinite(scale), _NONFIN)
    no_signal = alive & (~np.any(mask & (y_pad > 0.0), axis=1) | (scale == 0.0))
    alive &= _fail(out, rows, no_signal, _NOSIG)
    t2 = t_pad * t_pad
    alive &= _fail(out, rows, alive & ~np.all(np.isfinite(t2), axis=1), _NONFIN)
    sel = np.flatnonzero(alive)
    data = _BlockData(t2[sel], t_pad[sel], np.where(mask[sel], yk[sel] / scale[sel, None], 0.0),
                      mask[sel], n[sel])
    p, rss, has_start = _best_starts(data)
    alive = _fail(out, rows[sel], ~has_start, _NOCONV)
    sel, data, p, rss = sel[alive], data.take(alive), p[alive], rss[alive]
    p, rss = _levenberg_marquardt_batch(data, p, rss, max_iter)
    below = np.max(np.abs(p), axis=1) >= _DIVERGED
    alive = _fail(out, rows[sel], below, _BELOW)
    unconverged = alive & ~(_feasible_batch(p, data.lo, data.hi) & np.isfinite(rss))
    alive &= _fail(out, rows[sel], unconverged, _NOCONV)
    sel, data, p, rss = sel[alive], data.take(alive), p[alive], rss[alive]
    cov, degenerate = _scaled_covariance_batch(data, p, rss)
    alive = _fail(out, rows[sel], degenerate, _DEGEN)
    sel, p, rss, cov = sel[alive], p[alive], rss[alive], cov[alive]
    s = scale[sel]
    params = p / s[:, None]
    cov = cov / (s * s)[:, None, None]
    rmse = np.sqrt(rss / n[sel]) * k * s
    finite = (np.all(np.isfinite(params), axis=1) & np.all(np.isfinite(cov), axis=(1, 2))
              & np.isfinite(rmse))
    _fail(out, rows[sel], ~finite, _NONFIN)
    done = rows[sel[finite]]
    cov = cov[finite]
    out.params[done] = params[finite]
    out.cov[done] = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    out.rmse[done] = rmse[finite]


class _BlockData(NamedTuple):
    """A block's rescaled samples: ``t2 = tau^2``, ``t``, ``z`` and ``mask`` ``(B, N)`` (padding
    0, mask False), counts ``n`` ``(B,)``."""

    t2: np.ndarray
    t: np.ndarray
    z: np.ndarray
    mask: np.ndarray
    n: np.ndarray

    @property
    def lo(self) -> np.ndarray:
        """``min(0, tau_min)`` ``(B,)`` (samples are sorted by time)."""
        return np.minimum(0.0, self.t[:, 0])

    @property
    def hi(self) -> np.ndarray:
        """``max(1, tau_max)`` ``(B,)``."""
        return np.maximum(1.0, self.t[np.arange(self.n.size), self.n - 1])

    def take(self, sel: np.ndarray) -> _BlockData:
        return _BlockData(*(a[sel] for a in self))

    def model(self, p: np.ndarray) -> np.ndarray:
        """``X p`` ``(B, N)``: ``a tau^2 + b tau + c`` at every sample."""
        return p[:, 0, None] * self.t2 + p[:, 1, None] * self.t + p[:, 2, None]

    def rss(self, p: np.ndarray) -> np.ndarray:
        """``sum (z - 1 / X p)^2`` ``(B,)`` over the real samples."""
        r = self.z - 1.0 / self.model(p)
        return np.sum(np.where(self.mask, r * r, 0.0), axis=1)

    def jacobian(self, m: np.ndarray) -> np.ndarray:
        """``X / m^2`` as ``(B, 3, N)``, zero on the padding."""
        w = self.mask / (m * m)  # padding: m = c > 0 at every feasible p, so w = 0
        jac = np.empty((m.shape[0], 3, m.shape[1]))
        np.multiply(self.t2, w, out=jac[:, 0])
        np.multiply(self.t, w, out=jac[:, 1])
        jac[:, 2] = w
        return jac


def _min_on_intervals(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """:func:`_min_on_interval` of each row: ``p`` ``(..., 3)``, ``lo``, ``hi`` ``(...)``."""
    a, b, c = p[..., 0], p[..., 1], p[..., 2]
    vals = np.minimum((a * lo + b) * lo + c, (a * hi + b) * hi + c)
    t = -b / (2.0 * a)
    inner = (a > 0.0) & (lo < t) & (t < hi)
    return np.where(inner, np.minimum(vals, c - b * b / (4.0 * a)), vals)


def _feasible_batch(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Which rows of ``p`` ``(..., 3)`` keep ``r^2 > 0`` on ``[lo, hi]`` ``(...)``."""
    return np.all(np.isfinite(p), axis=-1) & (_min_on_intervals(p, lo, hi) > 0.0)


def _lstsq_batch(a: np.ndarray, b: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``np.linalg.lstsq(a[i], b[i], rcond=None)`` of each ``i``: ``a`` ``(B, N, c)``, ``b``
    ``(B, N)``, zero rows as padding, ``rows`` ``(B,)`` the real row counts; the minimum-norm
    solutions ``(B, c)``, through the SVD with lstsq's cutoff."""
    u, sv, vt = np.linalg.svd(a, full_matrices=False)
    cutoff = np.finfo(np.float64).eps * np.maximum(rows, a.shape[2])[:, None] * sv[:, :1]
    keep = sv > cutoff
    coef = np.sum(u * b[:, :, None], axis=1)  # U^T b
    coef = np.where(keep, coef / np.where(keep, sv, 1.0), 0.0)
    return np.sum(vt * coef[:, :, None], axis=1)  # V coef


def _start_candidates_batch(d: _BlockData) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_start_candidates` of each row: ``(B, 3, 3)`` candidates (constant, quadratic,
    linear) and ``(B, 3)`` whether each exists."""
    pos = d.mask & (d.z > 0.0)
    zp = np.where(pos, d.z, 0.0)
    npos = np.count_nonzero(pos, axis=1)
    cand = np.zeros((d.n.size, 3, 3))
    cand[:, 0, 2] = 1.0 / (np.sum(zp, axis=1) / npos)
    # distinct times among the positive samples (the samples are sorted by time)
    group = np.cumsum(np.concatenate([np.ones((d.n.size, 1), bool),
                                      d.t[:, 1:] != d.t[:, :-1]], axis=1), axis=1)
    last = np.maximum.accumulate(np.where(pos, group, 0), axis=1)
    prev = np.concatenate([np.zeros((d.n.size, 1), last.dtype), last[:, :-1]], axis=1)
    distinct = np.count_nonzero(pos & (group > prev), axis=1)
    exists = np.stack([np.ones(d.n.size, bool), distinct >= 3, distinct >= 2], axis=1)
    x = np.stack([d.t2, d.t, np.ones_like(d.t)], axis=2)  # (B, N, 3)
    w = (zp * zp)[:, :, None]
    for j, cols in ((1, [0, 1, 2]), (2, [1, 2])):
        sel = np.flatnonzero(exists[:, j])
        if sel.size:
            a_mat = np.where(pos[sel, :, None], x[sel][:, :, cols] * w[sel], 0.0)
            cand[sel[:, None], j, cols] = _lstsq_batch(a_mat, zp[sel], npos[sel])
    return cand, exists


def _best_starts(d: _BlockData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each row's start: the feasible candidate of least RSS (the first on a tie), its RSS,
    and whether there is one (``(B, 3)``, ``(B,)``, ``(B,)``)."""
    cand, exists = _start_candidates_batch(d)
    ok = exists & _feasible_batch(cand, d.lo[:, None], d.hi[:, None])
    rss = np.full(ok.shape, np.inf)
    for j in range(3):
        sel = np.flatnonzero(ok[:, j])
        if sel.size:
            rss[sel, j] = d.take(sel).rss(cand[sel, j])
    masked = np.where(ok, rss, np.inf)
    best = np.argmin(masked, axis=1)
    # a feasible start whose RSS is inf still counts: take the first feasible one then
    best = np.where(np.isinf(masked.min(axis=1)), np.argmax(ok, axis=1), best)
    idx = np.arange(best.size)
    return cand[idx, best], rss[idx, best], ok.any(axis=1)


def _solve_batch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.linalg.solve`` of each ``a[i]`` ``(3, 3)``, ``b[i]`` ``(3,)``: ``(B, 3)`` steps and
    ``(B,)`` which matrices were singular (their steps NaN)."""
    try:
        return np.linalg.solve(a, b[:, :, None])[:, :, 0], np.zeros(b.shape[0], bool)
    except np.linalg.LinAlgError:
        steps = np.full(b.shape, np.nan)
        singular = np.zeros(b.shape[0], bool)
        for i in range(b.shape[0]):
            try:
                steps[i] = np.linalg.solve(a[i], b[i])
            except np.linalg.LinAlgError:
                singular[i] = True
        return steps, singular


class _LMState(NamedTuple):
    """Per-row state of the batched Levenberg-Marquardt: ``p`` ``(B, 3)``, ``rss``, ``lam``
    ``(B,)``, the linearisation ``jtj`` ``(B, 3, 3)``, ``g`` and the damping diagonal ``d``
    ``(B, 3)``, ``tries`` (damped tries in this iteration) and ``iters`` ``(B,)`` int."""

    p: np.ndarray
    rss: np.ndarray
    lam: np.ndarray
    jtj: np.ndarray
    g: np.ndarray
    d: np.ndarray
    tries: np.ndarray
    iters: np.ndarray

    @classmethod
    def start(cls, p: np.ndarray, rss: np.ndarray) -> _LMState:
        rows = p.shape[0]
        return cls(p.copy(), rss.copy(), np.full(rows, 1e-3), np.zeros((rows, 3, 3)),
                   np.zeros((rows, 3)), np.ones((rows, 3)), np.zeros(rows, np.int64),
                   np.zeros(rows, np.int64))


def _linearise(d: _BlockData, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``J^T J`` ``(B, 3, 3)``, ``J^T r`` ``(B, 3)`` and the damping diagonal ``(B, 3)`` (its
    zeros replaced by 1) at ``p`` ``(B, 3)``, J the Jacobian of ``r = z - 1 / (X p)``."""
    m = d.model(p)
    jac = d.jacobian(m)
    r = np.where(d.mask, d.z - 1.0 / m, 0.0)
    jtj = np.empty((m.shape[0], 3, 3))
    for i in range(3):
        for j in range(i, 3):
            jtj[:, i, j] = jtj[:, j, i] = np.sum(jac[:, i] * jac[:, j], axis=1)
    g = np.sum(jac * r[:, None, :], axis=2)
    diag = np.diagonal(jtj, axis1=1, axis2=2).copy()
    diag[diag == 0.0] = 1.0
    return jtj, g, diag


def _levenberg_marquardt_batch(d: _BlockData, p: np.ndarray, rss: np.ndarray,
                               max_iter: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_levenberg_marquardt` of every row, in lockstep: each round makes one damped
    try per unfinished row. The rows' data are compacted as rows finish."""
    st = _LMState.start(p, rss)
    active = np.ones(p.shape[0], bool)
    stale = np.ones(p.shape[0], bool)  # rows whose linearisation is out of date
    live, dc = np.arange(p.shape[0]), d  # the rows that dc holds
    lo, hi = dc.lo, dc.hi
    while True:
        act = active[live]
        if not act.any():
            return st.p, st.rss
        if np.count_nonzero(act) < 0.75 * act.size:
            live, dc, lo, hi, act = live[act], dc.take(act), lo[act], hi[act], act[act]
        if stale[live].any():
            jtj, g, diag = _linearise(dc, st.p[live])
            upd = stale[live]
            for arr, val in ((st.jtj, jtj), (st.g, g), (st.d, diag)):
                arr[live[upd]] = val[upd]
            st.tries[live[upd]] = 0
            stale[live] = False
        _one_try(dc, st, live, act, lo, hi, active, stale, max_iter)


def _one_try(dc: _BlockData, st: _LMState, live: np.ndarray, act: np.ndarray, lo, hi,
             active: np.ndarray, stale: np.ndarray, max_iter: int) -> None:
    """One damped step for each active row among ``live`` (``act`` says which): accept it if
    it is feasible and does not raise the RSS, else raise the damping."""
    lam = st.lam[live]
    damped = st.jtj[live] + lam[:, None, None] * (np.eye(3) * st.d[live][:, None, :])
    damped[~act] = np.eye(3)  # finished rows: a harmless system
    step, singular = _solve_batch(damped, -st.g[live])
    cand = st.p[live] + step
    feas = act & ~singular & _feasible_batch(cand, lo, hi)
    rss_new = np.where(feas, dc.rss(np.where(feas[:, None], cand, st.p[live])), np.inf)
    accept = feas & (rss_new <= st.rss[live])
    rows = live[act]
    st.lam[rows] = np.where(singular, lam * 10.0, np.where(accept, lam, lam * 4.0))[act]
    st.tries[rows] += ~accept[act]
    active[rows[~accept[act] & (st.tries[rows] >= 40)]] = False  # no improvement: stop
    if accept.any():
        _accept_steps(st, live[accept], step[accept], cand[accept], rss_new[accept], active,
                      stale, max_iter)


def _accept_steps(st: _LMState, acc: np.ndarray, step: np.ndarray, cand: np.ndarray,
                  rss_new: np.ndarray, active: np.ndarray, stale: np.ndarray,
                  max_iter: int) -> None:
    """Take the accepted steps of rows ``acc``, then stop the rows that have converged."""
    rel_step = np.max(np.abs(step) / np.maximum(np.abs(cand), 1e-300), axis=1)
    drop = st.rss[acc] - rss_new
    st.p[acc], st.rss[acc] = cand, rss_new
    st.lam[acc] = np.maximum(st.lam[acc] / 5.0, 1e-12)
    st.iters[acc] += 1
    stop = ((drop <= 1e-12 * (rss_new + drop)) | (rss_new == 0.0) | (rel_step < 1e-15)
            | (np.max(np.abs(cand), axis=1) >= _DIVERGED) | (st.iters[acc] >= max_iter))
    active[acc[stop]] = False
    stale[acc[~stop]] = True


def _scaled_covariance_batch(d: _BlockData, p: np.ndarray, rss: np.ndarray
                             ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_scaled_covariance` of each row: ``(B, 3, 3)`` and ``(B,)`` which rows are
    degenerate (their covariance is not to be used)."""
    jac = d.jacobian(d.model(p))  # (B, 3, N)
    col = np.sqrt(np.sum(jac * jac, axis=2))
    bad = ~np.all(np.isfinite(col), axis=1) | np.any(col == 0.0, axis=1)
    sv = np.ones((p.shape[0], 3))  # stand-ins for the degenerate rows (dropped)
    vt = np.tile(np.eye(3), (p.shape[0], 1, 1))
    good = np.flatnonzero(~bad)
    if good.size:
        js = np.swapaxes(jac[good], 1, 2) / col[good][:, None, :]  # (G, N, 3), column-scaled
        _, sv[good], vt[good] = np.linalg.svd(js, full_matrices=False)
    bad |= sv[:, -1] <= sv[:, 0] * 1e-12
    # (V diag(1/sv^2) V^T)_il = sum_j vt_ji vt_jl / sv_j^2
    inv_scaled = np.sum(vt[:, :, :, None] * (vt / (sv * sv)[:, :, None])[:, :, None, :], axis=1)
    sigma2 = rss / (d.n - 3)
    cov = sigma2[:, None, None] * inv_scaled / (col[:, :, None] * col[:, None, :])
    return cov, bad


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
