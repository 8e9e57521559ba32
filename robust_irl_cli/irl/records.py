"""What a Robust-IRL fit reports: progress per iteration, one run, the best of the restarts."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class FitProgress(NamedTuple):
    """What the callback gets after each iteration: restart index, iteration, ``log P(o)``
    summed over windows, the penalised objective J, and the current theta ``(K,)``."""

    restart: int
    iteration: int
    log_likelihood: float
    objective: float
    theta: np.ndarray


class FitRun(NamedTuple):
    """One fit from one start.

    Attributes:
        theta: learned reward weights ``(K,)``.
        policy: its soft-optimal policy ``pi_i(a|s)``, ``(L, S, A)``.
        initial: learned start distribution ``p0 (S,)``.
        log_likelihood: ``sum_w log P(o^w)`` per iteration, ``(iterations + 1,)``; entry t
            at the parameters after t iterations (entry 0: the start).
        objective: ``J = log P(o) - W l2/2 |theta|^2`` per iteration, same shape.
        iterations: iterations done (EM: M-steps; L-BFGS: quasi-Newton steps).
        converged: whether the stopping rule was met before ``max_iter``.
        feature_expectation: ``mean_w sum_i E[phi | o^w]`` at the returned parameters
            (EM: at the last E-step), ``(K,)``.
        seconds: wall time by phase (``planning``, ``estep``, ``mstep`` or ``gradient``).
        evaluations: E-steps run (each one ``smooth`` or sampler call over all windows).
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
    evaluations: int


class FitResult(NamedTuple):
    """The outcome of ``robust_irl``: the best restart's ``FitRun`` fields, and

    Attributes:
        restart_objectives: final J of every start run, ``(starts run,)``: at most
            ``restarts + 1`` (``FitOptions.restart_patience`` can stop them earlier).
        best_restart: index of the returned restart (0: the start ``theta0``).
        optimizer: ``"lbfgs"`` or ``"em"``.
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
    evaluations: int
    restart_objectives: np.ndarray
    best_restart: int
    optimizer: str
