"""Many reward weights at once: soft policies and start likelihoods for a batch of thetas.

A sampler proposes several thetas that do not depend on one another (an ensemble's half
step); evaluating them together costs about one evaluation's Python overhead, which at the
sizes of a floor plan is most of the cost. Same maths as ``core.planning.soft_backup`` and
``inference.start_profile.start_log_likelihood``, with a leading batch axis B:

* ``soft_policies``: ``Q_i = r + T V_{i+1}``, ``V_i = logsumexp_a Q_i``,
  ``pi_i = exp(Q_i - V_i)`` for every theta, ``(B, H, S, A)``.
* ``start_log_likelihoods``: the scaled backward pass ``beta_i = D_i (pi_{i+1} . beta_{i+1})``
  with one sparse product per epoch for all B x W messages, ``log b (B, W, S)``. A
  theta whose messages lose their normaliser is redone alone by
  ``start_profile.start_log_likelihood`` (its log-space fallback).
"""

from __future__ import annotations

import numpy as np

from ..core.mdp import TabularMDP
from . import kernels
from .smoothing import Emissions, prepare_emissions
from .start_profile import start_log_likelihood


def soft_policies(mdp: TabularMDP, thetas: np.ndarray, horizon: int) -> np.ndarray:
    """The soft policies ``(B, H, S, A)`` of ``thetas (B, K)`` over ``horizon`` epochs."""
    thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    s_count, a_count = mdp.num_states, mdp.num_actions
    r = np.einsum("sak,bk->bsa", mdp.features, thetas)
    policy = np.empty((len(thetas), horizon, s_count, a_count))
    v_next = np.zeros((s_count, len(thetas)))
    for i in range(horizon - 1, -1, -1):
        q = r + (mdp.transitions @ v_next).T.reshape(len(thetas), s_count, a_count)
        m = q.max(axis=2, keepdims=True)
        e = np.exp(q - m)
        total = e.sum(axis=2, keepdims=True)
        policy[:, i] = e / total
        v_next = (m + np.log(total))[:, :, 0].T
    return policy


def start_log_likelihoods(mdp: TabularMDP, policies: np.ndarray,
                          log_emissions: np.ndarray | Emissions) -> np.ndarray:
    """``log b_w(s) = log P(o^w | s_0 = s)`` ``(B, W, S)`` under each of ``policies
    (B, L, S, A)``."""
    em = prepare_emissions(mdp, log_emissions)
    batch = policies.shape[0]
    w_count, length, _ = em.log_e.shape
    s_count, a_count = mdp.num_states, mdp.num_actions
    b = em.blocks
    u = np.ones((batch, w_count, s_count))
    log_scale = np.zeros((batch, w_count))
    ok = np.ones(batch * w_count, dtype=bool)
    for i in range(length - 1, -1, -1):
        kernels._load(b, em.log_e, em.shift, em.factors, i)
        v = (b.by_row @ u.reshape(batch, -1).T).T.reshape(batch * w_count, -1)
        c = kernels._guard(v.max(axis=1), ok)
        v /= c[:, None]
        log_scale += np.log(c).reshape(batch, w_count) + em.shift[:, i]
        u = np.einsum("bwsa,bsa->bws", v.reshape(batch, w_count, s_count, a_count),
                      policies[:, i])
    out = kernels.log_nonneg(u) + log_scale[:, :, None]
    for j in np.flatnonzero(~ok.reshape(batch, w_count).all(axis=1)):
        out[j] = start_log_likelihood(mdp, policies[j], em)
    return out
