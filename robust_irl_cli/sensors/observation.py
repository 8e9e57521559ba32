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
                                   sigma: float) -> np.ndarray:
    """``sound_samples_emissions`` per distinct motion, ``(L, M)``, before the scatter to the
    support (``motions.scatter``), in ``M / nnz`` of the memory."""
    from .sound import motion_curve

    params = motion_curve(motions.start, motions.end, listener)
    k = np.asarray(loudness, dtype=np.float64)[motions.kind]
    out = np.zeros((len(taus), len(motions.kind)))
    for i, (tau, y) in enumerate(zip(taus, intensities)):
        if len(tau) == 0:
            continue
        out[i] = log_likelihood_samples(tau, y, params, k, sigma)
    return out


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
) -> np.ndarray:
    """Range-finder emission per epoch.

    Seen (``n >= 1`` sightings, mean position ``x``, mean normalised time ``tau``): for a
    motion whose path is ever in view, ``log N(x; start + tau (end - start), sigma^2 / n I)``;
    for one never in view, ``false_alarm_logpdf`` (a sighting it cannot explain).
    Unseen: ``unseen="none"`` (the paper) gives no information; ``"negative"`` gives
    ``log P(no detection | m) = frames_in_view_m * log(1 - p_detect)``, with
    ``frames_in_view_m = frames_per_epoch * view_fraction_m``.

    Returns ``(L, nnz)``; ``range_motion_emissions`` (same arguments) gives it per distinct
    motion, ``(L, M)``.
    """
    return motions.scatter(range_motion_emissions(
        motions, view_fraction, n_sightings, sighting_xy, sighting_tau, noise_std=noise_std,
        detect_prob=detect_prob, frames_per_epoch=frames_per_epoch, unseen=unseen,
        false_alarm_logpdf=false_alarm_logpdf))


def range_motion_emissions(motions: Motions, view_fraction: np.ndarray,
                           n_sightings: np.ndarray, sighting_xy: np.ndarray,
                           sighting_tau: np.ndarray, *, noise_std: float, detect_prob: float,
                           frames_per_epoch: float, unseen: str = "none",
                           false_alarm_logpdf: float = -20.0) -> np.ndarray:
    """``range_emissions`` per distinct motion, ``(L, M)``."""
    if unseen not in ("none", "negative"):
        raise ValueError(f"unseen: expected 'none' or 'negative', got {unseen!r}")
    n = np.asarray(n_sightings)
    out_m = np.zeros((len(n), len(view_fraction)))
    visible = view_fraction > 0
    seen = n > 0
    if np.any(seen):
        tau = np.where(np.isfinite(sighting_tau), sighting_tau, 0.5)[seen]
        pos = motions.start[None] + tau[:, None, None] * (motions.end - motions.start)[None]
        var = noise_std**2 / n[seen][:, None]
        d2 = ((sighting_xy[seen][:, None, :] - pos) ** 2).sum(axis=-1)
        ll = -0.5 * d2 / var - np.log(2 * math.pi * var)
        out_m[seen] = np.where(visible[None], ll, false_alarm_logpdf)
    if unseen == "negative" and np.any(~seen):
        log_miss = frames_per_epoch * view_fraction * math.log1p(-min(detect_prob, 1 - 1e-12))
        out_m[~seen] = log_miss[None]
    return out_m
