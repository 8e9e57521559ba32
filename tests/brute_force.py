"""Brute-force enumeration of all hidden chains on tiny MDPs (test helper).

Enumerates every ``z = ((s_0,a_0), ..., (s_{L-1},a_{L-1}))`` and every final state
``s_L`` and evaluates the joint of docs/design.md directly with dense arrays, so it shares
no code with the smoother.
"""

from __future__ import annotations

import itertools

import numpy as np

from robust_irl_cli.core.mdp import TabularMDP


def random_mdp(rng: np.random.Generator, s: int, a: int, k: int = 3, deterministic=False,
               sparsity: float = 0.4) -> TabularMDP:
    """A random MDP with some zero transitions (so the support matters)."""
    if deterministic:
        t = np.zeros((s, a, s))
        t[np.arange(s)[:, None], np.arange(a)[None], rng.integers(0, s, (s, a))] = 1.0
    else:
        t = rng.random((s, a, s)) + 0.05
        t[rng.random((s, a, s)) < sparsity] = 0.0
        for i in range(s):
            for j in range(a):
                if t[i, j].sum() == 0:
                    t[i, j, rng.integers(s)] = 1.0
        t /= t.sum(axis=2, keepdims=True)
    phi = (rng.random((s, a, k)) < 0.5).astype(float)
    p0 = rng.random(s) + 0.1
    return TabularMDP(t, phi, p0 / p0.sum())


def random_policy(rng, s, a, length=None):
    shape = (s, a) if length is None else (length, s, a)
    p = rng.random(shape) + 0.05
    return p / p.sum(axis=-1, keepdims=True)


def chains(mdp: TabularMDP, length: int):
    """All (states (L,), actions (L,)) pairs."""
    sa = list(itertools.product(range(mdp.num_states), range(mdp.num_actions)))
    for z in itertools.product(sa, repeat=length):
        yield np.array([x[0] for x in z]), np.array([x[1] for x in z])


def joint(mdp, policy, dense_log_e, initial, states, actions) -> float:
    """``P(z, o)`` with ``s_L`` summed out; ``dense_log_e (L, S, A, S)``."""
    t = mdp.dense_transitions()
    length = len(states)
    pi = np.broadcast_to(policy, (length,) + policy.shape[-2:]) if policy.ndim == 2 else policy
    p = initial[states[0]]
    for i in range(length):
        s, a = states[i], actions[i]
        p *= pi[i, s, a]
        if i + 1 < length:
            s2 = states[i + 1]
            p *= t[s, a, s2] * np.exp(dense_log_e[i, s, a, s2])
        else:
            p *= float(np.sum(t[s, a] * np.exp(dense_log_e[i, s, a])))
    return p


def enumerate_posterior(mdp, policy, dense_log_e, initial):
    """Exact marginals ``(L, S, A)``, log P(o), transition counts ``(S, A, S)``, best chain."""
    length = dense_log_e.shape[0]
    t = mdp.dense_transitions()
    s_count, a_count = mdp.num_states, mdp.num_actions
    marg = np.zeros((length, s_count, a_count))
    trans = np.zeros((s_count, a_count, s_count))
    total = 0.0
    best, best_p = None, -1.0
    for states, actions in chains(mdp, length):
        p = joint(mdp, policy, dense_log_e, initial, states, actions)
        total += p
        if p > best_p:
            best, best_p = (states, actions), p
        marg[np.arange(length), states, actions] += p
        for i in range(length - 1):
            trans[states[i], actions[i], states[i + 1]] += p
        # last epoch: P(s_L | z, o) ∝ T e
        s, a = states[-1], actions[-1]
        w = t[s, a] * np.exp(dense_log_e[-1, s, a])
        trans[s, a] += p * w / w.sum()
    return marg / total, np.log(total), trans / total, best, np.log(best_p)


def dense_forward_backward(mdp, policy, dense_log_e, initial):
    """A textbook scaled forward-backward on the joint chain z = (s, a), with dense
    ``(S*A, S*A)`` epoch matrices ``M_i[z, z'] = T(s'|z) e_i(z, s') pi_{i+1}(a'|s')`` (each
    epoch's emissions shifted by their max, added back to the log-likelihood).
    Returns marginals ``(L, S, A)`` and log P(o)."""
    t = mdp.dense_transitions()
    s_count, a_count = mdp.num_states, mdp.num_actions
    length = dense_log_e.shape[0]
    pi = np.broadcast_to(policy, (length, s_count, a_count)) if policy.ndim == 2 else policy
    shifts = dense_log_e.reshape(length, -1).max(axis=1)
    e = np.exp(dense_log_e - shifts[:, None, None, None]) * t[None]  # (L, S, A, S)
    mats = [(e[i][:, :, :, None] * pi[i + 1][None, None]).reshape(s_count * a_count, -1)
            for i in range(length - 1)]
    last = e[-1].sum(axis=2).ravel()
    alpha = np.empty((length, s_count * a_count))
    a = (initial[:, None] * pi[0]).ravel()
    loglik = float(shifts.sum())
    for i in range(length):
        c = a.sum()
        alpha[i] = a / c
        loglik += np.log(c)
        if i + 1 < length:
            a = alpha[i] @ mats[i]
    loglik += np.log(alpha[-1] @ last)
    beta = np.empty_like(alpha)
    b = last / last.sum()
    beta[-1] = b
    for i in range(length - 2, -1, -1):
        b = mats[i] @ beta[i + 1]
        beta[i] = b / b.sum()
    gamma = alpha * beta
    gamma /= gamma.sum(axis=1, keepdims=True)
    return gamma.reshape(length, s_count, a_count), loglik
