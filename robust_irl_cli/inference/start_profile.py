"""The E-step with the start distribution profiled out: smoothing under the best ``p0``.

For a policy pi, the windows' likelihood is a mixture over the start state,
``P(o^w) = sum_s p0(s) b_w(s)`` with ``b_w(s) = P(o^w | s_0 = s)``, and the backward
messages do not depend on ``p0``. So one pass backward gives every ``b_w``; the ``p0``
that maximises ``sum_w log P(o^w)`` (over the states ``allowed``, the mixture-weight
problem, concave) is then found without touching the chain again (``best_start``); and
one pass forward from that ``p0``, combined with the stored backward messages, gives the
posterior marginals under it. Cost: one ``smooth`` (the two passes in the other order).

This is what makes the profile likelihood ``F(theta) = max_p0 log P(o | theta, p0)`` as
cheap as ``log P(o | theta, p0)``: by the envelope theorem its gradient is the one at
``(theta, p0*(theta))``, which the marginals returned here give (``irl.marginal``).

Probability space with per-epoch scaling, as ``smoothing``: backward messages are scaled
by their maximum, forward ones normalised. A window where that cannot vouch for the
result (a normaliser below ``kernels.TINY``) is redone in log space.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from typing import NamedTuple

import numpy as np

from ..core.mdp import TabularMDP
from . import kernels, mixing
from .checkpoint import run_calls
from .smoothing import Emissions, Posterior, _log_inputs, _prepare, _scaled_inputs
from .summary import (
    BLOCK_BYTES,
    PosteriorSummary,
    _block,
    summarise,
    summary_prepared,
    window_blocks,
)


class StartProfile(NamedTuple):
    """Smoothing under the best start distribution.

    Attributes:
        posterior: ``Posterior`` under ``initial`` (``transition_counts`` None); batched
            like the input.
        initial: ``p0* (S,)``, the maximiser of ``sum_w log P(o^w | p0)`` over
            distributions on the allowed states.
        log_start_likelihood: ``log b_w(s) = log P(o^w | s_0 = s)`` ``(W, S)`` (``-inf``
            where the observations exclude the start state).
    """

    posterior: Posterior
    initial: np.ndarray
    log_start_likelihood: np.ndarray


def best_start(log_b: np.ndarray, allowed: np.ndarray, guess: np.ndarray | None = None,
               tol: float = 1e-10, max_iter: int = 5_000) -> np.ndarray:
    """``argmax_p sum_w log sum_s p(s) b_w(s)`` over distributions on ``allowed (S,)`` bool,
    from ``log_b (W, S)``: the mixture-weight problem (concave), by sequential quadratic
    programming (``mixing.sqp_weights``: a non-negative least squares per step, Newton's
    step near the maximum) from ``guess`` (uniform on ``allowed`` if None, outside it, or
    zero on every start some window can have come from), until the maximum is certified
    within ``tol`` nats (``mixing.certified_gap``: ``W log max_s g_s`` with the gradient
    ``g_s = mean_w b_w(s) / (p . b_w)``, which is 1 where ``p > 0`` and at most 1 elsewhere
    at the maximum) or rounding stops the ascent. At most ``max_iter`` steps. Returns
    ``(S,)``."""
    b, p = _mixture_inputs(log_b, allowed, guess)
    return _on_allowed(log_b, allowed, mixing.sqp_weights(b, p, tol, max_iter))


def _best_start_squarem(log_b: np.ndarray, allowed: np.ndarray,
                        guess: np.ndarray | None = None, tol: float = 1e-10,
                        max_iter: int = 5_000) -> np.ndarray:
    """``best_start`` by the accelerated EM fixed point it used before
    (``mixing.squarem_weights``), for comparison (tests, benchmarks/bench_start_profile.py):
    stops when a SQUAREM step gains less than ``tol`` nats. Returns ``(S,)``."""
    b, p = _mixture_inputs(log_b, allowed, guess)
    return _on_allowed(log_b, allowed, mixing.squarem_weights(b, p, tol, max_iter))


def _mixture_inputs(log_b, allowed, guess) -> tuple[np.ndarray, np.ndarray]:
    """``b (W, n)`` on the ``n`` allowed states, each row scaled to maximum 1, and the
    start ``p (n,)`` from ``guess`` (see ``best_start``)."""
    allowed = np.asarray(allowed, dtype=bool)
    if not allowed.any():
        raise ValueError("best_start: no allowed start state")
    lb = np.where(allowed, log_b, -np.inf)
    m = np.max(lb, axis=1, keepdims=True)
    if not np.all(np.isfinite(m)):
        bad = int(np.flatnonzero(~np.isfinite(m[:, 0]))[0])
        raise ValueError(f"observations have probability 0 from every allowed start "
                         f"(window {bad})")
    b = np.exp(lb - m)[:, allowed]  # (W, n), each row's maximum 1
    p = None if guess is None else np.asarray(guess, dtype=np.float64)[allowed]
    if p is None or not np.all(p >= 0) or p.sum() <= 0 or np.any(b @ p <= 0):
        # (a warm start whose zeros cover every start some window can have come from
        # explains that window with probability 0: the objective is -inf there)
        p = np.full(b.shape[1], 1.0 / b.shape[1])
    return b, p / p.sum()


def _on_allowed(log_b: np.ndarray, allowed: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``p (n,)`` on the allowed states as ``(S,)``, zero elsewhere."""
    out = np.zeros(log_b.shape[1])
    out[np.asarray(allowed, dtype=bool)] = p
    return out


