"""Observation models: per-epoch log-emissions ``log e_i(s, a, s')`` on the transition's support.

An epoch's observation depends on the motion that happened in it, ``s -> s'`` (docs/design.md,
"E-step"): the sound follows the expert's continuous path from ``pos(s)`` to ``pos(s')``,
and a range sighting sees it somewhere along that path. The action matters only through
the motion, so emissions are computed per *distinct motion* and scattered onto the
support entries ``j`` (``mdp.support()`` order). Output shape ``(L, nnz)``; a row of zeros
means "no information". Sensors are conditionally independent given the motion, so
``fused = sound + range``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.special import log_ndtr

from ..core.parallel import ordered_map
from ..domains import Domain, motion_kinds
from .sound import expected_fit_params, log_likelihood_params, log_likelihood_samples


class Motions(NamedTuple):
    """The distinct motions of a domain's transition support.

    Attributes:
        start: ``(M, 2)`` metres, ``pos(s)``.
        end: ``(M, 2)`` metres, ``pos(s')``.
        kind: ``(M,)`` int, the ``domains.Motion`` of each (MOVE, TURN or STOP).
        end_state_in_view, start_state_in_view: ``(M,)`` bool.
        index: ``(nnz,)`` int, the motion of each support entry.
    """

    start: np.ndarray
    end: np.ndarray
    kind: np.ndarray
    start_in_view: np.ndarray
    end_in_view: np.ndarray
    index: np.ndarray

    def scatter(self, per_motion: np.ndarray) -> np.ndarray:
        """``(..., M)`` per-motion values -> ``(..., nnz)`` per support entry."""
        return per_motion[..., self.index]


def support_motions(domain: Domain) -> Motions:
    """Group the support entries of ``domain.mdp`` by motion
    ``(pos(s), heading(s), pos(s'), heading(s'))``."""
    s, _, s_next = domain.mdp.support()
    geo = domain.geometry
    pair = s * domain.mdp.num_states + s_next
    unique_pairs, index = np.unique(pair, return_inverse=True)
    s_u, n_u = unique_pairs // domain.mdp.num_states, unique_pairs % domain.mdp.num_states
    kind = motion_kinds(geo, s_u, n_u)
    return Motions(geo.positions[s_u], geo.positions[n_u], kind, geo.in_view[s_u],
                   geo.in_view[n_u], index.astype(np.int64))


def sound_samples_emissions(
    motions: Motions,
    listener: np.ndarray,
    loudness: Sequence[float],
    taus: Sequence[np.ndarray],
    intensities: Sequence[np.ndarray],
    sigma: float,
) -> np.ndarray:
    """The default sound emission: exact Gaussian likelihood of each epoch's raw samples.

    ``log e_i = sum_j log N(I_j; k_m / r_m^2(tau_j), sigma^2)`` for each motion m, with
    ``r_m^2`` from ``sound.motion_curve`` and ``k_m = loudness[kind_m]``.

    Args:
        loudness: ``(3,)`` source loudness per ``Motion`` (move, turn, stop), by its value.
        taus, intensities: per epoch, the samples' normalised times in [0, 1) and values.
        sigma: the microphone's noise std (the pooled estimate from ingest).
    Returns:
        ``(L, nnz)``; epochs without samples are rows of zeros.
    """
    return motions.scatter(sound_samples_motion_emissions(motions, listener, loudness, taus,
                                                          intensities, sigma))


def sound_samples_motion_emissions(motions: Motions, listener: np.ndarray,
                                   loudness: Sequence[float], taus: Sequence[np.ndarray],
                                   intensities: Sequence[np.ndarray],
                                   sigma: float, jobs: int = 1) -> np.ndarray:
    """``sound_samples_emissions`` per distinct motion, ``(L, M)``, before the scatter to the
    support (``motions.scatter``), in ``M / nnz`` of the memory. Epoch by epoch, so spans
    of epochs can run in ``jobs`` forked processes (``core.parallel``): the same rows."""
    from .sound import motion_curve

    params = motion_curve(motions.start, motions.end, listener)
    k = np.asarray(loudness, dtype=np.float64)[motions.kind]

    def rows(span: tuple[int, int]) -> np.ndarray:
        out = np.zeros((span[1] - span[0], len(motions.kind)))
        for i in range(*span):
            if len(taus[i]):
                out[i - span[0]] = log_likelihood_samples(taus[i], intensities[i], params, k,
                                                          sigma)
        return out

    length = len(taus)
    if jobs <= 1 or length < 2:
        return rows((0, length))
    cuts = np.linspace(0, length, min(length, 4 * jobs) + 1).astype(int)
    return np.concatenate(ordered_map(rows, list(zip(cuts[:-1], cuts[1:])), jobs))


def sound_params_emissions(
    motions: Motions,
    listener: np.ndarray,
    loudness: Sequence[float],
    k_ref: float,
    fit_params: np.ndarray,
    fit_cov: np.ndarray,
    model_cov: np.ndarray,
) -> np.ndarray:
    """The paper's sound emission: Gaussian in curve-parameter space.

    ``log e_i = log N(fit_i; mu_m, Sigma_i + Sigma_0)`` with ``mu_m`` the parameters a fit
    with loudness ``k_ref`` expects for motion m (``sound.expected_fit_params``).

    Args:
        fit_params: ``(L, 3)`` fitted (a, b, c), NaN where an epoch has no fit.
        fit_cov: ``(L, 3, 3)`` their covariance.
        model_cov: ``(3, 3)`` model noise ``Sigma_0``.
    Returns:
        ``(L, nnz)``; epochs without a fit are rows of zeros.
    """
    return motions.scatter(sound_params_motion_emissions(motions, listener, loudness, k_ref,
                                                         fit_params, fit_cov, model_cov))


def sound_params_motion_emissions(motions: Motions, listener: np.ndarray,
                                  loudness: Sequence[float], k_ref: float,
                                  fit_params: np.ndarray, fit_cov: np.ndarray,
                                  model_cov: np.ndarray) -> np.ndarray:
    """``sound_params_emissions`` per distinct motion, ``(L, M)``."""
    k = np.asarray(loudness, dtype=np.float64)[motions.kind]
    mu = expected_fit_params(motions.start, motions.end, listener, k, k_ref)
    out = np.zeros((len(fit_params), len(motions.kind)))
    for i in range(len(fit_params)):
        out[i] = log_likelihood_params(fit_params[i], fit_cov[i], mu, model_cov)
    return out


def in_view_fraction(motions: Motions, domain: Domain, points: int = 16) -> np.ndarray:
    """Fraction ``(M,)`` of each motion's straight path inside the range finder's view.

    The path from ``start`` to ``end`` is sampled at ``points`` midpoints; a point is in
    view if the grid cell under it is a viewed cell.
    """
    cells = domain.cells
    seen = np.zeros(domain.grid_shape, dtype=bool)
    seen[cells[domain.geometry.in_view, 0], cells[domain.geometry.in_view, 1]] = True
    tau = (np.arange(points) + 0.5) / points
    path = (motions.start[:, None, :]
            + tau[None, :, None] * (motions.end - motions.start)[:, None, :])
    row, col = domain.cell_at(path)  # the map's origin and yaw included
    return seen[row, col].mean(axis=1)


ROW_BLOCK_ELEMENTS = 1 << 15
"""The range emission is computed this many (epoch, motion) pairs at a time, so that its
temporaries stay small beside the ``(L, M)`` result."""


def log_box_gaussian(d: np.ndarray, half: float, sigma: np.ndarray | float) -> np.ndarray:
    """``log int_{[-half, half]^2} N(d; u, sigma^2 I) du / (2 half)^2``: the log density of a
    point ``d`` away from the centre of a uniform ``2 half`` square, seen through isotropic
    Gaussian noise of std ``sigma`` (the square's axes are ``d``'s axes). The integral
    factorises into the two axes' ``log_box_gaussian_axis``; ``half = 0`` is the Gaussian
    ``log N(d; 0, sigma^2 I)`` itself.

    Args:
        d: ``(..., 2)`` offsets from the square's centre, metres.
        half: half the square's side, metres (``>= 0``).
        sigma: the noise std, a scalar or broadcastable to ``d[..., 0]``.
    Returns:
        ``d.shape[:-1]``.
    """
    return (log_box_gaussian_axis(d[..., 0], half, sigma)
            + log_box_gaussian_axis(d[..., 1], half, sigma))


def log_box_gaussian_axis(d: np.ndarray, half: float, sigma: np.ndarray | float) -> np.ndarray:
    """One axis of ``log_box_gaussian``: ``log int_{-half}^{half} N(d; u, sigma^2) du / (2 half)``
    ``= log(Phi((d + half) / sigma) - Phi((d - half) / sigma)) - log(2 half)``, by
    ``log_ndtr_diff``: finite and decreasing in ``|d|`` however far ``d`` is (where the
    density underflows, its log does not). ``half = 0`` is ``log N(d; 0, sigma^2)``.

    Args:
        d: offsets (any shape), metres.
        half: half the interval's length, metres (``>= 0``).
        sigma: the noise std, broadcastable to ``d``.
    Returns:
        ``np.broadcast(d, sigma).shape``.
    """
    d = np.asarray(d, dtype=np.float64)
    sigma = np.asarray(sigma, dtype=np.float64)
    if half <= 0:
        return -0.5 * (d / sigma) ** 2 - 0.5 * np.log(2 * math.pi * sigma**2)
    return log_ndtr_diff((d + half) / sigma, (d - half) / sigma) - math.log(2 * half)


def log_ndtr_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``log(Phi(a) - Phi(b))`` for ``a > b`` (same shapes), accurate in either tail.

    By symmetry the pair is moved to the lower tail (``a + b <= 0``), where ``log_ndtr``
    keeps its relative precision; there ``Phi(b) / Phi(a) < 1`` and the difference is
    ``log_ndtr(a) + log(1 - exp(log_ndtr(b) - log_ndtr(a)))``.
    """
    flip = a + b > 0
    hi = np.where(flip, -b, a)
    lo = np.where(flip, -a, b)
    log_hi = log_ndtr(hi)
    return log_hi + np.log(-np.expm1(log_ndtr(lo) - log_hi))


def sighting_log_likelihood(motions: Motions, xy: np.ndarray, tau: np.ndarray, n: np.ndarray,
                            noise_std: float, cell_size: float = 0.0,
                            grid_yaw: float = 0.0) -> np.ndarray:
    """``log p(x | m)`` ``(k, M)`` of ``k`` epochs' mean sightings for every motion, ignoring
    the view (``range_motion_emissions`` puts the false alarms in).

    The expert is at ``c_m = start_m + tau (end_m - start_m)`` plus an offset uniform over a
    square of side ``cell_size`` in the grid's axes (turned by ``grid_yaw`` from the map's),
    one offset for all the epoch's sightings; each sighting adds isotropic noise of std
    ``noise_std``, so the mean of ``n`` is ``c_m + U(square) + N(0, noise_std^2 / n I)``
    (``log_box_gaussian``). ``cell_size = 0``: ``log N(x; c_m, noise_std^2 / n I)``.

    Args:
        xy: ``(k, 2)`` mean sighting positions, metres (map frame).
        tau: ``(k,)`` their mean normalised times in the epoch.
        n: ``(k,)`` sightings averaged (``>= 1``).
    """
    lead = tau[:, None]
    dx = xy[:, 0:1] - (motions.start[None, :, 0]
                       + lead * (motions.end[:, 0] - motions.start[:, 0])[None])
    dy = xy[:, 1:2] - (motions.start[None, :, 1]
                       + lead * (motions.end[:, 1] - motions.start[:, 1])[None])
    if cell_size <= 0:  # the point likelihood, as the paper's results were made
        var = noise_std**2 / n[:, None]
        return -0.5 * (dx**2 + dy**2) / var - np.log(2 * math.pi * var)
    if grid_yaw != 0.0:  # into the grid's axes
        c, s = math.cos(grid_yaw), math.sin(grid_yaw)
        dx, dy = c * dx + s * dy, -s * dx + c * dy
    sigma = noise_std / np.sqrt(n[:, None])
    half = 0.5 * cell_size
    return log_box_gaussian_axis(dx, half, sigma) + log_box_gaussian_axis(dy, half, sigma)


def range_emissions(
    motions: Motions,
    view_fraction: np.ndarray,
    n_sightings: np.ndarray,
    sighting_xy: np.ndarray,
    sighting_tau: np.ndarray,
    *,
    noise_std: float,
    detect_prob: float,
    frames_per_epoch: float,
    unseen: str = "none",
    false_alarm_logpdf: float = -20.0,
    cell_size: float = 0.0,
    grid_yaw: float = 0.0,
) -> np.ndarray:
    """Range-finder emission per epoch.

    Seen (``n >= 1`` sightings, mean position ``x``, mean normalised time ``tau``): for a
    motion whose path is ever in view, the density of ``x`` when the expert is anywhere in a
    cell-sized square (side ``cell_size``, the grid's axes, turned by ``grid_yaw``) centred
    on ``c = start + tau (end - start)``, uniformly, and each sighting adds Gaussian noise of
    std ``noise_std``. The position is one unknown shared by the epoch's sightings, so only
    the noise averages out: ``x - c ~ U(square) * N(0, noise_std^2 / n I)``
    (``log_box_gaussian``). ``cell_size = 0`` is the point likelihood of the paper,
    ``log N(x; c, noise_std^2 / n I)``. A motion never in view scores
    ``false_alarm_logpdf`` (a sighting it cannot explain).
    Unseen: ``unseen="none"`` (the paper) gives no information; ``"negative"`` gives
    ``log P(no detection | m) = frames_in_view_m * log(1 - p_detect)``, with
    ``frames_in_view_m = frames_per_epoch * view_fraction_m``.

    Returns ``(L, nnz)``; ``range_motion_emissions`` (same arguments) gives it per distinct
    motion, ``(L, M)``.
    """
    return motions.scatter(range_motion_emissions(
        motions, view_fraction, n_sightings, sighting_xy, sighting_tau, noise_std=noise_std,
        detect_prob=detect_prob, frames_per_epoch=frames_per_epoch, unseen=unseen,
        false_alarm_logpdf=false_alarm_logpdf, cell_size=cell_size, grid_yaw=grid_yaw))


def range_motion_emissions(motions: Motions, view_fraction: np.ndarray,
                           n_sightings: np.ndarray, sighting_xy: np.ndarray,
                           sighting_tau: np.ndarray, *, noise_std: float, detect_prob: float,
                           frames_per_epoch: float, unseen: str = "none",
                           false_alarm_logpdf: float = -20.0, cell_size: float = 0.0,
                           grid_yaw: float = 0.0) -> np.ndarray:
    """``range_emissions`` per distinct motion, ``(L, M)``."""
    if unseen not in ("none", "negative"):
        raise ValueError(f"unseen: expected 'none' or 'negative', got {unseen!r}")
    if not cell_size >= 0:
        raise ValueError(f"cell_size: expected >= 0, got {cell_size!r}")
    n = np.asarray(n_sightings)
    out_m = np.zeros((len(n), len(view_fraction)))
    visible = view_fraction > 0
    seen = n > 0
    if np.any(seen):
        rows = np.flatnonzero(seen)
        tau = np.where(np.isfinite(sighting_tau), sighting_tau, 0.5)
        step = max(1, ROW_BLOCK_ELEMENTS // max(len(visible), 1))
        for r in np.array_split(rows, range(step, len(rows), step)):
            ll = sighting_log_likelihood(motions, sighting_xy[r], tau[r], n[r], noise_std,
                                         cell_size, grid_yaw)
            out_m[r] = np.where(visible[None], ll, false_alarm_logpdf)
    if unseen == "negative" and np.any(~seen):
        log_miss = frames_per_epoch * view_fraction * math.log1p(-min(detect_prob, 1 - 1e-12))
        out_m[~seen] = log_miss[None]
    return out_m
