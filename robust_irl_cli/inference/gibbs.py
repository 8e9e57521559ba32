"""The paper's Gibbs E-step (Algorithm 3): sample the hidden chain node by node.

The chain ``z_i = (s_i, a_i)`` has the joint of ``estep`` (docs/design.md). Node ``z_i``'s
full conditional depends only on its Markov blanket ``z_{i-1}, z_{i+1}`` and the
emissions of epochs ``i-1`` and ``i``::

    P(z_i = (s,a) | rest) ∝ [i = 0:  p0(s)                                   ]
                            [i > 0:  T(s|s_{i-1},a_{i-1}) e_{i-1}(s_{i-1},a_{i-1},s)]
                          * pi_i(a|s)
                          * [i < L-1: T(s_{i+1}|s,a) e_i(s,a,s_{i+1})            ]
                            [i = L-1: f_{L-1}(s,a) = sum_s' T(s'|s,a) e_{L-1}(s,a,s')]

For ``i > 0`` the candidates are only the successors of ``(s_{i-1}, a_{i-1})`` on the
support, times all actions, so a node costs O(max row nnz * A), not O(S * A).

Schedule: one *sweep* resamples every node once: first all even epochs, then all
odd epochs, and all windows at once. Nodes of equal parity are conditionally
independent given the others (the chain is first-order), so updating them together
draws each from its exact full conditional: this is a (blocked) Gibbs sampler with
the same stationary law as the node-at-a-time Algorithm 3.

Estimate and stopping rule: the first ``burn_in`` sweeps are discarded. After sweep
``t`` of the kept ones, ``f_t = mean_w sum_i phi(s_i^w, a_i^w)`` (K,) and the running
average is ``m_t = (1/t) sum_{u<=t} f_u``. Its relative move over that sweep is
``delta_t = ||m_t - m_{t-1}||_1 / ||m_t||_1`` (0 if both vanish), defined for t >= 2.
Sampling stops, converged, at the first sweep where ``delta_t < threshold`` held for
``patience`` consecutive kept sweeps; or, not converged, after ``max_sweeps`` sweeps
(burn-in included). Since ``delta_t ≈ |f_t - m_{t-1}| / (t |m_t|)``, the number of
sweeps grows like ``1 / threshold``.

Randomness comes only from ``np.random.default_rng(seed)``: same inputs and seed,
same result.

Limitation (inherent to single-site Gibbs, not to this implementation): with
near-deterministic, sparse transitions such as the patrol domain's, a node's
neighbours often leave it one or two admissible values, so the chain moves between
trajectories that differ in several consecutive states only very slowly, if at all.
The estimate then depends on the initial chain and the stopping rule cannot notice
(on patrol, 4 windows x 10 epochs, 20,000 sweeps from the Viterbi chain and from a
prior draw disagreed by about 30% in feature expectation, with batch-means standard
errors of 2-4%). On small, well-connected MDPs it converges to the exact
expectation (tests/test_gibbs.py). ``estep.smooth`` has no such problem, nor has the
blocked sampler ``ffbs``, which draws whole windows exactly (kept apart: this module is
what ``--estep gibbs`` reproduces of the paper).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, NamedTuple

import numpy as np

from ..core.mdp import TabularMDP
from .smoothing import check_initial, last_epoch_log_factor, policy_per_epoch, support_log_emissions

Init = Literal["viterbi", "prior"]


class GibbsResult(NamedTuple):
    """Outcome of ``gibbs_feature_expectations``.

    Attributes:
        feature_expectation: ``m_T``, the running average of ``mean_w sum_i phi``, ``(K,)``
            (the Monte Carlo estimate of ``estep.expected_feature_counts``).
        sweeps: sweeps run, burn-in included.
        converged: whether the stopping rule fired before ``max_sweeps``.
        marginals: empirical ``P(s_i=s, a_i=a | o)`` over the kept sweeps,
            ``(W, L, S, A)`` (``(L, S, A)`` for one window).
        sweep_features: ``f_t`` of every kept sweep, ``(T, K)`` (for batch-means errors).
        states, actions: the last sample of the chain, ``(W, L)`` int (``(L,)`` for one
            window); pass them as ``init`` to continue the chain (EM does, between iterations).
    """

    feature_expectation: np.ndarray
    sweeps: int
    converged: bool
    marginals: np.ndarray
    sweep_features: np.ndarray
    states: np.ndarray
    actions: np.ndarray


class RunningAverage:
    """The running average ``m_t`` of per-sweep features and the stopping rule (module
    docstring): ``add(sweep, f_t)`` returns True once ``delta < threshold`` held for
    ``patience`` consecutive kept sweeps; ``callback(sweep, delta)`` is called from t = 2."""

    def __init__(self, k: int, threshold: float, patience: int,
                 callback: Callable[[int, float], None] | None = None) -> None:
        self.mean = np.zeros(k)
        self.trace: list[np.ndarray] = []
        self.threshold, self.patience, self.callback = threshold, patience, callback
        self.calm, self.converged = 0, False

    def add(self, sweep: int, f: np.ndarray) -> bool:
        self.trace.append(f)
        t = len(self.trace)
        previous, self.mean = self.mean, self.mean + (f - self.mean) / t
        if t >= 2:
            norm = np.abs(self.mean).sum()
            move = np.abs(self.mean - previous).sum()
            delta = move / norm if norm > 0 else (0.0 if move == 0 else np.inf)
            self.calm = self.calm + 1 if delta < self.threshold else 0
            if self.callback is not None:
                self.callback(sweep, float(delta))
            self.converged = self.calm >= self.patience
        return self.converged


class _Model(NamedTuple):
    """Precomputed model pieces in log space (internal)."""

    log_e: np.ndarray  # (W, L, nnz)
    log_pi: np.ndarray  # (L, S, A)
    log_p0: np.ndarray  # (S,)
    log_t: np.ndarray  # (nnz,)
    s_next: np.ndarray  # (nnz,)
    indptr: np.ndarray  # (S*A+1,)
    keys: np.ndarray  # (nnz,) row * S + s', strictly increasing
    log_f_last: np.ndarray  # (W, S*A)
    num_states: int
    num_actions: int
    out_width: int  # max nonzeros of a row (s, a)
    in_indptr: np.ndarray  # (S+1,) predecessors of s' are in_rows[in_indptr[s']:in_indptr[s'+1]]
    in_rows: np.ndarray  # (nnz,) predecessor rows s*A+a, grouped by s'
    in_support: np.ndarray  # (nnz,) their support index j
    in_width: int  # max number of predecessors of a state


def _model(mdp, policy, log_emissions, initial) -> tuple[_Model, bool]:
    le, batched = support_log_emissions(mdp, log_emissions)
    with np.errstate(divide="ignore"):
        log_pi = np.log(policy_per_epoch(mdp, policy, le.shape[1]))
        log_p0 = np.log(check_initial(mdp, initial))
    t = mdp.transitions
    s, a, s_next = mdp.support()
    keys = (s * mdp.num_actions + a) * mdp.num_states + s_next
    tt = mdp.transitions_t  # (S, S*A): row s' lists the (s, a) leading to it
    in_rows = tt.indices.astype(np.int64)
    in_next = np.repeat(np.arange(mdp.num_states), np.diff(tt.indptr))
    in_support = np.searchsorted(keys, in_rows * mdp.num_states + in_next)
    model = _Model(le, log_pi, log_p0, np.log(t.data), s_next, t.indptr, keys,
                   last_epoch_log_factor(mdp, le[:, -1]), mdp.num_states, mdp.num_actions,
                   int(np.max(np.diff(t.indptr))), tt.indptr, in_rows, in_support,
                   max(1, int(np.max(np.diff(tt.indptr)))))
    return model, batched


def _log_edge(model: _Model, rows: np.ndarray, s_next: np.ndarray, w: np.ndarray,
              epoch: np.ndarray) -> np.ndarray:
    """``log T(s'|row) + log e_epoch(row, s')`` for matching-shape index arrays; -inf off
    the support."""
    key = rows * model.num_states + s_next
    j = np.searchsorted(model.keys, key)
    jc = np.minimum(j, len(model.keys) - 1)
    ok = model.keys[jc] == key
    vals = model.log_t[jc] + model.log_e[w, epoch, jc]
    return np.where(ok, vals, -np.inf)


def _candidates(model: _Model, z: np.ndarray, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Candidate values and unnormalised log full conditionals of ``z[:, nodes]``.

    Returns ``(cand (W, n, C) int values s*A+a, logw (W, n, C))``, padded with -inf.
    ``nodes`` must not contain 0 together with others: node 0 has its own candidate set
    (the predecessors of ``s_1``; every ``(s, a)`` when L = 1).
    """
    w_count, length = z.shape
    a_count, s_count = model.num_actions, model.num_states
    n = len(nodes)
    w_idx = np.arange(w_count)[:, None, None]
    if n == 1 and nodes[0] == 0 and length > 1:
        return _first_node(model, z)
    if n == 1 and nodes[0] == 0:  # L = 1: every (s, a), then the last-epoch factor
        cand_s = np.repeat(np.arange(s_count), a_count)[None, None, :].repeat(w_count, 0)
        cand_a = np.tile(np.arange(a_count), s_count)[None, None, :].repeat(w_count, 0)
        logw = (model.log_p0[:, None] + model.log_pi[0]).ravel()[None, None, :]
        logw = np.broadcast_to(logw, cand_s.shape)
    else:
        prev = z[:, nodes - 1]  # (W, n) rows of the previous node
        start = model.indptr[prev]
        width = model.out_width
        k = np.arange(width)
        j = start[..., None] + k  # (W, n, m)
        valid = k < (model.indptr[prev + 1] - start)[..., None]
        j = np.where(valid, j, start[..., None])
        entry = model.log_t[j] + model.log_e[w_idx, (nodes - 1)[None, :, None], j]
        entry = np.where(valid, entry, -np.inf)
        s_c = model.s_next[j]
        cand_s = np.repeat(s_c, a_count, axis=2)  # (W, n, m*A)
        cand_a = np.tile(np.arange(a_count), width)[None, None, :] + 0 * cand_s
        logw = (np.repeat(entry, a_count, axis=2)
                + model.log_pi[nodes[None, :, None], cand_s, cand_a])
    cand = cand_s * a_count + cand_a
    epochs = np.broadcast_to(nodes[None, :, None], cand.shape)
    last = epochs == length - 1
    w_b = np.broadcast_to(w_idx, cand.shape)
    nxt = np.where(last, 0, np.minimum(epochs + 1, length - 1))
    nxt_state = z[w_b, nxt] // a_count
    ahead = np.where(
        last,
        model.log_f_last[w_b, cand],
        _log_edge(model, cand, nxt_state, w_b, epochs),
    )
    return cand, logw + ahead


