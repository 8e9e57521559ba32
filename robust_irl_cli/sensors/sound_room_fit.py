"""The room's sound parameters learned from a motion posterior: EM's M-step for
``sensors.sound_room``, and the starts it is run from.

Given the pairwise posterior summed per motion, ``xi_i(u) = P(motion u at epoch i | o)``,
the M-step maximises the expected complete-data log-likelihood of the sound::

    Qbar(phi) = sum_i sum_u xi_i(u) log p(y_i | u; phi),
    phi = (g_move, g_turn, g_stop, n0, rho, alpha, wall, s, tau)

over the parameters named free. ``Qbar`` has no closed form once the floor, the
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

from .sound_room import LOG_2PI, RoomPaths, RoomSound, SoundSamples

PAIR_MIN = 1e-4
KINDS = 3
# what the calibration learns by default: everything but the walls' transmission when the
# map has no walls between any path and the listener (callers drop "wall" then)
FREE = ("gains", "floor", "reverb", "exponent", "wall", "noise", "epoch_noise")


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
            "wall": (math.log(1e-3), 0.0), "noise": (-big, big), "epoch_noise": (-big, big)}
    names, bounds = [], []
    if "gains" in free:
        for m in np.nonzero(free_gains)[0]:
            names.append(f"gain{m}")
            bounds.append((-big, big))
    for name in ("floor", "reverb", "exponent", "wall", "noise", "epoch_noise"):
        if name in free:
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
    if "wall" in values:
        values["wall"] = min(values["wall"], 1.0)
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


class PairData(NamedTuple):
    """The pairs' samples and geometry, gathered once per M-step.

    Attributes:
        d2: ``(P, N)`` squared distances (1 where padded).
        walls: ``(P, N)`` walls crossed.
        y: ``(P, N)`` the samples (1 where padded).
        valid: ``(P, N)`` bool.
        kind: ``(P,)`` the motion's kind.
        weights: ``(P,)`` posterior mass of the pair.
    """

    d2: np.ndarray
    walls: np.ndarray
    y: np.ndarray
    valid: np.ndarray
    kind: np.ndarray
    weights: np.ndarray


def gather_pairs(samples: SoundSamples, paths: RoomPaths, epochs: np.ndarray,
                 motions: np.ndarray, weights: np.ndarray) -> PairData:
    """``PairData`` of the pairs ``(epochs[p], motions[p])`` with posterior ``weights``;
    pairs infeasible for their motion (``d^2 <= 0`` at a valid sample) are left out."""
    tau, valid = samples.tau[epochs], samples.valid[epochs]
    c = paths.curves[motions]
    d2 = (c[:, 0, None] * tau + c[:, 1, None]) * tau + c[:, 2, None]
    keep = ~np.any(valid & ~(d2 > 0), axis=1)
    k_count = paths.walls.shape[1]
    point = np.minimum((tau * k_count).astype(np.int64), k_count - 1)
    walls = np.take_along_axis(paths.walls[motions], point, axis=1)
    y = np.where(valid, samples.y[epochs], 1.0)
    d2 = np.where(valid, d2, 1.0)
    return PairData(d2[keep], walls[keep], y[keep], valid[keep],
                    paths.kind[motions][keep], weights[keep])


def expected_log_likelihood(data: PairData, room: RoomSound
                            ) -> tuple[float, dict[str, np.ndarray]]:
    """``Qbar = sum_p w_p log p(y_p | u_p)`` (without the power law's Jacobian, which no
    parameter moves) and its gradient by parameter name (``gains`` ``(3,)``, ``floor``,
    ``reverb``, ``exponent``, ``wall``, ``noise``, ``epoch_noise``).

    With ``A = sum r^2 - (sum r)^2 / n``, ``B = (sum r)^2 / n`` and ``T = s^2 + n tau^2``,
    an epoch's density is ``-1/2 [n log 2 pi + (n - 1) log s^2 + log T + A / s^2 + B / T]``
    (the within-epoch spread about the epoch's mean residual, and that mean with variance
    ``T / n``), so ``d/dr_j = -(r_j - rbar) / s^2 - rbar / T`` with ``rbar = sum r / n``.
    """
    n = data.valid.sum(axis=1).astype(np.float64)
    g = np.asarray(room.gains)[data.kind]
    trans = room.wall ** data.walls
    inv_d = data.d2 ** (-0.5 * room.exponent)
    direct = trans * inv_d
    mu = g[:, None] * (direct + room.reverb) + room.floor
    power = room.law == "power"
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(data.valid, np.log(data.y) - np.log(mu) if power else data.y - mu, 0.0)
    s2, v = room.noise ** 2, room.epoch_noise ** 2
    s1 = r.sum(axis=1)
    rbar = s1 / np.maximum(n, 1.0)
    a = (r * r).sum(axis=1) - s1 * rbar
    b = s1 * rbar
    t = s2 + n * v
    ll = -0.5 * (n * LOG_2PI + (n - 1) * math.log(s2) + np.log(t) + a / s2 + b / t)
    w = data.weights
    value = float(w @ ll)
    dl_dr = -(r - rbar[:, None]) / s2 - (rbar / t)[:, None]
    dl_dmu = np.where(data.valid, -dl_dr / mu if power else -dl_dr, 0.0) * w[:, None]
    grad_g = ((direct + room.reverb) * dl_dmu).sum(axis=1)
    weighted_g = g[:, None] * dl_dmu
    grads = {
        "gains": np.bincount(data.kind, weights=grad_g, minlength=KINDS),
        "floor": np.array(dl_dmu.sum()),
        "reverb": np.array(weighted_g.sum()),
        "exponent": np.array((weighted_g * direct * -0.5 * np.log(data.d2)).sum()),
        "wall": np.array((weighted_g * data.walls * direct / room.wall).sum()),
        "noise": np.array(w @ (-0.5 * ((n - 1) / s2 + 1 / t - a / s2**2 - b / t**2))
                          * 2 * room.noise),
        "epoch_noise": np.array(w @ (-0.5 * (n / t - n * b / t**2))
                                * 2 * room.epoch_noise),
    }
    return value, grads


def _objective(x: np.ndarray, data: PairData, room: RoomSound, layout: _Layout,
               total: float) -> tuple[float, np.ndarray]:
    """``-Qbar / total`` and its gradient in the optimiser's coordinates."""
    new = _unpack(x, room, layout)
    value, grads = expected_log_likelihood(data, new)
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


