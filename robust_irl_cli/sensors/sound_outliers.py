"""Epochs that no motion explains: the room model's outlier component.

The room model (``sensors.sound_room``) bounds an epoch's evidence by its model error
``tau`` (offset) and ``kappa`` (trend), both Gaussian. Real epochs break it in ways no
Gaussian of one scale covers: a robot that starts from rest after a turn ramps its motor up
in the first second (a knee, not a trend), a door, a voice. Under a Gaussian such an epoch
vetoes its true motion by tens of nats (on the room-acoustics renderings of
``benchmarks/roomsim``, the room alone fitted at the true motions puts the true motion
more than 12 nats below the best in 1.9-10% of epochs: ``benchmarks/roomsim/diagnose.py``),
and one veto breaks the chain of positions between two sightings. The joint fit then bends
the room to explain those epochs (loud stops, a distance exponent at its bound).

So each epoch's readings are a mixture: with probability ``1 - eps`` the room model at the
epoch's motion, with probability ``eps`` a background model that knows no motion::

    p(y_i | u) = (1 - eps) p_room(y_i | u) + eps p_bg(y_i),

    p_bg:  z_ij = m_i + beta_i c_ij + e_ij,  m_i ~ N(level, spread^2),
           beta_i ~ N(0, slope^2),  e_ij ~ N(0, s_bg^2)

(``z = log y`` under the power law, ``y`` under the additive one; ``c``: the samples' times
less their mean). ``p_bg`` is ``sound_room.epoch_log_density`` at the residuals ``z - level``
with ``(s_bg, spread, slope)``, a proper density of the readings in the room model's units,
so ``eps`` is a probability. Its four parameters are the log's own, estimated once by
moments (``background_model``); ``eps`` is learned with the room by EM (the responsibility
of the background for each epoch and motion, ``outlier_responsibility``). An epoch's
evidence against any motion is then at most about ``log((1 - eps) / eps) + log p_room(y_i |
u*) - log p_bg(y_i)`` nats, whatever its shape.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .sound_room import EpochSums, SoundSamples, centred_times, epoch_log_density, law_values

# where a learned share starts (EM cannot move a share that starts at 0)
OUTLIER_START = 0.05


class Background(NamedTuple):
    """The motion-free model of an epoch's readings (module docstring), in the law's units.

    Attributes:
        level: the mean of the epochs' mean readings.
        spread: the sd of an epoch's mean around ``level`` (the scatter's share removed).
        slope: the sd of an epoch's trend (per unit of the samples' time).
        noise: ``s_bg``, the scatter around each epoch's own line.
    """

    level: float
    spread: float
    slope: float
    noise: float


def _readings(samples: SoundSamples) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(z, c, scc)``: the readings in the law's units ``(L, N)`` (0 where not valid), the
    samples' times less their epoch's mean ``(L, N)``, and ``sum c^2`` ``(L,)``."""
    c = centred_times(samples.tau, samples.valid, samples.count)
    return law_values(samples.y, samples.valid, samples.law), c, (c * c).sum(axis=1)


def background_model(samples: SoundSamples) -> Background | None:
    """``Background`` by moments over the epochs with at least three readings: each
    epoch's least-squares line, the pooled scatter around the lines, and the spreads of the
    lines' levels and slopes less the scatter's share. None without three such epochs."""
    z, c, scc = _readings(samples)
    n = samples.count.astype(np.float64)
    use = (n >= 3) & (scc > 0)
    if use.sum() < 3:
        return None
    zbar = z[use].sum(axis=1) / n[use]
    slope = (c[use] * z[use]).sum(axis=1) / scc[use]
    resid = np.where(samples.valid[use], z[use] - zbar[:, None] - slope[:, None] * c[use], 0.0)
    s2 = float((resid * resid).sum() / (n[use] - 2).sum())
    s2 = max(s2, 1e-12)
    spread2 = float(zbar.var() - s2 * np.mean(1.0 / n[use]))
    slope2 = float(slope.var() - s2 * np.mean(1.0 / scc[use]))
    floor = 1e-6 * s2
    return Background(float(zbar.mean()), math.sqrt(max(spread2, floor)),
                      math.sqrt(max(slope2, floor)), math.sqrt(s2))


def background_log_density(samples: SoundSamples, bg: Background) -> np.ndarray:
    """``log p_bg(y_i)`` ``(L,)`` of each epoch's valid readings, the power law's Jacobian
    included (as ``sound_room``'s densities); 0 for an epoch without readings."""
    z, c, scc = _readings(samples)
    r = np.where(samples.valid, z - bg.level, 0.0)
    sums = EpochSums(samples.count, r.sum(axis=1), (r * r).sum(axis=1), (c * r).sum(axis=1),
                     scc)
    return epoch_log_density(sums, bg.noise, bg.spread, bg.slope) + samples.log_jacobian


def with_outliers(room_ll: np.ndarray, background_ll: np.ndarray, eps: float) -> np.ndarray:
    """``log((1 - eps) exp(room_ll) + eps exp(background_ll))``, broadcasting
    ``background_ll`` over the trailing motions of ``room_ll`` (``(L, M)`` with ``(L, 1)``,
    or ``(P,)`` with ``(P,)``); ``-inf`` stays where the motion is infeasible (the motion
    cannot have happened, whatever the sound), and ``room_ll`` as it is when ``eps = 0``."""
    if eps <= 0.0:
        return room_ll
    mixed = np.logaddexp(math.log1p(-eps) + room_ll, math.log(eps) + background_ll)
    return np.where(np.isneginf(room_ll), -np.inf, mixed)


def outlier_responsibility(room_ll: np.ndarray, background_ll: np.ndarray,
                           eps: float) -> np.ndarray:
    """``P(background | y_i, u)``, the EM responsibility of the background for each pair
    (shapes as ``with_outliers``); 0 where the motion is infeasible or ``eps = 0``."""
    if eps <= 0.0:
        return np.zeros(np.broadcast_shapes(np.shape(room_ll), np.shape(background_ll)))
    mixed = with_outliers(room_ll, background_ll, eps)
    with np.errstate(invalid="ignore"):
        gamma = np.exp(math.log(eps) + background_ll - mixed)
    return np.where(np.isfinite(mixed), np.clip(gamma, 0.0, 1.0), 0.0)
