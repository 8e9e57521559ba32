"""Tiny random MDPs and brute-force enumeration over every trajectory, for exact tests."""

from __future__ import annotations

import itertools

import numpy as np

from robust_irl_cli.core.mdp import TabularMDP


def random_mdp(rng: np.random.Generator, s: int, a: int, k: int, deterministic: bool = False,
               sparsity: float = 0.3) -> TabularMDP:
    if deterministic:
        t = np.zeros((s, a, s))
        t[np.arange(s)[:, None], np.arange(a)[None, :], rng.integers(0, s, size=(s, a))] = 1.0
    else:
        t = rng.random((s, a, s)) * (rng.random((s, a, s)) > sparsity)
        t[..., 0] += 1e-3  # every row has some mass
        t /= t.sum(axis=2, keepdims=True)
    phi = rng.random((s, a, k)) < 0.5
    p0 = rng.random(s) + 0.1
    return TabularMDP(t, phi.astype(float), p0 / p0.sum())


def enumerate_trajectories(mdp: TabularMDP, policy: np.ndarray, horizon: int, initial=None):
    """Yield (states (H+1,), actions (H,), probability) for every trajectory of length H."""
    t = mdp.dense_transitions()
    p0 = mdp.initial if initial is None else initial
    s_count, a_count = mdp.num_states, mdp.num_actions
    for states in itertools.product(range(s_count), repeat=horizon + 1):
        for actions in itertools.product(range(a_count), repeat=horizon):
            p = p0[states[0]]
            for i in range(horizon):
                pi = policy[i] if policy.ndim == 3 else policy
                p *= pi[states[i], actions[i]] * t[states[i], actions[i], states[i + 1]]
            if p > 0:
                yield np.array(states), np.array(actions), p
