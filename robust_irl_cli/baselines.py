"""Baselines and oracles (DESIGN.md, "Baselines and oracles").

* ``most_likely_trajectory``: the paper's baseline. Per epoch the ``(s, a)`` that
  maximises ``P(o_i | s, a) = sum_s' T(s'|s,a) e_i(s,a,s')``, ignoring the chain and
  the policy, then MaxEnt IRL on those pairs as if observed.
* ``viterbi``: the jointly most likely chain ``argmax_z P(z, o)`` under the model
  (``s_L`` summed out, as in ``estep``), by log-space max-product on the support;
  ``viterbi_irl`` alternates it with MaxEnt IRL (hard EM).
* ``oracle``: MaxEnt IRL on the true trajectories (simulated logs only).

All fits use ``maxent.maxent_irl`` with ridge ``l2`` (default ``DEFAULT_L2``): a
demonstration from a deterministic expert sits on the boundary of the feature
polytope, where the unregularised dual has no finite minimiser. With ``l2 = 1e-2``
the optimum satisfies ``E_theta[sum phi] - target = -l2 theta``: for a window of L
epochs the feature gap per epoch is ``1e-2 |theta| / L``, far below anything that
changes the greedy policy, while theta stays of order ``log(L / l2)``.

Log-emissions follow ``estep``: ``(L, nnz)`` / ``(W, L, nnz)`` or dense
``(L, S, A, S)`` / ``(W, L, S, A, S)``; trajectories are ``(W, L)`` int arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .estep import (
    check_initial,
    last_epoch_log_factor,
    policy_per_epoch,
    support_log_emissions,
)
from .maxent import MaxEntResult, maxent_irl
from .mdp import TabularMDP
from .planning import soft_backup
from .rollout import check_trajectories as _trajectories
from .rollout import feature_counts  # noqa: F401  (part of this module's API)

DEFAULT_L2 = 1e-2


class BaselineResult(NamedTuple):
    """A reward fitted to one trajectory per window.

    Attributes:
        theta: learned weights ``(K,)``.
        states: ``(W, L)`` int, the ``s_i`` the fit used (``-1``: epoch skipped).
        actions: ``(W, L)`` int, the ``a_i`` the fit used (``-1``: epoch skipped).
        target: the feature counts fitted, ``(K,)`` (per window, summed over L epochs).
        start_distribution: ``p0 (S,)`` the fit used (empirical start states).
        fit: the ``MaxEntResult`` of the (last) fit.
        iterations: decode/fit rounds (1 except for ``viterbi_irl``).
    """

    theta: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    target: np.ndarray
    start_distribution: np.ndarray
    fit: MaxEntResult
    iterations: int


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


def empirical_start(mdp: TabularMDP, start_states: np.ndarray) -> np.ndarray:
    """The empirical distribution of ``start_states`` over S states."""
    counts = np.bincount(np.asarray(start_states, dtype=np.int64), minlength=mdp.num_states)
    return counts / counts.sum()


def _fit(mdp, states, actions, horizon, l2, **kwargs) -> tuple[np.ndarray, np.ndarray, MaxEntResult]:
    target = feature_counts(mdp, states, actions)
    p0 = empirical_start(mdp, np.atleast_2d(states)[:, 0])
    fit = maxent_irl(mdp, target, horizon, l2=l2, start_distribution=p0, **kwargs)
    return target, p0, fit


def oracle(
    mdp: TabularMDP,
    states: np.ndarray,
    actions: np.ndarray,
    horizon: int | None = None,
    *,
    l2: float = DEFAULT_L2,
    **maxent_kwargs,
) -> BaselineResult:
    """MaxEnt IRL on the true trajectories ``states (W, L[+1]), actions (W, L)``.

    The target is ``feature_counts``; the start distribution the empirical start
    states; ``horizon`` defaults to L (it must be L for the counts to be comparable).
    """
    states, actions = _trajectories(mdp, states, actions)
    horizon = actions.shape[1] if horizon is None else horizon
    target, p0, fit = _fit(mdp, states, actions, horizon, l2, **maxent_kwargs)
    return BaselineResult(fit.theta, states, actions, target, p0, fit, 1)


def most_likely_trajectory(
    mdp: TabularMDP,
    log_emissions: np.ndarray,
    horizon: int | None = None,
    *,
    l2: float = DEFAULT_L2,
    **maxent_kwargs,
) -> BaselineResult:
    """The paper's baseline: per epoch ``argmax_{s,a} log sum_s' T(s'|s,a) e_i(s,a,s')``.

    Ties go to the lowest ``s * A + a``. An epoch whose log-emission row is all zeros
    ("no observation") is *skipped*: its pair is ``(-1, -1)`` and it does not enter
    the counts. The target is then ``H *`` the mean of ``phi`` over the observed
    epochs of all windows (a count over H epochs, as the M-step with horizon H
    expects; ``horizon`` H defaults to the window length L). The start distribution
    is the empirical one over the windows whose epoch 0 was observed (``mdp.initial``
    if none was).
    """
    le, _ = support_log_emissions(mdp, log_emissions)
    w_count, length, _ = le.shape
    horizon = length if horizon is None else horizon
    observed = np.any(le != 0.0, axis=2)  # (W, L)
    if not observed.any():
        raise ValueError("most_likely_trajectory: no epoch has an observation")
    score = last_epoch_log_factor(mdp, le)  # (W, L, S*A): log P(o_i | s, a)
    best = np.argmax(score, axis=2)  # (W, L), first maximiser
    states = np.where(observed, best // mdp.num_actions, -1)
    actions = np.where(observed, best % mdp.num_actions, -1)
    phi = mdp.features[best // mdp.num_actions, best % mdp.num_actions]  # (W, L, K)
    target = horizon * phi[observed].mean(axis=0)
    starts = states[observed[:, 0], 0]
    p0 = empirical_start(mdp, starts) if starts.size else mdp.initial
    fit = maxent_irl(mdp, target, horizon, l2=l2, start_distribution=p0, **maxent_kwargs)
    return BaselineResult(fit.theta, states, actions, target, p0, fit, 1)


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
    le, batched = support_log_emissions(mdp, log_emissions)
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


def viterbi_irl(
    mdp: TabularMDP,
    log_emissions: np.ndarray,
    *,
    policy: np.ndarray | None = None,
    initial: np.ndarray | None = None,
    l2: float = DEFAULT_L2,
    max_iter: int = 10,
    **maxent_kwargs,
) -> BaselineResult:
    """Hard EM: decode the Viterbi chain, fit MaxEnt IRL to it as if observed, re-plan.

    Round 1 decodes under ``policy`` (default: uniform over actions) and ``initial``
    (default ``mdp.initial``; kept fixed for decoding); each later round decodes under
    the soft-optimal policy ``soft_backup(mdp, theta, L).policy`` of the last fit.
    Stops when the decoded chain no longer changes, or after ``max_iter`` rounds
    (``max_iter=1``: a single fit to the Viterbi chain under ``policy``). Each fit's
    start distribution is the empirical one of the decoded start states.
    """
    if max_iter < 1:
        raise ValueError(f"max_iter: must be >= 1, got {max_iter}")
    le, _ = support_log_emissions(mdp, log_emissions)
    length = le.shape[1]
    pi = np.full((mdp.num_states, mdp.num_actions), 1.0 / mdp.num_actions) if policy is None else policy
    previous = None
    theta = None
    for iteration in range(1, max_iter + 1):
        path = viterbi(mdp, pi, le, initial)
        if previous is not None and np.array_equal(path.states, previous.states) and np.array_equal(
            path.actions, previous.actions
        ):
            iteration -= 1
            break
        kwargs = dict(maxent_kwargs)
        if theta is not None:
            kwargs.setdefault("initial", theta)
        target, p0, fit = _fit(mdp, path.states, path.actions, length, l2, **kwargs)
        theta, previous = fit.theta, path
        pi = soft_backup(mdp, theta, length).policy
    return BaselineResult(theta, previous.states, previous.actions, target, p0, fit, iteration)
