"""Sound in a real room: loudness is power (docs/design.md, "Loudness is power").

A sample ``y_ij`` of epoch ``i`` (a chunk's mean square, or a sound-level node's intensity)
under the motion ``u`` of kind ``m`` (move, turn, stop) has the mean power::

    mu_ij(u) = g_m (w^n_ij(u) / d_ij(u)^alpha + rho v^n_ij(u)) + n0,
    d_ij(u)^2 = a_u tau_ij^2 + b_u tau_ij + c_u            (sound.motion_curve)

with ``g_m`` the kind's gain, ``alpha`` the distance exponent (2 in free field),
``n_ij(u)`` the walls of the map that the straight line to the listener crosses, ``w`` the
direct path's transmission per wall, ``rho`` the diffuse reverberant share (proportional
to the source's power, nearly uniform in the listener's room), ``v`` its transmission per
wall (a hallway behind a wall is another room: its reverberant field reaches the listener
weakened) and ``n0 >= 0`` the ambient floor. On a room-acoustics rendering of the hallway
ring (``benchmarks/roomsim``, hallway-s1; a scratch fit during development, not a benchmark
of the project), fitting the chunks' log power at their true positions, the
reverberant share behind the central block was the term that mattered: with ``v`` free the
fit found ``alpha = 1.94``, ``v = 0.001``, ``w = 1`` (rms 0.56 in log units), against
``alpha = 1.19`` with one uniform ``rho`` (rms 0.77). Two noise laws:

- ``power`` (a mean square: its spread grows with its level): ``log y_ij = log mu_ij(u) +
  delta_i + e_ij``, in log units;
- ``additive`` (the simulator's Float32 intensity, which may be negative):
  ``y_ij = mu_ij(u) + delta_i + e_ij``, in intensity units;

(the additive law's residual ``delta_i + beta_i c_ij + e_ij`` likewise), with
``e_ij ~ N(0, s^2)`` the scatter inside an epoch, ``delta_i ~ N(0, tau^2)`` the model's error
shared by an epoch's samples (a hallway that does not fall as ``1/d^2``, an occluder the map
lacks) and ``beta_i ~ N(0, kappa^2)`` a trend across the epoch (``c_ij = tau_ij - mean_j
tau_ij``): a robot that speeds up, slows down or turns through the epoch is louder at one
end, which a curve of constant power reads as a motion towards or away from the listener.
Integrating both out, an epoch's residuals ``r (n,)`` are ``N(0, s^2 I + tau^2 1 1^T +
kappa^2 c c^T)``; as ``1 . c = 0`` the three parts are orthogonal and the log-density is::

    -1/2 [n log 2 pi + (n - 2) log s^2 + log T + log K + A / s^2 + B / T + C / K]
    T = s^2 + n tau^2,  K = s^2 + kappa^2 S_cc,  S_cc = sum c^2,
    B = (sum r)^2 / n,  C = (sum c r)^2 / S_cc,  A = sum r^2 - B - C

(``n - 1`` and no ``K`` term when ``S_cc = 0``). However many samples an epoch has, its
evidence about the motion is bounded by ``tau`` and ``kappa``, not ``s / sqrt(n)``. On a
room-acoustics log of a robot that accelerates (benchmarks/roomsim hallway-s1, the room fitted
at the true motions and the true reward's policy; a scratch measurement during development,
not a benchmark of the project), the within-epoch shape
under iid noise alone made sound worse than no sound (the most probable cell right in 61%
of epochs fused against 58% by range alone, 29% by sound alone); discounting the shape
gave 75% fused and 50% by sound alone. The power law's density of ``y`` adds the
Jacobian ``-sum_j log y_j`` (the same for every motion). Non-positive samples cannot be a
power: under the power law they are left out (``SoundSamples.valid``), and said by ingest.
With ``rho = n0 = tau = kappa = 0``, ``alpha = 2``, no walls and the additive law this is
the ideal model of ``sensors.sound_gains``.

Known limits. The gain is one per kind of motion; a motor's loudness grows with the robot's
speed (the room renderer makes it ``(v / v_cruise)^2``), so a robot that accelerates through
an epoch is louder than its kind at one end: the trend term absorbs a ramp, not the level
of a slow epoch. The walls are counted on the straight line; sound that goes round a block
through the hallway is the reverberant term's, weakened by ``v`` per wall. On the office
renderings (README, "Sensors in a real room") the learned reward still penalises turning
too much, and not for want of search: on one of them the calibration's maximum (exponent
at its bound 1, about 40% of the true moves read as stops, which a large trend lets mimic
a move's ramp) was more likely, by about 130 nats, than where the alternation ends when
started from the room fitted at the true motions (exponent 2.0, the true kinds). The outlier
component (``sensors.sound_outliers``, learned by default) leaves the epochs no motion
explains to a motion-free background, and there the office loops are learned; the position
posterior between sightings is then less often right (README, "Sensors in a real room").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Literal, NamedTuple

import numpy as np

LOG_2PI = math.log(2.0 * math.pi)
LAWS = ("power", "additive")
# (pairs x samples) float64 entries per block of the dense evaluation
BLOCK_ENTRIES = 2**23


@dataclass(frozen=True)
class RoomSound:
    """The per-log sound model (module docstring).

    Attributes:
        gains: ``(3,)`` ``g_m`` per ``Motion`` (move, turn, stop), > 0.
        floor: ``n0 >= 0``, the ambient power.
        reverb: ``rho >= 0``, the diffuse share.
        exponent: ``alpha`` in [1, 3].
        wall: the direct path's transmission per wall crossed, in (0, 1].
        reverb_wall: the reverberant share's transmission per wall crossed, in (0, 1].
        noise: ``s > 0``, the within-epoch scatter (log units under ``power``).
        epoch_noise: ``tau >= 0``, the model's error per epoch (same units).
        trend_noise: ``kappa >= 0``, the spread of a trend across the epoch (same units per
            epoch length).
        outlier: ``eps`` in [0, 1), the share of epochs that no motion explains
            (``sensors.sound_outliers``; the caller mixes the background in).
        law: ``"power"`` or ``"additive"``.
    """

    gains: tuple[float, float, float]
    floor: float = 0.0
    reverb: float = 0.0
    exponent: float = 2.0
    wall: float = 1.0
    reverb_wall: float = 1.0
    noise: float = 1.0
    epoch_noise: float = 0.0
    trend_noise: float = 0.0
    outlier: float = 0.0
    law: Literal["power", "additive"] = "power"

    def __post_init__(self) -> None:
        g = tuple(float(x) for x in self.gains)
        object.__setattr__(self, "gains", g)
        checks = {
            "gains": len(g) == 3 and all(math.isfinite(x) and x > 0 for x in g),
            "floor": math.isfinite(self.floor) and self.floor >= 0,
            "reverb": math.isfinite(self.reverb) and self.reverb >= 0,
            "exponent": 1.0 <= self.exponent <= 3.0,
            "wall": 0.0 < self.wall <= 1.0,
            "reverb_wall": 0.0 < self.reverb_wall <= 1.0,
            "noise": math.isfinite(self.noise) and self.noise > 0,
            "epoch_noise": math.isfinite(self.epoch_noise) and self.epoch_noise >= 0,
            "trend_noise": math.isfinite(self.trend_noise) and self.trend_noise >= 0,
            "outlier": 0.0 <= self.outlier < 1.0,
            "law": self.law in LAWS,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"RoomSound: invalid {', '.join(bad)}: {self}")

    def as_dict(self) -> dict:
        """The parameters by name (``gains`` as a list), for ``result.json``."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["gains"] = list(self.gains)
        return out

    def scaled(self, factor: float) -> RoomSound:
        """The same room with every gain times ``factor`` (the screen's move)."""
        return replace(self, gains=tuple(factor * g for g in self.gains))


