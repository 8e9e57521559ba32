"""The ``learn`` config section.

The fit's options mirror ``irl.options.FitOptions`` (the math does not import settings);
their defaults are the same, which a test checks, so the API and ``rirl learn`` run the
same fit unless told otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .schema import spec

METHODS = ("robust", "mlt", "viterbi", "oracle")


@dataclass(frozen=True)
class LearnConfig:
    """``learn``: how rewards are learned from the epochs table."""

    methods: tuple[str, ...] = spec(
        ("robust", "mlt"), help="methods `rirl run` learns with (robust, mlt, viterbi, oracle)"
    )
    observation: Literal["sound", "range", "fused"] = spec(
        "fused", help="which sensors the emissions use: sound, range, or both (fused)"
    )
    optimizer: Literal["auto", "lbfgs", "em"] = spec(
        "auto", help="robust-IRL's optimiser: lbfgs (quasi-Newton on the marginal likelihood "
        "with its exact gradient; needs estep exact), em, or auto (lbfgs with the exact "
        "E-step, em with a sampled one)"
    )
    estep: Literal["exact", "gibbs", "ffbs"] = spec(
        "exact", help="robust-IRL's E-step: exact forward-backward, the paper's Gibbs sampler, "
        "or ffbs (exact draws of whole windows; the gibbs_* settings apply, burn-in aside)"
    )
    mstep: Literal["maxent", "exact"] = spec(
        "exact", help="robust-IRL's M-step: exact (maximises the expected complete-data "
        "log-likelihood, so EM never decreases the likelihood) or maxent (the paper's MaxEnt "
        "dual, exact only for deterministic transitions)",
    )
    l2: float = spec(
        0.01, help="ridge on theta (keeps it finite for a deterministic expert)", min=0
    )
    estimate: Literal["map", "posterior_mean"] = spec(
        "map", help="robust-IRL's answer: map (the penalised likelihood's maximum) or "
        "posterior_mean (the mean of posterior draws of theta, the start distribution "
        "integrated out: the policy that minimises the expected ILE under the posterior; "
        "its credible intervals and policy stability come with it)"
    )
    prior_scale: float = spec(
        3.0, help="estimate posterior_mean: the prior's standard deviation of each weight "
        "(the likelihood barely fixes theta's scale, so the prior sets it; 3 was no worse "
        "than the maximum in every setting of benchmarks/posterior_decision.py, 10 and 30 "
        "were worse on the floor with a zone feature)", min_exclusive=0
    )
    credible_level: float = spec(0.95, help="estimate posterior_mean: the credible "
                                 "intervals' level", min_exclusive=0, max=0.999)
    max_iter: int = spec(100, help="iterations at most (EM: M-steps; lbfgs: quasi-Newton "
                         "steps)", min=1)
    tol: float = spec(
        1e-6, help="convergence, relative: EM stops when its objective (log-likelihood minus "
        "the ridge) changes by less than tol * max(1, |objective|); lbfgs when the gradient's "
        "largest entry is below tol per window and epoch", min_exclusive=0,
    )
    restarts: int = spec(4, help="extra fits from random theta (N(0, I)); the best objective "
                         "wins (the likelihood can have several maxima)", min=0)
    restart_patience: int = spec(
        0, help="stop restarting once this many starts in a row have not raised the best "
        "objective by more than 0.01 nats (0: run all restarts; 2 runs about 3 of 5 and "
        "can miss the highest maximum)", min=0)
    seed: int = spec(0, help="seed for restarts and the Gibbs sampler", min=0)
    gibbs_threshold: float = spec(
        1e-3, help="Gibbs stops when the running feature expectation moves less (relative)",
        min_exclusive=0,
    )
    gibbs_burn_in: int = spec(20, help="Gibbs sweeps discarded before averaging", min=0)
    gibbs_max_sweeps: int = spec(20_000, help="Gibbs sweeps at most", min=2)
    bootstrap: int = spec(
        100, help="refits on windows resampled with replacement, for each weight's interval, "
        "the direction theta/|theta|'s and the policy stability (0: none; the paper's sweeps "
        "set 0: one interval per sweep point would multiply their cost)", min=0,
    )
    jobs: int = spec(
        0, help="worker processes for the bootstrap's refits, the sound calibration's starts, "
        "the sound emissions and the baseline's decoding, and threads for robust-IRL's E-step "
        "(0: one per core, or one in a sweep's worker, whose pool has the cores; `rirl "
        "run/learn --jobs N` with N > 1 learns the methods side by "
        "side instead, one process each); the results are the same for any number, so it is "
        "not part of the cache key", min=0,
    )
    bootstrap_level: float = spec(0.95, help="the bootstrap intervals' coverage",
                                  min_exclusive=0, max=0.999)
    bootstrap_interval: Literal["t", "percentile"] = spec(
        "t", help="t: the estimate -+ a Student quantile (W-1 degrees of freedom) times the "
        "refits' spread, widened by sqrt(W/(W-1)) (calibrated where the model is right: 94 and "
        "95 of 100); percentile: the refits' quantiles (89 and 91 of 100 there)",
    )

    def check(self, path: str) -> None:
        from ..errors import ConfigError

        p = f"{path}." if path else ""
        if self.optimizer == "lbfgs" and self.estep != "exact":
            raise ConfigError(f"{p}optimizer: lbfgs needs the exact E-step's gradient; with "
                              f"estep {self.estep} use optimizer em (or auto)")
        for m in self.methods:
            if m not in METHODS:
                raise ConfigError(f"{p}methods: unknown method {m!r} "
                                  f"(methods: {', '.join(METHODS)})")