def room_m_step(samples: SoundSamples, paths: RoomPaths, room: RoomSound,
                posterior: np.ndarray, free: tuple[str, ...] = FREE,
                min_mass: float = 2.0) -> RoomStep:
    """Maximise ``Qbar`` (module docstring) over the ``free`` parameters, from ``room``.

    Args:
        samples: ``SoundSamples`` ``(L, N)``.
        paths: ``RoomPaths`` of the M motions.
        posterior: ``(L, M)`` ``xi_i(u)``, rows summing to 1.
        free: the parameter names to learn (``FREE`` order); a kind's gain is learned
            only with ``min_mass`` epochs of posterior mass.
    """
    epochs, motions, weights, dropped = posterior_pairs(posterior, samples.count)
    data = gather_pairs(samples, paths, epochs, motions, weights)
    mass = np.bincount(data.kind, weights=data.weights, minlength=KINDS)
    free_gains = mass >= min_mass
    scale = float(np.median(samples.y[samples.valid])) if samples.valid.any() else 1.0
    layout = _layout(room, free, free_gains, abs(scale) or 1.0)
    total = float(data.weights.sum())
    if not layout.names or total <= 0:
        return RoomStep(room, mass, free_gains & ("gains" in free), np.zeros(2), dropped)
    x0 = _pack(room, layout)
    before = _objective(x0, data, room, layout, total)[0]
    opt = scipy.optimize.minimize(_objective, x0, args=(data, room, layout, total), jac=True,
                                  method="L-BFGS-B", bounds=layout.bounds,
                                  options={"maxiter": 500})
    after = float(opt.fun)
    new = _unpack(opt.x, room, layout) if after < before else room
    return RoomStep(new, mass, free_gains & ("gains" in free),
                    np.array([-before, -min(after, before)]), dropped)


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
