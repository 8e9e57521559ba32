"""Learning from per-epoch log-emissions: Robust-IRL (EM) and the baselines, then scoring.

Pure functions over arrays; the stage that reads ingest artifacts and writes results is
``stages.learn``. Methods:

* ``robust``: Robust-IRL over the hidden chain (``fit.robust_irl``: L-BFGS on the
  marginal likelihood, or EM with any E-step).
* ``mlt``: the paper's most likely trajectory baseline (``baselines.most_likely_trajectory``).
* ``viterbi``: hard EM on the jointly most likely chain (``baselines.viterbi_irl``).
* ``oracle``: MaxEnt IRL on the true trajectories (needs ground truth).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Literal, NamedTuple

import numpy as np

from ..core.mdp import TabularMDP
from ..core.metrics import score
from ..core.planning import value_iteration
from ..errors import UserError
from . import baselines
from .bootstrap import BootstrapOptions, BootstrapResult, Refit, bootstrap
from .fit import robust_irl
from .options import FitOptions
from .records import FitProgress, FitResult

Method = Literal["robust", "mlt", "viterbi", "oracle"]
METHODS: tuple[str, ...] = ("robust", "mlt", "viterbi", "oracle")


class MethodOutcome(NamedTuple):
    """One method's result.

    Attributes:
        method: its name.
        theta: learned weights ``(K,)``.
        log_likelihood: EM's objective per iteration (robust), else empty.
        iterations: EM (or hard-EM) iterations; 0 for one-shot methods.
        converged: whether the method's own stopping rule was met.
        seconds: wall time of the method.
        details: method-specific extras (JSON-ready).
        initial: the learned start distribution ``(S,)`` (robust), else ``None``.
    """

    method: str
    theta: np.ndarray
    log_likelihood: np.ndarray
    iterations: int
    converged: bool
    seconds: float
    details: dict
    initial: np.ndarray | None = None


def run_method(
    mdp: TabularMDP,
    log_emissions: np.ndarray,
    method: str,
    options: FitOptions,
    truth: tuple[np.ndarray, np.ndarray] | None = None,
    progress: Callable[[FitProgress], None] | None = None,
) -> MethodOutcome:
    """Learn ``theta`` from ``log_emissions (W, L, nnz)`` with one method.

    ``options`` are robust-IRL's (the baselines use its ``l2``; ``mlt`` decodes in
    ``options.threads`` processes);
    ``truth = (states (W, L+1), actions (W, L))`` is needed by ``oracle`` only.
    """
    start = time.perf_counter()
    if method == "robust":
        res = robust_irl(mdp, log_emissions, options, callback=progress)
        return robust_outcome(res, time.perf_counter() - start)
    l2 = options.l2
    if method == "mlt":
        res = baselines.most_likely_trajectory(mdp, log_emissions, l2=l2, jobs=options.threads)
    elif method == "viterbi":
        res = baselines.viterbi_irl(mdp, log_emissions, l2=l2)
    elif method == "oracle":
        if truth is None:
            raise UserError("method oracle needs ground truth (true_state, true_action), "
                            "which this input does not carry")
        res = baselines.oracle(mdp, truth[0], truth[1], l2=l2)
    else:
        raise UserError(f"unknown method {method!r} (methods: {', '.join(METHODS)})")
    fit = res.fit
    return MethodOutcome(
        method, res.theta, np.zeros(0), int(res.iterations),
        bool(fit.converged), time.perf_counter() - start,
        {"mstep_iterations": int(fit.iterations),
         "feature_gap": [float(x) for x in fit.feature_gap]},
    )


def robust_outcome(res: FitResult, seconds: float) -> MethodOutcome:
    """``robust_irl``'s result as the ``robust`` method's outcome (``seconds``: its wall time)."""
    return MethodOutcome(
        "robust", res.theta, np.asarray(res.log_likelihood), int(res.iterations),
        bool(res.converged), seconds,
        {"phase_seconds": {k: float(v) for k, v in res.seconds.items()},
         "best_restart": int(res.best_restart), "optimizer": res.optimizer,
         "estep_evaluations": int(res.evaluations)},
        np.asarray(res.initial, dtype=np.float64),
    )


def method_refit(mdp: TabularMDP, log_emissions: np.ndarray, method: str,
                 options: FitOptions, truth: tuple[np.ndarray, np.ndarray] | None,
                 estimate: np.ndarray) -> Refit:
    """The bootstrap's refit of ``method`` on a resample of the windows (``bootstrap.Refit``):
    robust-IRL warm-started at ``estimate`` (one start, the E-step in one thread: the
    bootstrap's threads run whole refits), the baselines as they run; ``mlt``'s decoding is
    window by window, so it is done once and each refit takes its windows' rows of it."""
    if method == "robust":
        once = replace(options, restarts=0, threads=1)

        def refit(rows: np.ndarray) -> tuple[np.ndarray, bool]:
            res = robust_irl(mdp, log_emissions[rows], once, theta0=estimate)
            return res.theta, bool(res.converged)
        return refit
    if method == "mlt":
        best, observed = baselines.epoch_pairs(mdp, log_emissions, options.threads)

        def refit_mlt(rows: np.ndarray) -> tuple[np.ndarray, bool]:
            res = baselines.mlt_from_pairs(mdp, best[rows], observed[rows], l2=options.l2)
            return res.theta, bool(res.fit.converged)
        return refit_mlt

    def refit_baseline(rows: np.ndarray) -> tuple[np.ndarray, bool]:
        part = None if truth is None else (truth[0][rows], truth[1][rows])
        out = run_method(mdp, log_emissions[rows], method, options, part)
        return out.theta, out.converged
    return refit_baseline


def bootstrap_method(mdp: TabularMDP, log_emissions: np.ndarray, method: str,
                     options: FitOptions, outcome: MethodOutcome, discount: float,
                     boot: BootstrapOptions,
                     truth: tuple[np.ndarray, np.ndarray] | None = None) -> BootstrapResult:
    """``bootstrap.bootstrap`` of one method's ``outcome`` over the windows of
    ``log_emissions (W, L, nnz)``; the stability compares greedy policies at ``discount``."""
    refit = method_refit(mdp, log_emissions, method, options, truth, outcome.theta)

    def greedy(theta: np.ndarray) -> np.ndarray:
        return value_iteration(mdp, theta, discount).policy

    return bootstrap(refit, log_emissions.shape[0], greedy, outcome.theta, boot)


def scores(mdp: TabularMDP, theta_true: np.ndarray | None, theta: np.ndarray,
           discount: float) -> dict:
    """ILE, normalised ILE, EVD and policy agreement, or ``{}`` without a true reward."""
    if theta_true is None:
        return {}
    s = score(mdp, theta_true, theta, discount)
    return {"ile": s.ile, "normalized_ile": s.normalized_ile, "evd": s.evd,
            "policy_agreement": s.policy_agreement}