def _scaled_backward(b, le, shift, pi, beta, stored, ok) -> tuple[np.ndarray, np.ndarray]:
    """Backward messages scaled by their maximum into ``beta (W, L, S*A)`` (or None: not
    kept); returns the log scales ``(W, L)`` (shift plus log maximum per epoch) and
    ``beta_0 (W, S*A)``. ``b_w(s) = exp(sum_i scale_wi) u_0^w(s)`` with
    ``u_0 = sum_a pi_0 beta_0``. Clears ``ok`` where the messages vanish."""
    w_count, length, _ = le.shape
    s_count, a_count = pi.shape[1:]
    u = np.ones((w_count, s_count))
    log_scale = shift.copy()
    for i in range(length - 1, -1, -1):
        kernels._load(b, le, shift, stored, i)
        v = (b.by_row @ u.ravel()).reshape(w_count, -1)
        c = kernels._guard(v.max(axis=1), ok)
        v /= c[:, None]
        log_scale[:, i] += np.log(c)
        if beta is not None:
            beta[:, i] = v
        u = np.einsum("wsa,sa->ws", v.reshape(w_count, s_count, a_count), pi[i])
    return log_scale, v


def _start_likelihood(beta0: np.ndarray, pi0: np.ndarray, log_scale: np.ndarray) -> np.ndarray:
    """``log b_w (W, S)`` from the scaled ``beta_0 (W, S*A)`` and the scales ``(W, L)``."""
    w_count = beta0.shape[0]
    u0 = np.einsum("wsa,sa->ws", beta0.reshape(w_count, *pi0.shape), pi0)
    return kernels.log_nonneg(u0) + log_scale.sum(axis=1)[:, None]


def _scaled_forward(b, le, shift, pi, p0, beta, stored, log_scale, ok) -> np.ndarray:
    """Overwrite ``beta (W, L, S*A)`` with the marginals ``gamma_i ∝ alpha_i beta_i`` under
    ``p0 (S,)``; returns ``log P(o^w) (W,)`` from the forward normalisers. Clears ``ok``
    where a normaliser falls below ``kernels.TINY``."""
    w_count, length, _ = le.shape
    s_count = pi.shape[1]
    alpha = np.repeat((p0[:, None] * pi[0]).reshape(1, -1), w_count, axis=0)
    loglik = log_scale[:, -1].copy()
    for i in range(length):
        g = beta[:, i]
        np.multiply(g, alpha, out=g)
        total = kernels._guard(g.sum(axis=1), ok)
        g /= total[:, None]
        if i == length - 1:
            loglik += np.log(total)
            break
        kernels._load(b, le, shift, stored, i)
        pred = (b.by_next @ alpha.ravel()).reshape(w_count, s_count)
        c = kernels._guard(pred.sum(axis=1), ok)
        pred /= c[:, None]
        loglik += np.log(c) + shift[:, i]
        alpha = (pred[:, :, None] * pi[i + 1]).reshape(w_count, -1)
    return loglik


def _log_space_start_likelihood(mdp, prep, windows) -> np.ndarray:
    """``log b_w (n, S)`` for the given windows, in log space (smoothing under a uniform
    start: ``b_w(s) = P_u(o^w) P_u(s_0 = s | o^w) / u(s)``)."""
    log_pi, _ = _log_inputs(prep)
    s_count = mdp.num_states
    log_u = np.full(s_count, -np.log(s_count))
    marg, ll, _ = kernels.log_smooth(kernels.support(mdp), prep.log_e[windows], log_pi, log_u,
                                     windows, False)
    start = marg[:, 0].reshape(len(windows), s_count, -1).sum(axis=2)
    return kernels.log_nonneg(start) - log_u + ll[:, None]