class SoundSamples(NamedTuple):
    """L epochs' samples, padded to the longest.

    Attributes:
        tau: ``(L, N)`` normalised times in [0, 1) (0 where padded).
        y: ``(L, N)`` values (0 where padded).
        valid: ``(L, N)`` bool, the samples that enter the likelihood.
        count: ``(L,)`` valid samples per epoch (0: the epoch carries no sound).
        log_jacobian: ``(L,)`` ``-sum_j log y_ij`` over the valid samples (power law), else 0.
        law: the noise law the samples are read under.
    """

    tau: np.ndarray
    y: np.ndarray
    valid: np.ndarray
    count: np.ndarray
    log_jacobian: np.ndarray
    law: str = "power"


def pad_samples(taus: Sequence[np.ndarray], values: Sequence[np.ndarray], law: str,
                flags: Sequence[np.ndarray] | None = None) -> SoundSamples:
    """``SoundSamples`` of per-epoch ``taus`` and ``values`` (lists of ``(n_i,)``).
    Non-finite samples, samples flagged (``flags[i]`` True: clipped, silent) and, under the
    power law, non-positive ones are not valid."""
    n_max = max((len(t) for t in taus), default=0)
    l_count = len(taus)
    tau, y = np.zeros((l_count, n_max)), np.zeros((l_count, n_max))
    valid = np.zeros((l_count, n_max), dtype=bool)
    for i, (t, v) in enumerate(zip(taus, values)):
        t, v = np.asarray(t, dtype=np.float64), np.asarray(v, dtype=np.float64)
        ok = np.isfinite(t) & np.isfinite(v)
        if law == "power":
            ok &= v > 0
        if flags is not None and len(flags[i]):
            ok &= ~np.asarray(flags[i], dtype=bool)
        tau[i, :len(t)] = np.where(ok, t, 0.0)
        y[i, :len(v)] = np.where(ok, v, 1.0 if law == "power" else 0.0)
        valid[i, :len(t)] = ok
    count = valid.sum(axis=1)
    jac = -np.where(valid, np.log(np.where(valid, y, 1.0)), 0.0).sum(axis=1) \
        if law == "power" else np.zeros(l_count)
    return SoundSamples(tau, y, valid, count, jac, law)


