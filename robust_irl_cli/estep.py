"""Exact E-step: forward-backward smoothing over the hidden chain ``z_i = (s_i, a_i)``.

The model (DESIGN.md, "E-step: the hidden chain"), for one window of L epochs::

    P(z, o) = p0(s_0) pi_0(a_0|s_0)
              prod_{i<L-1} T(s_{i+1}|s_i,a_i) e_i(s_i,a_i,s_{i+1}) pi_{i+1}(a_{i+1}|s_{i+1})
              * f_{L-1}(s_{L-1}, a_{L-1}),
    f_{L-1}(s, a) = sum_{s'} T(s'|s,a) e_{L-1}(s,a,s'),

with ``e_i(s,a,s') = P(o_i | s_i=s, a_i=a, s_{i+1}=s')``. The final state ``s_L`` is
summed out (it is not part of the chain, but the last emission depends on it).

Log-emissions come in *support form*, ``(L, nnz)`` for one window or ``(W, L, nnz)``
for W windows of equal length, entry ``j`` belonging to the transition
``(s[j], a[j], s'[j]) = mdp.support()[.][j]``; or dense ``(L, S, A, S)`` /
``(W, L, S, A, S)`` for small problems (entries off the support are ignored). A row
of zeros means "no observation" in that epoch.

Messages are normalised per epoch (dynamax-style) and every product
``alpha * T * e`` is formed in log space with the per-window maximum subtracted
before exponentiating, so long windows (L = 10,000) neither underflow nor
overflow. The only approximation: within one epoch, transition mass below
``exp(-745)`` relative to that epoch's largest term is dropped (it would not change
any double-precision result by more than that relative amount).

Cost per window: O(L * nnz + L * S * A) time; memory O(L * S * A) for the stored
forward messages (the marginals have that size anyway) plus O(nnz).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from .mdp import TabularMDP
from .planning import check_initial


class Posterior(NamedTuple):
    """Exact posterior of the hidden chain given the observations.

    Shapes below are for batched input ``(W, L, nnz)``; for a single window
    ``(L, nnz)`` the leading W axis is dropped.

    Attributes:
        marginals: ``gamma_i(s, a) = P(s_i=s, a_i=a | o_0..o_{L-1})``, ``(W, L, S, A)``;
            each ``marginals[w, i]`` sums to 1.
        log_likelihood: ``log P(o_0..o_{L-1})`` per window, ``(W,)`` (a float for one
            window), the sum of the log scaling factors of the forward pass.
        transition_counts: expected transition counts on the support,
            ``sum_{i<L} P(s_i=s[j], a_i=a[j], s_{i+1}=s'[j] | o)``, ``(W, nnz)``
            (the last epoch's ``s_L`` included); each row sums to L. None when
            ``smooth(..., transition_counts=False)``.
    """

    marginals: np.ndarray
    log_likelihood: np.ndarray | float
    transition_counts: np.ndarray


class _Prepared(NamedTuple):
    """Checked inputs in batched support form (internal)."""

    log_e: np.ndarray  # (W, L, nnz)
    log_pi: np.ndarray  # (L, S, A)
    log_p0: np.ndarray  # (S,)
    batched: bool


def _log(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.log(x)


def support_log_emissions(mdp: TabularMDP, log_emissions: np.ndarray) -> tuple[np.ndarray, bool]:
    """Log-emissions as a batched support-form array ``(W, L, nnz)``, and whether the
    input was batched (``(W, L, nnz)`` or ``(W, L, S, A, S)``) rather than one window.

    Dense input ``(..., S, A, S)`` is read on the transition's support only.
    """
    le = np.asarray(log_emissions, dtype=np.float64)
    s_count, a_count, nnz = mdp.num_states, mdp.num_actions, mdp.nnz
    if le.ndim in (4, 5) and le.shape[-3:] == (s_count, a_count, s_count):
        s, a, s_next = mdp.support()
        le = le[..., s, a, s_next]
    elif le.ndim not in (2, 3) or le.shape[-1] != nnz:
        raise ValueError(
            f"log_emissions: expected (L, nnz) or (W, L, nnz) with nnz={nnz}, or dense "
            f"(L, S, A, S) / (W, L, S, A, S) with S={s_count}, A={a_count}; got {le.shape}"
        )
    batched = le.ndim == 3
    if not batched:
        le = le[None]
    if le.shape[1] < 1 or le.shape[0] < 1:
        raise ValueError(f"log_emissions: need at least one window and one epoch, got {le.shape}")
    if not np.max(le) < np.inf:  # one pass, no temporary: max is NaN or +inf if any entry is
        raise ValueError("log_emissions: contains NaN or +infinity")
    return le, batched


def policy_per_epoch(mdp: TabularMDP, policy: np.ndarray, length: int) -> np.ndarray:
    """``pi_i(a|s)`` for epochs ``i < length`` as ``(length, S, A)``.

    ``policy`` is time-varying ``(length, S, A)`` or stationary ``(S, A)`` (broadcast,
    read-only view). Rows must be distributions.
    """
    pi = np.asarray(policy, dtype=np.float64)
    s_count, a_count = mdp.num_states, mdp.num_actions
    if pi.shape == (s_count, a_count):
        pi = np.broadcast_to(pi, (length, s_count, a_count))
    elif pi.shape != (length, s_count, a_count):
        raise ValueError(
            f"policy: expected (L, S, A) = ({length}, {s_count}, {a_count}) or (S, A), "
            f"got {pi.shape}"
        )
    if not np.all(np.isfinite(pi)) or np.any(pi < 0):
        raise ValueError("policy: must be finite and nonnegative")
    if np.max(np.abs(pi.sum(axis=-1) - 1.0)) > 1e-8:
        raise ValueError("policy: each pi_i(.|s) must sum to 1")
    return pi


def _prepare(mdp, policy, log_emissions, initial) -> _Prepared:
    le, batched = support_log_emissions(mdp, log_emissions)
    pi = policy_per_epoch(mdp, policy, le.shape[1])
    p0 = check_initial(mdp, initial)
    # exact distributions (inputs are checked to 1e-8), so forward normalisers are plain sums
    log_pi = _log(pi) - np.log(pi.sum(axis=-1, keepdims=True))
    return _Prepared(le, log_pi, _log(p0) - np.log(p0.sum()), batched)


class _Support(NamedTuple):
    """Flat support arrays and the sums over them (internal)."""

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
_SMALL = 16_384


def _support(mdp: TabularMDP) -> _Support:
    t = mdp.transitions
    s, a, s_next = mdp.support()
    rows = s * mdp.num_actions + a
    nnz = mdp.nnz
    to_next = sp.csr_array(
        (np.ones(nnz), (np.arange(nnz), s_next)), shape=(nnz, mdp.num_states)
    )
    order = np.argsort(s_next, kind="stable")
    sorted_next = s_next[order]
    first = np.flatnonzero(np.r_[True, sorted_next[1:] != sorted_next[:-1]])
    return _Support(rows, s_next, np.log(t.data), t.indptr, np.diff(t.indptr), to_next,
                    _row_indicator(t), order, first, sorted_next[first])


def _sum_rows(sup: _Support, x: np.ndarray) -> np.ndarray:
    """``out[w, r] = sum_{j in CSR row r} x[w, j]``: ``(W, nnz) -> (W, S*A)``."""
    if x.size <= _SMALL:
        return np.add.reduceat(x, sup.indptr[:-1], axis=1)
    return x @ sup.to_row


def _sum_next(sup: _Support, x: np.ndarray) -> np.ndarray:
    """``out[w, s'] = sum_{j: s'[j] = s'} x[w, j]``: ``(W, nnz) -> (W, S)``."""
    if x.size <= _SMALL:
        out = np.zeros((x.shape[0], sup.to_next.shape[1]))
        out[:, sup.next_states] = np.add.reduceat(x[:, sup.by_next], sup.next_starts, axis=1)
        return out
    return x @ sup.to_next


def _row_indicator(t: sp.csr_array) -> sp.csr_array:
    """``(nnz, rows)`` indicator of each stored entry's CSR row: ``x @ it`` sums rows
    (for large arrays a sparse product is faster than ``np.add.reduceat`` along axis 1)."""
    nnz, n_rows = t.nnz, t.shape[0]
    rows = np.repeat(np.arange(n_rows), np.diff(t.indptr))
    return sp.csr_array((np.ones(nnz), (np.arange(nnz), rows)), shape=(nnz, n_rows))


def _row_logsumexp(sup: _Support, values: np.ndarray) -> np.ndarray:
    """``log sum_{j in CSR row r} exp(values[..., j])``: ``(..., nnz) -> (..., S*A)``."""
    m = np.max(values, axis=-1, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    flat = np.exp(values - m).reshape(-1, values.shape[-1])
    sums = _sum_rows(sup, flat).reshape(values.shape[:-1] + (len(sup.row_len),))
    return _log(sums) + m


def last_epoch_log_factor(mdp: TabularMDP, log_e_last: np.ndarray) -> np.ndarray:
    """``log f_{L-1}(s,a) = log sum_s' T(s'|s,a) e_{L-1}(s,a,s')`` as ``(W, S*A)``
    from ``log_e_last (W, nnz)`` (any leading shape: ``(..., nnz) -> (..., S*A)``)."""
    sup = _support(mdp)
    return _row_logsumexp(sup, sup.log_t + log_e_last)


def _forward(sup: _Support, prep: _Prepared, mdp: TabularMDP, store: bool = True):
    """Normalised predictive messages in log space, ``log alpha_i(z) = log P(z_i | o_0..o_{i-1})``
    ``(W, L, S*A)`` (None unless ``store``), and ``log P(o)`` ``(W,)``."""
    le, log_pi = prep.log_e, prep.log_pi
    w_count, length, _ = le.shape
    sa = mdp.num_states * mdp.num_actions
    stored = np.empty((w_count, length, sa)) if store else None
    # alpha_0 = p0 pi_0 sums to 1: p0 and pi_0 are distributions
    log_alpha = np.repeat((prep.log_p0[:, None] + log_pi[0]).reshape(1, sa), w_count, axis=0)
    loglik = np.zeros(w_count)
    for i in range(length - 1):
        if store:
            stored[:, i] = log_alpha
        terms = np.repeat(log_alpha, sup.row_len, axis=1)  # log alpha_i(s_j, a_j), (W, nnz)
        terms += sup.log_t
        terms += le[:, i]
        shift = _finite_max(terms, i, "forward")
        terms -= shift
        np.exp(terms, out=terms)
        pred = _sum_next(sup, terms)  # (W, S): mass arriving in s'
        c = pred.sum(axis=1)  # pi_{i+1}(.|s') sums to 1
        _check_positive(c, i)
        log_pred = _log(pred) - np.log(c)[:, None]
        log_alpha = (log_pred[:, :, None] + log_pi[i + 1][None]).reshape(w_count, sa)
        loglik += np.log(c) + shift[:, 0]
    if store:
        stored[:, -1] = log_alpha
    last = log_alpha + _row_logsumexp(sup, sup.log_t + le[:, -1])
    shift = _finite_max(last, length - 1, "forward")
    c = np.exp(last - shift).sum(axis=1)
    loglik += np.log(c) + shift[:, 0]
    return stored, loglik


def _finite_max(terms: np.ndarray, epoch: int, where: str) -> np.ndarray:
    m = np.max(terms, axis=-1, keepdims=True)
    bad = np.flatnonzero(~np.isfinite(m[:, 0]))
    if bad.size:
        raise ValueError(
            f"observations have probability 0 under the model (window {int(bad[0])}, "
            f"epoch {epoch}, {where} pass)"
        )
    return m


def _check_positive(c: np.ndarray, epoch: int) -> None:
    bad = np.flatnonzero(~(c > 0))
    if bad.size:
        raise ValueError(
            f"observations have probability 0 under the model (window {int(bad[0])}, "
            f"epoch {epoch + 1})"
        )


def smooth(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray,
    initial: np.ndarray | None = None,
    *,
    transition_counts: bool = True,
) -> Posterior:
    """Exact posterior marginals and log-likelihood of the hidden chain (forward-backward).

    Args:
        mdp: the known MDP (transitions and sizes).
        policy: ``pi_i(a|s)``, time-varying ``(L, S, A)`` or stationary ``(S, A)``.
        log_emissions: ``log e_i`` in support form ``(L, nnz)`` / ``(W, L, nnz)`` or dense
            ``(L, S, A, S)`` / ``(W, L, S, A, S)``; see the module docstring.
        initial: ``p0 (S,)``; defaults to ``mdp.initial``.
        transition_counts: also compute ``Posterior.transition_counts`` (else None). The
            marginals then come from the pairwise posteriors on the support; without,
            from ``alpha_i beta_i`` directly, which saves about a third of the backward pass.
    Returns:
        ``Posterior`` (batched if the input was batched).

    Forward: ``alpha_0(s,a) = p0(s) pi_0(a|s)``,
    ``alpha_{i+1}(s',a') ∝ sum_{s,a} alpha_i(s,a) T(s'|s,a) e_i(s,a,s') pi_{i+1}(a'|s')``
    with normaliser ``c_{i+1}``, and ``c_L = sum_z alpha_{L-1}(z) f_{L-1}(z)``;
    ``log P(o) = sum_i log c_i``. Backward: ``beta_{L-1} ∝ f_{L-1}``,
    ``beta_i(s,a) ∝ sum_{s'} T(s'|s,a) e_i(s,a,s') sum_{a'} pi_{i+1}(a'|s') beta_{i+1}(s',a')``;
    ``gamma_i ∝ alpha_i beta_i``.
    """
    prep = _prepare(mdp, policy, log_emissions, initial)
    sup = _support(mdp)
    log_alpha, loglik = _forward(sup, prep, mdp)
    le, log_pi = prep.log_e, prep.log_pi
    w_count, length, nnz = le.shape
    s_count, a_count = mdp.num_states, mdp.num_actions
    marg = log_alpha  # overwritten epoch by epoch, after log alpha_i's last use
    counts = np.zeros((w_count, nnz)) if transition_counts else None
    # last epoch: the pairs (z_{L-1}, s_L) have weight alpha T e_{L-1}
    last = sup.log_t + le[:, -1]
    log_beta = _row_logsumexp(sup, last)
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
        log_beta = _row_logsumexp(sup, msg)
        if transition_counts:
            msg += np.repeat(log_alpha[:, i], sup.row_len, axis=1)
            _pair_posterior(msg, sup, marg, counts, i)
        else:
            marg[:, i] = _normalise_log(log_alpha[:, i] + log_beta)
    marg = marg.reshape(w_count, length, s_count, a_count)
    if not prep.batched:
        return Posterior(marg[0], float(loglik[0]), None if counts is None else counts[0])
    return Posterior(marg, loglik, counts)


def _pair_posterior(pair: np.ndarray, sup: _Support, marg: np.ndarray, counts: np.ndarray,
                    i: int) -> None:
    """From unnormalised log ``P(z_i, s_{i+1}, o)`` on the support ``(W, nnz)`` (overwritten):
    ``marg[:, i] = P(z_i | o)`` (the sum over ``s_{i+1}``) and ``counts += P(z_i, s_{i+1} | o)``."""
    pair -= np.max(pair, axis=1, keepdims=True)
    np.exp(pair, out=pair)
    node = _sum_rows(sup, pair)  # (W, S*A)
    z = node.sum(axis=1, keepdims=True)
    marg[:, i] = node / z
    pair /= z
    counts += pair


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
    return _log(total) + m


def log_likelihood(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray,
    initial: np.ndarray | None = None,
) -> np.ndarray | float:
    """``log P(o_0..o_{L-1})`` per window ``(W,)`` (a float for one window): the forward
    pass of ``smooth`` alone (same arguments)."""
    prep = _prepare(mdp, policy, log_emissions, initial)
    _, loglik = _forward(_support(mdp), prep, mdp, store=False)
    return loglik if prep.batched else float(loglik[0])


def expected_feature_counts(mdp: TabularMDP, posterior: Posterior) -> np.ndarray:
    """``mean_w sum_i E[phi(s_i, a_i) | o^w]``, shape ``(K,)``: the M-step's target."""
    marg = np.asarray(posterior.marginals)
    if marg.ndim == 3:
        marg = marg[None]
    return np.einsum("sa,sak->k", marg.sum(axis=1).mean(axis=0), mdp.features)


def start_marginal(posterior: Posterior) -> np.ndarray:
    """``mean_w P(s_0 = s | o^w)``, shape ``(S,)``: the re-estimated start distribution."""
    marg = np.asarray(posterior.marginals)
    if marg.ndim == 3:
        marg = marg[None]
    p0 = marg[:, 0].sum(axis=-1).mean(axis=0)
    return p0 / p0.sum()
