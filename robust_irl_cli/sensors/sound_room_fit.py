"""The room's sound parameters learned from a motion posterior: EM's M-step for
``sensors.sound_room``, and the starts it is run from.

Given the pairwise posterior summed per motion, ``xi_i(u) = P(motion u at epoch i | o)``,
the M-step maximises the expected complete-data log-likelihood of the sound::

    Qbar(phi) = sum_i sum_u xi_i(u) log p(y_i | u; phi),
    phi = (g_move, g_turn, g_stop, n0, rho, alpha, w, v, s, tau, kappa)

over the parameters named free. With the outlier share ``eps`` (``sensors.sound_outliers``)
free, the background's responsibility ``gamma_i(u)`` at the current parameters splits each
pair: ``phi`` is fitted with the weights ``xi (1 - gamma)`` and ``eps`` is EM's closed form
``sum xi gamma / sum xi``. ``Qbar`` has no closed form once the floor, the
reverberation and the epoch's model error enter; it is a smooth function of a few
parameters, maximised by L-BFGS-B on bounded transforms (logs of the positive ones) from
the current values, and the step is kept only if it raises ``Qbar`` (a generalised EM step:
the objective cannot fall). Pairs whose posterior is below ``PAIR_MIN`` are left out of the
sum (their share of the mass is reported): the posterior after a reward fit is
concentrated on few motions per epoch, so ``Qbar`` costs a few motions per epoch, not M.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import NamedTuple

import numpy as np
import scipy.optimize

from .sound_outliers import outlier_responsibility
from .sound_room import (
    EpochSums,
    PairGeometry,
    RoomPaths,
    RoomSound,
    SoundSamples,
    epoch_log_density,
    epoch_parts,
    geometry_log_likelihood,
    pair_geometry,
    pair_mean,
    pair_residuals,
)

PAIR_MIN = 1e-3
KINDS = 3
# what the calibration learns by default: everything but the walls' transmission when the
# map has no walls between any path and the listener (callers drop "wall" then)
FREE = ("gains", "floor", "reverb", "exponent", "wall", "reverb_wall", "noise", "epoch_noise",
        "trend_noise", "outlier")
# the outlier share's range: EM's closed-form step is clipped into it (a share at 0 could
# never move again; above one half the background would be the model)
OUTLIER_BOUNDS = (1e-4, 0.5)


class RoomStep(NamedTuple):
    """One M-step.

    Attributes:
        room: the new parameters.
        mass: ``(3,)`` posterior epochs with sound per kind.
        updated: ``(3,)`` bool, the kinds whose gain was free (mass >= ``min_mass``).
        objective: ``(2,)`` ``Qbar`` before and after, per unit of posterior mass.
        dropped_mass: the share of the posterior mass left out (pairs below ``PAIR_MIN``).
    """

    room: RoomSound
    mass: np.ndarray
    updated: np.ndarray
    objective: np.ndarray
    dropped_mass: float


class _Layout(NamedTuple):
    """Where each free parameter sits in the optimiser's vector, and its bounds."""

    names: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]


def _layout(room: RoomSound, free: tuple[str, ...], free_gains: np.ndarray,
            scale: float) -> _Layout:
    """The optimiser's coordinates: ``log g_m`` of the free gains, ``log n0``, ``log rho``,
    ``alpha``, ``log wall``, ``log s``, ``log tau``; ``scale`` is the data's typical
    power (bounds for the floor)."""
    big = 40.0
    spec = {"floor": (math.log(1e-9 * scale), math.log(10 * scale)),
            "reverb": (math.log(1e-9), math.log(10.0)), "exponent": (1.0, 3.0),
            "wall": (math.log(1e-3), 0.0), "reverb_wall": (math.log(1e-4), 0.0),
            "noise": (-big, big), "epoch_noise": (-big, big), "trend_noise": (-big, big)}
    names, bounds = [], []
    if "gains" in free:
        for m in np.nonzero(free_gains)[0]:
            names.append(f"gain{m}")
            bounds.append((-big, big))
    for name in FREE[1:]:
        if name in free and name in spec:
            names.append(name)
            bounds.append(spec[name])
    return _Layout(tuple(names), tuple(bounds))


def _pack(room: RoomSound, layout: _Layout) -> np.ndarray:
    x = []
    for name, (lo, hi) in zip(layout.names, layout.bounds):
        if name.startswith("gain"):
            v = math.log(room.gains[int(name[4:])])
        elif name == "exponent":
            v = room.exponent
        else:
            v = math.log(max(getattr(room, name), math.exp(lo)))
        x.append(min(max(v, lo), hi))
    return np.array(x)


def _unpack(x: np.ndarray, room: RoomSound, layout: _Layout) -> RoomSound:
    gains = list(room.gains)
    values = {}
    for name, v in zip(layout.names, x):
        if name.startswith("gain"):
            gains[int(name[4:])] = math.exp(v)
        elif name == "exponent":
            values[name] = float(v)
        else:
            values[name] = math.exp(v)
    for name in ("wall", "reverb_wall"):
        if name in values:
            values[name] = min(values[name], 1.0)
    return replace(room, gains=tuple(gains), **values)


