"""The ``attack`` config section (kept apart from the attack code so configs load fast)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .schema import spec

ATTACK_METHODS = ("robust", "posterior", "mlt", "viterbi", "oracle", "random")


@dataclass(frozen=True)
class AttackConfig:
    """``attack``: the penetration experiment (``rirl attack``, patrol domain).

    Each run: the patroller patrols for ``budget_seconds`` with its true policy; the
    learner observes it from the hiding spot for ``observe_seconds``, learns, then waits
    for a moment to walk the shortest path to the goal at ``speed``. It fails if the
    patroller sees it on the way (its line of sight along its heading, ``sight_range``
    metres, walls block) or if it is not at the goal by the end of the budget.
    """

    methods: tuple[str, ...] = spec(
        ("robust", "mlt", "random", "oracle"),
        help="methods `rirl attack` compares (robust, posterior, mlt, viterbi, oracle, random; "
        "posterior: robust-IRL's posterior draws, the chance of getting through averaged over "
        "them)",
    )
    runs: int = spec(200, help="runs per method (each a fresh patrol, the same for every method)",
                     min=1)
    observe_seconds: float = spec(
        600.0, help="how long the learner observes before it learns and may leave", min_exclusive=0
    )
    budget_seconds: float = spec(
        1800.0, help="total time to observe, learn and reach the goal (the paper's 30 minutes)",
        min_exclusive=0,
    )
    speed: float = spec(0.5, help="the learner's speed along its route, metres per second",
                        min_exclusive=0)
    sight_range: float = spec(
        3.0, help="the patroller sees this far along its heading (metres; walls block)", min=0
    )
    model: Literal["optimal", "soft"] = spec(
        "optimal", help="the learner's model of the patroller: optimal acts optimally for the "
        "learned reward (the oracle: for the true one), as the ILE assumes; soft is the learned "
        "MaxEnt policy itself (pi_0 of the soft finite-horizon backup)",
    )
    threshold: float = spec(
        0.95, help="leave when the probability of reaching the goal unseen reaches this",
        min=0, max=1,
    )
    at_deadline: Literal["go", "stay"] = spec(
        "go", help="if the threshold was never reached: go at the last moment that still arrives "
        "in time, or stay hidden (the run then fails out of time)",
    )

    def check(self, path: str) -> None:
        from ..errors import ConfigError

        p = f"{path}." if path else ""
        for m in self.methods:
            if m not in ATTACK_METHODS:
                raise ConfigError(f"{p}methods: unknown method {m!r} "
                                  f"(methods: {', '.join(ATTACK_METHODS)})")
        if len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"{p}methods: a method is listed twice")
        if self.observe_seconds >= self.budget_seconds:
            raise ConfigError(f"{p}observe_seconds: must be below budget_seconds "
                              f"({self.observe_seconds} >= {self.budget_seconds})")
