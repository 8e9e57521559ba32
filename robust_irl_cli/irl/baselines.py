"""Baselines and oracles (docs/design.md, "Baselines and oracles").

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

from ..core.mdp import TabularMDP
from ..core.parallel import ordered_map
from ..core.planning import soft_backup
from ..core.rollout import check_trajectories as _trajectories
from ..core.rollout import feature_counts  # noqa: F401  (part of this module's API)
from ..inference.motion_form import observed_epochs
from ..inference.smoothing import (
    last_epoch_log_factor,
    support_log_emissions,
)
from ..inference.viterbi import ViterbiPath, viterbi  # noqa: F401  (viterbi_irl decodes with it)
from .maxent import MaxEntResult, maxent_irl
from .options import DEFAULT_L2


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


def empirical_start(mdp: TabularMDP, start_states: np.ndarray) -> np.ndarray:
    """The empirical distribution of ``start_states`` over S states."""
    counts = np.bincount(np.asarray(start_states, dtype=np.int64), minlength=mdp.num_states)
    return counts / counts.sum()


def _fit(mdp, states, actions, horizon, l2,
         **kwargs) -> tuple[np.ndarray, np.ndarray, MaxEntResult]:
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


CHUNK_ENTRIES = 2**22  # log-emission entries per chunk of windows (32 MiB of float64)


def _epoch_best_pairs(mdp: TabularMDP, le, jobs: int = 1) -> np.ndarray:
    """``argmax_{s,a} last_epoch_log_factor`` per window and epoch, ``(W, L)`` int (the flat
    ``s * A + a``, ties to the lowest), of ``le (W, L, nnz)`` (or ``MotionLogEmissions``).
    The scores ``(W, L, S*A)`` are made and reduced chunk by chunk of whole windows of at
    least ``CHUNK_ENTRIES`` entries, so that neither they nor their temporaries (several
    copies of the input) outgrow a chunk's. Each chunk is large enough to take the same
    summation path as the whole, so the scores, hence the pairs, are the same bit for bit;
    the chunks run in ``jobs`` forked processes (``core.parallel``)."""
    w_count, length, nnz = le.shape
    per = max(1, CHUNK_ENTRIES // max(1, length * nnz))

    def chunk(w: int) -> np.ndarray:
        return np.argmax(last_epoch_log_factor(mdp, np.asarray(le[w:w + per])), axis=2)

    return np.concatenate(ordered_map(chunk, range(0, w_count, per), jobs))


def most_likely_trajectory(
    mdp: TabularMDP,
    log_emissions: np.ndarray,
    horizon: int | None = None,
    *,
    l2: float = DEFAULT_L2,
    jobs: int = 1,
    **maxent_kwargs,
) -> BaselineResult:
    """The paper's baseline: per epoch ``argmax_{s,a} log sum_s' T(s'|s,a) e_i(s,a,s')``
    (decoded in ``jobs`` forked processes: the same pairs for any number).

    Ties go to the lowest ``s * A + a``. An epoch whose log-emission row is all zeros
    ("no observation") is *skipped*: its pair is ``(-1, -1)`` and it does not enter
    the counts. The target is then ``H *`` the mean of ``phi`` over the observed
    epochs of all windows (a count over H epochs, as the M-step with horizon H
    expects; ``horizon`` H defaults to the window length L). The start distribution
    is the empirical one over the windows whose epoch 0 was observed (``mdp.initial``
    if none was).
    """
    best, observed = epoch_pairs(mdp, log_emissions, jobs)
    return mlt_from_pairs(mdp, best, observed, horizon, l2=l2, **maxent_kwargs)


def epoch_pairs(mdp: TabularMDP, log_emissions: np.ndarray,
                jobs: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """``most_likely_trajectory``'s decoding: each epoch's best flat pair ``s * A + a``
    ``(W, L)`` and whether it was observed ``(W, L)`` bool, in ``jobs`` processes. Window by
    window: the pairs of a subset of windows are these rows (the bootstrap's refits index
    them)."""
    le, _ = support_log_emissions(mdp, log_emissions, motion_form=True)  # read by window
    return _epoch_best_pairs(mdp, le, jobs), observed_epochs(le)


def mlt_from_pairs(mdp: TabularMDP, best: np.ndarray, observed: np.ndarray,
                   horizon: int | None = None, *, l2: float = DEFAULT_L2,
                   **maxent_kwargs) -> BaselineResult:
    """``most_likely_trajectory`` from its decoding ``epoch_pairs``: ``best (W, L)`` flat
    pairs, ``observed (W, L)`` bool; ``horizon`` defaults to L."""
    length = best.shape[1]
    horizon = length if horizon is None else horizon
    if not observed.any():
        raise ValueError("most_likely_trajectory: no epoch has an observation")
    states = np.where(observed, best // mdp.num_actions, -1)
    actions = np.where(observed, best % mdp.num_actions, -1)
    phi = mdp.features[best // mdp.num_actions, best % mdp.num_actions]  # (W, L, K)
    target = horizon * phi[observed].mean(axis=0)
    starts = states[observed[:, 0], 0]
    p0 = empirical_start(mdp, starts) if starts.size else mdp.initial
    fit = maxent_irl(mdp, target, horizon, l2=l2, start_distribution=p0, **maxent_kwargs)
    return BaselineResult(fit.theta, states, actions, target, p0, fit, 1)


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
    le, _ = support_log_emissions(mdp, log_emissions, motion_form=True)  # Viterbi's by epoch
    length = le.shape[1]
    pi = (np.full((mdp.num_states, mdp.num_actions), 1.0 / mdp.num_actions) if policy is None
          else policy)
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
