"""Robust-IRL by expectation-maximisation over the hidden chain (docs/design.md, "EM").

Parameters: reward weights ``theta (K,)`` and start distribution ``p0 (S,)``; the
expert's policy is the soft-optimal ``pi_i = soft_backup(mdp, theta, L).policy``
(H = L, the window length). Observed data: W windows of L epochs. EM maximises::

    J(theta, p0) = sum_w log P(o^w; theta, p0) - W * l2/2 |theta|^2

(the l2 = 0 case is maximum likelihood; l2 > 0 is MAP-EM with a Gaussian prior,
matching the ridge of ``maxent_irl``, whose dual is a per-window mean).

* E-step (``estep="exact"``, the default): ``estep.smooth`` gives the posterior
  marginals ``gamma^w_i(s,a)`` and ``log P(o^w)``. ``estep="gibbs"``: the paper's
  sampler (``gibbs``), with the log-likelihood for the trace still computed exactly
  by the forward pass (the sampler has none). ``estep="ffbs"``: the same with exact
  whole-window draws (``ffbs``) instead of single-site Gibbs.
* M-step for p0 (exact): ``p0 = mean_w P(s_0 = . | o^w)``.
* M-step for theta maximises the expected complete-data log-likelihood (per window)
  ``Qbar(theta) = (1/W) sum_w sum_i sum_{s,a} gamma^w_i(s,a) log pi_i(a|s; theta)``
  minus ``l2/2 |theta|^2``:

  - ``mstep="maxent"`` (the paper's and docs/design.md's, the default): the MaxEnt dual
    ``maxent_irl(target = mean_w sum_i E[phi], start_distribution = p0)``. With
    deterministic transitions ``log pi_i(a_i|s_i) = r(s_i,a_i) + V_{i+1}(s_{i+1}) - V_i(s_i)``
    telescopes, so ``Qbar = theta . target - p0 . V_0 = -dual``: the two M-steps are the
    same problem. With stochastic transitions the leftover terms
    ``V_{i+1}(s_{i+1}) - E_T[V_{i+1} | s_i, a_i]`` do not vanish under the posterior and
    the MaxEnt M-step is only an approximation of the EM M-step (J can decrease).
  - ``mstep="exact"``: L-BFGS on ``-Qbar + l2/2 |theta|^2`` with the gradient of
    ``expected_complete_log_likelihood`` (one soft backup and one forward pass),
    warm-started, so J never decreases (generalised EM).

Both M-steps are warm-started at the previous theta. ``ConvergenceMonitor`` records
J per iteration, declares convergence when it changes by less than ``tol``
(absolute), and warns (``LogLikelihoodDecreaseWarning``) if it drops.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
import scipy.optimize as opt

from ..core.mdp import TabularMDP
from ..core.planning import soft_backup
from ..inference.ffbs import ffbs_feature_expectations
from ..inference.gibbs import gibbs_feature_expectations
from ..inference.smoothing import (
    Posterior,
    check_initial,
    expected_feature_counts,
    log_likelihood,
    smooth,
    start_marginal,
    support_log_emissions,
)
from .baselines import DEFAULT_L2
from .maxent import maxent_irl

EStep = Literal["exact", "gibbs", "ffbs"]
MStep = Literal["maxent", "exact"]


class LogLikelihoodDecreaseWarning(RuntimeWarning):
    """EM's objective went down between iterations (with an exact E-step and M-step it
    cannot: a bug, or the approximate MaxEnt M-step on stochastic transitions)."""


class ConvergenceMonitor:
    """Records EM's objective per iteration and decides convergence (like hmmlearn's).

    Args:
        tol: converged once ``|J_t - J_{t-1}| < tol`` (absolute).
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
        return len(self.history) >= 2 and abs(self.history[-1] - self.history[-2]) < self.tol


@dataclass(frozen=True)
class EMSettings:
    """EM's options, validated on construction (see ``robust_irl``)."""

    estep: EStep = "exact"
    mstep: MStep = "maxent"
    l2: float = DEFAULT_L2
    max_iter: int = 100
    tol: float = 1e-6
    restarts: int = 0
    restart_scale: float = 1.0
    learn_initial: bool = True
    mstep_tol: float = 1e-9
    mstep_max_iter: int = 500
    gibbs_threshold: float = 1e-3
    gibbs_burn_in: int = 20
    gibbs_max_sweeps: int = 100_000

    def __post_init__(self) -> None:
        if self.estep not in ("exact", "gibbs", "ffbs"):
            raise ValueError(f"estep: expected 'exact', 'gibbs' or 'ffbs', got {self.estep!r}")
        if self.mstep not in ("maxent", "exact"):
            raise ValueError(f"mstep: expected 'maxent' or 'exact', got {self.mstep!r}")
        if not self.l2 >= 0:
            raise ValueError(f"l2: must be >= 0, got {self.l2}")
        if self.max_iter < 0 or self.restarts < 0 or self.mstep_max_iter < 1:
            raise ValueError("max_iter, restarts must be >= 0 and mstep_max_iter >= 1")
        if not (self.tol > 0 and self.mstep_tol > 0 and self.gibbs_threshold > 0):
            raise ValueError("tol, mstep_tol and gibbs_threshold must be > 0")
        if self.restart_scale < 0:
            raise ValueError(f"restart_scale: must be >= 0, got {self.restart_scale}")


