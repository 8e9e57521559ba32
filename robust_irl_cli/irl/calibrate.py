"""Robust-IRL with the microphone's loudness learned alongside the reward (docs/design.md,
"Sensor gains learned with the reward").

The objective is the fit's, with the gains ``k (3,)`` (one per motion kind) and the noise
``sigma`` as parameters of the sound emissions::

    J(theta, p0, k, sigma) = sum_w log P(o^w | theta, p0, k, sigma) - W l2/2 |theta|^2.

``calibrate_gains`` alternates two steps, each of which cannot lower J:

1. the reward step: ``robust_irl`` at the current emissions, warm-started at the last
   theta, run to its own convergence (L-BFGS on the marginal likelihood with the start
   distribution profiled out, or EM with the exact M-step): it maximises over
   ``(theta, p0)`` with ``(k, sigma)`` fixed;
2. the gain step: one EM step in ``(k, sigma)`` with ``(theta, p0)`` fixed, closed form
   given the pairwise posterior (``sensors.sound_gains.gain_step``); the emissions are
   then recomputed from the sound's sufficient statistics.

It stops when no gain nor sigma moves by more than ``tol`` (relative) in a gain step,
and the returned fit is always the reward step at the returned gains. The sampled
E-steps have no exact pairwise posterior: calibration needs ``estep="exact"``.

Where it starts matters: EM in the gains has local maxima. A microphone whose gains are
all twice the configured ones, started at the configured ones, ends with turns and stops
confused (on a patrol log, J = 12194 there against 20465 from the truth), because the
first posterior, under gains half the truth, explains loud epochs by the wrong motions.
So the configured gains are first scaled by each factor of a grid (``scales``; the
ratios between the kinds kept) and scored by ``log P(o)`` under the uniform policy
(one forward pass each: the reward's fit is not needed to tell a gain wrong by a factor
of two); the alternation then runs from the ``starts`` best scales and the best final
J wins.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from ..core.mdp import TabularMDP
from ..core.parallel import ordered_map
from ..core.planning import soft_backup
from ..inference.motion_form import MotionLogEmissions
from ..inference.smoothing import log_likelihood, pair_marginals
from ..sensors.sound_gains import SoundStatistics, gain_step, statistics_log_likelihood
from .fit import robust_irl
from .options import FitOptions
from .records import FitResult
from .scale_search import ScaleSearch, search_scale


@dataclass(frozen=True)
class CalibrationOptions:
    """Options of ``calibrate_gains``.

    Attributes:
        max_rounds: gain steps at most.
        tol: stop when every gain and sigma changes by less than this, relative.
        min_mass: epochs of posterior mass a motion kind needs for its gain to be
            re-estimated (else it keeps the configured one).
        scales: the factors of the configured gains screened for the starts; None (the
            default): ``scale_search.search_scale``'s decades, then eighth-decades.
        starts: how many basins of the screen the alternation runs from (the best
            factor of each).
        jobs: the alternations from the starts run in this many forked worker processes
            (``core.parallel.ordered_map``; the same result for any number).
    """

    max_rounds: int = 50
    tol: float = 1e-4
    min_mass: float = 2.0
    scales: tuple[float, ...] | None = None
    starts: int = 2
    jobs: int = 1

    def __post_init__(self) -> None:
        if self.max_rounds < 1 or not self.tol > 0 or not self.min_mass >= 0:
            raise ValueError("max_rounds must be >= 1, tol > 0, min_mass >= 0")
        if self.scales is not None and (not self.scales or min(self.scales) <= 0):
            raise ValueError("scales: at least one, all > 0")
        if self.starts < 1 or self.jobs < 1:
            raise ValueError("starts and jobs must be >= 1")


class SoundEmissionModel(NamedTuple):
    """What the emissions are made of, per epoch row (windows laid end to end, ``W * L``
    rows) and distinct motion ``u`` (``sensors.observation.Motions``).

    Attributes:
        stats: the sound's ``SoundStatistics`` ``(W * L, M)``.
        other: ``(W * L, M)`` the other sensors' log-emissions (zeros for sound alone).
        kind: ``(M,)`` each motion's ``Motion`` value.
        index: ``(nnz,)`` the motion of each support entry.
        windows: W.
    """

    stats: SoundStatistics
    other: np.ndarray
    kind: np.ndarray
    index: np.ndarray
    windows: int

    def log_emissions(self, gains: np.ndarray, sigma: float) -> MotionLogEmissions:
        """``(W, L, nnz)`` log-emissions at ``gains (3,)`` and ``sigma``, per motion."""
        k = np.asarray(gains, dtype=np.float64)[self.kind]
        per_motion = statistics_log_likelihood(self.stats, k, sigma) + self.other
        return MotionLogEmissions(per_motion.reshape(self.windows, -1, len(self.kind)),
                                  self.index)

    def motion_posterior(self, xi: np.ndarray) -> np.ndarray:
        """Pairwise posteriors ``(W, L, nnz)`` summed per motion: ``(W * L, M)``."""
        return motion_sums(self.index, len(self.kind), xi)


def motion_sums(index: np.ndarray, m_count: int, xi: np.ndarray) -> np.ndarray:
    """Pairwise posteriors ``xi (W, L, nnz)`` summed per motion (``index (nnz,)``: each
    support entry's motion): ``(W * L, M)``."""
    nnz = len(index)
    to_motion = sp.csr_array((np.ones(nnz), (np.arange(nnz), index)), shape=(nnz, m_count))
    return np.asarray(to_motion.T @ xi.reshape(-1, nnz).T).T


def uniform_policy_score(mdp: TabularMDP, length: int,
                         emissions_at: Callable[[float], np.ndarray]) -> Callable[[float], float]:
    """``c -> sum_w log P(o^w)`` under the uniform policy and ``mdp.initial`` of the
    emissions ``emissions_at(c)`` (``(W, length, nnz)``): the scale search's score."""
    uniform = soft_backup(mdp, np.zeros(mdp.num_features), length).policy
    return lambda c: float(np.sum(log_likelihood(mdp, uniform, emissions_at(c))))


class CalibrationResult(NamedTuple):
    """Calibrated gains and the reward fit at them.

    Attributes:
        gains: ``(3,)`` loudness per ``Motion`` (move, turn, stop).
        sigma: the noise std.
        fit: ``robust_irl``'s result at ``gains`` and ``sigma``.
        updated: ``(3,)`` bool, the kinds re-estimated in the last gain step.
        mass: ``(3,)`` their posterior mass (epochs with sound) in that step.
        objective: ``J`` after each step, reward and gain steps alternating ``(2 R + 1,)``.
        gains_trace: ``(R + 1, 3)`` the gains before each reward step.
        sigma_trace: ``(R + 1,)``.
        rounds: gain steps taken (R).
        converged: the last gain step moved nothing by more than ``tol``.
        start_scale: the factor of the given gains this run started from.
        screen: ``(F,)`` ``log P(o)`` of each factor screened under the uniform policy.
        screen_factors: ``(F,)`` those factors.
        scale_on_edge: the best screened factor lay on the search's edge (the truth may
            lie beyond it).
        room: the room's sound model (``sensors.sound_room.RoomSound``) when the room was
            calibrated (``irl.calibrate_room``), else None.
        fit_iterations: ``(R + 1,)`` the iterations of each reward step (``fit`` is the
            last: warm-started at the reward before it, it often takes 0 or 1).
    """

    gains: np.ndarray
    sigma: float
    fit: FitResult
    updated: np.ndarray
    mass: np.ndarray
    objective: np.ndarray
    gains_trace: np.ndarray
    sigma_trace: np.ndarray
    rounds: int
    converged: bool
    start_scale: float = 1.0
    screen: np.ndarray | None = None
    screen_factors: np.ndarray | None = None
    scale_on_edge: bool = False
    room: object = None
    fit_iterations: tuple[int, ...] = ()


def calibrate_gains(mdp: TabularMDP, model: SoundEmissionModel, gains: np.ndarray,
                    sigma: float, fit_options: FitOptions,
                    options: CalibrationOptions | None = None,
                    callback: Callable[[int, np.ndarray, float], None] | None = None,
                    ) -> CalibrationResult:
    """Maximise ``J`` over the reward, the start distribution, the gains and sigma: the
    configured ``gains (3,)`` screened by scale, then the alternation of the reward step
    and the gain step from the best ``options.starts`` scales, at ``sigma`` (module
    docstring). ``callback(round, gains, sigma)`` is called after each gain step (in the
    worker processes when ``options.jobs > 1``)."""
    options = options or CalibrationOptions()
    if fit_options.estep != "exact":
        raise ValueError("calibrating the gains needs the exact E-step (estep='exact')")
    gains = np.asarray(gains, dtype=np.float64)
    search = screen_search(mdp, model, gains, sigma, options.scales, options.starts)

    starts = sorted(search.starts)
    inner = one_thread_each(fit_options, options.jobs, len(starts))

    def run(c: float) -> CalibrationResult:
        return alternate(mdp, model, c * gains, sigma, inner, options, callback)

    runs = [r._replace(start_scale=c, screen=search.scores, screen_factors=search.factors,
                       scale_on_edge=search.on_edge)
            for c, r in zip(starts, ordered_map(run, starts, options.jobs))]
    return max(runs, key=lambda r: r.objective[-1])


def one_thread_each(fit_options: FitOptions, jobs: int, starts: int) -> FitOptions:
    """The fits' options when ``starts`` alternations run in ``jobs`` processes: one E-step
    thread each then (the processes have the cores), else as given."""
    return replace(fit_options, threads=1) if min(jobs, starts) > 1 else fit_options


def screen_search(mdp: TabularMDP, model: SoundEmissionModel, gains: np.ndarray,
                  sigma: float, scales=None, basins: int = 2) -> ScaleSearch:
    """The gains' scale screened under the uniform policy: over ``scales`` when given
    (never on an edge; its ``basins`` best are the starts), else by ``search_scale``."""
    score = uniform_policy_score(mdp, model.stats.count.shape[0] // model.windows,
                                 lambda c: model.log_emissions(c * gains, sigma))
    if scales is None:
        return search_scale(score, basins=basins)
    values = np.array([score(c) for c in scales])
    best = np.argsort(-values, kind="stable")[:basins]
    return ScaleSearch(np.asarray(scales, dtype=float), values,
                       tuple(float(scales[b]) for b in best), False)


def alternate(mdp: TabularMDP, model: SoundEmissionModel, gains: np.ndarray, sigma: float,
              fit_options: FitOptions, options: CalibrationOptions,
              callback: Callable[[int, np.ndarray, float], None] | None = None,
              ) -> CalibrationResult:
    """The alternation of the reward step and the gain step from ``gains (3,)`` and
    ``sigma``, until a gain step moves nothing by more than ``options.tol`` (relative) or
    ``options.max_rounds`` gain steps; it ends with a reward step at the last gains."""
    gains = np.asarray(gains, dtype=np.float64).copy()
    trace_g, trace_s, objective = [gains.copy()], [float(sigma)], []
    theta, step, converged, rounds, iterations = None, None, False, 0, []
    options_now = fit_options
    while True:
        log_e = model.log_emissions(gains, sigma)
        fit = robust_irl(mdp, log_e, options_now, theta0=theta)
        theta, options_now = fit.theta, replace(fit_options, restarts=0)
        iterations.append(int(fit.iterations))
        objective.append(float(fit.objective[-1]))
        if converged or rounds == options.max_rounds:
            break
        step = _gain_step(mdp, model, fit, log_e, gains, options.min_mass)
        rounds += 1
        change = np.abs(np.append(step.gains - gains, step.sigma - sigma))
        converged = bool(np.all(change <= options.tol * np.abs(np.append(gains, sigma))))
        gains, sigma = step.gains, step.sigma
        objective.append(fit_objective(mdp, model.log_emissions(gains, sigma), fit,
                                    fit_options.l2))
        trace_g.append(gains.copy())
        trace_s.append(sigma)
        if callback is not None:
            callback(rounds, gains.copy(), sigma)
    updated = step.updated if step is not None else np.zeros(3, dtype=bool)
    mass = step.mass if step is not None else np.zeros(3)
    return CalibrationResult(gains, float(sigma), fit, updated, mass, np.array(objective),
                             np.array(trace_g), np.array(trace_s), rounds, converged,
                             fit_iterations=tuple(iterations))


# the pairwise posteriors (and smooth's marginals) of one block of windows at a time
PAIR_BLOCK_BYTES = 2**28


def fit_motion_posterior(mdp: TabularMDP, motion_posterior: Callable, fit: FitResult,
                         log_e: MotionLogEmissions) -> np.ndarray:
    """The motion posterior ``(W * L, M)`` at the reward step's ``(theta, p0)``
    (``fit.policy``: theta's soft policy): ``motion_posterior(xi)`` of the pairwise
    posteriors ``(W, L, nnz)``, made and summed per motion a block of windows at a time
    (at most ``PAIR_BLOCK_BYTES`` of them), so they never exist for all windows at once;
    windows are independent and each motion's sum runs over its entries in order, so the
    result is the same to the last bit for any block size."""
    w_count, length, nnz = log_e.shape
    sa = mdp.num_states * mdp.num_actions
    per = max(1, PAIR_BLOCK_BYTES // (8 * length * (nnz + sa)))
    return np.concatenate([
        motion_posterior(pair_marginals(mdp, fit.policy, log_e[w:w + per], fit.initial)[0])
        for w in range(0, w_count, per)])


def _gain_step(mdp: TabularMDP, model: SoundEmissionModel, fit: FitResult, log_e: np.ndarray,
               gains: np.ndarray, min_mass: float):
    """The gain step on the motion posterior at the reward step's fit
    (``fit_motion_posterior``)."""
    posterior = fit_motion_posterior(mdp, model.motion_posterior, fit, log_e)
    return gain_step(model.stats, model.kind, posterior, gains, min_mass)


def fit_objective(mdp: TabularMDP, log_e: np.ndarray, fit: FitResult, l2: float) -> float:
    """``J`` at the fit's ``(theta, p0)`` for the emissions ``log_e (W, L, nnz)``."""
    ll = float(np.sum(log_likelihood(mdp, fit.policy, log_e, fit.initial)))
    return ll - log_e.shape[0] * 0.5 * l2 * float(fit.theta @ fit.theta)
