"""Planning in a known tabular MDP: discounted (evaluation) and soft finite-horizon (learning).

Conventions (docs/design.md, "The model"):

* Learning uses finite-horizon maximum causal entropy with horizon H:
  ``V_H = 0``, ``Q_i(s,a) = r(s,a) + sum_s' T(s'|s,a) V_{i+1}(s')``,
  ``V_i(s) = logsumexp_a Q_i(s,a)``, ``pi_i(a|s) = exp(Q_i(s,a) - V_i(s))``
  for epochs ``i = 0..H-1``; ``log Z = p0 . V_0``.
* Evaluation uses the discounted infinite-horizon MDP with discount gamma.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .mdp import TabularMDP

GREEDY_TIE_TOL = 1e-9


class DiscountedSolution(NamedTuple):
    """Optimal discounted values of an MDP under reward ``theta . phi``.

    Attributes:
        q: ``Q*(s, a)``, shape ``(S, A)``.
        v: ``V*(s) = max_a Q*(s, a)``, shape ``(S,)``.
        policy: greedy action per state, shape ``(S,)`` int; ties go to the lowest
            action index (within a relative tolerance of 1e-9), so it is deterministic.
        iterations: value-iteration sweeps plus policy-improvement steps used.
    """

    q: np.ndarray
    v: np.ndarray
    policy: np.ndarray
    iterations: int


class SoftBackup(NamedTuple):
    """Finite-horizon maximum-causal-entropy backup.

    Attributes:
        q: ``Q_i(s, a)``, shape ``(H, S, A)``.
        v: ``V_i(s)``, shape ``(H, S)`` (``V_H = 0`` is not stored).
        policy: ``pi_i(a | s)``, shape ``(H, S, A)``, each ``policy[i, s]`` sums to 1.
        log_partition: ``log Z = initial . v[0]``, a float.
    """

    q: np.ndarray
    v: np.ndarray
    policy: np.ndarray
    log_partition: float


def _logsumexp_actions(q: np.ndarray) -> np.ndarray:
    """``log sum_a exp q[..., a]`` over the last axis, stable for -inf rows."""
    m = q.max(axis=-1)
    m_safe = np.where(np.isfinite(m), m, 0.0)
    return m_safe + np.log(np.exp(q - m_safe[..., None]).sum(axis=-1))


def greedy_actions(q: np.ndarray) -> np.ndarray:
    """Argmax over the last axis of ``q (S, A)``, ties to the lowest index (relative tol)."""
    best = q.max(axis=-1, keepdims=True)
    tol = GREEDY_TIE_TOL * np.maximum(1.0, np.abs(best))
    return np.argmax(q >= best - tol, axis=-1)


def policy_matrix(mdp: TabularMDP, policy: np.ndarray) -> sp.csr_array:
    """The state-to-state matrix ``P_pi(s, s') = sum_a pi(a|s) T(s'|s,a)``, CSR ``(S, S)``.

    ``policy`` is either stochastic ``(S, A)`` or deterministic ``(S,)`` action indices.
    """
    s_count, a_count = mdp.num_states, mdp.num_actions
    pi = _as_stochastic(mdp, policy)
    rows = np.repeat(np.arange(s_count), a_count)
    cols = np.arange(s_count * a_count)
    select = sp.csr_array((pi.ravel(), (rows, cols)), shape=(s_count, s_count * a_count))
    return sp.csr_array(select @ mdp.transitions)


def _as_stochastic(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    policy = np.asarray(policy)
    s_count, a_count = mdp.num_states, mdp.num_actions
    if policy.shape == (s_count,) and np.issubdtype(policy.dtype, np.integer):
        if policy.min() < 0 or policy.max() >= a_count:
            raise ValueError(f"policy: action indices must lie in [0, {a_count})")
        pi = np.zeros((s_count, a_count))
        pi[np.arange(s_count), policy] = 1.0
        return pi
    if policy.shape != (s_count, a_count):
        raise ValueError(
            f"policy: expected (S,) action indices or (S, A) = ({s_count}, {a_count}) "
            f"probabilities, got shape {policy.shape}"
        )
    return policy.astype(np.float64)


def policy_evaluation(
    mdp: TabularMDP, policy: np.ndarray, theta: np.ndarray, discount: float
) -> np.ndarray:
    """Discounted value ``V^pi (S,)`` of ``policy`` by an exact sparse linear solve.

    Solves ``(I - gamma P_pi) V = r_pi`` with ``r_pi(s) = sum_a pi(a|s) r(s,a)``.
    """
    _check_discount(discount)
    pi = _as_stochastic(mdp, policy)
    r_pi = (pi * mdp.reward(theta)).sum(axis=1)
    system = sp.identity(mdp.num_states, format="csc") - discount * sp.csc_array(
        policy_matrix(mdp, pi)
    )
    return np.asarray(spla.spsolve(system, r_pi), dtype=np.float64).reshape(mdp.num_states)


def value_iteration(
    mdp: TabularMDP,
    theta: np.ndarray,
    discount: float,
    tol: float = 1e-10,
    max_iter: int = 100_000,
) -> DiscountedSolution:
    """Optimal discounted ``Q*``, ``V*`` and a greedy policy under ``r = theta . phi``.

    Value iteration until the Bellman residual is below ``tol``, then policy
    iteration from its greedy policy (exact solves) until the policy is stable,
    so the returned values are exact up to the linear solver's precision.
    """
    _check_discount(discount)
    r = mdp.reward(theta)
    v = np.zeros(mdp.num_states)
    iterations = 0
    for iterations in range(1, max_iter + 1):  # noqa: B007  (the count is returned)
        q = r + discount * mdp.expected_next(v)
        v_new = q.max(axis=1)
        delta = np.max(np.abs(v_new - v)) if v.size else 0.0
        v = v_new
        if delta <= tol * max(1.0, float(np.max(np.abs(v)))):
            break
    policy = greedy_actions(r + discount * mdp.expected_next(v))
    for _ in range(1000):
        iterations += 1
        v = policy_evaluation(mdp, policy, theta, discount)
        q = r + discount * mdp.expected_next(v)
        improved = greedy_actions(q)
        # keep the current action where it is still (tolerably) optimal, so this terminates
        keep = q[np.arange(mdp.num_states), policy] >= q.max(axis=1) - GREEDY_TIE_TOL * np.maximum(
            1.0, np.abs(q.max(axis=1))
        )
        improved = np.where(keep, policy, improved)
        if np.array_equal(improved, policy):
            break
        policy = improved
    q = r + discount * mdp.expected_next(v)
    return DiscountedSolution(q=q, v=q.max(axis=1), policy=greedy_actions(q), iterations=iterations)


def soft_backup(
    mdp: TabularMDP, theta: np.ndarray, horizon: int, initial: np.ndarray | None = None
) -> SoftBackup:
    """Finite-horizon soft (maximum causal entropy) backup; see the module docstring.

    Args:
        mdp: the MDP; ``initial`` defaults to ``mdp.initial``.
        theta: reward weights ``(K,)``.
        horizon: ``H >= 1`` decision epochs.
    Returns:
        ``SoftBackup`` with ``q, policy (H, S, A)``, ``v (H, S)`` and ``log_partition``.
    """
    _check_horizon(horizon)
    p0 = check_initial(mdp, initial)
    r = mdp.reward(theta)
    q = np.empty((horizon, mdp.num_states, mdp.num_actions))
    v = np.empty((horizon, mdp.num_states))
    v_next = np.zeros(mdp.num_states)
    for i in range(horizon - 1, -1, -1):
        q[i] = r + mdp.expected_next(v_next)
        v[i] = _logsumexp_actions(q[i])
        v_next = v[i]
    policy = np.exp(q - v[..., None])
    # exact ties at huge |theta| round each tied action to probability 1: renormalise
    policy /= policy.sum(axis=-1, keepdims=True)
    return SoftBackup(q=q, v=v, policy=policy, log_partition=float(p0 @ v[0]))


def occupancy(
    mdp: TabularMDP,
    policy: np.ndarray,
    initial: np.ndarray | None = None,
    horizon: int | None = None,
) -> np.ndarray:
    """State-action occupancy ``D_i(s, a) = P(s_i = s, a_i = a)``, shape ``(H, S, A)``.

    ``policy`` is time-varying ``(H, S, A)`` or stationary ``(S, A)`` (then ``horizon``
    is required). ``D_0(s, a) = p0(s) pi_0(a|s)`` and
    ``D_{i+1}(s', a') = sum_{s,a} D_i(s,a) T(s'|s,a) pi_{i+1}(a'|s')``.
    """
    policy = np.asarray(policy, dtype=np.float64)
    s_count, a_count = mdp.num_states, mdp.num_actions
    if policy.ndim == 2:
        if horizon is None:
            raise ValueError("occupancy: a stationary (S, A) policy needs a horizon")
        _check_horizon(horizon)
    elif policy.ndim == 3:
        horizon = policy.shape[0]
    if policy.shape[-2:] != (s_count, a_count) or policy.ndim not in (2, 3):
        raise ValueError(
            f"policy: expected (H, S, A) or (S, A) with S={s_count}, A={a_count}, "
            f"got {policy.shape}"
        )
    p0 = check_initial(mdp, initial)
    out = np.empty((horizon, s_count, a_count))
    d = p0
    for i in range(horizon):
        pi_i = policy[i] if policy.ndim == 3 else policy
        out[i] = d[:, None] * pi_i
        d = mdp.transitions_t @ out[i].ravel()
    return out


def expected_features(
    mdp: TabularMDP, theta: np.ndarray, horizon: int, initial: np.ndarray | None = None
) -> np.ndarray:
    """``E_theta[sum_{i<H} phi(s_i, a_i)]`` under the soft-optimal policy, shape ``(K,)``."""
    return dual_and_gradient(mdp, theta, np.zeros(mdp.num_features), horizon, initial)[2]


def _soft_backward(
    mdp: TabularMDP, r_am: np.ndarray, horizon: int, policy_out: np.ndarray
) -> np.ndarray:
    """Backward soft backup in action-major layout; fills ``policy_out (H, A, S)`` with
    ``pi_i(a|s)`` and returns ``V_0 (S,)``."""
    t_am, _ = mdp.action_major
    shape = r_am.shape
    v = np.zeros(shape[1])
    q = np.empty(shape)
    for i in range(horizon - 1, -1, -1):
        np.add(r_am, (t_am @ v).reshape(shape), out=q)
        m = q.max(axis=0)
        np.subtract(q, m, out=q)
        np.exp(q, out=q)
        z = q.sum(axis=0)
        v = m + np.log(z)
        np.divide(q, z, out=policy_out[i])
    return v


def dual_and_gradient(
    mdp: TabularMDP,
    theta: np.ndarray,
    target: np.ndarray,
    horizon: int,
    initial: np.ndarray | None = None,
    l2: float = 0.0,
) -> tuple[float, np.ndarray, np.ndarray]:
    """The MaxEnt dual, its gradient and the model's feature expectation in one pass.

    ``dual = log Z(theta) - theta . target + l2/2 |theta|^2``,
    ``grad = E_theta[sum_i phi] - target + l2 theta``.

    Memory-lean: keeps only ``pi_i`` (H, A, S) between the backward soft backup and
    the forward occupancy pass, and accumulates occupancies.

    Returns:
        ``(dual, grad (K,), expected_features (K,))``.
    """
    _check_horizon(horizon)
    theta = np.asarray(theta, dtype=np.float64)
    p0 = check_initial(mdp, initial)
    r_am = np.ascontiguousarray(mdp.reward(theta).T)
    policy = np.empty((horizon,) + r_am.shape)
    log_z = float(p0 @ _soft_backward(mdp, r_am, horizon, policy))
    _, t_am_t = mdp.action_major
    visits = np.zeros(r_am.shape)
    sa = np.empty(r_am.shape)
    d = p0
    for i in range(horizon):
        np.multiply(policy[i], d, out=sa)
        visits += sa
        d = t_am_t @ sa.ravel()
    feats = np.einsum("as,sak->k", visits, mdp.features)
    target = np.asarray(target, dtype=np.float64)
    dual = log_z - float(theta @ target) + 0.5 * l2 * float(theta @ theta)
    grad = feats - target + l2 * theta
    return dual, grad, feats


def _check_discount(discount: float) -> None:
    if not 0.0 <= discount < 1.0:
        raise ValueError(f"discount: must lie in [0, 1), got {discount}")


def _check_horizon(horizon: int) -> None:
    if int(horizon) != horizon or horizon < 1:
        raise ValueError(f"horizon: must be a positive integer, got {horizon}")


def check_initial(mdp: TabularMDP, initial: np.ndarray | None) -> np.ndarray:
    """The start distribution ``p0 (S,)`` (``mdp.initial`` if None), checked."""
    if initial is None:
        return mdp.initial
    p0 = np.asarray(initial, dtype=np.float64)
    if p0.shape != (mdp.num_states,):
        raise ValueError(f"initial: expected shape ({mdp.num_states},), got {p0.shape}")
    if not np.all(np.isfinite(p0)) or np.any(p0 < 0) or abs(p0.sum() - 1.0) > 1e-8:
        raise ValueError("initial: must be a finite, nonnegative distribution summing to 1")
    return p0