class EMProgress(NamedTuple):
    """What the callback gets after each E-step: restart index, iteration (M-steps done),
    ``log P(o)`` summed over windows, the objective J, and the current theta."""

    restart: int
    iteration: int
    log_likelihood: float
    objective: float
    theta: np.ndarray


class EMResult(NamedTuple):
    """Outcome of ``robust_irl`` (the best restart).

    Attributes:
        theta: learned reward weights ``(K,)``.
        policy: its soft-optimal policy ``pi_i(a|s)``, ``(H, S, A)`` with H = L.
        initial: learned start distribution ``p0 (S,)``.
        log_likelihood: ``sum_w log P(o^w)`` per iteration, ``(iterations + 1,)``; entry
            t is evaluated at the parameters after t M-steps (entry 0: the start).
        objective: ``J`` per iteration (log-likelihood minus ``W l2/2 |theta|^2``), same shape.
        iterations: M-steps done.
        converged: whether the monitor declared convergence before ``max_iter``.
        feature_expectation: the last E-step's ``mean_w sum_i E[phi]``, ``(K,)``.
        seconds: wall time per phase, ``{"planning", "estep", "mstep", "total"}``
            (this restart; ``"total"`` covers all restarts).
        restart_objectives: final J of every restart, ``(restarts + 1,)``.
        best_restart: index of the returned restart (0: from ``theta0``).
    """

    theta: np.ndarray
    policy: np.ndarray
    initial: np.ndarray
    log_likelihood: np.ndarray
    objective: np.ndarray
    iterations: int
    converged: bool
    feature_expectation: np.ndarray
    seconds: dict
    restart_objectives: np.ndarray
    best_restart: int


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
    pi = sb.policy
    w = gamma - gamma.sum(axis=2, keepdims=True) * pi
    total = np.zeros((mdp.num_states, mdp.num_actions))
    m = w[0]
    total += m
    for i in range(1, length):
        arrive = mdp.transitions_t @ m.ravel()  # (S,)
        m = w[i] + pi[i] * arrive[:, None]
        total += m
    return value, np.einsum("sa,sak->k", total, mdp.features)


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
                       options={"maxiter": max_iter, "gtol": tol * scale, "ftol": 0.0, "maxcor": 20})
    start_value = fun(np.asarray(theta_init, dtype=np.float64))[0]
    return res.x if res.fun <= start_value else np.asarray(theta_init, dtype=np.float64)


class _EStepOut(NamedTuple):
    log_likelihood: float  # summed over windows
    features: np.ndarray  # (K,)
    start: np.ndarray  # (S,)
    gamma: np.ndarray  # (L, S, A) mean over windows
    chain: tuple[np.ndarray, np.ndarray] | None  # Gibbs: the last sample (states, actions)


def _estep(mdp, policy, le, p0, settings: EMSettings, seed: int, chain) -> _EStepOut:
    """One E-step; the Gibbs chain starts from the previous iteration's last sample
    (``chain``), or from the Viterbi chain on the first iteration."""
    if settings.estep == "exact":
        post: Posterior = smooth(mdp, policy, le, p0, transition_counts=False)
        return _EStepOut(float(np.sum(post.log_likelihood)), expected_feature_counts(mdp, post),
                         start_marginal(post), post.marginals.mean(axis=0), None)
    if settings.estep == "ffbs":  # independent draws: no chain to continue, no burn-in
        res = ffbs_feature_expectations(mdp, policy, le, p0, threshold=settings.gibbs_threshold,
                                        seed=seed, max_sweeps=settings.gibbs_max_sweeps)
    else:
        res = gibbs_feature_expectations(
            mdp, policy, le, p0, threshold=settings.gibbs_threshold,
            burn_in=settings.gibbs_burn_in, seed=seed, max_sweeps=settings.gibbs_max_sweeps,
            init="viterbi" if chain is None else chain,
        )
    ll = float(np.sum(log_likelihood(mdp, policy, le, p0)))
    start = res.marginals[:, 0].sum(axis=-1).mean(axis=0)
    return _EStepOut(ll, res.feature_expectation, start / start.sum(), res.marginals.mean(axis=0),
                     (res.states, res.actions))


