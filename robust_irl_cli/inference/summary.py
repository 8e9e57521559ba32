"""The E-step a fit needs, in bounded memory: the posterior summed over windows.

A fit never looks at one window's marginals: the M-step and the marginal likelihood's
gradient take ``sum_w gamma^w_i(s, a)`` per epoch (the soft policy is time-varying and the
same in every window), the start distribution's update takes ``P(s_0 | o^w)``, and the
objective ``log P(o^w)``. ``smooth_summary`` returns just those. It runs ``smooth``'s passes
on blocks of windows, each block's marginals in one work array of at most ``block_bytes``
(at least one window), and adds them up window by window in window order, so its output
does not depend on the block size (it equals ``summarise(smooth(...))`` to the last bit).

Memory beyond the inputs: the ``(L, S, A)`` sum, one block's ``(b, L, S*A)`` marginals and
``O(b * nnz)`` per-epoch work arrays; emission factors are kept for all epochs only when
they fit ``kernels.STORE_BYTES`` (shared among the threads), as in ``smooth``. Float32
log-emissions are read as they are (the passes compute in float64 epoch by epoch), which
halves the input.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np

from ..core.mdp import TabularMDP
from . import kernels
from .checkpoint import CheckpointRedo, checkpointed_block, window_cost
from .smoothing import (
    Emissions,
    Implementation,
    Posterior,
    _prepare,
    _Prepared,
    _smooth_prepared,
)

__all__ = ["BLOCK_BYTES", "PosteriorSummary", "summarise", "smooth_summary",
           "summary_feature_counts", "summary_start_marginal", "window_blocks"]

BLOCK_BYTES = 2**28
"""Default bound on one block's marginals, ``(b, L, S*A)`` float64 (256 MiB)."""


class PosteriorSummary(NamedTuple):
    """The posterior of W windows, reduced to what a fit uses.

    Attributes:
        epoch_marginals: ``sum_w P(s_i = s, a_i = a | o^w)``, ``(L, S, A)``.
        start_marginals: ``P(s_0 = s | o^w)`` per window, ``(W, S)``.
        log_likelihood: ``log P(o^w)`` per window, ``(W,)``.
        transition_counts: ``(W, nnz)`` as ``Posterior.transition_counts``, or None.
    """

    epoch_marginals: np.ndarray
    start_marginals: np.ndarray
    log_likelihood: np.ndarray
    transition_counts: np.ndarray | None


def summarise(posterior: Posterior) -> PosteriorSummary:
    """A ``Posterior`` (one window or batched) reduced to a ``PosteriorSummary``."""
    marg = np.asarray(posterior.marginals)
    counts = posterior.transition_counts
    if marg.ndim == 3:  # one window
        marg = marg[None]
        counts = None if counts is None else np.asarray(counts)[None]
    total = np.zeros(marg.shape[1:])
    for m in marg:  # window order, as smooth_summary adds them
        total += m
    return PosteriorSummary(total, marg[:, 0].sum(axis=-1),
                            np.atleast_1d(np.asarray(posterior.log_likelihood, dtype=float)),
                            counts)


def summary_feature_counts(mdp: TabularMDP, summary: PosteriorSummary) -> np.ndarray:
    """``mean_w sum_i E[phi(s_i, a_i) | o^w]``, ``(K,)``: ``expected_feature_counts``."""
    w_count = summary.start_marginals.shape[0]
    return np.einsum("sa,sak->k", summary.epoch_marginals.sum(axis=0) / w_count, mdp.features)


def summary_start_marginal(summary: PosteriorSummary) -> np.ndarray:
    """``mean_w P(s_0 = s | o^w)``, ``(S,)``: ``start_marginal``."""
    p0 = summary.start_marginals.mean(axis=0)
    return p0 / p0.sum()