def law_values(y: np.ndarray, valid: np.ndarray, law: str) -> np.ndarray:
    """The readings ``y (..., N)`` as ``law`` reads them: ``log y`` (power) or ``y``
    (additive); 0 where not ``valid``."""
    if law == "power":
        return np.where(valid, np.log(np.where(valid, y, 1.0)), 0.0)
    return np.where(valid, y, 0.0)


def centred_times(tau: np.ndarray, valid: np.ndarray, count: np.ndarray) -> np.ndarray:
    """``c (..., N)``: the valid samples' times ``tau`` less their epoch's mean (``count``
    ``(...,)`` valid samples per epoch), 0 elsewhere."""
    mean_tau = np.where(valid, tau, 0.0).sum(axis=-1) / np.maximum(count, 1)
    return np.where(valid, tau - mean_tau[..., None], 0.0)


class RoomPaths(NamedTuple):
    """Each motion's path as the sound sees it.

    Attributes:
        curves: ``(M, 3)`` ``(a, b, c)`` of ``d^2(tau)`` from the listener.
        kind: ``(M,)`` each motion's ``Motion`` value.
        walls: ``(M, K)`` walls between the listener and the path's point at
            ``tau = (k + 0.5) / K``; a sample uses its nearest point.
    """

    curves: np.ndarray
    kind: np.ndarray
    walls: np.ndarray


def walls_crossed(opaque: np.ndarray, cell_at, points: np.ndarray, listener: np.ndarray,
                  cell_size: float) -> np.ndarray:
    """Walls ``(...)`` int between ``points (..., 2)`` and ``listener (2,)``: the runs of
    opaque cells that the straight segment crosses, sampled at 4 points per cell of length.

    ``opaque``: ``(rows, cols)`` bool; ``cell_at(xy (..., 2)) -> (row, col)`` the map's
    cell lookup (``Domain.cell_at``). The end cells are not tested.
    """
    points = np.asarray(points, dtype=np.float64)
    length = np.linalg.norm(points - listener, axis=-1)
    steps = max(2, int(np.ceil(4 * float(length.max(initial=0.0)) / cell_size)) + 1)
    t = np.linspace(0.0, 1.0, steps)[1:-1]
    ray = points[..., None, :] + t[:, None] * (listener - points[..., None, :])
    row, col = cell_at(ray)
    hit = opaque[row, col]
    start_row, start_col = cell_at(points)
    end_row, end_col = cell_at(listener[None])
    own = (((row == start_row[..., None]) & (col == start_col[..., None]))
           | ((row == end_row[0]) & (col == end_col[0])))
    hit = hit & ~own
    entering = hit[..., 1:] & ~hit[..., :-1]
    return (entering.sum(axis=-1) + hit[..., 0]).astype(np.int64)


