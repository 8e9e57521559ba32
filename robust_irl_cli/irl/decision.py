"""The Bayes decision from posterior draws of theta, and what the draws say about it
(docs/design.md, "The posterior over the reward and the Bayes decision").

For a linear reward every fixed policy's value is linear in theta,
``V^pi(theta) = theta . mu^pi``, so ``argmax_pi E[V^pi(theta) | o] = argmax_pi E[theta | o] .
mu^pi``: the policy that maximises the expected value (minimises the expected ILE) is the
optimal policy of the posterior mean (Ramachandran and Amir 2007). From the same draws:
equal-tailed credible intervals of each weight and of the direction ``theta / |theta|``, the
direction's concentration (the mean resultant length of the unit vectors: 1 when every
draw points the same way, about 0 when the direction is not identified) and the policy
stability (the share of draws whose own optimal policy is the decision's).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

# Below this policy stability the data do not tell the rewards apart: more than half the
# posterior's draws would act otherwise than the decision.
IDENTIFIED_STABILITY = 0.5
STABILITY_DRAWS = 100  # draws (evenly thinned) whose optimal policies are compared


class PosteriorDecision(NamedTuple):
    """Attributes:
        theta: the posterior mean ``(K,)``, the decision's reward.
        low, high: each weight's equal-tailed credible interval ``(K,)``.
        direction_low, direction_high: the same for ``theta_k / |theta|`` ``(K,)``.
        concentration: ``|mean of theta / |theta||`` over the draws, in [0, 1].
        stability: share of the compared draws whose greedy policy equals the decision's.
        compared: how many draws were compared.
        level: the intervals' level.
    """

    theta: np.ndarray
    low: np.ndarray
    high: np.ndarray
    direction_low: np.ndarray
    direction_high: np.ndarray
    concentration: float
    stability: float
    compared: int
    level: float

    @property
    def identified(self) -> bool:
        """Whether most of the posterior acts as the decision does."""
        return self.stability >= IDENTIFIED_STABILITY


def posterior_decision(draws: np.ndarray, greedy: Callable[[np.ndarray], np.ndarray],
                       level: float = 0.95, compared: int = STABILITY_DRAWS
                       ) -> PosteriorDecision:
    """The decision and its intervals from ``draws (N, K)``; ``greedy(theta)`` is the
    optimal (discounted) policy ``(S,)`` of a reward."""
    if not 0 < level < 1:
        raise ValueError(f"level: must be in (0, 1), got {level}")
    draws = np.asarray(draws, dtype=np.float64)
    mean = draws.mean(axis=0)
    tails = [(1 - level) / 2, (1 + level) / 2]
    low, high = np.quantile(draws, tails, axis=0)
    norms = np.linalg.norm(draws, axis=1, keepdims=True)
    unit = draws / np.where(norms > 0, norms, 1.0)
    d_low, d_high = np.quantile(unit, tails, axis=0)
    decision = greedy(mean)
    picks = draws[np.unique(np.linspace(0, len(draws) - 1, min(compared, len(draws)))
                            .astype(int))]
    same = [np.array_equal(greedy(t), decision) for t in picks]
    return PosteriorDecision(mean, low, high, d_low, d_high,
                             float(np.linalg.norm(unit.mean(axis=0))), float(np.mean(same)),
                             len(picks), level)
