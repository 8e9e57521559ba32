"""Sampling trajectories from a policy in a tabular MDP (vectorised over trajectories)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .mdp import TabularMDP


class Trajectories(NamedTuple):
    """Sampled trajectories.

    Attributes:
        states: ``(N, H+1)`` int, ``s_0 .. s_H``.
        actions: ``(N, H)`` int, ``a_0 .. a_{H-1}``.
    """

    states: np.ndarray
    actions: np.ndarray


def _sample_rows(probs_cum: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Index of the first cumulative probability above ``u`` per row; ``probs_cum (N, A)``."""
    idx = (probs_cum < u[:, None] * probs_cum[:, -1:]).sum(axis=1)
    return np.minimum(idx, probs_cum.shape[1] - 1)


def sample_next_states(mdp: TabularMDP, states: np.ndarray, actions: np.ndarray,
                       rng: np.random.Generator) -> np.ndarray:
    """Draw ``s' ~ T(. | s, a)`` for each pair (vectorised over the CSR rows)."""
    t = mdp.transitions
    rows = states * mdp.num_actions + actions
    cum = np.cumsum(t.data)
    start = t.indptr[rows]
    end = t.indptr[rows + 1]
    base = np.where(start > 0, cum[np.maximum(start - 1, 0)], 0.0)
    target = base + rng.random(len(rows)) * (cum[end - 1] - base)
    j = np.searchsorted(cum, target, side="right")
    return t.indices[np.clip(j, start, end - 1)].astype(np.int64)


def sample_trajectories(
    mdp: TabularMDP,
    policy: np.ndarray,
    count: int,
    rng: np.random.Generator,
    horizon: int | None = None,
    initial: np.ndarray | None = None,
) -> Trajectories:
    """Draw ``count`` trajectories; ``policy`` is ``(H, S, A)`` time-varying or ``(S, A)``
    stationary (then ``horizon`` is required); starts from ``initial`` (default the MDP's)."""
    policy = np.asarray(policy, dtype=np.float64)
    if policy.ndim == 3:
        horizon = policy.shape[0]
    elif horizon is None:
        raise ValueError("sample_trajectories: a stationary policy needs a horizon")
    p0 = mdp.initial if initial is None else np.asarray(initial, dtype=np.float64)
    states = np.empty((count, horizon + 1), dtype=np.int64)
    actions = np.empty((count, horizon), dtype=np.int64)
    states[:, 0] = _sample_rows(np.cumsum(np.broadcast_to(p0, (count, len(p0))), axis=1),
                                rng.random(count))
    for i in range(horizon):
        pi = policy[i] if policy.ndim == 3 else policy
        s = states[:, i]
        actions[:, i] = _sample_rows(np.cumsum(pi[s], axis=1), rng.random(count))
        states[:, i + 1] = sample_next_states(mdp, s, actions[:, i], rng)
    return Trajectories(states, actions)


def feature_counts(mdp: TabularMDP, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """``mean_w sum_i phi(s_i^w, a_i^w)``, ``(K,)``, for ``states, actions (W, L)`` (or ``(L,)``).

    ``states`` may have one more column (``s_L``), which is ignored.
    """
    states, actions = check_trajectories(mdp, states, actions)
    return mdp.features[states, actions].sum(axis=1).mean(axis=0)


def check_trajectories(mdp, states, actions) -> tuple[np.ndarray, np.ndarray]:
    """Validated ``(states (W, L), actions (W, L))``; ``states`` may carry ``s_L``, dropped."""
    states = np.atleast_2d(np.asarray(states))
    actions = np.atleast_2d(np.asarray(actions))
    length = actions.shape[1]
    if states.shape[0] != actions.shape[0] or states.shape[1] not in (length, length + 1):
        raise ValueError(
            f"states {states.shape} and actions {actions.shape}: expected (W, L) or (W, L+1) "
            "states for (W, L) actions"
        )
    states = states[:, :length]
    for name, arr, n in (("states", states, mdp.num_states), ("actions", actions, mdp.num_actions)):
        if not np.issubdtype(arr.dtype, np.integer) or arr.min() < 0 or arr.max() >= n:
            raise ValueError(f"{name}: expected integers in [0, {n})")
    return states, actions