def window_blocks(w_count: int, window_bytes: int, block_bytes: int) -> list[slice]:
    """Consecutive slices of ``range(w_count)``, each of at most ``block_bytes //
    window_bytes`` windows (at least one)."""
    per_block = max(1, int(block_bytes) // max(1, int(window_bytes)))
    return [slice(w, min(w + per_block, w_count)) for w in range(0, w_count, per_block)]


def smooth_summary(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray | Emissions,
    initial: np.ndarray | None = None,
    *,
    transition_counts: bool = False,
    implementation: Implementation = "scaled",
    block_bytes: int = BLOCK_BYTES,
    threads: int = 1,
) -> PosteriorSummary:
    """``summarise(smooth(mdp, policy, log_emissions, initial, ...))`` without the
    ``(W, L, S, A)`` marginals: windows in blocks of at most ``block_bytes`` of marginals.

    Arguments as ``smoothing.smooth`` (``log_emissions`` may be float32). The output is
    batched (``start_marginals (W, S)``) even for one window ``(L, nnz)``. ``threads > 1``
    splits each block's windows among that many threads (numpy and scipy's sparse products
    release the GIL); a block then holds at least ``threads`` windows. The output is the
    same to the last bit for any ``threads`` and ``block_bytes``.
    """
    return summary_prepared(mdp, _prepare(mdp, policy, log_emissions, initial),
                            transition_counts, implementation, block_bytes, threads)


def summary_prepared(mdp: TabularMDP, prep: _Prepared, transition_counts: bool = False,
                     implementation: Implementation = "scaled",
                     block_bytes: int = BLOCK_BYTES, threads: int = 1) -> PosteriorSummary:
    """``smooth_summary`` on inputs already checked by ``smoothing._prepare``."""
    if int(threads) < 1:
        raise ValueError(f"threads: expected at least 1, got {threads}")
    threads = int(threads)
    log_windows = np.zeros(prep.log_e.shape[0], dtype=bool)
    pool = ThreadPoolExecutor(threads) if threads > 1 and prep.log_e.shape[0] > 1 else None
    try:
        while True:
            try:
                return _summary_pass(mdp, prep, transition_counts, implementation,
                                     block_bytes, threads, pool, log_windows)
            except CheckpointRedo as redo:  # windows in log space from the start, then
                log_windows[redo.windows] = True
    finally:
        if pool is not None:
            pool.shutdown()


def _summary_pass(mdp, prep, transition_counts, implementation, block_bytes, threads, pool,
                  log_windows) -> PosteriorSummary:
    """One pass of ``summary_prepared`` over blocks of windows: whole windows where
    ``threads`` of them fit ``block_bytes``, else checkpointed (``checkpoint``)."""
    w_count, length, nnz = prep.log_e.shape
    sa = mdp.num_states * mdp.num_actions
    total = np.zeros((length, sa))
    start = np.empty((w_count, mdp.num_states))
    loglik = np.empty(w_count)
    counts = np.zeros((w_count, nnz)) if transition_counts else None
    checkpointed = implementation == "scaled" and threads * length * sa * 8 > block_bytes
    window_bytes = window_cost(length, sa, nnz) if checkpointed else length * sa * 8
    work = None
    for block in window_blocks(w_count, window_bytes, max(block_bytes, threads * window_bytes)):
        n, sub = block.stop - block.start, _block(mdp, prep, block)
        block_counts = None if counts is None else counts[block]
        if checkpointed:
            try:
                loglik[block] = checkpointed_block(mdp, sub, total, start[block], block_counts,
                                                   pool, threads, log_windows[block])
            except CheckpointRedo as redo:
                raise CheckpointRedo(redo.windows + block.start) from None
            continue
        if work is None or work.shape[0] != n:
            work = np.empty((n, length, sa))  # reused: no page faults after the first
        loglik[block] = _smooth_block(mdp, sub, work, block_counts, implementation, pool,
                                      threads)
        for m in work:  # window order, whatever the blocks and threads
            total += m
        start[block] = work[:, 0].reshape(n, mdp.num_states, -1).sum(axis=-1)
    return PosteriorSummary(total.reshape(length, mdp.num_states, mdp.num_actions), start,
                            loglik, counts)


def _smooth_block(mdp, sub: _Prepared, work, counts, implementation, pool, threads):
    """``_smooth_prepared`` on one block, its windows split among the ``pool``'s threads
    (each window's passes are independent of the others': the same bits either way)."""
    n = sub.log_e.shape[0]
    if pool is None or n == 1:
        return _smooth_prepared(mdp, sub, work, counts, implementation)
    parts = window_blocks(n, 1, -(-n // threads))
    limit = (kernels.STORE_BYTES if sub.store_bytes is None else sub.store_bytes) // threads
    futures = [pool.submit(_smooth_prepared, mdp,
                           _block(mdp, sub, part)._replace(store_bytes=limit), work[part],
                           None if counts is None else counts[part], implementation)
               for part in parts]
    return np.concatenate([f.result() for f in futures])


def _block(mdp: TabularMDP, prep: _Prepared, block: slice) -> _Prepared:
    """The checked inputs of the windows ``block`` (views, no copies of the emissions)."""
    if block == slice(0, prep.log_e.shape[0]):
        return prep
    sub = None
    if prep.emissions is not None:
        e = prep.emissions
        factors = None if e.factors is None else e.factors[:, block]
        sub = Emissions(e.log_e[block], True, e.shift[block], factors,
                        kernels.blocks(mdp, block.stop - block.start))
    return prep._replace(log_e=prep.log_e[block], shift=prep.shift[block], emissions=sub)
