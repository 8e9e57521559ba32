"""Robust-IRL by direct ascent of the marginal likelihood (docs/design.md, "Fitting by the
marginal likelihood's exact gradient").

The objective is EM's, over the same parameters: theta ``(K,)`` and the start
distribution ``p0 (S,)``::

    J(theta, p0) = sum_w log P(o^w | theta, p0) - W l2/2 |theta|^2.

Its gradient in theta is exact (Fisher's identity): the posterior expectation of the
complete-data score, ``sum_w sum_i sum_{s,a} gamma^w_i(s,a) d/dtheta log pi_i(a|s; theta)``,
which is also the gradient of EM's ``Qbar(.; theta)`` at theta itself
(``em.log_policy_gradient``: one adjoint pass of the soft backup).

The start distribution is profiled out: L-BFGS climbs ``F(theta) = max_p0 J(theta, p0)``,
one fixed function of theta alone. Each evaluation finds ``p0*(theta)`` exactly
(``inference.start_profile``: one backward pass gives every window's likelihood from
every start state, the mixture-weight problem is solved on those, then one forward pass
gives the marginals under ``p0*``), at the cost of one ``smooth``; by the envelope
theorem ``dF/dtheta`` is ``dJ/dtheta`` at ``(theta, p0*(theta))``. Why not the
alternatives: an ECM-style closed-form p0 update between L-BFGS steps changes the
function under the quasi-Newton model; a softmax p0 as S more parameters of the same
L-BFGS is exact but badly scaled (theta's curvature grows with W L, the start's with
W p0(s)): on the patrol benchmark it took 37 E-steps where the profile takes about 10,
and on flat corridor logs it stopped 0.04 nats short of the maximum.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import scipy.optimize as opt

from ..core.mdp import TabularMDP
from ..core.planning import soft_backup
from ..inference.smoothing import Emissions
from ..inference.start_profile import best_start_summary
from ..inference.summary import PosteriorSummary, smooth_summary, summary_feature_counts
from .em import log_policy_gradient
from .options import FitOptions
from .records import FitProgress, FitRun


class MarginalValue(NamedTuple):
    """``J`` and its gradient in theta at one point.

    Attributes:
        objective: ``J(theta, p0)``.
        log_likelihood: ``sum_w log P(o^w | theta, p0)``.
        grad_theta: ``dJ/dtheta (K,)``.
        initial: the ``p0 (S,)`` used: ``p0*(theta)`` when profiled, else the one given.
        policy: the soft policy ``(L, S, A)`` at theta.
        feature_expectation: ``mean_w sum_i E[phi | o^w]`` ``(K,)``.
    """

    objective: float
    log_likelihood: float
    grad_theta: np.ndarray
    initial: np.ndarray
    policy: np.ndarray
    feature_expectation: np.ndarray


def marginal_objective(mdp: TabularMDP, emissions: Emissions, theta: np.ndarray,
                       p0: np.ndarray, l2: float, allowed: np.ndarray | None = None,
                       threads: int = 1) -> MarginalValue:
    """``J`` and its exact gradient in theta (module docstring). With ``allowed`` (``(S,)``
    bool) at ``p0*(theta)`` over those states, ``p0`` being the fixed point's start; else at
    ``p0``. ``emissions``: ``smoothing.prepare_emissions``, ``(W, L, nnz)``."""
    w_count, length, _ = emissions.log_e.shape
    policy = soft_backup(mdp, theta, length).policy
    if allowed is not None:
        profiled = best_start_summary(mdp, policy, emissions, allowed, p0, threads=threads)
        post: PosteriorSummary = profiled.summary
        p0 = profiled.initial
    else:
        post = smooth_summary(mdp, policy, emissions, p0, threads=threads)
    gamma = post.epoch_marginals  # (L, S, A), summed over windows
    ll = float(np.sum(post.log_likelihood))
    grad_theta = log_policy_gradient(mdp, policy, gamma) - w_count * l2 * theta
    objective = ll - w_count * 0.5 * l2 * float(theta @ theta)
    return MarginalValue(objective, ll, grad_theta, p0, policy,
                         summary_feature_counts(mdp, post))


def lbfgs_fit(mdp: TabularMDP, emissions: Emissions, theta: np.ndarray, p0: np.ndarray,
              options: FitOptions, restart: int = 0,
              callback: Callable[[FitProgress], None] | None = None) -> FitRun:
    """Maximise ``F(theta)`` (or ``J(theta, p0)`` at the given p0 when
    ``options.learn_initial`` is False) by L-BFGS from ``theta (K,)``.

    Stops when the gradient's largest entry is below ``tol`` per window and epoch
    (``tol * W * L``; with the curvature of a flat likelihood, about ``W l2``, that leaves
    less than ``(tol L)^2 W / (2 l2)`` nats), or after ``max_iter`` iterations
    (``converged`` False then). Not on a small change of F: on a flat ridge the steps are
    small long before the top.
    """
    w_count, length, _ = emissions.log_e.shape
    seconds = {"evaluation": 0.0}
    recent: deque[tuple[np.ndarray, MarginalValue]] = deque(maxlen=4)  # scipy re-asks
    count = [0]
    start = [np.asarray(p0, dtype=np.float64)]  # the fixed point's warm start
    allowed = start[0] > 0 if options.learn_initial else None  # p0's support, fixed

    def evaluate(x: np.ndarray) -> MarginalValue:
        for seen, value in reversed(recent):
            if np.array_equal(seen, x):
                return value
        t0 = time.perf_counter()
        value = marginal_objective(mdp, emissions, x, start[0], options.l2, allowed,
                                   options.threads)
        if options.learn_initial:
            start[0] = value.initial
        seconds["evaluation"] += time.perf_counter() - t0
        recent.append((x.copy(), value))
        count[0] += 1
        return value

    def fun(x):
        value = evaluate(x)
        return -value.objective, -value.grad_theta

    trace: list[tuple[float, float]] = []  # (log-likelihood, J) per iteration

    def record(x: np.ndarray) -> None:
        value = evaluate(np.asarray(x))
        trace.append((value.log_likelihood, value.objective))
        if callback is not None:
            callback(FitProgress(restart, len(trace) - 1, value.log_likelihood,
                                 value.objective, np.array(x, dtype=np.float64)))

    x0 = np.asarray(theta, dtype=np.float64).copy()
    record(x0)
    res = opt.minimize(fun, x0, jac=True, method="L-BFGS-B", callback=record,
                       options={"maxiter": options.max_iter, "maxcor": 20,
                                "gtol": options.tol * w_count * length,
                                "ftol": 1e-15})
    best = evaluate(res.x)
    if trace[-1] != (best.log_likelihood, best.objective):
        trace.append((best.log_likelihood, best.objective))
    lls, objective = np.array(trace).T
    return FitRun(np.array(res.x, dtype=np.float64), best.policy, best.initial, lls, objective,
                  len(trace) - 1, bool(res.status == 0), best.feature_expectation, seconds,
                  count[0])
