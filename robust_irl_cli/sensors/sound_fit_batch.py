"""Sound curve fits of many epochs at once (what ingest runs).

:func:`fit_sound_curves` runs ``sensors.sound_fit.fit_sound_curve``'s algorithm (the same
checks, starts, Levenberg-Marquardt steps with the same damping schedule, acceptance and
stopping rules, and covariance) on a block of epochs in padded ``(E, N)`` arrays: every
epoch keeps its own state and the block steps in lockstep, one damped solve per epoch and
round. The 3 x 3 solves are LAPACK's, as in the per-epoch code; sums and products are
taken in another order, so results agree to rounding, not bit for bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .sound import REASONS, SoundFit, no_fit
from .sound_fit import DIVERGED

_OK, _TOO_FEW, _DEGEN, _NONFIN, _NOSIG, _BELOW, _BADK, _NOCONV = range(len(REASONS))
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
            return no_fit(int(self.n[i]), REASONS[self.reason[i]])
        return SoundFit(self.params[i].copy(), self.cov[i].copy(), float(self.rmse[i]),
                        int(self.n[i]), True, "")

    def fits(self) -> list[SoundFit]:
        return [self.fit(i) for i in range(self.n.size)]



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
    below = np.max(np.abs(p), axis=1) >= DIVERGED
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
            | (np.max(np.abs(cand), axis=1) >= DIVERGED) | (st.iters[acc] >= max_iter))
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


