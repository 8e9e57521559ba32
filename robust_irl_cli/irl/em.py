"""Robust-IRL by expectation-maximisation over the hidden chain (docs/design.md, "EM").

Parameters: reward weights ``theta (K,)`` and start distribution ``p0 (S,)``; the
expert's policy is the soft-optimal ``pi_i = soft_backup(mdp, theta, L).policy``
(H = L, the window length). Observed data: W windows of L epochs. EM maximises::

    J(theta, p0) = sum_w log P(o^w; theta, p0) - W * l2/2 |theta|^2

(the l2 = 0 case is maximum likelihood; l2 > 0 is MAP-EM with a Gaussian prior,
matching the ridge of ``maxent_irl``, whose dual is a per-window mean).

* E-step (``estep="exact"``): ``smoothing.smooth`` gives the posterior marginals
  ``gamma^w_i(s,a)`` and ``log P(o^w)``. ``estep="gibbs"``: the paper's sampler
  (``gibbs``), with the log-likelihood for the trace still computed exactly by the
  forward pass (the sampler has none). ``estep="ffbs"``: the same with exact whole-window
  draws (``ffbs``) instead of single-site Gibbs.
* M-step for p0 (exact): ``p0 = mean_w P(s_0 = . | o^w)``.
* M-step for theta maximises the expected complete-data log-likelihood (per window)
  ``Qbar(theta) = (1/W) sum_w sum_i sum_{s,a} gamma^w_i(s,a) log pi_i(a|s; theta)``
  minus ``l2/2 |theta|^2``:

  - ``mstep="exact"`` (the default): L-BFGS on ``-Qbar + l2/2 |theta|^2`` with the
    gradient of ``expected_complete_log_likelihood`` (one soft backup and one adjoint
    pass), warm-started, so J never decreases (generalised EM).
  - ``mstep="maxent"`` (the paper's): the MaxEnt dual
    ``maxent_irl(target = mean_w sum_i E[phi], start_distribution = p0)``. With
    deterministic transitions ``log pi_i(a_i|s_i) = r(s_i,a_i) + V_{i+1}(s_{i+1}) - V_i(s_i)``
    telescopes, so ``Qbar = theta . target - p0 . V_0 = -dual``: the two M-steps are the
    same problem. With stochastic transitions the leftover terms
    ``V_{i+1}(s_{i+1}) - E_T[V_{i+1} | s_i, a_i]`` do not vanish under the posterior and
    the MaxEnt M-step is only an approximation of the EM M-step (J can decrease).

``ConvergenceMonitor`` records J per iteration, declares convergence when it changes by
less than ``tol * max(1, |J|)`` (relative), and warns (``LogLikelihoodDecreaseWarning``)
if it drops. ``irl.fit.robust_irl`` runs EM (``optimizer="em"``) or direct L-BFGS on J
(``irl.marginal``), which reaches the maximum in far fewer E-steps.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import scipy.optimize as opt

from ..core.mdp import TabularMDP
from ..core.planning import soft_backup
from ..inference.ffbs import ffbs_feature_expectations
from ..inference.gibbs import gibbs_feature_expectations
from ..inference.smoothing import Emissions, log_likelihood
from ..inference.summary import (
    smooth_summary,
    summary_feature_counts,
    summary_start_marginal,
)
from .maxent import maxent_irl
from .options import FitOptions
from .records import FitProgress, FitRun


class LogLikelihoodDecreaseWarning(RuntimeWarning):
    """EM's objective went down between iterations (with an exact E-step and M-step it
    cannot: a bug, or the approximate MaxEnt M-step on stochastic transitions)."""


class ConvergenceMonitor:
    """Records EM's objective per iteration and decides convergence (like hmmlearn's).

    Args:
        tol: converged once ``|J_t - J_{t-1}| < tol * max(1, |J_{t-1}|)`` (relative: an
            absolute rule stops short on flat surfaces with large |J|, or never on small ones).
        drop_tol: a drop ``J_t < J_{t-1} - drop_tol * max(1, |J_{t-1}|)`` warns.
        warn: whether drops warn (off for the Monte Carlo E-step, whose M-step input is noisy).
    """

    def __init__(self, tol: float, drop_tol: float = 1e-9, warn: bool = True) -> None:
        if not tol > 0 or drop_tol < 0:
            raise ValueError(f"tol must be > 0 and drop_tol >= 0, got {tol}, {drop_tol}")
        self.tol, self.drop_tol, self.warn = float(tol), float(drop_tol), warn
        self.history: list[float] = []
        self.drops: list[int] = []  # iterations whose J dropped (beyond drop_tol)

    def report(self, value: float) -> None:
        """Record ``J_t``; on the first drop of this run, warn (later drops are only
        recorded in ``drops``, so a drifting run does not flood the output)."""
        value = float(value)
        if self.history:
            prev = self.history[-1]
            if value < prev - self.drop_tol * max(1.0, abs(prev)):
                self.drops.append(len(self.history))
                if self.warn and len(self.drops) == 1:
                    warnings.warn(
                        f"EM objective decreased at iteration {len(self.history)}: "
                        f"{prev:.12g} -> {value:.12g} (by {prev - value:.3g}); "
                        "further decreases in this run are not reported",
                        LogLikelihoodDecreaseWarning,
                        stacklevel=3,
                    )
        self.history.append(value)

    @property
    def converged(self) -> bool:
        """Whether the last change is below ``tol``."""
        if len(self.history) < 2:
            return False
        prev, last = self.history[-2], self.history[-1]
        return abs(last - prev) < self.tol * max(1.0, abs(prev))


def expected_complete_log_likelihood(
    mdp: TabularMDP, theta: np.ndarray, gamma: np.ndarray
) -> tuple[float, np.ndarray]:
    """``Q(theta) = sum_i sum_{s,a} gamma_i(s,a) log pi_i(a|s; theta)`` and its gradient.

    Args:
        gamma: posterior marginals ``(L, S, A)`` (e.g. averaged over windows); the policy
            is ``soft_backup(mdp, theta, L)``.
    Returns:
        ``(Q, dQ/dtheta (K,))``. With ``w_i = gamma_i - rho_i pi_i``,
        ``rho_i(s) = sum_a gamma_i(s,a)``, the signed mass ``m_0 = w_0``,
        ``m_i(s,a) = w_i(s,a) + pi_i(a|s) sum_{s',a'} T(s|s',a') m_{i-1}(s',a')`` gives
        ``dQ/dtheta = sum_i sum_{s,a} m_i(s,a) phi(s,a)`` (differentiate
        ``log pi_i = Q_i - V_i`` through the soft backup).
    """
    gamma = np.asarray(gamma, dtype=np.float64)
    length = gamma.shape[0]
    if gamma.shape != (length, mdp.num_states, mdp.num_actions):
        raise ValueError(f"gamma: expected (L, S, A), got {gamma.shape}")
    sb = soft_backup(mdp, theta, length)
    log_pi = sb.q - sb.v[..., None]
    value = float(np.sum(np.where(gamma > 0, gamma * log_pi, 0.0)))
    return value, log_policy_gradient(mdp, sb.policy, gamma)


def log_policy_gradient(mdp: TabularMDP, policy: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """``d/dtheta sum_i sum_{s,a} gamma_i(s,a) log pi_i(a|s; theta)`` at the theta whose soft
    backup gave ``policy (L, S, A)``; ``gamma (L, S, A)`` nonnegative weights. Returns ``(K,)``.

    The adjoint of the soft backup: ``w_i = gamma_i - rho_i pi_i`` with
    ``rho_i(s) = sum_a gamma_i(s,a)``, ``m_0 = w_0``,
    ``m_i(s,a) = w_i(s,a) + pi_i(a|s) sum_{s',a'} T(s|s',a') m_{i-1}(s',a')``, and the
    gradient is ``sum_i sum_{s,a} m_i(s,a) phi(s,a)``. With ``gamma`` the posterior
    marginals this is Fisher's identity: the gradient of ``log P(o | theta)``.
    """
    pi = policy
    w = gamma - gamma.sum(axis=2, keepdims=True) * pi
    total = w[0].copy()
    m = w[0]
    for i in range(1, gamma.shape[0]):
        arrive = mdp.transitions_t @ m.ravel()  # (S,)
        m = w[i] + pi[i] * arrive[:, None]
        total += m
    return np.einsum("sa,sak->k", total, mdp.features)


def exact_mstep(
    mdp: TabularMDP, gamma: np.ndarray, theta_init: np.ndarray, l2: float,
    tol: float = 1e-9, max_iter: int = 500,
) -> np.ndarray:
    """``argmax_theta Q(theta) - l2/2 |theta|^2`` by L-BFGS from ``theta_init``
    (``gamma (L, S, A)``, per-window mean marginals). Monotone: never worse than the start."""

    def fun(theta):
        q, g = expected_complete_log_likelihood(mdp, theta, gamma)
        return -q + 0.5 * l2 * theta @ theta, -g + l2 * theta

    scale = max(1.0, float(gamma.shape[0]))
    res = opt.minimize(fun, np.asarray(theta_init, dtype=np.float64), jac=True, method="L-BFGS-B",
                       options={"maxiter": max_iter, "gtol": tol * scale, "ftol": 0.0,
                                "maxcor": 20})
    start_value = fun(np.asarray(theta_init, dtype=np.float64))[0]
    return res.x if res.fun <= start_value else np.asarray(theta_init, dtype=np.float64)


class _EStepOut(NamedTuple):
    log_likelihood: float  # summed over windows
    features: np.ndarray  # (K,)
    start: np.ndarray  # (S,)
    gamma: np.ndarray  # (L, S, A) mean over windows
    chain: tuple[np.ndarray, np.ndarray] | None  # Gibbs: the last sample (states, actions)


def _estep(mdp, policy, emissions: Emissions, p0, options: FitOptions, seed: int,
           chain) -> _EStepOut:
    """One E-step; the Gibbs chain starts from the previous iteration's last sample
    (``chain``), or from the Viterbi chain on the first iteration."""
    if options.estep == "exact":
        post = smooth_summary(mdp, policy, emissions, p0, threads=options.threads)
        w_count = post.start_marginals.shape[0]
        return _EStepOut(float(np.sum(post.log_likelihood)), summary_feature_counts(mdp, post),
                         summary_start_marginal(post), post.epoch_marginals / w_count, None)
    le = emissions.log_e
    if options.estep == "ffbs":  # independent draws: no chain to continue, no burn-in
        res = ffbs_feature_expectations(mdp, policy, le, p0, threshold=options.gibbs_threshold,
                                        seed=seed, max_sweeps=options.gibbs_max_sweeps)
    else:
        res = gibbs_feature_expectations(
            mdp, policy, le, p0, threshold=options.gibbs_threshold,
            burn_in=options.gibbs_burn_in, seed=seed, max_sweeps=options.gibbs_max_sweeps,
            init="viterbi" if chain is None else chain,
        )
    ll = float(np.sum(log_likelihood(mdp, policy, emissions, p0)))
    start = res.marginals[:, 0].sum(axis=-1).mean(axis=0)
    return _EStepOut(ll, res.feature_expectation, start / start.sum(), res.marginals.mean(axis=0),
                     (res.states, res.actions))


def _mstep(mdp, out: _EStepOut, theta, p0, length: int, options: FitOptions) -> np.ndarray:
    """theta's M-step (module docstring), warm-started at ``theta``."""
    if options.mstep == "maxent":
        return maxent_irl(mdp, out.features, length, l2=options.l2, initial=theta,
                          start_distribution=p0, tol=options.mstep_tol,
                          max_iter=options.mstep_max_iter).theta
    return exact_mstep(mdp, out.gamma, theta, options.l2, options.mstep_tol,
                       options.mstep_max_iter)