def room_paths(curves: np.ndarray, kind: np.ndarray, walls: np.ndarray | None = None,
               points: int = 8) -> RoomPaths:
    """``RoomPaths`` of ``curves (M, 3)`` and ``kind (M,)``; ``walls (M, K)`` (None: no
    walls anywhere, ``K = points``)."""
    curves = np.atleast_2d(np.asarray(curves, dtype=np.float64))
    if walls is None:
        walls = np.zeros((len(curves), points), dtype=np.int64)
    return RoomPaths(curves, np.asarray(kind, dtype=np.int64), np.asarray(walls, np.int64))


class EpochSums(NamedTuple):
    """An epoch's residual sums (any matching shapes).

    Attributes:
        n: valid samples.
        s1: ``sum r``.
        s2: ``sum r^2``.
        scr: ``sum c r`` (``c``: the samples' times less their mean).
        scc: ``sum c^2``.
    """

    n: np.ndarray
    s1: np.ndarray
    s2: np.ndarray
    scr: np.ndarray
    scc: np.ndarray


def epoch_parts(sums: EpochSums, noise: float, epoch_noise: float, trend_noise: float):
    """``(A, B, C, T, K, m)`` of the module docstring's density (``m``: the dimensions of
    variance ``s^2``)."""
    n = np.asarray(sums.n, dtype=np.float64)
    has_trend = sums.scc > 0
    scc = np.where(has_trend, sums.scc, 1.0)
    b = sums.s1 * sums.s1 / np.maximum(n, 1.0)
    c = np.where(has_trend, sums.scr * sums.scr / scc, 0.0)
    a = sums.s2 - b - c
    t = noise * noise + n * epoch_noise * epoch_noise
    k = noise * noise + trend_noise * trend_noise * np.where(has_trend, sums.scc, 0.0)
    m = n - 1 - has_trend
    return a, b, c, t, k, m


def epoch_log_density(sums: EpochSums, noise: float, epoch_noise: float,
                      trend_noise: float = 0.0) -> np.ndarray:
    """``log N(r; 0, s^2 I + tau^2 1 1^T + kappa^2 c c^T)`` from an epoch's ``EpochSums``
    (module docstring). ``n = 0`` gives 0."""
    a, b, c, t, k, m = epoch_parts(sums, noise, epoch_noise, trend_noise)
    has_trend = sums.scc > 0
    out = -0.5 * (sums.n * LOG_2PI + m * math.log(noise * noise) + np.log(t) + a / noise**2
                  + b / t + np.where(has_trend, np.log(k) + c / k, 0.0))
    return np.where(sums.n > 0, out, 0.0)


class PairGeometry(NamedTuple):
    """P (epoch, motion) pairs' samples and paths, gathered once and reused at any room.

    Attributes:
        log_d2: ``(P, N)`` ``log d^2`` at each sample (0 where not valid).
        walls: ``(P, N)`` float, walls crossed at each sample.
        z: ``(P, N)`` the samples as the law reads them: ``log y`` (power) or ``y``
            (additive); 0 where not valid.
        valid: ``(P, N)`` bool.
        kind: ``(P,)`` the motion's kind.
        feasible: ``(P,)`` ``d^2 > 0`` at every valid sample.
        count: ``(P,)`` valid samples.
        log_jacobian: ``(P,)`` the epoch's ``-sum log y`` (power law), else 0.
        centred: ``(P, N)`` ``c``: the valid samples' times less their mean (0 elsewhere).
        scc: ``(P,)`` ``sum c^2``.
    """

    log_d2: np.ndarray
    walls: np.ndarray
    z: np.ndarray
    valid: np.ndarray
    kind: np.ndarray
    feasible: np.ndarray
    count: np.ndarray
    log_jacobian: np.ndarray
    centred: np.ndarray
    scc: np.ndarray


def pair_geometry(samples: SoundSamples, paths: RoomPaths, epochs: np.ndarray,
                  motions: np.ndarray) -> PairGeometry:
    """``PairGeometry`` of the pairs ``(epochs[p], motions[p])``."""
    tau, valid = samples.tau[epochs], samples.valid[epochs]
    c = paths.curves[motions]
    d2 = (c[:, 0, None] * tau + c[:, 1, None]) * tau + c[:, 2, None]
    ok = valid & (d2 > 0)
    feasible = ~np.any(valid & ~ok, axis=1)
    k_count = paths.walls.shape[1]
    point = np.minimum((tau * k_count).astype(np.int64), k_count - 1)
    walls = np.take_along_axis(paths.walls[motions], point, axis=1).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_d2 = np.where(ok, np.log(np.where(ok, d2, 1.0)), 0.0)
    z = law_values(samples.y[epochs], valid, samples.law)
    count = samples.count[epochs]
    centred = centred_times(tau, valid, count)
    return PairGeometry(log_d2, np.where(valid, walls, 0.0), z, valid, paths.kind[motions],
                        feasible, count, samples.log_jacobian[epochs], centred,
                        (centred * centred).sum(axis=1))


