"""Robust-IRL: learn reward weights from hidden trajectories (docs/design.md, "The model").

``robust_irl`` maximises the penalised marginal likelihood
``J(theta, p0) = sum_w log P(o^w | theta, p0) - W l2/2 |theta|^2`` over the reward
weights and the start distribution, by L-BFGS with the exact gradient
(``optimizer="lbfgs"``, chosen by ``"auto"`` with the exact E-step: ``irl.marginal``) or
by EM (``optimizer="em"``: ``irl.em``; the only choice with the sampled E-steps). Both
climb the same J; the emission factors are computed once per fit.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from ..core.mdp import TabularMDP
from ..core.planning import check_initial
from ..inference.kernels import factor_budget
from ..inference.smoothing import Emissions, prepare_emissions
from .em import em_fit
from .marginal import lbfgs_fit
from .options import RESTART_GAIN, FitOptions
from .records import FitProgress, FitResult, FitRun


def robust_irl(
    mdp: TabularMDP,
    log_emissions: np.ndarray | Emissions,
    options: FitOptions | None = None,
    *,
    theta0: np.ndarray | None = None,
    initial: np.ndarray | None = None,
    callback: Callable[[FitProgress], None] | None = None,
) -> FitResult:
    """Fit theta and p0 to the observations; the best of up to ``options.restarts + 1``
    starts (fewer when ``options.restart_patience`` starts in a row find no higher maximum).

    Args:
        mdp: the known MDP.
        log_emissions: ``(L, nnz)`` / ``(W, L, nnz)`` support form, dense ``(L, S, A, S)``
            / ``(W, L, S, A, S)``, or ``smoothing.prepare_emissions``'s result.
        options: ``FitOptions`` (default: the CLI's defaults).
        theta0: the first start (zeros if omitted); restarts draw
            ``theta ~ N(0, restart_scale^2 I)`` from ``default_rng(options.seed)``.
        initial: the first p0 (``mdp.initial`` if omitted); learned unless
            ``options.learn_initial`` is False.
        callback: called with a ``FitProgress`` after every iteration.
    """
    options = options or FitOptions()
    emissions = prepare_emissions(mdp, log_emissions, factor_budget()
                                  if options.factor_bytes is None else options.factor_bytes)
    k = mdp.num_features
    first = np.zeros(k) if theta0 is None else np.asarray(theta0, dtype=np.float64).copy()
    if first.shape != (k,) or not np.all(np.isfinite(first)):
        raise ValueError(f"theta0: expected finite theta of shape ({k},)")
    p0 = check_initial(mdp, initial)
    master = np.random.default_rng(options.seed)
    starts = [first] + [options.restart_scale * master.normal(size=k)
                        for _ in range(options.restarts)]
    run_seeds = master.integers(2**63, size=len(starts))
    t_start = time.perf_counter()
    runs: list[FitRun] = []
    best_j, stale = -np.inf, 0  # the best J so far; starts in a row that did not raise it
    for r, (theta, seed) in enumerate(zip(starts, run_seeds)):
        if options.restart_patience and stale >= options.restart_patience:
            break
        runs.append(_fit_one(mdp, emissions, theta, p0.copy(), options, int(seed), r, callback))
        j = runs[-1].objective[-1]
        stale = 0 if j > best_j + RESTART_GAIN else stale + 1
        best_j = max(best_j, j)
    finals = np.array([run.objective[-1] for run in runs])
    best = int(np.argmax(finals))
    seconds = dict(runs[best].seconds, total=time.perf_counter() - t_start)
    return FitResult(*runs[best]._replace(seconds=seconds), restart_objectives=finals,
                     best_restart=best, optimizer=options.resolved_optimizer)


def _fit_one(mdp, emissions: Emissions, theta, p0, options: FitOptions, seed: int,
             restart: int, callback) -> FitRun:
    if options.resolved_optimizer == "lbfgs":
        return lbfgs_fit(mdp, emissions, theta, p0, options, restart, callback)
    return em_fit(mdp, emissions, theta, p0, options, seed, restart, callback)
