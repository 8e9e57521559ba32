"""Kernels of the exact E-step (internal to ``estep``; model and conventions there).

Two implementations of the same forward-backward recursions, batched over W windows:

* **Probability space** (the fast path). Per window and epoch the log-emissions are
  shifted by their maximum over the support, ``m_i = max_j log e_i[j]``, exponentiated
  once and multiplied by ``T``: ``D_i[j] = T_j exp(log e_i[j] - m_i)`` in ``[0, 1]``. Epoch
  i's ``D_i`` for all windows is the data of one block-diagonal sparse matrix with T's
  structure, ``(W*S*A, W*S)``; the forward step is its transpose (CSC, no copy) times
  ``alpha_i``, the backward step the matrix (CSR) times ``u_{i+1}``, each one C loop over
  ``W * nnz`` entries. Forward messages are normalised (``sum_z alpha_i(z) = 1``), backward
  messages scaled so that ``sum_z alpha_i(z) beta_i(z) = 1``; then ``gamma_i = alpha_i beta_i``.
  Per epoch and window this is 3 elementwise passes and one sparse product over nnz in
  each direction, instead of the ~10 passes of the log-space version.
* **Log space** (the reference, and the fallback): messages in logs, each epoch's terms
  shifted by their maximum and each row sum by its row's maximum; robust to any
  dynamic range.

When the probability-space path cannot vouch for its result in a window, that window is
recomputed in log space (``smooth`` does it): a forward normaliser
``c_{i+1} = sum alpha_i T e_i exp(-m_i)`` (or its backward counterpart) below ``TINY``, or
capping backward messages at ``CAP`` (which keeps them finite where ``alpha ~ 0``)
removing more than ``1e-9`` of posterior mass.
Otherwise every term lost to underflow is below the smallest subnormal (~5e-324) in
absolute value, so its relative effect on a normaliser above ``TINY`` is below
``nnz * 1e-73``. This happens only when the observations favour, by more than ~575 nats,
motions the filter gives (almost) no probability to.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from ..core.mdp import TabularMDP
from .motion_form import MotionLogEmissions

TINY = 1e-250
CAP = 1e300


def log_nonneg(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.log(x)


# --------------------------------------------------------------------------- probability space

class Blocks(NamedTuple):
    """Work arrays of the probability-space path for W windows.

    ``data`` is a view of both matrices' stored values: write an epoch's ``D_i`` into it.
    """

    data: np.ndarray  # (W, nnz)
    by_row: sp.csr_array  # (W*S*A, W*S): block w is D_i[w] on T's support
    by_next: sp.csc_array  # (W*S, W*S*A): its transpose, sharing the arrays
    t: np.ndarray  # (nnz,) T on the support
    row_len: np.ndarray  # (S*A,) support entries per row
    s_next: np.ndarray  # (nnz,)


def blocks(mdp: TabularMDP, w_count: int) -> Blocks:
    t = mdp.transitions
    nnz, sa, s_count = mdp.nnz, mdp.num_states * mdp.num_actions, mdp.num_states
    idx = np.int32 if w_count * max(nnz, sa, s_count) < 2**31 - 1 else np.int64
    offsets = np.arange(w_count)[:, None]
    indptr = np.append((t.indptr[:-1][None, :] + nnz * offsets).ravel(), w_count * nnz)
    indices = (t.indices[None, :] + s_count * offsets).ravel()
    by_row = sp.csr_array((np.zeros(w_count * nnz), indices.astype(idx), indptr.astype(idx)),
                          shape=(w_count * sa, w_count * s_count))
    by_next = by_row.T
    if not (np.shares_memory(by_next.data, by_row.data) and by_row.data.flags.c_contiguous):
        raise RuntimeError("scipy copied the block matrix's data")  # pragma: no cover
    return Blocks(by_row.data.reshape(w_count, nnz), by_row, by_next, t.data,
                  np.diff(t.indptr), t.indices.astype(np.int64))


def epoch_shifts(le) -> np.ndarray:
    """``m[w, i] = max_j le[w, i, j]`` (0 where an epoch is all ``-inf``):
    ``(W, L, nnz) -> (W, L)`` (or from ``MotionLogEmissions``, over its motions)."""
    if isinstance(le, MotionLogEmissions):
        m = le.epoch_max()
    else:
        m = np.max(le, axis=2).astype(np.float64)  # float32 input: the shifts stay float64
    m[~np.isfinite(m)] = 0.0
    return m


def _fill(b: Blocks, le, shift: np.ndarray, i: int) -> None:
    """``b.data = T exp(le[:, i] - shift[:, i])`` for ``le (W, L, nnz)`` or
    ``MotionLogEmissions`` (exponentiated per motion, then spread onto the support: the
    same values, M exponentials instead of nnz)."""
    if isinstance(le, MotionLogEmissions):
        _motion_exp(le, shift, i, b.data)
    elif le.dtype == np.float64:
        np.subtract(le[:, i], shift[:, i, None], out=b.data)
        np.exp(b.data, out=b.data)
    else:  # float32: one casting copy, then float64 arithmetic (mixed-type ufuncs buffer)
        np.copyto(b.data, le[:, i])
        np.subtract(b.data, shift[:, i, None], out=b.data)
        np.exp(b.data, out=b.data)
    np.multiply(b.data, b.t, out=b.data)


def _motion_exp(le: MotionLogEmissions, shift: np.ndarray, i: int, out: np.ndarray) -> None:
    """``out = exp(le[:, i] - shift[:, i])`` ``(W, nnz)``: the epoch's M motions
    exponentiated (float64), then spread onto the support entries."""
    e = np.subtract(le.per_motion[:, i], shift[:, i, None], dtype=np.float64)
    np.exp(e, out=e)
    np.take(e, le.index, axis=1, out=out)


# smooth() computes every epoch's D_i once (forward and backward share them) when they
# fit in this many bytes, else twice, in the pass that needs it
STORE_BYTES = 2**29
# a fit keeps them for all its E-steps (they do not depend on theta) within this share of
# the memory available when it starts (``factor_budget``)
FACTOR_SHARE = 1 / 3


def factor_budget() -> int:
    """Bytes a fit may keep its factors in: ``FACTOR_SHARE`` of the memory available now
    (Linux's MemAvailable), at least ``STORE_BYTES`` (also where it cannot be read)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return max(STORE_BYTES, int(int(line.split()[1]) * 1024 * FACTOR_SHARE))
    except (OSError, ValueError, IndexError):
        pass
    return STORE_BYTES


def factors(b: Blocks, le, shift: np.ndarray, limit: int | None = None) -> np.ndarray | None:
    """Every epoch's ``D_i`` as ``(L, W, nnz)`` (contiguous per epoch), or None if larger
    than ``limit`` bytes (default ``STORE_BYTES``). ``le``: ``(W, L, nnz)`` or
    ``MotionLogEmissions``."""
    w_count, length, nnz = le.shape
    if w_count * length * nnz * 8 > (STORE_BYTES if limit is None else limit):
        return None  # float64 whatever le is
    out = np.empty((length, w_count, nnz))
    if isinstance(le, MotionLogEmissions):
        for i in range(length):
            _motion_exp(le, shift, i, out[i])
        np.multiply(out, b.t, out=out)
        return out
    for i in range(length):  # epoch by epoch: a transposing ufunc call is ~2x slower
        if le.dtype == np.float64:
            np.subtract(le[:, i], shift[:, i, None], out=out[i])
        else:
            np.copyto(out[i], le[:, i])
            out[i] -= shift[:, i, None]
    np.exp(out, out=out)
    np.multiply(out, b.t, out=out)
    return out


def _load(b: Blocks, le: np.ndarray, shift: np.ndarray, stored: np.ndarray | None,
          i: int, offset: int = 0) -> np.ndarray:
    """Make epoch i's ``D_i`` the block matrices' data (from ``stored[i - offset]`` if
    given, else computed); returns it ``(W, nnz)``."""
    if stored is None:
        if not np.may_share_memory(b.by_row.data, b.data):  # a pass before read ``stored``
            b.by_row.data = b.by_next.data = b.data.reshape(-1)
        _fill(b, le, shift, i)
        return b.data
    b.by_row.data = b.by_next.data = stored[i - offset].reshape(-1)
    return stored[i - offset]


def _guard(norm: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Mark windows whose normaliser is below ``TINY`` (or NaN) as failed in ``ok`` and give
    them a harmless normaliser of 1 (their results are discarded); returns ``norm``."""
    good = norm >= TINY
    if not good.all():
        ok &= good
        norm[~good] = 1.0
    return norm


def initial_message(p0: np.ndarray, pi0: np.ndarray, w_count: int) -> np.ndarray:
    """``alpha_0(s, a) = p0(s) pi_0(a|s)`` for each window: ``(W, S*A)``."""
    return np.repeat((p0[:, None] * pi0).reshape(1, -1), w_count, axis=0)


def prob_forward(b: Blocks, le: np.ndarray, shift: np.ndarray, pi: np.ndarray, p0: np.ndarray,
                 store: np.ndarray | None = None, stored: np.ndarray | None = None,
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Forward pass in probability space.

    Args:
        le: ``(W, L, nnz)``; shift: ``epoch_shifts(le)``; pi: ``(L, S, A)`` rows summing to 1;
        p0: ``(S,)`` summing to 1; store: ``(W, L, S*A)`` to receive ``alpha_i`` or None;
        stored: ``factors(b, le, shift)`` or None.
    Returns:
        ``(log P(o) (W,), ok (W,) bool)``: which windows can be trusted (the others must be
        redone in log space).
    """
    w_count, length, _ = le.shape
    loglik, ok = shift.sum(axis=1), np.ones(w_count, dtype=bool)
    forward_steps(b, le, shift, pi, initial_message(p0, pi[0], w_count), range(length),
                  loglik, ok, store, stored)
    return loglik, ok


def forward_steps(b: Blocks, le, shift, pi, alpha: np.ndarray, epochs: range,
                  loglik: np.ndarray | None, ok: np.ndarray, store: np.ndarray | None = None,
                  stored: np.ndarray | None = None, keep: np.ndarray | None = None,
                  ) -> np.ndarray | None:
    """``prob_forward``'s recursion over the consecutive ``epochs`` from ``alpha`` =
    ``alpha_{epochs.start} (W, S*A)``: ``store[:, i - epochs.start] = alpha_i``, a copy of
    ``D_i`` into ``keep[i - epochs.start]`` (``(len(epochs), W, nnz)``) if given, the log
    normalisers added to ``loglik (W,)`` (None: not summed). Returns ``alpha_{epochs.stop}``,
    or None after the last epoch (whose normaliser ``alpha_{L-1} . f_{L-1}`` it adds)."""
    w_count, length, _ = le.shape
    s_count = pi.shape[1]
    for i in epochs:
        if store is not None:
            store[:, i - epochs.start] = alpha
        data = _load(b, le, shift, stored, i)
        if keep is not None:
            keep[i - epochs.start] = data
        if i == length - 1:  # f_{L-1} exp(-m_{L-1}): the last epoch sums s_L out
            f = (b.by_row @ np.ones(w_count * s_count)).reshape(w_count, -1)
            c = _guard(np.einsum("wz,wz->w", alpha, f), ok)
            if loglik is not None:
                loglik += np.log(c)
            return None
        pred = (b.by_next @ alpha.ravel()).reshape(w_count, s_count)
        c = _guard(pred.sum(axis=1), ok)
        if loglik is not None:
            loglik += np.log(c)
        pred /= c[:, None]
        alpha = (pred[:, :, None] * pi[i + 1]).reshape(w_count, -1)
    return alpha


def prob_backward(b: Blocks, le: np.ndarray, shift: np.ndarray, pi: np.ndarray,
                  marg: np.ndarray, ok: np.ndarray, counts: np.ndarray | None = None,
                  stored: np.ndarray | None = None) -> None:
    """Backward pass in probability space, after ``prob_forward(..., store=marg)``.

    Overwrites ``marg (W, L, S*A)`` (holding ``alpha``) with ``gamma``, adds the pairwise
    posteriors ``alpha_i(z_j) D_i[j] u_{i+1}(s'_j) / d_i`` on the support to
    ``counts (W, nnz)`` if given (``(W, L, nnz)``: per epoch, see ``add_pairs``), and clears
    ``ok`` for windows that must be redone in log space. Per epoch:
    ``u_{i+1}(s') = sum_a' pi_{i+1}(a'|s') beta_{i+1}(s',a')`` (1 for ``i = L-1``: ``s_L``
    is summed out), ``v_i = D_i u_{i+1}``, ``d_i = alpha_i . v_i``,
    ``beta_i = v_i / d_i`` (capped at ``CAP``), ``gamma_i = alpha_i beta_i``.
    """
    w_count, length, _ = le.shape
    backward_steps(b, le, shift, pi, marg, ok, np.ones((w_count, pi.shape[1])),
                   range(length), counts, stored)


def backward_steps(b: Blocks, le, shift, pi, marg: np.ndarray, ok: np.ndarray, u: np.ndarray,
                   epochs: range, counts: np.ndarray | None = None,
                   stored: np.ndarray | None = None, offset: int = 0) -> np.ndarray:
    """``prob_backward``'s recursion over the consecutive ``epochs``, last first, from
    ``u = u_{epochs.stop} (W, S)``; ``marg[:, i - epochs.start]`` holds ``alpha_i`` and
    receives ``gamma_i``; ``D_i`` from ``stored[i - offset]`` if given. Returns
    ``u_{epochs.start}`` (unused when the range starts at 0)."""
    w_count = le.shape[0]
    s_count, a_count = pi.shape[1:]
    for i in reversed(epochs):
        data = _load(b, le, shift, stored, i, offset)
        v = (b.by_row @ u.ravel()).reshape(w_count, -1)  # <= max u <= CAP
        alpha = marg[:, i - epochs.start]  # a view: overwritten with gamma_i below
        r = 1.0 / _guard(np.einsum("wz,wz->w", alpha, v), ok)
        if counts is not None:  # each alpha r D u <= gamma_i(z) <= 1: no overflow
            xi = np.repeat(alpha * r[:, None], b.row_len, axis=1)
            xi *= data
            xi *= np.take(u, b.s_next, axis=1)  # (with out=, take buffers: 3x slower)
            add_pairs(counts, i, xi)
        if i > 0:
            with np.errstate(over="ignore"):
                big = np.flatnonzero(v.max(axis=1) * r > CAP)
                if big.size:
                    capped = _cap(alpha[big], v[big] * r[big, None], ok, big)
        np.multiply(alpha, v, out=alpha)  # gamma_i = alpha_i v_i / d_i, alpha_i's last use
        alpha *= r[:, None]
        if i > 0:
            with np.errstate(over="ignore"):
                beta = np.multiply(v, r[:, None], out=v)
            if big.size:
                beta[big] = capped
            u = np.einsum("wsa,sa->ws", beta.reshape(w_count, s_count, a_count), pi[i])
    return u


def _cap(alpha: np.ndarray, beta: np.ndarray, ok: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """``min(beta, CAP)`` (``(n, S*A)`` for the given windows, may hold +inf), keeping the
    recursion finite; a window where the cap removes more than 1e-9 of posterior mass
    (``sum_z alpha beta`` drops) is marked failed."""
    capped = np.minimum(beta, CAP)
    with np.errstate(invalid="ignore"):  # inf * 0 where alpha = 0: no mass
        lost = np.nansum(alpha * (beta - capped), axis=1)
    ok[windows[lost > 1e-9]] = False
    return capped


# --------------------------------------------------------------------------- log space

class Support(NamedTuple):
    """Flat support arrays and the sums over them (log-space path)."""

    rows: np.ndarray  # (nnz,) row s*A+a
    s_next: np.ndarray  # (nnz,)
    log_t: np.ndarray  # (nnz,)
    indptr: np.ndarray  # (S*A+1,)
    row_len: np.ndarray  # (S*A,) nonzeros per row, all >= 1
    to_next: sp.csr_array  # (nnz, S) indicator of s'[j]
    to_row: sp.csr_array  # (nnz, S*A) indicator of row[j]
    by_next: np.ndarray  # support indices sorted by s' (stable)
    next_starts: np.ndarray  # where each nonempty s' segment starts in ``by_next``
    next_states: np.ndarray  # the s' of each nonempty segment


# Below this many elements a (W, nnz) array is summed with np.add.reduceat, above it with
# a sparse product (scipy's per-call overhead is ~30 us; reduceat along axis 1 is slower
# per element). Both give the same sums up to rounding.
SMALL = 16_384


def support(mdp: TabularMDP) -> Support:
    t = mdp.transitions
    s, a, s_next = mdp.support()
    rows = s * mdp.num_actions + a
    nnz = mdp.nnz
    to_next = sp.csr_array((np.ones(nnz), (np.arange(nnz), s_next)), shape=(nnz, mdp.num_states))
    to_row = sp.csr_array((np.ones(nnz), (np.arange(nnz), rows)), shape=(nnz, t.shape[0]))
    order = np.argsort(s_next, kind="stable")
    sorted_next = s_next[order]
    first = np.flatnonzero(np.r_[True, sorted_next[1:] != sorted_next[:-1]])
    return Support(rows, s_next, np.log(t.data), t.indptr, np.diff(t.indptr), to_next,
                   to_row, order, first, sorted_next[first])


def _sum_rows(sup: Support, x: np.ndarray) -> np.ndarray:
    """``out[w, r] = sum_{j in CSR row r} x[w, j]``: ``(W, nnz) -> (W, S*A)``."""
    if x.size <= SMALL:
        return np.add.reduceat(x, sup.indptr[:-1], axis=1)
    return x @ sup.to_row


def _sum_next(sup: Support, x: np.ndarray) -> np.ndarray:
    """``out[w, s'] = sum_{j: s'[j] = s'} x[w, j]``: ``(W, nnz) -> (W, S)``."""
    if x.size <= SMALL:
        out = np.zeros((x.shape[0], sup.to_next.shape[1]))
        out[:, sup.next_states] = np.add.reduceat(x[:, sup.by_next], sup.next_starts, axis=1)
        return out
    return x @ sup.to_next


def row_logsumexp(sup: Support, values: np.ndarray) -> np.ndarray:
    """``log sum_{j in CSR row r} exp(values[..., j])``: ``(..., nnz) -> (..., S*A)``, each
    row shifted by its own maximum (rows may differ by any amount)."""
    flat = values.reshape(-1, values.shape[-1])
    m = np.maximum.reduceat(flat, sup.indptr[:-1], axis=1)  # every row has an entry
    m[~np.isfinite(m)] = 0.0
    x = flat - np.repeat(m, sup.row_len, axis=1)
    np.exp(x, out=x)
    return (log_nonneg(_sum_rows(sup, x)) + m).reshape(values.shape[:-1] + (len(sup.row_len),))


def _impossible(windows: np.ndarray, bad: np.ndarray, epoch: int, where: str = "") -> None:
    if bad.size:
        raise ValueError(
            f"observations have probability 0 under the model (window {int(windows[bad[0]])}, "
            f"epoch {epoch}{', ' + where + ' pass' if where else ''})"
        )


def _finite_max(terms: np.ndarray, windows, epoch: int, where: str) -> np.ndarray:
    m = np.max(terms, axis=-1, keepdims=True)
    _impossible(windows, np.flatnonzero(~np.isfinite(m[:, 0])), epoch, where)
    return m


def log_forward(sup: Support, le, log_pi, log_p0, windows, store: bool = True):
    """Normalised predictive messages in log space, ``log alpha_i(z) = log P(z_i | o_0..o_{i-1})``
    ``(W, L, S*A)`` (None unless ``store``), and ``log P(o)`` ``(W,)``. ``windows (W,)``:
    the windows' indices in the caller's batch, for error messages."""
    w_count, length, _ = le.shape
    sa = log_pi.shape[1] * log_pi.shape[2]
    stored = np.empty((w_count, length, sa)) if store else None
    # alpha_0 = p0 pi_0 sums to 1: p0 and pi_0 are distributions
    log_alpha = np.repeat((log_p0[:, None] + log_pi[0]).reshape(1, sa), w_count, axis=0)
    loglik = np.zeros(w_count)
    for i in range(length - 1):
        if store:
            stored[:, i] = log_alpha
        terms = np.repeat(log_alpha, sup.row_len, axis=1)  # log alpha_i(s_j, a_j), (W, nnz)
        terms += sup.log_t
        terms += le[:, i]
        shift = _finite_max(terms, windows, i, "forward")
        terms -= shift
        np.exp(terms, out=terms)
        pred = _sum_next(sup, terms)  # (W, S): mass arriving in s'
        c = pred.sum(axis=1)  # pi_{i+1}(.|s') sums to 1
        _impossible(windows, np.flatnonzero(~(c > 0)), i + 1)
        log_pred = log_nonneg(pred) - np.log(c)[:, None]
        log_alpha = (log_pred[:, :, None] + log_pi[i + 1][None]).reshape(w_count, sa)
        loglik += np.log(c) + shift[:, 0]
    if store:
        stored[:, -1] = log_alpha
    last = log_alpha + row_logsumexp(sup, sup.log_t + le[:, -1])
    shift = _finite_max(last, windows, length - 1, "forward")
    c = np.exp(last - shift).sum(axis=1)
    loglik += np.log(c) + shift[:, 0]
    return stored, loglik


def log_smooth(sup: Support, le, log_pi, log_p0, windows, transition_counts: bool,
               per_epoch: bool = False):
    """Forward-backward in log space:
    ``(gamma (W, L, S*A), log P(o) (W,), counts (W, nnz) or None)``; with ``per_epoch`` the
    counts are ``(W, L, nnz)``, one row of pairwise posteriors per epoch."""
    log_alpha, loglik = log_forward(sup, le, log_pi, log_p0, windows)
    w_count, length, nnz = le.shape
    s_count, a_count = log_pi.shape[1:]
    marg = log_alpha  # overwritten epoch by epoch, after log alpha_i's last use
    shape = (w_count, length, nnz) if per_epoch else (w_count, nnz)
    counts = np.zeros(shape) if transition_counts else None
    # last epoch: the pairs (z_{L-1}, s_L) have weight alpha T e_{L-1}
    last = sup.log_t + le[:, -1]
    log_beta = row_logsumexp(sup, last)
    if transition_counts:
        last += np.repeat(log_alpha[:, -1], sup.row_len, axis=1)
        _pair_posterior(last, sup, marg, counts, length - 1)
    else:
        marg[:, -1] = _normalise_log(log_alpha[:, -1] + log_beta)
    for i in range(length - 2, -1, -1):
        # log u_{i+1}(s') = log sum_a' pi_{i+1}(a'|s') beta_{i+1}(s',a')
        log_u = _logsumexp_last(log_beta.reshape(w_count, s_count, a_count) + log_pi[i + 1][None])
        msg = np.take(log_u, sup.s_next, axis=1)  # (W, nnz)
        msg += sup.log_t
        msg += le[:, i]
        log_beta = row_logsumexp(sup, msg)
        if transition_counts:
            msg += np.repeat(log_alpha[:, i], sup.row_len, axis=1)
            _pair_posterior(msg, sup, marg, counts, i)
        else:
            marg[:, i] = _normalise_log(log_alpha[:, i] + log_beta)
    return marg, loglik, counts


def _pair_posterior(pair: np.ndarray, sup: Support, marg: np.ndarray, counts: np.ndarray,
                    i: int) -> None:
    """From unnormalised log ``P(z_i, s_{i+1}, o)`` on the support ``(W, nnz)`` (overwritten):
    ``marg[:, i] = P(z_i | o)`` (the sum over ``s_{i+1}``) and ``counts += P(z_i, s_{i+1} | o)``."""
    pair -= np.max(pair, axis=1, keepdims=True)
    np.exp(pair, out=pair)
    node = _sum_rows(sup, pair)  # (W, S*A)
    z = node.sum(axis=1, keepdims=True)
    marg[:, i] = node / z
    pair /= z
    add_pairs(counts, i, pair)


def add_pairs(counts: np.ndarray, i: int, xi: np.ndarray) -> None:
    """Add epoch ``i``'s pairwise posteriors ``xi (W, nnz)`` to ``counts``: summed over
    epochs when it is ``(W, nnz)``, into ``counts[:, i]`` when it is ``(W, L, nnz)``."""
    if counts.ndim == 3:
        counts[:, i] += xi
    else:
        counts += xi


def _normalise_log(x: np.ndarray) -> np.ndarray:
    """``exp(x)`` normalised over the last axis (``(W, n)``)."""
    p = np.exp(x - np.max(x, axis=-1, keepdims=True))
    return p / p.sum(axis=-1, keepdims=True)


def _logsumexp_last(x: np.ndarray) -> np.ndarray:
    """``log sum_a exp x[..., a]`` over a short last axis (actions), by an explicit loop:
    numpy's reductions over a length-A contiguous axis are slow."""
    m = x[..., 0].copy()
    for k in range(1, x.shape[-1]):
        np.maximum(m, x[..., k], out=m)
    m = np.where(np.isfinite(m), m, 0.0)
    total = np.zeros_like(m)
    for k in range(x.shape[-1]):
        total += np.exp(x[..., k] - m)
    return log_nonneg(total) + m