def smooth_best_start(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray | Emissions,
    allowed: np.ndarray | None = None,
    guess: np.ndarray | None = None,
    threads: int = 1,
) -> StartProfile:
    """Posterior marginals under the start distribution that maximises the likelihood.

    Args:
        mdp, policy, log_emissions: as ``smoothing.smooth``.
        allowed: ``(S,)`` bool, the states ``p0`` may give mass to (default: those of
            ``mdp.initial``).
        guess: a start for ``best_start``'s fixed point (e.g. the last fit step's p0).
        threads: the windows split among this many threads for both passes (the same
            result to the last bit for any number).

    A window is trusted to the scaled passes when neither loses its normaliser and the
    forward pass's ``log P(o^w)`` agrees with ``log sum_s p0(s) b_w(s)`` from the backward
    one (to 1e-9 relative: a backward message that underflowed where the forward mass
    went shows there); any other window is redone in log space, and ``p0`` solved again.
    """
    allowed = mdp.initial > 0 if allowed is None else np.asarray(allowed, dtype=bool)
    return _best_start_prepared(mdp, _prepare(mdp, policy, log_emissions, None), allowed,
                                guess, threads)


def _best_start_prepared(mdp, prep, allowed: np.ndarray, guess, threads: int) -> StartProfile:
    """``smooth_best_start`` on inputs checked by ``smoothing._prepare``."""
    w_count, length, _ = prep.log_e.shape
    in_log_space = np.zeros(w_count, dtype=bool)
    log_b_log = np.zeros((w_count, mdp.num_states))  # rows of windows in log space
    with ThreadPoolExecutor(threads) if threads > 1 and w_count > 1 else nullcontext() as pool:
        while True:
            marg, log_b, p0, ok = _scaled_passes(mdp, prep, allowed, guess, in_log_space,
                                                 log_b_log, pool, threads)
            newly = ~ok & ~in_log_space
            if not newly.any():
                break
            log_b_log[newly] = _log_space_start_likelihood(mdp, prep, np.flatnonzero(newly))
            in_log_space |= newly
    if in_log_space.any():
        redo = np.flatnonzero(in_log_space)
        log_pi, log_p0 = _log_inputs(prep._replace(p0=p0))
        marg[redo] = kernels.log_smooth(kernels.support(mdp), prep.log_e[redo], log_pi,
                                        log_p0, redo, False)[0]
    with np.errstate(divide="ignore"):
        loglik = _logsumexp_rows(log_b + np.log(p0))
    marg = marg.reshape(w_count, length, mdp.num_states, mdp.num_actions)
    if not prep.batched:
        return StartProfile(Posterior(marg[0], float(loglik[0]), None), p0, log_b[0])
    return StartProfile(Posterior(marg, loglik, None), p0, log_b)


