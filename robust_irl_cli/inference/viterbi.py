"""The jointly most likely hidden chain: ``argmax_z P(z, o)`` (beyond the paper).

Log-space max-product on the transition's support, ``s_L`` summed out as in
``inference.smoothing``; log-emissions ``(L, nnz)`` / ``(W, L, nnz)`` or dense
``(L, S, A, S)`` / ``(W, L, S, A, S)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.mdp import TabularMDP
from .smoothing import check_initial, last_epoch_log_factor, policy_per_epoch, support_log_emissions


class ViterbiPath(NamedTuple):
    """The jointly most likely hidden chain ``argmax_z P(z, o)``.

    Attributes:
        states: ``s_0..s_{L-1}``, ``(W, L)`` int (``(L,)`` for one window).
        actions: ``a_0..a_{L-1}``, same shape.
        log_prob: ``max_z log P(z, o)`` with ``s_L`` summed out, ``(W,)`` (float for one window).
    """

    states: np.ndarray
    actions: np.ndarray
    log_prob: np.ndarray | float


class _ColumnSegments(NamedTuple):
    order: np.ndarray  # support indices sorted by s' (stable)
    starts: np.ndarray  # start of each nonempty s' segment in ``order``
    targets: np.ndarray  # the s' of each nonempty segment
    segment: np.ndarray  # segment id of each sorted position


def _column_segments(s_next: np.ndarray) -> _ColumnSegments:
    order = np.argsort(s_next, kind="stable")
    sorted_next = s_next[order]
    first = np.r_[True, sorted_next[1:] != sorted_next[:-1]]
    starts = np.flatnonzero(first)
    return _ColumnSegments(order, starts, sorted_next[starts], np.cumsum(first) - 1)


def viterbi(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray,
    initial: np.ndarray | None = None,
) -> ViterbiPath:
    """``argmax_z P(z, o)`` by max-product in log space on the transition support.

    ``delta_0(s,a) = log p0(s) + log pi_0(a|s)``,
    ``delta_{i+1}(s',a') = max_{s,a} [delta_i(s,a) + log T(s'|s,a) + log e_i(s,a,s')]
    + log pi_{i+1}(a'|s')``, and the chain ends at ``argmax_z delta_{L-1}(z) + log f_{L-1}(z)``
    (``s_L`` summed out). Ties go to the lowest support index / ``s*A+a``.
    Cost O(L * nnz) per window; back-pointers ``(W, L, S)`` int.
    """
    le, batched = support_log_emissions(mdp, log_emissions, motion_form=True)  # read by epoch
    w_count, length, nnz = le.shape
    with np.errstate(divide="ignore"):
        log_pi = np.log(policy_per_epoch(mdp, policy, length))
        log_p0 = np.log(check_initial(mdp, initial))
    s, a, s_next = mdp.support()
    rows = s * mdp.num_actions + a
    log_t = np.log(mdp.transitions.data)
    seg = _column_segments(s_next)
    s_count, sa = mdp.num_states, mdp.num_states * mdp.num_actions
    back = np.zeros((w_count, max(length - 1, 0), s_count), dtype=np.int64)
    delta = np.broadcast_to((log_p0[:, None] + log_pi[0]).ravel(), (w_count, sa))
    positions = np.arange(nnz)
    for i in range(length - 1):
        vals = (delta[:, rows] + log_t + le[:, i])[:, seg.order]
        best = np.maximum.reduceat(vals, seg.starts, axis=1)  # (W, segments)
        hit = vals == best[:, seg.segment]
        first = np.minimum.reduceat(np.where(hit, positions, nnz), seg.starts, axis=1)
        arrive = np.full((w_count, s_count), -np.inf)
        arrive[:, seg.targets] = best
        back[:, i, seg.targets] = seg.order[np.minimum(first, nnz - 1)]
        delta = (arrive[:, :, None] + log_pi[i + 1][None]).reshape(w_count, sa)
    final = delta + last_epoch_log_factor(mdp, le[:, -1])
    z = np.argmax(final, axis=1)
    log_prob = final[np.arange(w_count), z]
    if not np.all(np.isfinite(log_prob)):
        bad = int(np.flatnonzero(~np.isfinite(log_prob))[0])
        raise ValueError(f"observations have probability 0 under the model (window {bad})")
    chain = np.empty((w_count, length), dtype=np.int64)
    chain[:, -1] = z
    for i in range(length - 2, -1, -1):
        nxt_state = chain[:, i + 1] // mdp.num_actions
        chain[:, i] = rows[back[np.arange(w_count), i, nxt_state]]
    states, actions = chain // mdp.num_actions, chain % mdp.num_actions
    if not batched:
        return ViterbiPath(states[0], actions[0], float(log_prob[0]))
    return ViterbiPath(states, actions, log_prob)
