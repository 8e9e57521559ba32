"""Robust-IRL by direct ascent of the marginal likelihood (docs/design.md, "Fitting by the
marginal likelihood's exact gradient").

The objective is EM's, over the same parameters: theta ``(K,)`` and the start
distribution ``p0 (S,)``::

    J(theta, p0) = sum_w log P(o^w | theta, p0) - W l2/2 |theta|^2.

Its gradient is exact (Fisher's identity): the gradient of ``log P(o | theta)`` is the
posterior expectation of the complete-data score,
``sum_w sum_i sum_{s,a} gamma^w_i(s,a) d/dtheta log pi_i(a|s; theta)``, which is also the
gradient of EM's ``Qbar(.; theta)`` at theta itself (``em.log_policy_gradient``: one
adjoint pass of the soft backup). The start distribution is a softmax,
``p0 = softmax(eta)`` over the states it gives mass to (states it gives none keep none, as
under EM), with ``dJ/deta = sum_w P(s_0 | o^w) - W p0``. One evaluation of J and its
gradient costs one soft backup, one ``smooth`` and one adjoint pass; L-BFGS climbs on
both blocks at once. (An ECM-style closed-form p0 update between L-BFGS steps would
change the function under the quasi-Newton model, which then converges slowly on flat
likelihoods; the softmax keeps one smooth function.)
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
from ..inference.smoothing import Emissions, expected_feature_counts, smooth
from .em import log_policy_gradient
from .options import FitOptions
from .records import FitProgress, FitRun


class MarginalValue(NamedTuple):
    """``J`` and its gradient at one point.

    Attributes:
        objective: ``J(theta, p0)``.
        log_likelihood: ``sum_w log P(o^w | theta, p0)``.
        grad_theta: ``dJ/dtheta (K,)``.
        grad_start: ``dJ/deta (S,)`` for ``p0 = softmax(eta)`` (0 where ``p0 = 0``).
        policy: the soft policy ``(L, S, A)`` at theta.
        feature_expectation: ``mean_w sum_i E[phi | o^w]`` ``(K,)``.
    """

    objective: float
    log_likelihood: float
    grad_theta: np.ndarray
    grad_start: np.ndarray
    policy: np.ndarray
    feature_expectation: np.ndarray


def marginal_objective(mdp: TabularMDP, emissions: Emissions, theta: np.ndarray,
                       p0: np.ndarray, l2: float) -> MarginalValue:
    """``J(theta, p0)`` and its exact gradient (module docstring); ``emissions`` from
    ``smoothing.prepare_emissions`` ``(W, L, nnz)``."""
    w_count, length, _ = emissions.log_e.shape
    policy = soft_backup(mdp, theta, length).policy
    post = smooth(mdp, policy, emissions, p0, transition_counts=False)
    gamma = post.marginals.sum(axis=0)  # (L, S, A), summed over windows
    ll = float(np.sum(post.log_likelihood))
    grad_theta = log_policy_gradient(mdp, policy, gamma) - w_count * l2 * theta
    grad_start = np.where(p0 > 0, gamma[0].sum(axis=-1) - w_count * p0, 0.0)
    objective = ll - w_count * 0.5 * l2 * float(theta @ theta)
    return MarginalValue(objective, ll, grad_theta, grad_start, policy,
                         expected_feature_counts(mdp, post))


class _Parameters:
    """``x = (theta, eta)`` <-> ``(theta, p0)``; eta only over the states ``p0`` covers."""

    def __init__(self, p0: np.ndarray, learn_initial: bool, k: int) -> None:
        self.k, self.p0 = k, p0
        self.free = np.flatnonzero(p0 > 0) if learn_initial else np.zeros(0, dtype=np.int64)

    def pack(self, theta: np.ndarray) -> np.ndarray:
        eta = np.log(self.p0[self.free])
        return np.concatenate([theta, eta - eta.mean() if eta.size else eta])

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not self.free.size:
            return x[: self.k], self.p0
        eta = x[self.k:]
        p = np.exp(eta - eta.max())
        p0 = np.zeros_like(self.p0)
        p0[self.free] = p / p.sum()
        return x[: self.k], p0

    def gradient(self, value: MarginalValue) -> np.ndarray:
        return np.concatenate([value.grad_theta, value.grad_start[self.free]])


def lbfgs_fit(mdp: TabularMDP, emissions: Emissions, theta: np.ndarray, p0: np.ndarray,
              options: FitOptions, restart: int = 0,
              callback: Callable[[FitProgress], None] | None = None) -> FitRun:
    """Maximise J by L-BFGS from ``(theta (K,), p0 (S,))``.

    Stops when the gradient's largest entry is below ``tol`` per window and epoch
    (``tol * W * L``), when an iteration lowers ``-J`` by less than ``tol * 1e-4`` relative,
    or after ``max_iter`` iterations (``converged`` False then).
    """
    w_count, length, _ = emissions.log_e.shape
    params = _Parameters(np.asarray(p0, dtype=np.float64), options.learn_initial,
                         mdp.num_features)
    seconds = {"evaluation": 0.0}
    recent: deque[tuple[np.ndarray, MarginalValue]] = deque(maxlen=4)  # scipy re-asks
    count = [0]

    def evaluate(x: np.ndarray) -> MarginalValue:
        for seen, value in reversed(recent):
            if np.array_equal(seen, x):
                return value
        t0 = time.perf_counter()
        value = marginal_objective(mdp, emissions, *params.unpack(x), options.l2)
        seconds["evaluation"] += time.perf_counter() - t0
        recent.append((x.copy(), value))
        count[0] += 1
        return value

    def fun(x):
        value = evaluate(x)
        return -value.objective, -params.gradient(value)

    trace: list[tuple[float, float]] = []  # (log-likelihood, J) per iteration

    def record(x: np.ndarray) -> None:
        value = evaluate(np.asarray(x))
        trace.append((value.log_likelihood, value.objective))
        if callback is not None:
            theta_x, _ = params.unpack(np.asarray(x))
            callback(FitProgress(restart, len(trace) - 1, value.log_likelihood,
                                 value.objective, theta_x.copy()))

    x0 = params.pack(np.asarray(theta, dtype=np.float64))
    record(x0)
    res = opt.minimize(fun, x0, jac=True, method="L-BFGS-B", callback=record,
                       options={"maxiter": options.max_iter, "maxcor": 20,
                                "gtol": options.tol * w_count * length,
                                "ftol": options.tol * 1e-4})
    best = evaluate(res.x)
    if trace[-1] != (best.log_likelihood, best.objective):
        trace.append((best.log_likelihood, best.objective))
    theta_fit, p0_fit = params.unpack(res.x)
    lls, objective = np.array(trace).T
    return FitRun(theta_fit.copy(), best.policy, p0_fit, lls, objective, len(trace) - 1,
                  bool(res.status == 0), best.feature_expectation, seconds, count[0])
