"""Robust-IRL with the room's sound model learned alongside the reward (docs/design.md,
"Loudness is power"; the sound model is ``sensors.sound_room``).

The objective is the fit's, with the room's parameters ``phi`` (gains, floor, reverberant
share, distance exponent, walls' transmission, the two noise levels) in the emissions::

    J(theta, p0, phi) = sum_w log P(o^w | theta, p0, phi) - W l2/2 |theta|^2.

As in ``irl.calibrate``, two steps alternate, neither lowering J: the reward step
(``robust_irl`` at the current emissions, warm-started) and the sound step, a generalised
EM step in ``phi`` at the reward step's pairwise posterior (``sensors.sound_room_fit``). The
sound step maximises the expected complete-data log-likelihood over the pairs that carry
posterior mass; a step that would lower J (through the few pairs left out) is refused,
and the alternation ends there. The gains' scale is searched first over decades
(``irl.scale_search``) at the room's other starting values.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from ..core.mdp import TabularMDP
from ..core.parallel import ordered_map
from ..inference.motion_form import MotionLogEmissions
from ..sensors.sound_outliers import with_outliers
from ..sensors.sound_room import (
    RoomPaths,
    RoomSound,
    SoundSamples,
    block_geometry,
    dense_blocks,
    room_log_likelihood,
)
from ..sensors.sound_room_fit import FREE, SHAPE_STARTS, room_m_step
from .calibrate import (
    CalibrationResult,
    fit_motion_posterior,
    fit_objective,
    motion_sums,
    one_thread_each,
    uniform_policy_score,
)
from .fit import robust_irl
from .options import FitOptions
from .scale_search import ScaleSearch, search_scale


@dataclass(frozen=True)
class RoomCalibrationOptions:
    """Options of ``calibrate_room``.

    Attributes:
        max_rounds: sound steps at most.
        tol: stop when no parameter moves by more than this (relative; the exponent and
            the walls' transmission absolute).
        min_mass: epochs of posterior mass a kind needs for its gain to be learned.
        free: the parameters learned (``sound_room_fit.FREE``'s names).
        starts: basins of the scale search the alternation runs from.
        jobs: the alternations from the starts run in this many forked worker processes
            (``core.parallel.ordered_map``; the same result for any number).
    """

    max_rounds: int = 50
    tol: float = 1e-4
    min_mass: float = 2.0
    free: tuple[str, ...] = FREE
    starts: int = 2
    jobs: int = 1

    def __post_init__(self) -> None:
        if self.max_rounds < 1 or not self.tol > 0 or not self.min_mass >= 0:
            raise ValueError("max_rounds must be >= 1, tol > 0, min_mass >= 0")
        unknown = set(self.free) - set(FREE)
        if unknown or self.starts < 1 or self.jobs < 1:
            raise ValueError(f"free: unknown {sorted(unknown)}; starts and jobs must be >= 1")


class RoomEmissionModel(NamedTuple):
    """What the emissions are made of, per epoch row (windows laid end to end, ``W * L``
    rows) and distinct motion.

    Attributes:
        samples: ``SoundSamples`` ``(W * L, N)``.
        paths: ``RoomPaths`` of the M motions.
        other: ``(W * L, M)`` the other sensors' log-emissions (zeros for sound alone).
        index: ``(nnz,)`` the motion of each support entry.
        windows: W.
        geometries: the dense evaluation's blocks gathered once (``with_geometry``), or
            None (gathered at each evaluation).
        background: ``(W * L,)`` each epoch's ``log p_bg`` (``sensors.sound_outliers``),
            mixed in at the room's ``outlier`` share; None: no background (``outlier``
            must then be 0).
    """

    samples: SoundSamples
    paths: RoomPaths
    other: np.ndarray
    index: np.ndarray
    windows: int
    geometries: tuple | None = None
    background: np.ndarray | None = None

    def sound_log_likelihood(self, room: RoomSound) -> np.ndarray:
        """``(W * L, M)`` ``log p(y_i | u)`` of the sound alone under ``room``, the
        background mixed in."""
        ll = room_log_likelihood(self.samples, self.paths, room, self.geometries)
        if room.outlier > 0:
            if self.background is None:
                raise ValueError("a room with an outlier share needs the background density")
            ll = with_outliers(ll, self.background[:, None], room.outlier)
        return ll

    def log_emissions(self, room: RoomSound) -> MotionLogEmissions:
        """``(W, L, nnz)`` log-emissions under ``room``, per motion."""
        per_motion = self.sound_log_likelihood(room) + self.other
        return MotionLogEmissions(per_motion.reshape(self.windows, -1, len(self.paths.kind)),
                                  self.index)

    def motion_posterior(self, xi: np.ndarray) -> np.ndarray:
        """Pairwise posteriors ``(W', L, nnz)`` summed per motion: ``(W' * L, M)``."""
        return motion_sums(self.index, len(self.paths.kind), xi)


# the dense blocks' gathered geometry is kept when it takes at most this much memory
GEOMETRY_BYTES = 2**29


def with_geometry(model: RoomEmissionModel, budget: int = GEOMETRY_BYTES) -> RoomEmissionModel:
    """``model`` with its dense blocks' ``PairGeometry`` gathered once, when they fit in
    ``budget`` bytes (four float64 arrays and a bool per pair-sample); the same numbers
    either way, computed once instead of at every evaluation."""
    l_count, n_max = model.samples.y.shape
    if l_count * len(model.paths.kind) * n_max * 33 > budget:
        return model
    blocks = dense_blocks(model.samples, model.paths)
    return model._replace(geometries=tuple(block_geometry(model.samples, model.paths, lo, hi)
                                           for lo, hi in blocks))


def calibrate_room(mdp: TabularMDP, model: RoomEmissionModel, room: RoomSound,
                   fit_options: FitOptions, options: RoomCalibrationOptions | None = None,
                   callback: Callable[[int, RoomSound], None] | None = None,
                   ) -> CalibrationResult:
    """Maximise ``J`` over the reward, the start distribution and the room: the gains'
    scale searched (``scale_search``), then the alternation from the best of each basin;
    the best final J wins (the alternations in ``options.jobs`` processes; ``callback`` is
    called in them then). ``CalibrationResult.room`` holds the room."""
    options = options or RoomCalibrationOptions()
    if fit_options.estep != "exact":
        raise ValueError("calibrating the sound needs the exact E-step (estep='exact')")
    model = with_geometry(model)
    search = room_scale_search(mdp, model, room, options.starts)

    starts = sorted(search.starts)
    inner = one_thread_each(fit_options, options.jobs, len(starts))

    def run(c: float) -> CalibrationResult:
        return alternate_room(mdp, model, room.scaled(c), inner, options, callback)

    runs = [r._replace(start_scale=c, screen=search.scores, screen_factors=search.factors,
                       scale_on_edge=search.on_edge)
            for c, r in zip(starts, ordered_map(run, starts, options.jobs))]
    return max(runs, key=lambda r: r.objective[-1])


def room_scale_search(mdp: TabularMDP, model: RoomEmissionModel, room: RoomSound,
                      basins: int) -> ScaleSearch:
    """``search_scale`` of ``sum_w log P(o^w)`` at the room with its gains times ``c``,
    under the uniform policy."""
    score = uniform_policy_score(mdp, model.samples.count.shape[0] // model.windows,
                                 lambda c: model.log_emissions(room.scaled(c)))
    return search_scale(score, basins=basins)


def _moved(old: RoomSound, new: RoomSound, tol: float) -> bool:
    """Whether any parameter moved by more than ``tol`` (relative; exponent and wall
    absolute)."""
    rel = np.array([*old.gains, old.floor, old.reverb, old.noise, old.epoch_noise,
                    old.trend_noise])
    now = np.array([*new.gains, new.floor, new.reverb, new.noise, new.epoch_noise,
                    new.trend_noise])
    if np.any(np.abs(now - rel) > tol * np.maximum(np.abs(rel), 1e-300)):
        return True
    return any(abs(getattr(new, k) - getattr(old, k)) > tol
               for k in ("exponent", "wall", "reverb_wall", "outlier"))


def alternate_room(mdp: TabularMDP, model: RoomEmissionModel, room: RoomSound,
                   fit_options: FitOptions, options: RoomCalibrationOptions,
                   callback: Callable[[int, RoomSound], None] | None = None,
                   ) -> CalibrationResult:
    """The alternation of the reward step and the sound step from ``room``, until a sound
    step moves nothing by more than ``options.tol``, would lower J, or
    ``options.max_rounds`` were taken; it ends with a reward step at the last room."""
    trace, objective = [room], []
    theta, converged, rounds, step, iterations = None, False, 0, None, []
    options_now = fit_options
    while True:
        log_e = model.log_emissions(room)
        fit = robust_irl(mdp, log_e, options_now, theta0=theta)
        theta, options_now = fit.theta, replace(fit_options, restarts=0)
        iterations.append(int(fit.iterations))
        objective.append(float(fit.objective[-1]))
        if converged or rounds == options.max_rounds:
            break
        posterior = fit_motion_posterior(mdp, model.motion_posterior, fit, log_e)
        step = room_m_step(model.samples, model.paths, room, posterior, options.free,
                           options.min_mass, SHAPE_STARTS if rounds == 0 else (),
                           background=model.background)
        rounds += 1
        after = fit_objective(mdp, model.log_emissions(step.room), fit, fit_options.l2)
        if not after >= objective[-1] - 1e-9 * max(1.0, abs(objective[-1])):
            converged = True  # the step would lower J: keep the room, end with a fit
            objective.append(objective[-1])
            trace.append(room)
            continue
        converged = not _moved(room, step.room, options.tol)
        room = step.room
        objective.append(after)
        trace.append(room)
        if callback is not None:
            callback(rounds, room)
    updated = step.updated if step is not None else np.zeros(3, dtype=bool)
    mass = step.mass if step is not None else np.zeros(3)
    return CalibrationResult(np.array(room.gains), float(room.noise), fit, updated, mass,
                             np.array(objective), np.array([r.gains for r in trace]),
                             np.array([r.noise for r in trace]), rounds, converged,
                             room=room, fit_iterations=tuple(iterations))


def room_start(samples: SoundSamples, gains: np.ndarray, exponent: float | None,
               wall: float | None, outlier: float = 0.0) -> RoomSound:
    """The room the calibration starts from (under the samples' noise law): the configured
    ``gains``, ``sound_room_fit.floor_start``'s floor, a reverberant share of 1% of the gain
    (``rho = 0.01``: a direct path at 10 m), the exponent and the walls' transmission given
    or 2 and 0.5, the within-epoch scatter from successive differences and the epoch's
    model error and its trend as large (all in the law's units), the ``outlier`` share
    given (EM cannot move a share that starts at 0: a learned one starts at 5%)."""
    from ..sensors.sound_room_fit import floor_start, noise_start

    s = noise_start(samples, samples.law)
    return RoomSound(tuple(float(g) for g in gains), floor=floor_start(samples),
                     reverb=0.01, exponent=2.0 if exponent is None else float(exponent),
                     wall=0.5 if wall is None else float(wall), noise=s, epoch_noise=s,
                     trend_noise=s, outlier=float(outlier), law=samples.law)
