"""Blocked Gibbs E-step: forward-filter backward-sample (FFBS) whole windows.

Where the paper's sampler (``gibbs``) resamples one node ``z_i = (s_i, a_i)`` at a time,
FFBS draws a whole window's chain at once, exactly from its posterior given the current
policy (the joint of ``estep``, docs/design.md). With ``alpha_i`` the normalised predictive
messages of ``estep.forward_messages``::

    z_{L-1}         ~ alpha_{L-1}(z) f_{L-1}(z),   f_{L-1}(s,a) = sum_s' T(s'|s,a) e_{L-1}(s,a,s')
    z_i | z_{i+1}   ~ alpha_i(z) T(s_{i+1}|z) e_i(z, s_{i+1})      (i = L-2, ..., 0)

(``pi_{i+1}(a_{i+1}|s_{i+1})`` does not depend on ``z_i`` and drops out). The candidates
for ``z_i`` are the predecessors ``(s, a)`` of ``s_{i+1}`` on the support (a row of
``T^T``), weighted in log space with their maximum subtracted, so a draw costs
O(L * max in-degree) per window after one O(L * nnz) forward pass, and any dynamic range
of the emissions is safe. Draws are independent: no burn-in, no mixing problem (the
reason for this module: single-site Gibbs barely moves on the sparse patrol domain).

Estimate and stopping rule: those of ``gibbs`` (``RunningAverage``), a *sweep* being one
new chain per window: ``f_t = mean_w sum_i phi(s_i^w, a_i^w)`` of draw t, running average
``m_t``, stop after ``patience`` consecutive draws with ``||m_t - m_{t-1}||_1 / ||m_t||_1 <
threshold`` or after ``max_sweeps``. Since draws are i.i.d., ``m_t``'s Monte Carlo
standard error is ``std(f) / sqrt(t)`` exactly (no batch means needed).

Draws are made ``batch`` sweeps at a time (vectorised over windows and draws); a batch is
consumed sweep by sweep, so the stopping rule sees exactly the sequence of single draws.
Randomness comes only from ``np.random.default_rng(seed)``: same inputs, seed and batch,
same result.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from ..core.mdp import TabularMDP
from .gibbs import RunningAverage
from .smoothing import forward_messages, last_epoch_log_factor, support_log_emissions


class FFBSResult(NamedTuple):
    """Outcome of ``ffbs_feature_expectations``: Monte Carlo estimates from i.i.d. exact
    draws of whole windows from ``P(z | o)``.

    Attributes:
        feature_expectation: the mean of ``mean_w sum_i phi`` over the draws, ``(K,)``
            (estimates ``smoothing.expected_feature_counts``).
        draws: draws made per window (one "sweep" of the stopping rule each).
        converged: whether the stopping rule fired before ``max_sweeps``.
        marginals: empirical ``P(s_i=s, a_i=a | o)`` over the draws, ``(W, L, S, A)``
            (``(L, S, A)`` for one window).
        draw_features: ``mean_w sum_i phi`` of every draw, ``(T, K)``, i.i.d.
        states, actions: the last draw, ``(W, L)`` int (``(L,)`` for one window).
    """

    feature_expectation: np.ndarray
    draws: int
    converged: bool
    marginals: np.ndarray
    draw_features: np.ndarray
    states: np.ndarray
    actions: np.ndarray


class _Sampler(NamedTuple):
    """Precomputed pieces for drawing chains (internal)."""

    log_alpha: np.ndarray  # (W, L, S*A)
    log_e: np.ndarray  # (W, L, nnz)
    last_cum: np.ndarray  # (W, S*A) cumulative P(z_{L-1} | o), last entry 1
    log_t: np.ndarray  # (nnz,)
    in_indptr: np.ndarray  # (S+1,) predecessors of s' are in_rows[in_indptr[s']:in_indptr[s'+1]]
    in_rows: np.ndarray  # (nnz,) predecessor rows s*A+a, grouped by s'
    in_support: np.ndarray  # (nnz,) their support index j
    in_width: int  # max number of predecessors of a state
    num_actions: int


def _sampler(mdp: TabularMDP, policy, log_emissions, initial) -> tuple[_Sampler, bool]:
    le, batched = support_log_emissions(mdp, log_emissions)
    alpha, _ = forward_messages(mdp, policy, le, initial)
    w_count, length = alpha.shape[:2]
    with np.errstate(divide="ignore"):
        log_alpha = np.log(alpha.reshape(w_count, length, -1))
    last = log_alpha[:, -1] + last_epoch_log_factor(mdp, le[:, -1])
    p = np.exp(last - np.max(last, axis=1, keepdims=True))
    cum = np.cumsum(p, axis=1)
    cum /= cum[:, -1:]
    s, a, s_next = mdp.support()
    keys = (s * mdp.num_actions + a) * mdp.num_states + s_next
    tt = mdp.transitions_t  # (S, S*A): row s' lists the (s, a) leading to it
    in_rows = tt.indices.astype(np.int64)
    in_next = np.repeat(np.arange(mdp.num_states), np.diff(tt.indptr))
    in_support = np.searchsorted(keys, in_rows * mdp.num_states + in_next)
    return _Sampler(log_alpha, le, cum, np.log(mdp.transitions.data), tt.indptr, in_rows,
                    in_support, max(1, int(np.max(np.diff(tt.indptr)))), mdp.num_actions), batched


def _pick(logw: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One index per row of ``logw (..., C)`` (unnormalised log weights, -inf allowed) by
    the inverse CDF; returns ``(...)`` int."""
    p = np.exp(logw - np.max(logw, axis=-1, keepdims=True))
    cum = np.cumsum(p, axis=-1)
    u = rng.random(cum.shape[:-1]) * cum[..., -1]
    return np.minimum((cum <= u[..., None]).sum(axis=-1), cum.shape[-1] - 1)