def _scaled_passes(mdp, prep, allowed, guess, in_log_space, log_b_log, pool=None, threads=1):
    """Backward, best start, forward in probability space; windows ``in_log_space`` take
    their ``log b`` from ``log_b_log``; the windows split among the ``pool``'s threads.
    Returns ``(marg, log_b, p0, ok)``."""
    w_count, length, _ = prep.log_e.shape
    marg = np.empty((w_count, length, mdp.num_states * mdp.num_actions))
    ok = np.ones(w_count, dtype=bool)
    parts = [slice(0, w_count)] if pool is None else window_blocks(w_count, 1,
                                                                   -(-w_count // threads))
    limit = None if pool is None else kernels.STORE_BYTES // threads
    subs = [_block(mdp, prep, part)._replace(store_bytes=limit) for part in parts]
    inputs: list = [None] * len(parts)
    log_scale = np.empty((w_count, length))
    beta0 = np.empty((w_count, marg.shape[2]))

    def backward(k: int) -> None:
        inputs[k] = b, shift, stored = _scaled_inputs(mdp, subs[k])
        part = parts[k]
        log_scale[part], beta0[part] = _scaled_backward(b, subs[k].log_e, shift, subs[k].pi,
                                                        marg[part], stored, ok[part])

    run_calls(pool, [(backward, k) for k in range(len(parts))])
    log_b = _start_likelihood(beta0, prep.pi[0], log_scale)
    if (~ok & ~in_log_space).any():  # their log b first: p0 depends on every window's
        return marg, log_b, None, ok
    log_b[in_log_space] = log_b_log[in_log_space]
    p0 = best_start(log_b, allowed, guess)
    forward_ll = np.empty(w_count)

    def forward(k: int) -> None:
        b, shift, stored = inputs[k]
        part = parts[k]
        forward_ll[part] = _scaled_forward(b, subs[k].log_e, shift, subs[k].pi, p0, marg[part],
                                           stored, log_scale[part], ok[part])

    run_calls(pool, [(forward, k) for k in range(len(parts))])
    with np.errstate(divide="ignore"):
        mixture_ll = _logsumexp_rows(log_b + np.log(p0))
    ok &= np.abs(forward_ll - mixture_ll) <= 1e-9 * np.maximum(1.0, np.abs(mixture_ll))
    return marg, log_b, p0, ok


def _logsumexp_rows(x: np.ndarray) -> np.ndarray:
    m = np.max(x, axis=1)
    return m + np.log(np.exp(x - m[:, None]).sum(axis=1))


class StartSummary(NamedTuple):
    """``StartProfile`` with the posterior reduced to a ``summary.PosteriorSummary``."""

    summary: PosteriorSummary
    initial: np.ndarray
    log_start_likelihood: np.ndarray


def best_start_summary(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray | Emissions,
    allowed: np.ndarray | None = None,
    guess: np.ndarray | None = None,
    block_bytes: int = BLOCK_BYTES,
    threads: int = 1,
) -> StartSummary:
    """``smooth_best_start`` reduced to what a fit uses, in bounded memory (``summary``).

    When all windows' marginals fit ``block_bytes`` this is ``smooth_best_start``
    summarised. Otherwise two sweeps over blocks of windows: backward passes that keep
    only ``log b_w``, then, under the best ``p0``, ``smooth_summary``'s passes; a window
    whose forward ``log P(o^w)`` disagrees with ``log sum_s p0(s) b_w(s)`` (to 1e-9
    relative) gets its ``log b_w`` again in log space, and ``p0`` is solved again.
    """
    allowed = mdp.initial > 0 if allowed is None else np.asarray(allowed, dtype=bool)
    prep = _prepare(mdp, policy, log_emissions, None)
    w_count, length, _ = prep.log_e.shape
    window_bytes = length * mdp.num_states * mdp.num_actions * 8
    if w_count * window_bytes <= block_bytes:  # the inputs are checked once, here
        profile = _best_start_prepared(mdp, prep, allowed, guess, threads)
        return StartSummary(summarise(profile.posterior), profile.initial,
                            np.atleast_2d(profile.log_start_likelihood))
    log_b, in_log_space = _blocked_start_likelihood(mdp, prep, window_bytes, block_bytes)
    while True:
        p0 = best_start(log_b, allowed, guess)
        summary = summary_prepared(mdp, prep._replace(p0=p0), block_bytes=block_bytes,
                                   threads=threads)
        with np.errstate(divide="ignore"):
            mixture = _logsumexp_rows(log_b + np.log(p0))
        bad = (np.abs(summary.log_likelihood - mixture)
               > 1e-9 * np.maximum(1.0, np.abs(mixture))) & ~in_log_space
        if not bad.any():
            return StartSummary(summary._replace(log_likelihood=mixture), p0, log_b)
        log_b[bad] = _log_space_start_likelihood(mdp, prep, np.flatnonzero(bad))
        in_log_space |= bad


def start_log_likelihood(mdp: TabularMDP, policy: np.ndarray,
                         log_emissions: np.ndarray | Emissions,
                         block_bytes: int = BLOCK_BYTES) -> np.ndarray:
    """``log b_w(s) = log P(o^w | s_0 = s)`` ``(W, S)`` under ``policy``: backward passes
    only (no forward pass, no marginals), in bounded memory; ``-inf`` where the observations
    exclude the start state. What a sampler over theta needs per proposal: the windows'
    likelihood under any start distribution is then ``logsumexp_s(log p0(s) + log b_w(s))``."""
    prep = _prepare(mdp, policy, log_emissions, None)
    window_bytes = prep.log_e.shape[1] * mdp.num_states * mdp.num_actions * 8
    return _blocked_start_likelihood(mdp, prep, window_bytes, block_bytes)[0]


def _blocked_start_likelihood(mdp, prep, window_bytes: int, block_bytes: int):
    """``(log b_w (W, S), in_log_space (W,) bool)`` by scaled backward passes over blocks
    of windows (``beta_0`` kept, no messages stored), log space where those fail."""
    w_count = prep.log_e.shape[0]
    log_b = np.empty((w_count, mdp.num_states))
    ok = np.ones(w_count, dtype=bool)
    for block in window_blocks(w_count, window_bytes, block_bytes):
        sub = _block(mdp, prep, block)
        b, shift, stored = _scaled_inputs(mdp, sub)
        log_scale, beta0 = _scaled_backward(b, sub.log_e, shift, sub.pi, None, stored,
                                            ok[block])
        log_b[block] = _start_likelihood(beta0, sub.pi[0], log_scale)
    redo = ~ok
    if redo.any():
        log_b[redo] = _log_space_start_likelihood(mdp, prep, np.flatnonzero(redo))
    return log_b, redo
