"""The tabular MDP the learner knows (everything but the reward weights).

Transitions are stored sparse as a CSR matrix of shape ``(S*A, S)`` whose row
``s*A + a`` is ``T(. | s, a)``; a dense ``(S, A, S)`` array is accepted and
converted. Rewards are linear in features: ``r(s, a) = theta . phi(s, a)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp

ROW_SUM_TOL = 1e-8


def _names(names: Sequence[str] | None, n: int, prefix: str, what: str) -> tuple[str, ...]:
    if names is None:
        return tuple(f"{prefix}{i}" for i in range(n))
    names = tuple(str(x) for x in names)
    if len(names) != n:
        raise ValueError(f"{what}: expected {n} names, got {len(names)}")
    if len(set(names)) != n:
        raise ValueError(f"{what}: names must be unique")
    return names


def _as_csr(transitions, num_states: int | None) -> tuple[sp.csr_array, int, int]:
    """Return (T as CSR (S*A, S), S, A) from a dense (S, A, S) or (S*A, S) input."""
    if sp.issparse(transitions):
        t = sp.csr_array(transitions, dtype=np.float64)
        if t.ndim != 2:
            raise ValueError(f"transitions: sparse input must be 2-D (S*A, S), got {t.ndim}-D")
    else:
        arr = np.asarray(transitions, dtype=np.float64)
        if arr.ndim == 3:
            s, a, s2 = arr.shape
            if s != s2:
                raise ValueError(f"transitions: dense shape must be (S, A, S), got {arr.shape}")
            arr = arr.reshape(s * a, s)
        elif arr.ndim != 2:
            raise ValueError(
                f"transitions: expected shape (S, A, S) or (S*A, S), got {arr.shape}"
            )
        t = sp.csr_array(arr)
    rows, cols = t.shape
    s = cols if num_states is None else num_states
    if cols != s or s == 0 or rows % s != 0:
        raise ValueError(
            f"transitions: shape {t.shape} is not (S*A, S) for S={s} states"
        )
    return t, s, rows // s


def _checked_transitions(transitions) -> tuple[sp.csr_array, int, int]:
    """``(T, S, A)`` with ``T`` as CSR ``(S*A, S)``, explicit zeros dropped and indices sorted;
    raises ``ValueError`` unless every row is a probability distribution."""
    t, num_states, num_actions = _as_csr(transitions, None)
    data = t.data
    if not np.all(np.isfinite(data)):
        raise ValueError("transitions: contains NaN or infinity")
    if np.any(data < 0):
        raise ValueError("transitions: contains negative entries")
    t.eliminate_zeros()
    t.sort_indices()
    sums = np.asarray(t.sum(axis=1)).ravel()
    bad = np.flatnonzero(np.abs(sums - 1.0) > ROW_SUM_TOL)
    if bad.size:
        r = int(bad[0])
        raise ValueError(
            f"transitions: row for state {r // num_actions}, action {r % num_actions} "
            f"sums to {sums[r]:.6g}, not 1 ({bad.size} bad rows)"
        )
    return t, num_states, num_actions


def _checked_features(features, num_states: int, num_actions: int) -> np.ndarray:
    """``phi`` as float ``(S, A, K)``; raises ``ValueError`` on another shape or a non-finite
    entry."""
    phi = np.asarray(features, dtype=np.float64)
    if phi.ndim != 3 or phi.shape[:2] != (num_states, num_actions):
        raise ValueError(
            f"features: expected shape (S, A, K) = ({num_states}, {num_actions}, K), "
            f"got {phi.shape}"
        )
    if not np.all(np.isfinite(phi)):
        raise ValueError("features: contains NaN or infinity")
    return phi


def _checked_initial(initial, num_states: int) -> np.ndarray:
    """``p0`` as float ``(S,)``; raises ``ValueError`` unless it is a probability
    distribution."""
    p0 = np.asarray(initial, dtype=np.float64)
    if p0.shape != (num_states,):
        raise ValueError(f"initial: expected shape ({num_states},), got {p0.shape}")
    if not np.all(np.isfinite(p0)):
        raise ValueError("initial: contains NaN or infinity")
    if np.any(p0 < 0):
        raise ValueError("initial: contains negative entries")
    if abs(p0.sum() - 1.0) > ROW_SUM_TOL:
        raise ValueError(f"initial: sums to {p0.sum():.6g}, not 1")
    return p0


@dataclass(frozen=True, eq=False)
class TabularMDP:
    """A finite MDP with linear-in-features rewards; validates itself on construction.

    Attributes:
        transitions: ``T`` as CSR ``(S*A, S)``; row ``s*A + a`` is ``T(. | s, a)``.
        features: ``phi`` of shape ``(S, A, K)``.
        initial: start distribution ``p0`` of shape ``(S,)``.
        state_names, action_names, feature_names: labels, lengths S, A, K.

    Derived (read-only): ``num_states``, ``num_actions``, ``num_features``,
    ``transitions_t`` (the transpose, CSR ``(S, S*A)``, for forward passes).
    """

    transitions: sp.csr_array
    features: np.ndarray
    initial: np.ndarray
    state_names: tuple[str, ...] = ()
    action_names: tuple[str, ...] = ()
    feature_names: tuple[str, ...] = ()
    transitions_t: sp.csr_array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t, num_states, num_actions = _checked_transitions(self.transitions)
        phi = _checked_features(self.features, num_states, num_actions)
        p0 = _checked_initial(self.initial, num_states)
        for arr in (phi, p0):
            arr.setflags(write=False)
        set_ = object.__setattr__
        set_(self, "transitions", t)
        set_(self, "features", phi)
        set_(self, "initial", p0)
        set_(self, "state_names",
             _names(self.state_names or None, num_states, "s", "state_names"))
        set_(self, "action_names",
             _names(self.action_names or None, num_actions, "a", "action_names"))
        set_(self, "feature_names",
             _names(self.feature_names or None, phi.shape[2], "f", "feature_names"))
        set_(self, "transitions_t", sp.csr_array(t.T))

    @property
    def num_states(self) -> int:
        return self.features.shape[0]

    @property
    def num_actions(self) -> int:
        return self.features.shape[1]

    @property
    def num_features(self) -> int:
        return self.features.shape[2]

    @property
    def nnz(self) -> int:
        """Number of nonzero transition probabilities."""
        return int(self.transitions.nnz)

    def support(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The transition's support as flat arrays of length nnz: ``(s, a, s')``.

        Entry ``j`` is the j-th stored nonzero of the CSR matrix, so
        ``transitions.data[j] = T(s'[j] | s[j], a[j])``.
        """
        t = self.transitions
        rows = np.repeat(np.arange(t.shape[0]), np.diff(t.indptr))
        return rows // self.num_actions, rows % self.num_actions, t.indices.astype(np.int64)

    def reward(self, theta: np.ndarray) -> np.ndarray:
        """``r(s, a) = theta . phi(s, a)``, shape ``(S, A)``."""
        theta = np.asarray(theta, dtype=np.float64)
        if theta.shape != (self.num_features,):
            raise ValueError(f"theta: expected shape ({self.num_features},), got {theta.shape}")
        return self.features @ theta

    @cached_property
    def action_major(self) -> tuple[sp.csr_array, sp.csr_array]:
        """``T`` with rows reordered to ``a*S + s`` (CSR ``(A*S, S)``) and its transpose
        (CSR ``(S, A*S)``): planning keeps per-action arrays ``(A, S)`` contiguous, which
        makes reductions over actions fast. Built on first use."""
        s_count, a_count = self.num_states, self.num_actions
        order = (np.arange(s_count)[None, :] * a_count + np.arange(a_count)[:, None]).ravel()
        t_am = sp.csr_array(self.transitions[order])
        t_am.sort_indices()
        return t_am, sp.csr_array(t_am.T)

    def expected_next(self, values: np.ndarray) -> np.ndarray:
        """``sum_s' T(s'|s,a) values(s')`` for ``values (S,)``; returns ``(S, A)``."""
        return (self.transitions @ values).reshape(self.num_states, self.num_actions)

    def dense_transitions(self) -> np.ndarray:
        """``T`` as a dense ``(S, A, S)`` array (small problems and tests only)."""
        s, a = self.num_states, self.num_actions
        return self.transitions.toarray().reshape(s, a, s)

    def with_initial(self, initial: np.ndarray) -> TabularMDP:
        """The same MDP with another start distribution."""
        return TabularMDP(
            self.transitions, self.features, initial,
            self.state_names, self.action_names, self.feature_names,
        )
