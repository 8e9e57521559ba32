"""Forward-backward with checkpoints, for windows too long to keep every forward message.

``smooth`` keeps ``alpha_i`` for every epoch of every window, ``(W, L, S*A)``; at
1e4 states and L = 1,250 that is 400 MB per window. Here a first forward pass keeps only
every k-th message (the checkpoints, ``ceil(L/k)`` per window); then, segment by segment
from the last, the segment's messages are recomputed from its checkpoint, keeping its
emission factors ``D_i`` as they are computed, and the backward recursion runs through
the segment on those factors (no second ``exp``). Cost: one more sparse product per epoch
than ``smooth`` (the exponentials stay two per entry); memory per window
``8 (ceil(L/k) S*A + k (S*A + nnz))`` bytes, smallest near ``k = sqrt(L S*A / (S*A + nnz))``.

The arithmetic per window is ``smooth``'s, operation for operation, so the marginals are
the same to the last bit; each segment's are added to the per-epoch sum window by window
in window order, as ``summary`` adds whole windows. Windows are split among threads
(``parts``), each with its own work matrices, joined after every segment.

A window whose forward pass fails (``kernels``: a normaliser below ``TINY``) is computed in
log space instead. One whose backward pass fails cannot be: part of its marginals are
already in the sum, so ``CheckpointRedo`` names it and the caller starts again with it in
log space.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..core.mdp import TabularMDP
from . import kernels
from .smoothing import _log_inputs, _Prepared


class CheckpointRedo(Exception):  # noqa: N818 (a signal, not an error)
    """The windows ``windows`` (indices in the block) failed in the backward pass."""

    def __init__(self, windows: np.ndarray):
        super().__init__(f"redo windows {windows.tolist()} in log space")
        self.windows = windows


def segment_length(length: int, sa: int, nnz: int) -> int:
    """The k that about minimises ``ceil(L/k) S*A + k (S*A + nnz)``."""
    return max(1, min(length, round(math.sqrt(length * sa / (sa + nnz)))))


def window_cost(length: int, sa: int, nnz: int) -> int:
    """Bytes per window of the checkpointed passes (checkpoints, segment messages and
    factors)."""
    k = segment_length(length, sa, nnz)
    return 8 * (-(-length // k) * sa + k * (sa + nnz))


class _Part:
    """One thread's windows of a block: views into the block's buffers, its own matrices."""

    def __init__(self, mdp: TabularMDP, sub: _Prepared, checkpoints, seg_alpha, keep, counts):
        n = sub.log_e.shape[0]
        self.sub, self.b = sub, kernels.blocks(mdp, n)
        self.checkpoints, self.seg_alpha, self.keep, self.counts = (checkpoints, seg_alpha,
                                                                    keep, counts)
        self.ok = np.ones(n, dtype=bool)
        self.loglik = sub.shift.sum(axis=1)
        self.u = np.ones((n, mdp.num_states))

    def forward(self, segments: list[range]) -> None:
        s = self.sub
        alpha = kernels.initial_message(s.p0, s.pi[0], s.log_e.shape[0])
        for k, seg in enumerate(segments):
            self.checkpoints[k] = alpha
            alpha = kernels.forward_steps(self.b, s.log_e, s.shift, s.pi, alpha, seg,
                                          self.loglik, self.ok)

    def backward(self, k: int, seg: range) -> None:
        s = self.sub
        scratch = np.ones_like(self.ok)  # the forward's verdict is in self.ok already
        kernels.forward_steps(self.b, s.log_e, s.shift, s.pi, self.checkpoints[k], seg, None,
                              scratch, store=self.seg_alpha, keep=self.keep)
        self.u = kernels.backward_steps(self.b, s.log_e, s.shift, s.pi, self.seg_alpha,
                                        self.ok, self.u, seg, self.counts, stored=self.keep,
                                        offset=seg.start)


def checkpointed_block(mdp: TabularMDP, sub: _Prepared, total: np.ndarray, start: np.ndarray,
                       counts: np.ndarray | None, pool: ThreadPoolExecutor | None,
                       threads: int, log_windows: np.ndarray) -> np.ndarray:
    """Add the block's marginals to ``total (L, S*A)``, write ``start (n, S)`` and the
    transition counts into ``counts (n, nnz)`` (or None); windows ``log_windows`` (bool
    ``(n,)``) in log space. Returns ``log P(o^w) (n,)``; raises ``CheckpointRedo``."""
    n, length, nnz = sub.log_e.shape
    sa = mdp.num_states * mdp.num_actions
    k = segment_length(length, sa, nnz)
    segments = [range(i, min(i + k, length)) for i in range(0, length, k)]
    checkpoints = np.empty((len(segments), n, sa))
    seg_alpha = np.empty((n, k, sa))
    keep = np.empty((k, n, nnz))
    split = [slice(0, n)] if pool is None else [
        slice(i, min(i + -(-n // threads), n)) for i in range(0, n, -(-n // threads))]
    parts = [_Part(mdp, _sub(mdp, sub, p), checkpoints[:, p], seg_alpha[p], keep[:, p],
                   None if counts is None else counts[p]) for p in split]
    run_calls(pool, [(part.forward, segments) for part in parts])
    loglik = np.concatenate([part.loglik for part in parts])
    ok = np.concatenate([part.ok for part in parts])
    in_log = log_windows | ~ok
    log_marg, log_ll, log_counts = _log_space(mdp, sub, np.flatnonzero(in_log),
                                              counts is not None)
    loglik[in_log] = log_ll
    for j, seg in reversed(list(enumerate(segments))):
        run_calls(pool, [(part.backward, j, seg) for part in parts])
        failed = ~np.concatenate([part.ok for part in parts]) & ~in_log
        if failed.any():
            raise CheckpointRedo(np.flatnonzero(failed))
        _accumulate(total, seg, seg_alpha, log_marg, in_log)
    gamma0 = np.where(in_log[:, None], 0.0, seg_alpha[:, 0])
    if log_marg is not None:
        gamma0[in_log] = log_marg[:, 0]
        if counts is not None:  # after the scaled passes, which wrote into these rows too
            counts[in_log] = log_counts
    start[:] = gamma0.reshape(n, mdp.num_states, -1).sum(axis=-1)
    return loglik


def _accumulate(total, seg: range, seg_alpha, log_marg, in_log) -> None:
    """``total[i] += gamma^w_i`` for the segment's epochs, window by window in order."""
    rows = slice(seg.start, seg.stop)
    log_rank = np.cumsum(in_log) - 1
    for w in range(seg_alpha.shape[0]):
        if in_log[w]:
            total[rows] += log_marg[log_rank[w], rows]
        else:
            total[rows] += seg_alpha[w, :len(seg)]


def _log_space(mdp, sub: _Prepared, redo: np.ndarray, transition_counts: bool):
    """Log-space ``(marginals (len(redo), L, S*A), log P(o), counts or None)`` of the
    windows ``redo``; ``(None, empty, None)`` for none."""
    if redo.size == 0:
        return None, np.empty(0), None
    log_pi, log_p0 = _log_inputs(sub)
    return kernels.log_smooth(kernels.support(mdp), sub.log_e[redo], log_pi, log_p0, redo,
                              transition_counts)


def _sub(mdp, prep: _Prepared, part: slice) -> _Prepared:
    if part == slice(0, prep.log_e.shape[0]):
        return prep
    return prep._replace(log_e=prep.log_e[part], shift=prep.shift[part], emissions=None)


def run_calls(pool, calls) -> None:
    """Each ``(fn, *args)`` in ``calls``, in the pool's threads if any; re-raises."""
    if pool is None or len(calls) == 1:
        for fn, *args in calls:
            fn(*args)
        return
    for future in [pool.submit(fn, *args) for fn, *args in calls]:
        future.result()