def posterior_pairs(posterior: np.ndarray, count: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(epochs, motions, weights, dropped share)`` of the entries of ``posterior (L, M)``
    at least ``PAIR_MIN``, on epochs with sound (``count (L,) > 0``)."""
    xi = np.where(count[:, None] > 0, posterior, 0.0)
    total = float(xi.sum())
    epochs, motions = np.nonzero(xi >= PAIR_MIN)
    weights = xi[epochs, motions]
    dropped = 1.0 - float(weights.sum()) / total if total > 0 else 0.0
    return epochs, motions, weights, dropped


def expected_log_likelihood(geom: PairGeometry, weights: np.ndarray, room: RoomSound
                            ) -> tuple[float, dict[str, np.ndarray]]:
    """``Qbar = sum_p w_p log p(y_p | u_p)`` (without the power law's Jacobian, which no
    parameter moves) over feasible pairs, and its gradient by parameter name (``gains``
    ``(3,)``, ``floor``, ``reverb``, ``exponent``, ``wall``, ``reverb_wall``, ``noise``,
    ``epoch_noise``, ``trend_noise``).

    With ``sound_room.epoch_parts``' ``A, B, C, T, K`` and ``rbar = sum r / n``,
    ``g = sum c r / S_cc``: ``d log p / d r_j = -(r_j - rbar - g c_j) / s^2 - rbar / T
    - g c_j / K``; the variances' derivatives follow from the density's three orthogonal
    parts (``sound_room``'s module docstring).
    """
    n = geom.count.astype(np.float64)
    direct, reverb, mu = pair_mean(geom, room)
    r = pair_residuals(geom, mu, room.law)
    sums = EpochSums(n, r.sum(axis=1), (r * r).sum(axis=1), (geom.centred * r).sum(axis=1),
                     geom.scc)
    ll = epoch_log_density(sums, room.noise, room.epoch_noise, room.trend_noise)
    w = weights
    value = float(w @ ll)
    a, b, c, t, k, m = epoch_parts(sums, room.noise, room.epoch_noise, room.trend_noise)
    s2 = room.noise ** 2
    trend = geom.scc > 0
    rbar = sums.s1 / np.maximum(n, 1.0)
    slope = np.where(trend, sums.scr / np.where(trend, geom.scc, 1.0), 0.0)
    dl_dr = (-(r - rbar[:, None] - slope[:, None] * geom.centred) / s2 - (rbar / t)[:, None]
             - (slope / k)[:, None] * geom.centred)
    scale = -w[:, None] / mu if room.law == "power" else -w[:, None]
    dl_dmu = np.where(geom.valid, dl_dr * scale, 0.0)
    g = np.asarray(room.gains)[geom.kind]
    weighted_g = g[:, None] * dl_dmu
    d_s2 = -0.5 * (m / s2 + 1 / t + np.where(trend, 1 / k - c / k**2, 0.0) - a / s2**2
                   - b / t**2)
    grads = {
        "gains": np.bincount(geom.kind, weights=((direct + reverb) * dl_dmu).sum(axis=1),
                             minlength=KINDS),
        "floor": np.array(dl_dmu.sum()),
        "reverb": np.array((weighted_g * reverb).sum() / room.reverb),
        "exponent": np.array((weighted_g * direct * -0.5 * geom.log_d2).sum()),
        "wall": np.array((weighted_g * geom.walls * direct / room.wall).sum()),
        "reverb_wall": np.array((weighted_g * geom.walls * reverb).sum() / room.reverb_wall),
        "noise": np.array(w @ d_s2 * 2 * room.noise),
        "epoch_noise": np.array(w @ (-0.5 * (n / t - n * b / t**2)) * 2 * room.epoch_noise),
        "trend_noise": np.array(w @ np.where(trend, -0.5 * (geom.scc / k - geom.scc * c / k**2),
                                             0.0) * 2 * room.trend_noise),
    }
    return value, grads


def _objective(x: np.ndarray, geom: PairGeometry, weights: np.ndarray, room: RoomSound,
               layout: _Layout, total: float) -> tuple[float, np.ndarray]:
    """``-Qbar / total`` and its gradient in the optimiser's coordinates."""
    new = _unpack(x, room, layout)
    value, grads = expected_log_likelihood(geom, weights, new)
    if not math.isfinite(value):
        return 1e300, np.zeros_like(x)
    out = np.empty_like(x)
    for i, name in enumerate(layout.names):
        if name.startswith("gain"):
            m = int(name[4:])
            out[i] = grads["gains"][m] * new.gains[m]  # d/dlog g
        elif name == "exponent":
            out[i] = grads[name]
        else:
            out[i] = grads[name] * getattr(new, name)  # d/dlog x
    return -value / total, -out / total


# the room's shapes the first M-step also starts from (reverberant share, exponent): Qbar
# is not concave in them, and a first posterior far from the truth pulls the share to 0
SHAPE_STARTS = tuple((rho, alpha) for rho in (1e-3, 1e-2, 0.1, 0.5) for alpha in (1.3, 2.0))


def _outlier_split(geom: PairGeometry, weights: np.ndarray, room: RoomSound,
                   background: np.ndarray | None) -> tuple[np.ndarray, float]:
    """The weights the room model keeps, ``xi (1 - gamma)`` ``(P,)``, and the outlier
    share's EM step (module docstring); ``background (P,)``: the pairs' ``log p_bg``."""
    if background is None:
        raise ValueError("a room with an outlier share needs the background density")
    gamma = outlier_responsibility(geometry_log_likelihood(geom, room), background,
                                   room.outlier)
    total = float(weights.sum())
    eps = float(weights @ gamma) / total if total > 0 else room.outlier
    return weights * (1.0 - gamma), float(np.clip(eps, *OUTLIER_BOUNDS))


def room_m_step(samples: SoundSamples, paths: RoomPaths, room: RoomSound,
                posterior: np.ndarray, free: tuple[str, ...] = FREE,
                min_mass: float = 2.0, shape_starts: tuple = (),
                background: np.ndarray | None = None) -> RoomStep:
    """Maximise ``Qbar`` (module docstring) over the ``free`` parameters, from ``room`` and
    from ``room`` with each ``(reverb, exponent)`` of ``shape_starts`` (the best wins).

    Args:
        samples: ``SoundSamples`` ``(L, N)``.
        paths: ``RoomPaths`` of the M motions.
        posterior: ``(L, M)`` ``xi_i(u)``, rows summing to 1.
        free: the parameter names to learn (``FREE`` order); a kind's gain is learned
            only with ``min_mass`` epochs of posterior mass the room model keeps.
        background: ``(L,)`` each epoch's ``log p_bg`` (``sound_outliers``), needed when
            the room's outlier share is above 0 (learned when ``"outlier"`` is free).
    """
    epochs, motions, weights, dropped = posterior_pairs(posterior, samples.count)
    geom = pair_geometry(samples, paths, epochs, motions)
    keep = geom.feasible
    geom = PairGeometry(*(x[keep] for x in geom))
    weights, epochs = weights[keep], epochs[keep]
    if room.outlier > 0:  # the room model is fitted to the epochs it explains
        weights, eps = _outlier_split(geom, weights, room,
                                      None if background is None else background[epochs])
        if "outlier" in free:
            room = replace(room, outlier=eps)
    mass = np.bincount(geom.kind, weights=weights, minlength=KINDS)
    free_gains = mass >= min_mass
    scale = float(np.median(samples.y[samples.valid])) if samples.valid.any() else 1.0
    layout = _layout(room, free, free_gains, abs(scale) or 1.0)
    total = float(weights.sum())
    if not layout.names or total <= 0:
        return RoomStep(room, mass, free_gains & ("gains" in free), np.zeros(2), dropped)
    args = (geom, weights, room, layout, total)
    before = _objective(_pack(room, layout), *args)[0]
    best_x, best = None, before
    starts = [room] + [replace(room, reverb=r, exponent=a if "exponent" in free else
                               room.exponent) for r, a in shape_starts if "reverb" in free]
    for start in starts:
        opt = scipy.optimize.minimize(_objective, _pack(start, layout), args=args, jac=True,
                                      method="L-BFGS-B", bounds=layout.bounds,
                                      options={"maxiter": 500})
        if float(opt.fun) < best:
            best_x, best = opt.x, float(opt.fun)
    new = _unpack(best_x, room, layout) if best_x is not None else room
    return RoomStep(new, mass, free_gains & ("gains" in free), np.array([-before, -best]),
                    dropped)


def noise_start(samples: SoundSamples, law: str) -> float:
    """A start for the within-epoch scatter ``s``: the median over epochs of the spread of
    successive differences, ``median |r_j - r_{j-1}| / (sqrt 2 * 0.6745)`` of the
    transformed samples (``log y`` under the power law), which a slow trend inside the
    epoch barely moves. 1.0 when no epoch has two valid samples."""
    z = np.log(np.where(samples.valid, samples.y, 1.0)) if law == "power" else samples.y
    both = samples.valid[:, 1:] & samples.valid[:, :-1]
    diffs = np.abs(np.diff(z, axis=1))[both]
    if diffs.size == 0:
        return 1.0
    value = float(np.median(diffs)) / (math.sqrt(2.0) * 0.6745)
    return value if value > 0 else 1.0


def floor_start(samples: SoundSamples, quantile: float = 0.05) -> float:
    """A start for the ambient floor ``n0``: the ``quantile`` of the valid samples in the
    quietest tenth of the epochs (by their median), never negative."""
    med = np.array([np.median(row[ok]) if ok.any() else np.nan
                    for row, ok in zip(samples.y, samples.valid)])
    quiet = np.isfinite(med) & (med <= np.nanquantile(med, 0.1)) if np.isfinite(med).any() \
        else np.zeros(len(med), dtype=bool)
    values = samples.y[quiet][samples.valid[quiet]]
    return max(0.0, float(np.quantile(values, quantile))) if values.size else 0.0