def _first_node(model: _Model, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Node 0 when L > 1: the candidates are the predecessors ``(s, a)`` of ``s_1``,
    weighted ``p0(s) pi_0(a|s) T(s_1|s,a) e_0(s,a,s_1)``; returns ``(W, 1, C)`` arrays."""
    w_count = z.shape[0]
    a_count = model.num_actions
    s1 = z[:, 1] // a_count
    start = model.in_indptr[s1]
    k = np.arange(model.in_width)
    valid = k < (model.in_indptr[s1 + 1] - start)[:, None]
    e = np.minimum(start[:, None] + k, len(model.in_rows) - 1)
    rows, j = model.in_rows[e], model.in_support[e]
    s, a = rows // a_count, rows % a_count
    logw = (model.log_p0[s] + model.log_pi[0][s, a] + model.log_t[j]
            + model.log_e[np.arange(w_count)[:, None], 0, j])
    logw = np.where(valid, logw, -np.inf)
    return rows[:, None, :], logw[:, None, :]


def full_conditional(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray,
    initial: np.ndarray | None,
    states: np.ndarray,
    actions: np.ndarray,
    node: int,
) -> np.ndarray:
    """``P(z_node = (s, a) | z_{-node}, o)`` as ``(W, S, A)`` (``(S, A)`` for one window),
    for the chain ``states, actions (W, L)``; the sampler's conditional, exposed for tests."""
    model, batched = _model(mdp, policy, log_emissions, initial)
    z = np.atleast_2d(states) * mdp.num_actions + np.atleast_2d(actions)
    cand, logw = _candidates(model, z, np.array([node]))
    out = np.zeros((z.shape[0], mdp.num_states * mdp.num_actions))
    p = _normalised(logw[:, 0])
    np.add.at(out, (np.arange(z.shape[0])[:, None].repeat(cand.shape[2], 1), cand[:, 0]), p)
    out = out.reshape(z.shape[0], mdp.num_states, mdp.num_actions)
    return out if batched else out[0]


def _normalised(logw: np.ndarray) -> np.ndarray:
    m = np.max(logw, axis=-1, keepdims=True)
    if not np.all(np.isfinite(m)):
        raise ValueError(
            "gibbs: a node has no value of positive probability given its neighbours "
            "(the initial chain is impossible under the observations; use init='viterbi')"
        )
    p = np.exp(logw - m)
    return p / p.sum(axis=-1, keepdims=True)


def _resample(model: _Model, z: np.ndarray, nodes: np.ndarray, rng: np.random.Generator) -> None:
    cand, logw = _candidates(model, z, nodes)
    cum = np.cumsum(_normalised(logw), axis=-1)
    u = rng.random(cum.shape[:2])
    pick = np.minimum((cum < u[..., None]).sum(axis=-1), cum.shape[-1] - 1)
    z[:, nodes] = np.take_along_axis(cand, pick[..., None], axis=-1)[..., 0]


def _initial_chain(mdp, model: _Model, policy, initial, init, rng) -> np.ndarray:
    w_count, length, _ = model.log_e.shape
    a_count = mdp.num_actions
    if isinstance(init, str):
        if init == "viterbi":
            from ..irl.baselines import viterbi

            path = viterbi(mdp, policy, model.log_e, initial)
            return path.states * a_count + path.actions
        if init == "prior":
            from ..core.rollout import sample_trajectories

            pi = policy_per_epoch(mdp, policy, length)
            traj = sample_trajectories(mdp, np.ascontiguousarray(pi), w_count, rng,
                                       initial=check_initial(mdp, initial))
            return traj.states[:, :length] * a_count + traj.actions
        raise ValueError(f"init: expected 'viterbi', 'prior' or (states, actions), got {init!r}")
    states, actions = (np.atleast_2d(np.asarray(x, dtype=np.int64)) for x in init)
    if states.shape != (w_count, length) or actions.shape != (w_count, length):
        raise ValueError(f"init: states and actions must have shape ({w_count}, {length})")
    return states * a_count + actions


def gibbs_feature_expectations(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray,
    initial: np.ndarray | None = None,
    *,
    threshold: float = 1e-3,
    burn_in: int = 20,
    seed: int = 0,
    max_sweeps: int = 100_000,
    patience: int = 5,
    init: Init | tuple[np.ndarray, np.ndarray] = "viterbi",
    callback: Callable[[int, float], None] | None = None,
) -> GibbsResult:
    """Monte Carlo feature expectations of the hidden chain by Gibbs sampling.

    Args:
        mdp, policy, log_emissions, initial: as ``estep.smooth``.
        threshold: stop when the running average's relative L1 move per sweep stays
            below this for ``patience`` consecutive kept sweeps (module docstring).
        burn_in: sweeps discarded before averaging.
        seed: seed of ``np.random.default_rng``.
        max_sweeps: hard cap on sweeps, burn-in included.
        init: the starting chain: ``"viterbi"`` (the default: the jointly most likely
            chain, always of positive probability), ``"prior"`` (a draw from the prior
            chain, ignoring observations), or explicit ``(states, actions)`` ``(W, L)``.
        callback: called as ``callback(sweep, delta)`` after each kept sweep.
    Returns:
        ``GibbsResult``.
    """
    if threshold <= 0:
        raise ValueError(f"threshold: must be > 0, got {threshold}")
    if burn_in < 0 or max_sweeps < burn_in + 2 or patience < 1:
        raise ValueError("need burn_in >= 0, patience >= 1 and max_sweeps >= burn_in + 2")
    rng = np.random.default_rng(seed)
    model, batched = _model(mdp, policy, log_emissions, initial)
    w_count, length, _ = model.log_e.shape
    z = _initial_chain(mdp, model, policy, initial, init, rng)
    a_count, sa = mdp.num_actions, mdp.num_states * mdp.num_actions
    blocks = [np.array([0])] + [b for b in (np.arange(2, length, 2), np.arange(1, length, 2))
                                if b.size]
    counts = np.zeros((w_count, length, sa))
    wi = (np.arange(w_count)[:, None], np.arange(length)[None, :])
    phi = mdp.features
    avg = RunningAverage(mdp.num_features, threshold, patience, callback)
    sweep = 0
    for sweep in range(1, max_sweeps + 1):
        for nodes in blocks:
            _resample(model, z, nodes, rng)
        if sweep <= burn_in:
            continue
        counts[wi[0], wi[1], z] += 1.0
        if avg.add(sweep, phi[z // a_count, z % a_count].sum(axis=1).mean(axis=0)):
            break
    counts /= len(avg.trace)
    marginals = counts.reshape(w_count, length, mdp.num_states, a_count)
    return GibbsResult(
        feature_expectation=avg.mean,
        sweeps=sweep,
        converged=avg.converged,
        marginals=marginals if batched else marginals[0],
        sweep_features=np.array(avg.trace),
        states=z // a_count if batched else z[0] // a_count,
        actions=z % a_count if batched else z[0] % a_count,
    )