def em_fit(mdp: TabularMDP, emissions: Emissions, theta: np.ndarray, p0: np.ndarray,
           options: FitOptions, seed: int, restart: int = 0,
           callback: Callable[[FitProgress], None] | None = None) -> FitRun:
    """EM from ``(theta (K,), p0 (S,))`` on prepared emissions ``(W, L, nnz)``."""
    w_count, length, _ = emissions.log_e.shape
    monitor = ConvergenceMonitor(options.tol, warn=options.estep == "exact")
    seconds = {"planning": 0.0, "estep": 0.0, "mstep": 0.0}
    lls: list[float] = []
    seeds = np.random.default_rng(seed)
    it, chain = 0, None
    for it in range(options.max_iter + 1):
        t0 = time.perf_counter()
        policy = soft_backup(mdp, theta, length).policy
        t1 = time.perf_counter()
        out = _estep(mdp, policy, emissions, p0, options, int(seeds.integers(2**63)), chain)
        chain = out.chain
        t2 = time.perf_counter()
        seconds["planning"] += t1 - t0
        seconds["estep"] += t2 - t1
        objective = out.log_likelihood - w_count * 0.5 * options.l2 * float(theta @ theta)
        lls.append(out.log_likelihood)
        monitor.report(objective)
        if callback is not None:
            callback(FitProgress(restart, it, out.log_likelihood, objective, theta.copy()))
        if monitor.converged or it == options.max_iter:
            break
        new_p0 = out.start if options.learn_initial else p0
        theta = _mstep(mdp, out, theta, new_p0, length, options)
        p0 = new_p0
        seconds["mstep"] += time.perf_counter() - t2
    return FitRun(theta, policy, p0, np.array(lls), np.array(monitor.history), it,
                  monitor.converged, out.features, seconds, it + 1)
