"""Penetrating a patrol: the learner's route, the patroller's sight, the filtered belief and
the exact probability of reaching the goal unseen. Pure functions over arrays; the
experiment that simulates, learns and attacks is ``attack_stage``.

The model, in decision epochs of ``D`` seconds. The learner leaves its hiding spot 'H' at
the start of epoch ``d`` and walks the shortest hallway path to the goal 'G' at a known
speed, covering ``step = speed * D / cell_size`` cells per epoch; it is in route cell ``j``
(``j = 1..n``, ``j = n`` the goal; 0 is the hiding spot, where it is hidden) while its
distance travelled ``u`` (in cells) lies in ``[j - 1/2, j + 1/2)``, and arrives after
``K = ceil(n / step)`` epochs. During its ``k``-th epoch en route it passes the cells
``C_k``; the patroller, in state ``s_k`` at the start of that epoch and ``s_{k+1}`` at its
end, sees the learner if either state sees a cell of ``C_k``: ``v_k(s) = 1`` iff state
``s`` (a cell and a heading) has a cell of ``C_k`` on its line of sight, the ray from its
own cell along its heading up to ``sight_range`` metres, stopped by walls. So::

    P(unseen | b) = sum_{s_0..s_K} b(s_0) prod_{k<K} P_pi(s_{k+1}|s_k)
                                   (1 - v_k(s_k)) (1 - v_k(s_{k+1})),

computed exactly by the forward recursion ``m_0 = b * u_0``,
``m_{k+1} = (m_k P_pi) * u_k * u_{k+1}`` with ``u_k = 1 - v_k`` and ``u_K = 1``; the
answer is ``sum m_K``. ``P_pi(s'|s) = sum_a pi(a|s) T(s'|s,a)`` is the model of the
patroller the learner believes in (learned, or the truth for the oracle), and ``b`` its
filtered belief ``P(s_d | o_0..o_{d-1})`` from the sensors.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from ..core.mdp import TabularMDP
from ..core.planning import check_initial
from .base import Domain
from .grid import shortest_path

# (d_row, d_col) for headings N, E, S, W: the patrol domain's state s = 4 j + h.
_STEP = ((-1, 0), (0, 1), (1, 0), (0, -1))


class Route(NamedTuple):
    """The learner's way from its hiding spot to the goal.

    Attributes:
        cells: ``(n, 2)`` int (row, col) of the hallway cells walked, hiding spot excluded,
            the goal last.
        step: cells covered per epoch, ``speed * D / cell_size``.
        occupied: per epoch en route ``k = 0..K-1``, the indices into ``cells`` passed
            during it, ``(K,)`` tuple of int arrays.
    """

    cells: np.ndarray
    step: float
    occupied: tuple[np.ndarray, ...]

    @property
    def epochs(self) -> int:
        """``K``: epochs from leaving the hiding spot to standing on the goal."""
        return len(self.occupied)


class AttackPlan(NamedTuple):
    """When the learner leaves, and what it expected.

    Attributes:
        departure: the epoch it leaves at, or ``-1`` if it stays hidden.
        probability: its ``P(unseen)`` at that epoch (``nan`` if it stays).
        threshold_met: whether it left because the probability reached the threshold.
    """

    departure: int
    probability: float
    threshold_met: bool


def plan_route(domain: Domain, speed: float, epoch_seconds: float) -> Route:
    """The shortest hallway path from 'H' to 'G' walked at ``speed`` m/s (patrol domain)."""
    grid = domain.grid
    if grid is None:
        raise ValueError("the attack needs a map with a hiding spot and a goal "
                         "(domain.kind: patrol)")
    if speed <= 0 or epoch_seconds <= 0:
        raise ValueError("speed and epoch_seconds must be positive")
    walk = grid.walkable.copy()
    walk[grid.hide] = True
    path = shortest_path(walk, grid.hide, grid.goal)
    if not path:
        raise ValueError("the goal cannot be reached from the hiding spot")
    cells = np.array(path[1:], dtype=np.int64).reshape(-1, 2)
    n = len(cells)
    step = speed * epoch_seconds / domain.cell_size
    epochs = math.ceil(n / step - 1e-12)
    occupied = []
    for k in range(epochs):
        lo, hi = k * step, min((k + 1) * step, n)
        # cell j (1-based) is occupied while u in [j - 1/2, j + 1/2)
        first = max(1, math.floor(lo + 0.5))
        last = min(n, math.floor(hi + 0.5 - 1e-12) if hi < n else n)
        occupied.append(np.arange(first - 1, last, dtype=np.int64))
    return Route(cells, step, tuple(occupied))


def sight_lines(domain: Domain, sight_range: float) -> sp.csr_array:
    """``(S, rows*cols)`` bool CSR: the grid cells each patroller state sees, its own cell
    included, then along its heading up to ``sight_range`` metres until a wall."""
    grid = domain.grid
    if grid is None:
        raise ValueError("sight lines need a map (domain.kind: patrol)")
    n_rows, n_cols = grid.shape
    reach = int(math.floor(sight_range / domain.cell_size + 1e-9))
    clear = grid.walkable.copy()
    clear[grid.hide] = True
    rows, cols = [], []
    for s, (r, c) in enumerate(domain.cells):
        dr, dc = _STEP[s % 4]
        for k in range(reach + 1):
            rr, cc = r + k * dr, c + k * dc
            if not (0 <= rr < n_rows and 0 <= cc < n_cols) or not clear[rr, cc]:
                break
            rows.append(s)
            cols.append(rr * n_cols + cc)
    data = np.ones(len(rows), dtype=bool)
    return sp.csr_array((data, (rows, cols)), shape=(domain.mdp.num_states, n_rows * n_cols))


def exposure(domain: Domain, route: Route, sight_range: float) -> np.ndarray:
    """``v (K, S)`` bool: ``v[k, s]`` iff state ``s`` sees a cell the learner passes in its
    ``k``-th epoch en route."""
    sees = sight_lines(domain, sight_range).astype(np.int64).tocsc()
    n_cols = domain.grid.shape[1]
    flat = route.cells[:, 0] * n_cols + route.cells[:, 1]
    out = np.zeros((route.epochs, domain.mdp.num_states), dtype=bool)
    for k, idx in enumerate(route.occupied):
        out[k] = np.asarray(sees[:, flat[idx]].sum(axis=1)).ravel() > 0
    return out


def unseen_probability(transitions: sp.csr_array, belief: np.ndarray,
                       exposed: np.ndarray) -> np.ndarray:
    """Exact ``P(the learner reaches the goal unseen)`` for each belief (module docstring).

    Args:
        transitions: ``P_pi`` ``(S, S)``, the patroller's state-to-state chain
            (``planning.policy_matrix(mdp, policy)``).
        belief: ``(S,)`` or ``(N, S)``, distributions over the patroller's state when the
            learner leaves.
        exposed: ``v (K, S)`` bool from ``exposure``.
    Returns:
        ``(N,)`` probabilities (a float for one belief).
    """
    b = np.atleast_2d(np.asarray(belief, dtype=np.float64))
    unseen = 1.0 - np.asarray(exposed, dtype=np.float64)  # (K, S)
    k_count = unseen.shape[0]
    pt = sp.csr_array(transitions.T)
    m = b * unseen[0]
    for k in range(k_count):
        after = unseen[k] * (unseen[k + 1] if k + 1 < k_count else 1.0)
        m = (pt @ m.T).T * after
    p = np.clip(m.sum(axis=1), 0.0, 1.0)
    return p if np.ndim(belief) == 2 else float(p[0])


def first_seen(states: np.ndarray, exposed: np.ndarray) -> int:
    """The epoch en route (0..K-1) in which a patroller on ``states (K+1,)`` sees the
    learner, or ``-1`` if it never does."""
    k_count = exposed.shape[0]
    s = np.asarray(states)
    ks = np.arange(k_count)
    hit = exposed[ks, s[:k_count]] | exposed[ks, s[1:k_count + 1]]
    return int(np.argmax(hit)) if hit.any() else -1


def forward_filter(mdp: TabularMDP, policy: np.ndarray, log_emissions: np.ndarray,
                   initial: np.ndarray | None = None) -> np.ndarray:
    """Filtered beliefs ``b_i(s) = P(s_i = s | o_0..o_{i-1})`` for ``i = 0..L``.

    Args:
        mdp: the patroller's MDP.
        policy: ``pi(a|s)`` ``(S, A)``, stationary.
        log_emissions: ``(L, nnz)`` support form, ``log P(o_i | s_i, a_i, s_{i+1})``.
        initial: ``b_0`` ``(S,)``; defaults to ``mdp.initial``.
    Returns:
        ``(L+1, S)``, each row a distribution. Computed in log space per epoch (the
        largest term is subtracted before exponentiating), so sharp sightings and long
        logs neither underflow nor overflow. An epoch whose observation has probability
        zero under every motion the belief allows is treated as uninformative (the
        prediction is kept), rather than giving an undefined belief.
    """
    s, a, s_next = mdp.support()
    t = mdp.transitions
    log_e = np.asarray(log_emissions, dtype=np.float64)
    if log_e.ndim != 2 or log_e.shape[1] != mdp.nnz:
        raise ValueError(f"log_emissions: expected (L, nnz={mdp.nnz}), got {log_e.shape}")
    pi = np.asarray(policy, dtype=np.float64)
    if pi.shape != (mdp.num_states, mdp.num_actions):
        raise ValueError(f"policy: expected (S, A) = {(mdp.num_states, mdp.num_actions)}, "
                         f"got {pi.shape}")
    with np.errstate(divide="ignore"):
        log_move = np.log(pi[s, a]) + np.log(t.data)
    beliefs = np.empty((log_e.shape[0] + 1, mdp.num_states))
    b = check_initial(mdp, initial)
    beliefs[0] = b
    for i in range(log_e.shape[0]):
        with np.errstate(divide="ignore"):
            prior = np.log(b)[s] + log_move
        terms = prior + log_e[i]
        top = terms.max()
        if not np.isfinite(top):
            terms, top = prior, prior.max()
        w = np.bincount(s_next, weights=np.exp(terms - top), minlength=mdp.num_states)
        b = w / w.sum()
        beliefs[i + 1] = b
    return beliefs


def choose_departure(probability: np.ndarray, first: int, threshold: float,
                     at_deadline: str) -> AttackPlan:
    """The first epoch ``d >= first`` whose ``P(unseen)`` reaches ``threshold``; if none,
    the last epoch (``at_deadline = "go"``) or none at all (``"stay"``).

    ``probability (D,)`` holds ``P(unseen)`` for departure epochs ``first .. first+D-1``
    (the last one still arrives within the budget).
    """
    p = np.asarray(probability, dtype=np.float64)
    if p.size == 0:
        return AttackPlan(-1, math.nan, False)
    ok = np.flatnonzero(p >= threshold)
    if ok.size:
        return AttackPlan(first + int(ok[0]), float(p[ok[0]]), True)
    if at_deadline == "go":
        return AttackPlan(first + p.size - 1, float(p[-1]), False)
    return AttackPlan(-1, math.nan, False)


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval for a binomial proportion (95% by default)."""
    if n <= 0:
        return (math.nan, math.nan)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    low = 0.0 if successes == 0 else max(0.0, centre - half)  # exact at the ends (no rounding)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return (low, high)
