"""The learn stage's uncertainty: the bootstrap over windows (``learn.bootstrap``) and the
posterior part: ``learn.estimate: posterior_mean`` replaces robust-IRL's
maximum by the mean of posterior draws (``irl.posterior``, ``irl.decision``), and every
result says whether its log identifies the reward.

``result.json`` gains ``credible`` (the credible intervals, the direction's concentration,
the policy stability and the sampler's diagnostics; ``{"computed": false, "why": ...}``
without draws) and ``identification`` (from the posterior's stability when there are draws,
else the bootstrap's, else unknown). ``details.map_theta`` keeps the maximum.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..core.parallel import resolve_jobs
from ..core.planning import value_iteration
from ..domains.base import Domain
from ..irl.bootstrap import BootstrapOptions, BootstrapResult
from ..irl.decision import IDENTIFIED_STABILITY, PosteriorDecision, posterior_decision
from ..irl.methods import MethodOutcome, bootstrap_method
from ..irl.options import FitOptions
from ..irl.posterior import PosteriorOptions, PosteriorSample, sample_posterior
from ..settings import Config


class PosteriorMean(NamedTuple):
    """The posterior-mean outcome and what ``result.json`` records of it."""

    outcome: MethodOutcome
    sample: PosteriorSample
    decision: PosteriorDecision


def posterior_options(cfg: Config) -> PosteriorOptions:
    return PosteriorOptions(prior_scale=cfg.learn.prior_scale, seed=cfg.learn.seed)


def posterior_mean(domain: Domain, cfg: Config, log_emissions: np.ndarray,
                   outcome: MethodOutcome) -> PosteriorMean:
    """Draws started at robust-IRL's maximum ``outcome.theta``; the returned outcome's theta
    is their mean, its seconds include the sampler's, its details the maximum and the
    sampler's phase time."""
    sample = sample_posterior(domain.mdp, log_emissions, outcome.theta, posterior_options(cfg))

    def greedy(theta: np.ndarray) -> np.ndarray:
        return value_iteration(domain.mdp, theta, domain.discount).policy

    decision = posterior_decision(sample.draws, greedy, cfg.learn.credible_level)
    details = dict(outcome.details, map_theta=[float(x) for x in outcome.theta])
    phases = dict(details.get("phase_seconds", {}), posterior=round(sample.seconds, 3))
    details["phase_seconds"] = phases
    new = outcome._replace(theta=decision.theta, seconds=outcome.seconds + sample.seconds,
                           details=details)
    return PosteriorMean(new, sample, decision)


def credible_record(domain: Domain, cfg: Config, post: PosteriorMean | None) -> dict:
    """``result.json``'s ``credible``."""
    if post is None:
        return {"computed": False, "why": f"learn.estimate is {cfg.learn.estimate}"}
    names = domain.mdp.feature_names
    d, s = post.decision, post.sample
    return {
        "computed": True, "level": d.level, "prior_scale": cfg.learn.prior_scale,
        "theta": _bands(names, d.low, d.high),
        "direction": _bands(names, d.direction_low, d.direction_high),
        "concentration": d.concentration, "stability": d.stability,
        "stability_draws": d.compared,
        "draws": int(s.chain.shape[0] * s.chain.shape[1]), "walkers": int(s.chain.shape[1]),
        "rounds": s.rounds, "converged": s.converged,
        "rhat": {n: _num(x) for n, x in zip(names, s.rhat)},
        "ess": {n: _num(x) for n, x in zip(names, s.ess)},
        "acceptance": s.acceptance, "evaluations": s.evaluations,
        "seconds": round(s.seconds, 3),
    }


def identification_record(credible: dict, intervals: dict) -> dict:
    """``result.json``'s ``identification``: whether most of the reward's uncertainty acts as
    the answer does (stability at least ``IDENTIFIED_STABILITY``), from the posterior's draws
    or else the bootstrap's refits."""
    for source, rec in (("posterior", credible), ("bootstrap", intervals)):
        if rec.get("computed"):
            stability = float(rec["stability"])
            return {"identified": stability >= IDENTIFIED_STABILITY, "source": source,
                    "stability": stability, "threshold": IDENTIFIED_STABILITY}
    return {"identified": None, "source": None, "stability": None,
            "threshold": IDENTIFIED_STABILITY}


def warnings_of(result: dict) -> list[str]:
    """What a user must hear about the posterior and the identification of one result."""
    out = []
    cred = result.get("credible") or {}
    if cred.get("computed") and not cred["converged"]:
        worst = max((v for v in cred["rhat"].values() if v is not None), default=float("nan"))
        least = min((v for v in cred["ess"].values() if v is not None), default=float("nan"))
        out.append(f"{result['method']}: the posterior sampler did not converge after "
                   f"{cred['rounds']} rounds (R-hat up to {worst:.3f}, ESS down to "
                   f"{least:.0f}): the posterior mean and its intervals are rough")
    ident = result.get("identification") or {}
    if ident.get("identified") is False:
        what = "posterior draws" if ident["source"] == "posterior" else "bootstrap refits"
        out.append(f"{result['method']}: the log does not identify the reward: only "
                   f"{ident['stability']:.0%} of {what} share the answer's policy (below "
                   f"{ident['threshold']:.0%}); record longer, or read the answer as a guess")
    return out


def bootstrap_run(domain: Domain, cfg: Config, options: FitOptions, log_emissions: np.ndarray,
                  truth, method: str, outcome: MethodOutcome) -> BootstrapResult | None:
    """The bootstrap over windows of ``learn.bootstrap`` refits in ``learn.jobs`` processes,
    or None when it is 0 or there is one window (nothing to resample)."""
    if cfg.learn.bootstrap < 1 or log_emissions.shape[0] < 2:
        return None
    boot = BootstrapOptions(resamples=cfg.learn.bootstrap, level=cfg.learn.bootstrap_level,
                            seed=cfg.learn.seed, interval=cfg.learn.bootstrap_interval,
                            jobs=resolve_jobs(cfg.learn.jobs))
    return bootstrap_method(domain.mdp, log_emissions, method, options, outcome,
                            domain.discount, boot, truth)


def intervals_record(domain: Domain, boot: BootstrapResult | None, asked: int,
                     interval: str = "t") -> dict:
    """``result.json``'s ``intervals``: per feature the bootstrap interval of the weight and
    of the direction, the policy stability, the refits; ``{"computed": false, "why": ...}``
    without them."""
    if boot is None:
        why = "learn.bootstrap is 0" if asked < 1 else "one window: nothing to resample"
        return {"computed": False, "why": why}
    names = domain.mdp.feature_names
    return {
        "computed": True, "level": boot.level, "interval": interval,
        "resamples": int(boot.theta_draws.shape[0]),
        "unconverged": boot.unconverged, "stability": boot.stability,
        "theta": {n: [_num(lo), _num(hi)]
                  for n, lo, hi in zip(names, boot.theta_low, boot.theta_high)},
        "direction": {n: [_num(lo), _num(hi)]
                      for n, lo, hi in zip(names, boot.direction_low, boot.direction_high)},
    }


def _bands(names, low, high) -> dict:
    return {n: [_num(lo), _num(hi)] for n, lo, hi in zip(names, low, high)}


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None
