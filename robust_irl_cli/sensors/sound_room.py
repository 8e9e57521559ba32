"""Sound in a real room: loudness is power (docs/design.md, "Loudness is power").

A sample ``y_ij`` of epoch ``i`` (a chunk's mean square, or a sound-level node's intensity)
under the motion ``u`` of kind ``m`` (move, turn, stop) has the mean power::

    mu_ij(u) = g_m (w_ij(u) / d_ij(u)^alpha + rho) + n0,
    d_ij(u)^2 = a_u tau_ij^2 + b_u tau_ij + c_u            (sound.motion_curve)

with ``g_m`` the kind's gain, ``alpha`` the distance exponent (2 in free field),
``w_ij(u) = wall^(walls crossed)`` the direct path's transmission through the map's walls,
``rho`` the diffuse reverberant share (proportional to the source's power, nearly uniform
in the room) and ``n0 >= 0`` the ambient floor. Two noise laws:

- ``power`` (a mean square: its spread grows with its level): ``log y_ij = log mu_ij(u) +
  delta_i + e_ij``, in log units;
- ``additive`` (the simulator's Float32 intensity, which may be negative):
  ``y_ij = mu_ij(u) + delta_i + e_ij``, in intensity units;

with ``e_ij ~ N(0, s^2)`` the scatter inside an epoch and ``delta_i ~ N(0, tau^2)`` the
model's error shared by an epoch's samples (a hallway that does not fall as ``1/d^2``, an
occluder the map lacks, the robot's own dynamics). Integrating ``delta_i`` out, an epoch's
residuals ``r (n,)`` are ``N(0, s^2 I + tau^2 1 1^T)``, whose log-density (matrix
determinant lemma and Sherman-Morrison, ``q = tau^2 / s^2``) is::

    -1/2 [n log(2 pi s^2) + log(1 + n q) + (sum r^2 - q (sum r)^2 / (1 + n q)) / s^2]

so however many samples an epoch has, its evidence about the motion is bounded by the
model's error ``tau``, not ``s / sqrt(n)``. The power law's density of ``y`` adds the
Jacobian ``-sum_j log y_j`` (the same for every motion). Non-positive samples cannot be a
power: under the power law they are left out (``SoundSamples.valid``), and said by ingest.
With ``rho = n0 = tau = 0``, ``alpha = 2``, no walls and the additive law this is the ideal
model of ``sensors.sound_gains``.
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
        noise: ``s > 0``, the within-epoch scatter (log units under ``power``).
        epoch_noise: ``tau >= 0``, the model's error per epoch (same units).
        law: ``"power"`` or ``"additive"``.
    """

    gains: tuple[float, float, float]
    floor: float = 0.0
    reverb: float = 0.0
    exponent: float = 2.0
    wall: float = 1.0
    noise: float = 1.0
    epoch_noise: float = 0.0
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
            "noise": math.isfinite(self.noise) and self.noise > 0,
            "epoch_noise": math.isfinite(self.epoch_noise) and self.epoch_noise >= 0,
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
    """

    tau: np.ndarray
    y: np.ndarray
    valid: np.ndarray
    count: np.ndarray
    log_jacobian: np.ndarray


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
    return SoundSamples(tau, y, valid, count, jac)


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


def epoch_log_density(sum_r: np.ndarray, sum_r2: np.ndarray, n: np.ndarray, noise: float,
                      epoch_noise: float) -> np.ndarray:
    """``log N(r; 0, s^2 I + tau^2 1 1^T)`` from an epoch's ``sum r``, ``sum r^2`` and ``n``
    (any matching shapes; module docstring). ``n = 0`` gives 0."""
    s2 = noise * noise
    q = (epoch_noise * epoch_noise) / s2
    one_nq = 1.0 + n * q
    quad = (sum_r2 - q * sum_r * sum_r / one_nq) / s2
    out = -0.5 * (n * (LOG_2PI + math.log(s2)) + np.log(one_nq) + quad)
    return np.where(n > 0, out, 0.0)


def pair_residual_sums(samples: SoundSamples, paths: RoomPaths, room: RoomSound,
                       epochs: np.ndarray, motions: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(sum_j r_pj, sum_j r_pj^2, feasible_p)``, each ``(P,)``, of the residuals of epoch
    ``epochs[p]``'s samples under motion ``motions[p]`` (``log y - log mu`` under the power
    law, ``y - mu`` under the additive one). Infeasible: ``d^2 <= 0`` or ``mu <= 0`` at a
    valid sample."""
    tau, y, valid = samples.tau[epochs], samples.y[epochs], samples.valid[epochs]
    c = paths.curves[motions]
    d2 = (c[:, 0, None] * tau + c[:, 1, None]) * tau + c[:, 2, None]
    k_count = paths.walls.shape[1]
    point = np.minimum((tau * k_count).astype(np.int64), k_count - 1)
    walls = np.take_along_axis(paths.walls[motions], point, axis=1)
    gains = np.asarray(room.gains)[paths.kind[motions]]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        direct = room.wall ** walls * np.where(d2 > 0, d2, np.inf) ** (-0.5 * room.exponent)
        mu = gains[:, None] * (direct + room.reverb) + room.floor
        if room.law == "power":
            r = np.log(y) - np.log(mu)
        else:
            r = y - mu
    feasible = ~np.any(valid & ~((d2 > 0) & (mu > 0) & np.isfinite(r)), axis=1)
    r = np.where(valid, r, 0.0)
    r = np.where(np.isfinite(r), r, 0.0)
    return r.sum(axis=1), (r * r).sum(axis=1), feasible


def pair_log_likelihood(samples: SoundSamples, paths: RoomPaths, room: RoomSound,
                        epochs: np.ndarray, motions: np.ndarray) -> np.ndarray:
    """``log p(y_i | u)`` ``(P,)`` for the pairs ``(epochs[p], motions[p])``: the epoch's
    density with its model error integrated out (module docstring), ``-inf`` where the
    motion is infeasible, 0 for an epoch without valid samples."""
    sum_r, sum_r2, feasible = pair_residual_sums(samples, paths, room, epochs, motions)
    n = samples.count[epochs]
    out = epoch_log_density(sum_r, sum_r2, n, room.noise, room.epoch_noise)
    out = out + samples.log_jacobian[epochs]
    return np.where(feasible | (n == 0), out, -np.inf)


def room_log_likelihood(samples: SoundSamples, paths: RoomPaths, room: RoomSound
                        ) -> np.ndarray:
    """``log p(y_i | u)`` ``(L, M)`` for every epoch and motion, a block of epochs at a
    time (at most ``BLOCK_ENTRIES`` pair-samples)."""
    l_count, n_max = samples.y.shape
    m_count = len(paths.kind)
    out = np.zeros((l_count, m_count))
    per = max(1, BLOCK_ENTRIES // max(1, m_count * max(n_max, 1)))
    for lo in range(0, l_count, per):
        hi = min(l_count, lo + per)
        epochs = np.repeat(np.arange(lo, hi), m_count)
        motions = np.tile(np.arange(m_count), hi - lo)
        out[lo:hi] = pair_log_likelihood(samples, paths, room, epochs, motions).reshape(
            hi - lo, m_count)
    return out