def pair_mean(geom: PairGeometry, room: RoomSound
              ) -> tuple[np.ndarray, np.ndarray | float, np.ndarray]:
    """``(direct, reverb, mu)``, each ``(P, N)`` (``reverb`` a float without walls' effect):
    the direct path's ``w^n / d^alpha``, the reverberant ``rho v^n`` and the mean power
    ``g (direct + reverb) + n0`` at each sample."""
    log_direct = -0.5 * room.exponent * geom.log_d2
    if room.wall != 1.0:
        log_direct = log_direct + math.log(room.wall) * geom.walls
    direct = np.exp(log_direct)
    reverb = (room.reverb * np.exp(math.log(room.reverb_wall) * geom.walls)
              if room.reverb_wall != 1.0 else room.reverb)
    gains = np.asarray(room.gains)[geom.kind]
    return direct, reverb, gains[:, None] * (direct + reverb) + room.floor


def pair_residuals(geom: PairGeometry, mu: np.ndarray, law: str) -> np.ndarray:
    """``(P, N)`` residuals ``log y - log mu`` (power) or ``y - mu`` (additive), 0 where
    not valid."""
    if law == "power":
        with np.errstate(divide="ignore", invalid="ignore"):
            r = geom.z - np.log(mu)
    else:
        r = geom.z - mu
    return np.where(geom.valid, r, 0.0)


def geometry_log_likelihood(geom: PairGeometry, room: RoomSound) -> np.ndarray:
    """``log p(y_i | u)`` ``(P,)`` of the pairs: the epoch's density with its model error
    integrated out (module docstring), ``-inf`` where the motion is infeasible, 0 for an
    epoch without valid samples."""
    mu = pair_mean(geom, room)[2]
    r = pair_residuals(geom, mu, room.law)
    n = geom.count
    sums = EpochSums(n, r.sum(axis=1), (r * r).sum(axis=1), (geom.centred * r).sum(axis=1),
                     geom.scc)
    out = epoch_log_density(sums, room.noise, room.epoch_noise,
                            room.trend_noise) + geom.log_jacobian
    good = geom.feasible & np.isfinite(out)
    return np.where(good | (n == 0), np.where(n == 0, 0.0, out), -np.inf)


def dense_blocks(samples: SoundSamples, paths: RoomPaths) -> list[tuple[int, int]]:
    """The epoch blocks ``[(lo, hi)]`` of the dense evaluation (at most ``BLOCK_ENTRIES``
    pair-samples each)."""
    l_count, n_max = samples.y.shape
    per = max(1, BLOCK_ENTRIES // max(1, len(paths.kind) * max(n_max, 1)))
    return [(lo, min(l_count, lo + per)) for lo in range(0, l_count, per)]


def block_geometry(samples: SoundSamples, paths: RoomPaths, lo: int, hi: int
                   ) -> PairGeometry:
    """``PairGeometry`` of every motion for the epochs ``lo..hi - 1`` (epoch-major)."""
    m_count = len(paths.kind)
    return pair_geometry(samples, paths, np.repeat(np.arange(lo, hi), m_count),
                         np.tile(np.arange(m_count), hi - lo))


def room_log_likelihood(samples: SoundSamples, paths: RoomPaths, room: RoomSound,
                        geometries: Sequence[PairGeometry] | None = None) -> np.ndarray:
    """``log p(y_i | u)`` ``(L, M)`` for every epoch and motion, block by block
    (``dense_blocks``); ``geometries``: those blocks' ``block_geometry``, made once by a
    caller that evaluates many rooms (else made here)."""
    m_count = len(paths.kind)
    out = np.zeros((samples.y.shape[0], m_count))
    for b, (lo, hi) in enumerate(dense_blocks(samples, paths)):
        geom = geometries[b] if geometries is not None else block_geometry(samples, paths,
                                                                           lo, hi)
        out[lo:hi] = geometry_log_likelihood(geom, room).reshape(hi - lo, m_count)
    return out
