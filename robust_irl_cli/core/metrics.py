"""How good a learned reward is, judged by the behaviour it induces (docs/design.md, "Metrics").

All metrics plan with the discounted infinite-horizon MDP: ``pi_L`` is the greedy
optimal policy for the learned reward, and values are computed under the *true*
reward, so a reward that induces the expert's behaviour scores 0 whatever its scale.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .mdp import TabularMDP
from .planning import GREEDY_TIE_TOL, policy_evaluation, value_iteration


class PolicyLoss(NamedTuple):
    """Values behind the metrics, all ``(S,)``.

    Attributes:
        v_true: ``V*_true``, optimal values under the true reward.
        v_learned: ``V^{pi_L}_true``, the learned greedy policy's values under the true reward.
        policy_learned: ``pi_L`` as action indices ``(S,)``.
        optimal_actions: boolean ``(S, A)``, the actions optimal under the true reward.
    """

    v_true: np.ndarray
    v_learned: np.ndarray
    policy_learned: np.ndarray
    optimal_actions: np.ndarray


def policy_loss(
    mdp: TabularMDP, theta_true: np.ndarray, theta_learned: np.ndarray, discount: float
) -> PolicyLoss:
    """Plan for both rewards and evaluate the learned greedy policy under the true one."""
    true = value_iteration(mdp, theta_true, discount)
    learned = value_iteration(mdp, theta_learned, discount)
    v_learned = policy_evaluation(mdp, learned.policy, theta_true, discount)
    best = true.q.max(axis=1, keepdims=True)
    optimal = true.q >= best - GREEDY_TIE_TOL * np.maximum(1.0, np.abs(best))
    return PolicyLoss(true.v, v_learned, learned.policy, optimal)


def _value_gap(loss: PolicyLoss) -> np.ndarray:
    """``V*_true - V^{pi_L}_true``, with differences within planner precision set to 0."""
    gap = loss.v_true - loss.v_learned
    scale = max(1.0, float(np.max(np.abs(loss.v_true), initial=0.0)))
    return np.where(np.abs(gap) <= 1e-9 * scale, 0.0, gap)


class Scores(NamedTuple):
    """All metrics from one planning pass.

    Attributes:
        ile: ``|| V*_true - V^{pi_L}_true ||_p`` over states.
        normalized_ile: ``ile / ||V*_true||_p`` (0 if both are 0).
        evd: ``p0 . (V*_true - V^{pi_L}_true)``.
        policy_agreement: fraction of states whose learned greedy action is optimal
            under the true reward.
    """

    ile: float
    normalized_ile: float
    evd: float
    policy_agreement: float


def score(
    mdp: TabularMDP,
    theta_true: np.ndarray,
    theta_learned: np.ndarray,
    discount: float,
    p: float = 1,
    initial: np.ndarray | None = None,
) -> Scores:
    """ILE, normalised ILE, EVD (start distribution ``initial``, default the MDP's)
    and policy agreement, planning only once."""
    loss = policy_loss(mdp, theta_true, theta_learned, discount)
    gap = _value_gap(loss)
    ile_value = float(np.linalg.norm(gap, ord=p))
    den = float(np.linalg.norm(loss.v_true, ord=p))
    if den == 0.0:
        nile = 0.0 if ile_value == 0.0 else float("inf")
    else:
        nile = ile_value / den
    p0 = mdp.initial if initial is None else np.asarray(initial, dtype=np.float64)
    hits = loss.optimal_actions[np.arange(mdp.num_states), loss.policy_learned]
    return Scores(ile_value, nile, float(p0 @ gap), float(hits.mean()))


def ile(mdp, theta_true, theta_learned, discount: float, p: float = 1) -> float:
    """Inverse learning error ``|| V*_true - V^{pi_L}_true ||_p`` over states.

    Values within the planner's precision of each other count as equal, so a learned
    reward that induces an optimal policy scores exactly 0.
    """
    return score(mdp, theta_true, theta_learned, discount, p).ile


def normalized_ile(mdp, theta_true, theta_learned, discount: float, p: float = 1) -> float:
    """ILE divided by ``||V*_true||_p``."""
    return score(mdp, theta_true, theta_learned, discount, p).normalized_ile


def evd(mdp, theta_true, theta_learned, discount: float, initial=None) -> float:
    """Expected value difference ``p0 . (V*_true - V^{pi_L}_true)``."""
    return score(mdp, theta_true, theta_learned, discount, initial=initial).evd


def policy_agreement(mdp, theta_true, theta_learned, discount: float) -> float:
    """Fraction of states whose learned greedy action is optimal under the true reward."""
    return score(mdp, theta_true, theta_learned, discount).policy_agreement
