"""How Robust-IRL fits: one frozen, self-validating record of options.

Its defaults are the CLI's (the ``learn`` config section, ``settings/learn.py``): the
API's ``robust_irl`` and ``rirl learn`` run the same fit unless told otherwise, and a
test checks that every option shared with the config section has the same default.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Literal

DEFAULT_L2 = 1e-2
RESTART_GAIN = 1e-2  # nats: a restart that gains less has found no higher maximum

Optimizer = Literal["auto", "lbfgs", "em"]
EStep = Literal["exact", "gibbs", "ffbs"]
MStep = Literal["maxent", "exact"]


@dataclass(frozen=True)
class FitOptions:
    """Options of ``robust_irl``.

    Attributes:
        optimizer: ``"lbfgs"``: quasi-Newton ascent of the marginal likelihood with its
            exact gradient (Fisher's identity; ``irl.marginal``), theta and the start
            distribution together; needs ``estep="exact"`` (the sampled E-steps give no
            exact gradient). ``"em"``: expectation-maximisation (``irl.em``), any E-step.
            ``"auto"`` (the default): lbfgs with the exact E-step, else em
            (``resolved_optimizer``).
        estep: ``"exact"`` (forward-backward), ``"gibbs"`` (the paper's sampler) or
            ``"ffbs"`` (exact whole-window draws); the sampled ones run with EM only.
        mstep: EM's M-step: ``"exact"`` (maximises the expected complete-data
            log-likelihood, so EM never decreases it) or ``"maxent"`` (the paper's MaxEnt
            dual, exact only for deterministic transitions).
        l2: ridge (Gaussian prior) on theta, per window.
        max_iter: iterations at most (EM: M-steps; L-BFGS: quasi-Newton steps).
        tol: convergence, relative: the fit stops when an iteration changes the penalised
            objective by less than ``tol * max(1, |J|)`` (EM), or when the gradient's
            largest entry falls below ``tol`` per window and epoch (L-BFGS).
        restarts: extra fits from ``theta ~ N(0, restart_scale^2 I)``; the best objective
            wins. The likelihood has several maxima on flat corridor logs and on noisy
            patrol logs alike (``benchmarks/bench_restarts.py``: two restarts still missed
            the best in 2 of 20 patrol logs, four in none), so four by default.
        restart_patience: stop restarting once this many starts in a row have not raised
            the best objective by more than ``RESTART_GAIN`` nats (0, the default: run every
            restart). 2 ran about 3.3 starts of 5 on ``benchmarks/bench_restarts.py``'s 100
            logs and ended where all five do, but on a patrol log with the ``params`` sound
            likelihood only the last start finds the highest maximum, more than 1 nat above
            the others (``tests/test_restarts.py``): a fit that must be at the maximum runs them
            all.
        restart_scale: the standard deviation of the restarts' theta.
        learn_initial: re-estimate the start distribution (else keep the one given).
        seed: seeds the restarts and the samplers.
        mstep_tol, mstep_max_iter: the inner L-BFGS of EM's M-step.
        gibbs_threshold, gibbs_burn_in, gibbs_max_sweeps: the samplers' stopping rule.
        threads: the exact E-step's windows split among this many threads
            (``inference.summary``); the fit is the same to the last bit for any number.
        factor_bytes: the E-step's factors ``T exp(log e)`` ``(L, W, nnz)`` float64 do not
            depend on theta, so a fit computes them once and keeps them for all its
            E-steps when they fit this many bytes, else every E-step computes them in both
            passes; None (the default): ``inference.kernels.factor_budget()``, a third of
            the memory available when the fit starts. The same fit either way.
    """

    optimizer: Optimizer = "auto"
    estep: EStep = "exact"
    mstep: MStep = "exact"
    l2: float = DEFAULT_L2
    max_iter: int = 100
    tol: float = 1e-6
    restarts: int = 4
    restart_patience: int = 0
    restart_scale: float = 1.0
    learn_initial: bool = True
    seed: int = 0
    mstep_tol: float = 1e-9
    mstep_max_iter: int = 500
    gibbs_threshold: float = 1e-3
    gibbs_burn_in: int = 20
    gibbs_max_sweeps: int = 20_000
    threads: int = 1
    factor_bytes: int | None = None

    def __post_init__(self) -> None:
        _one_of("optimizer", self.optimizer, ("auto", "lbfgs", "em"))
        _one_of("estep", self.estep, ("exact", "gibbs", "ffbs"))
        _one_of("mstep", self.mstep, ("maxent", "exact"))
        if self.optimizer == "lbfgs" and self.estep != "exact":
            raise ValueError(f"optimizer 'lbfgs' needs the exact E-step's gradient; with "
                             f"estep={self.estep!r} use optimizer='em'")
        if not self.l2 >= 0:
            raise ValueError(f"l2: must be >= 0, got {self.l2}")
        if (self.max_iter < 0 or self.restarts < 0 or self.restart_patience < 0
                or self.mstep_max_iter < 1):
            raise ValueError("max_iter, restarts and restart_patience must be >= 0, "
                             "mstep_max_iter >= 1")
        if not (self.tol > 0 and self.mstep_tol > 0 and self.gibbs_threshold > 0):
            raise ValueError("tol, mstep_tol and gibbs_threshold must be > 0")
        if self.threads < 1:
            raise ValueError(f"threads: must be >= 1, got {self.threads}")
        if self.factor_bytes is not None and self.factor_bytes < 0:
            raise ValueError(f"factor_bytes: must be >= 0 or None, got {self.factor_bytes}")
        if self.restart_scale < 0 or self.gibbs_burn_in < 0 or self.gibbs_max_sweeps < 2:
            raise ValueError("restart_scale, gibbs_burn_in must be >= 0, gibbs_max_sweeps >= 2")

    @property
    def resolved_optimizer(self) -> str:
        """The optimizer that runs: ``"auto"`` resolved by the E-step."""
        if self.optimizer != "auto":
            return self.optimizer
        return "lbfgs" if self.estep == "exact" else "em"

    @classmethod
    def from_mapping(cls, values: dict) -> FitOptions:
        """The options named in ``values`` (other keys ignored), defaults for the rest."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in names})


def _one_of(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}: expected one of {', '.join(map(repr, allowed))}, got {value!r}")