def _run(mdp, le, theta, p0, settings: EMSettings, seed: int, restart: int, callback):
    w_count, length, _ = le.shape
    monitor = ConvergenceMonitor(settings.tol, warn=settings.estep == "exact")
    seconds = {"planning": 0.0, "estep": 0.0, "mstep": 0.0}
    lls: list[float] = []
    seeds = np.random.default_rng(seed)
    it, chain = 0, None
    for it in range(settings.max_iter + 1):
        t0 = time.perf_counter()
        policy = soft_backup(mdp, theta, length).policy
        t1 = time.perf_counter()
        out = _estep(mdp, policy, le, p0, settings, int(seeds.integers(2**63)), chain)
        chain = out.chain
        t2 = time.perf_counter()
        seconds["planning"] += t1 - t0
        seconds["estep"] += t2 - t1
        objective = out.log_likelihood - w_count * 0.5 * settings.l2 * float(theta @ theta)
        lls.append(out.log_likelihood)
        monitor.report(objective)
        if callback is not None:
            callback(EMProgress(restart, it, out.log_likelihood, objective, theta.copy()))
        if monitor.converged or it == settings.max_iter:
            break
        new_p0 = out.start if settings.learn_initial else p0
        if settings.mstep == "maxent":
            theta = maxent_irl(
                mdp, out.features, length, l2=settings.l2, initial=theta, start_distribution=new_p0,
                tol=settings.mstep_tol, max_iter=settings.mstep_max_iter,
            ).theta
        else:
            theta = exact_mstep(mdp, out.gamma, theta, settings.l2, settings.mstep_tol,
                                settings.mstep_max_iter)
        p0 = new_p0
        seconds["mstep"] += time.perf_counter() - t2
    return theta, policy, p0, np.array(lls), np.array(monitor.history), it, monitor.converged, \
        out.features, seconds


def robust_irl(
    mdp: TabularMDP,
    log_emissions: np.ndarray,
    horizon: int | None = None,
    *,
    estep: EStep = "exact",
    mstep: MStep = "maxent",
    theta0: np.ndarray | None = None,
    initial: np.ndarray | None = None,
    restarts: int = 0,
    seed: int = 0,
    l2: float = DEFAULT_L2,
    max_iter: int = 100,
    tol: float = 1e-6,
    callback: Callable[[EMProgress], None] | None = None,
    **options,
) -> EMResult:
    """Learn reward weights from hidden trajectories by EM (module docstring).

    Args:
        mdp: the known MDP.
        log_emissions: ``(L, nnz)`` / ``(W, L, nnz)`` support form or dense
            ``(L, S, A, S)`` / ``(W, L, S, A, S)`` (``estep`` conventions).
        horizon: the soft-backup horizon H; must equal L (the default).
        estep: ``"exact"`` (forward-backward), ``"gibbs"`` (the paper's sampler) or
            ``"ffbs"`` (exact whole-window draws; ``gibbs_*`` options apply but burn-in).
        mstep: ``"maxent"`` (MaxEnt dual, exact only for deterministic transitions)
            or ``"exact"`` (maximises the expected complete-data log-likelihood).
        theta0: the first start (zeros if omitted).
        initial: the first p0 (``mdp.initial`` if omitted); re-estimated each
            iteration unless ``learn_initial=False``.
        restarts: extra runs from ``theta ~ N(0, restart_scale^2 I)`` drawn from
            ``default_rng(seed)``; the run with the highest final J is returned.
        seed: seeds the restarts and the Gibbs sampler.
        l2: ridge (MAP prior) on theta, per window; see ``baselines.DEFAULT_L2``.
        max_iter: maximum M-steps per run; tol: the monitor's absolute tolerance on J.
            With ``estep="gibbs"`` the M-step input is noisy, so J jitters by the Monte Carlo
            error and a tight ``tol`` is rarely met: expect ``max_iter`` iterations
            (decreases do not warn then). The sampler continues its chain across iterations.
        callback: called with an ``EMProgress`` after every E-step.
        options: further ``EMSettings`` fields (``learn_initial``, ``mstep_tol``,
            ``gibbs_threshold``, ``gibbs_burn_in``, ``gibbs_max_sweeps``, ...).
    """
    settings = EMSettings(estep=estep, mstep=mstep, l2=l2, max_iter=max_iter, tol=tol,
                          restarts=restarts, **options)
    le, _ = support_log_emissions(mdp, log_emissions)
    length = le.shape[1]
    if horizon is not None and horizon != length:
        raise ValueError(f"horizon: must equal the window length L={length}, got {horizon}")
    k = mdp.num_features
    first = np.zeros(k) if theta0 is None else np.asarray(theta0, dtype=np.float64).copy()
    if first.shape != (k,) or not np.all(np.isfinite(first)):
        raise ValueError(f"theta0: expected finite theta of shape ({k},)")
    p0 = check_initial(mdp, initial)
    master = np.random.default_rng(seed)
    starts = [first] + [settings.restart_scale * master.normal(size=k) for _ in range(restarts)]
    run_seeds = master.integers(2**63, size=len(starts))
    t_start = time.perf_counter()
    runs = [_run(mdp, le, th, p0.copy(), settings, int(sd), r, callback)
            for r, (th, sd) in enumerate(zip(starts, run_seeds))]
    finals = np.array([run[4][-1] for run in runs])
    best = int(np.argmax(finals))
    theta, policy, p0_best, lls, objective, iterations, converged, feats, seconds = runs[best]
    seconds = dict(seconds, total=time.perf_counter() - t_start)
    return EMResult(theta, policy, p0_best, lls, objective, iterations, converged, feats,
                    seconds, finals, best)