def _draw(sm: _Sampler, draws: int, rng: np.random.Generator) -> np.ndarray:
    """``draws`` independent posterior chains per window, as ``z = s*A + a``, ``(W, draws, L)``."""
    w_count, length, _ = sm.log_alpha.shape
    z = np.empty((w_count, draws, length), dtype=np.int64)
    u = rng.random((w_count, draws))
    for w in range(w_count):
        z[w, :, -1] = np.searchsorted(sm.last_cum[w], u[w], side="right")
    np.minimum(z[:, :, -1], sm.last_cum.shape[1] - 1, out=z[:, :, -1])
    w_idx = np.arange(w_count)[:, None, None]
    k = np.arange(sm.in_width)
    for i in range(length - 2, -1, -1):
        s1 = z[:, :, i + 1] // sm.num_actions
        start = sm.in_indptr[s1]
        valid = k < (sm.in_indptr[s1 + 1] - start)[..., None]  # (W, draws, C)
        e = np.minimum(start[..., None] + k, len(sm.in_rows) - 1)
        rows, j = sm.in_rows[e], sm.in_support[e]
        logw = sm.log_alpha[w_idx, i, rows] + sm.log_t[j] + sm.log_e[w_idx, i, j]
        logw[~valid] = -np.inf
        z[:, :, i] = np.take_along_axis(rows, _pick(logw, rng)[..., None], axis=-1)[..., 0]
    return z


def sample_chains(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray,
    initial: np.ndarray | None = None,
    *,
    draws: int = 1,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """``draws`` independent exact posterior samples of each window's hidden chain.

    Arguments as ``estep.smooth``. Returns ``(states, actions)``, each ``(draws, W, L)``
    int (``(draws, L)`` for one window).
    """
    if draws < 1:
        raise ValueError(f"draws: must be >= 1, got {draws}")
    sm, batched = _sampler(mdp, policy, log_emissions, initial)
    z = _draw(sm, draws, np.random.default_rng(seed)).transpose(1, 0, 2)
    if not batched:
        z = z[:, 0]
    return z // mdp.num_actions, z % mdp.num_actions


def ffbs_feature_expectations(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray,
    initial: np.ndarray | None = None,
    *,
    threshold: float = 1e-3,
    seed: int = 0,
    max_sweeps: int = 100_000,
    patience: int = 5,
    batch: int = 32,
    callback: Callable[[int, float], None] | None = None,
) -> FFBSResult:
    """Monte Carlo feature expectations of the hidden chain from exact FFBS draws.

    Args:
        mdp, policy, log_emissions, initial: as ``estep.smooth``.
        threshold, patience, max_sweeps, callback: the stopping rule of
            ``gibbs.gibbs_feature_expectations`` (module docstring); one sweep is one draw
            per window, and every sweep is kept (no burn-in).
        seed: seed of ``np.random.default_rng``.
        batch: sweeps drawn per vectorised batch (changes which random numbers a sweep
            uses, not the estimator).
    Returns:
        ``FFBSResult``.
    """
    if threshold <= 0:
        raise ValueError(f"threshold: must be > 0, got {threshold}")
    if max_sweeps < 2 or patience < 1 or batch < 1:
        raise ValueError("need max_sweeps >= 2, patience >= 1 and batch >= 1")
    rng = np.random.default_rng(seed)
    sm, batched = _sampler(mdp, policy, log_emissions, initial)
    w_count, length, sa = sm.log_alpha.shape
    a_count = mdp.num_actions
    phi = mdp.features
    avg = RunningAverage(mdp.num_features, threshold, patience, callback)
    counts = np.zeros(w_count * length * sa)
    cell = (np.arange(w_count)[:, None, None] * length + np.arange(length)) * sa  # (W, 1, L)
    sweep, z = 0, None
    while sweep < max_sweeps and not avg.converged:
        z = _draw(sm, min(batch, max_sweeps - sweep), rng)
        feats = phi[z // a_count, z % a_count].sum(axis=2).mean(axis=0)  # (draws, K)
        used = 0
        for f in feats:
            sweep += 1
            used += 1
            if avg.add(sweep, f):
                break
        z = z[:, :used]
        counts += np.bincount((cell + z).ravel(), minlength=counts.size)
    counts /= len(avg.trace)
    marginals = counts.reshape(w_count, length, mdp.num_states, a_count)
    last = z[:, -1]
    return FFBSResult(
        feature_expectation=avg.mean,
        draws=sweep,
        converged=avg.converged,
        marginals=marginals if batched else marginals[0],
        draw_features=np.array(avg.trace),
        states=last // a_count if batched else last[0] // a_count,
        actions=last % a_count if batched else last[0] % a_count,
    )
