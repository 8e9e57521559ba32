"""Posterior draws of the reward weights (docs/design.md, "The posterior over the reward and
the Bayes decision").

The model: ``theta ~ N(0, s^2 I)``, ``p0 ~ Dirichlet(1)`` on the allowed start states, each
window's start ``z_w ~ p0``, the window's chain and observations from the soft policy at
theta. With ``b_w(s; theta) = P(o^w | s_0 = s, theta)`` (backward passes only:
``inference.start_profile.start_log_likelihood``), the joint posterior is ::

    p(theta, p0, z | o)  ∝  N(theta; 0, s^2 I) Dir(p0) prod_w p0(z_w) b_w(z_w; theta),

whose theta-marginal is ``N(theta) int P(o | theta, p0) Dir(p0) dp0``: the start
distribution integrated out, exactly, by sampling it alongside.

The sampler (``sample_posterior``) is Gibbs over three blocks per walker of an ensemble:

1. ``theta | p0``, the starts summed out: ``log N(theta) + sum_w log sum_s p0(s) b_w(s; theta)``.
   During the burn-in by the affine-invariant stretch move (Goodman and Weare 2010, as
   emcee), from a Laplace approximation at a given point (the fit's maximum; Hessian by
   central differences); the moves are reversible for walker k's own target whatever the
   complementary walkers' targets, so walkers carrying different p0 are fine. After it, by
   independence Metropolis-Hastings from a Student t fitted to the burn-in's second half
   (a proposal whose tails are heavier than the posterior's, so the ratio stays bounded):
   on a corridor log this mixes in one or two steps where the stretch move took 20-30.
2. ``z | theta, p0``: ``z_w ~ Categorical(p0(s) b_w(s; theta))``, from the cached ``b``.
3. ``p0 | z ~ Dirichlet(1 + counts(z))``.

Only step 1 evaluates the model: one soft backup and one backward pass per proposal, a
half ensemble (stretch) or the whole one (independence) at once
(``inference.batched``). The burn-in is discarded; rounds of kept steps continue until every
weight's split R-hat and effective sample size pass (``mcmc_diagnostics``) or
``max_rounds`` is reached. Everything is drawn from one ``numpy.random.default_rng(seed)``
in a fixed order, so the draws are the same on every run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..core.mdp import TabularMDP
from ..inference.batched import soft_policies, start_log_likelihoods
from ..inference.kernels import factor_budget
from ..inference.smoothing import Emissions, prepare_emissions
from .mcmc_diagnostics import effective_sample_size, split_rhat

STUDENT_DOF = 4.0  # the independence proposal's tails
STRETCH = 2.0  # Goodman and Weare's a: proposals scale the walker's offset by z in [1/a, a]


@dataclass(frozen=True)
class PosteriorOptions:
    """Attributes:
        prior_scale: ``s``, the prior's standard deviation of every weight.
        walkers: ensemble size (even, at least ``2 K + 2``; 0: ``max(16, 4 K)``).
        burn_in: stretch-move steps from the Laplace start, all discarded; the second
            half's draws fit the independence proposal of the steps that are kept.
        steps: kept steps per round (each walker one independence proposal per step).
        max_rounds: rounds at most; a round is added while a diagnostic fails.
        rhat_max: every weight's split R-hat must be at most this.
        ess_min: every weight's effective sample size must be at least this.
        seed: seeds everything the sampler draws.
    """

    prior_scale: float = 3.0
    walkers: int = 0
    burn_in: int = 100
    steps: int = 100
    max_rounds: int = 4
    rhat_max: float = 1.05
    ess_min: float = 200.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.prior_scale) and self.prior_scale > 0):
            raise ValueError(f"prior_scale: must be a positive number, got {self.prior_scale}")
        if (self.walkers < 0 or self.walkers % 2 or self.steps < 8 or self.max_rounds < 1
                or self.burn_in < 4):
            raise ValueError("walkers must be even and >= 0, burn_in >= 4, steps >= 8, "
                             "max_rounds >= 1")
        if self.rhat_max <= 1 or self.ess_min <= 0:
            raise ValueError("rhat_max must exceed 1 and ess_min be positive")

    def walker_count(self, k: int) -> int:
        """The ensemble's size for ``k`` weights."""
        if self.walkers == 0:
            return max(16, 4 * k)
        if self.walkers < 2 * k + 2:
            raise ValueError(f"walkers: {self.walkers} is too few for {k} weights "
                             f"(at least {2 * k + 2})")
        return self.walkers


class PosteriorSample(NamedTuple):
    """Draws of theta from its posterior, the burn-in removed.

    Attributes:
        chain: ``(N, C, K)``: N kept steps of C walkers.
        log_target: ``log p(theta | p0, o)`` up to a constant at each kept draw ``(N, C)``.
        start: the start distribution of each walker at the last step ``(C, S)``.
        rhat: split R-hat per weight ``(K,)``.
        ess: effective sample size per weight ``(K,)``.
        converged: every weight passed ``rhat_max`` and ``ess_min``.
        rounds: rounds run.
        acceptance: the share of stretch proposals accepted.
        evaluations: model evaluations (soft backup + backward pass) used.
        seconds: wall time.
    """

    chain: np.ndarray
    log_target: np.ndarray
    start: np.ndarray
    rhat: np.ndarray
    ess: np.ndarray
    converged: bool
    rounds: int
    acceptance: float
    evaluations: int
    seconds: float

    @property
    def draws(self) -> np.ndarray:
        """Every kept draw ``(N C, K)``, step-major."""
        return self.chain.reshape(-1, self.chain.shape[-1])


class _Model:
    """``log b (W, S)`` at theta, and the log target given a start distribution."""

    def __init__(self, mdp: TabularMDP, emissions: Emissions, prior_scale: float):
        self.mdp, self.emissions, self.scale = mdp, emissions, prior_scale
        self.allowed = mdp.initial > 0
        self.evaluations = 0

    def log_b(self, thetas: np.ndarray) -> np.ndarray:
        """``log b (B, W, n)`` on the allowed starts for ``thetas (B, K)``."""
        self.evaluations += len(thetas)
        policies = soft_policies(self.mdp, thetas, self.emissions.log_e.shape[1])
        return start_log_likelihoods(self.mdp, policies, self.emissions)[:, :, self.allowed]

    def log_target(self, theta: np.ndarray, log_b: np.ndarray, log_p0: np.ndarray) -> float:
        """``log N(theta; 0, s^2 I) + sum_w log sum_s p0(s) b_w(s)``, up to a constant."""
        terms = log_b + log_p0
        m = np.max(terms, axis=1)
        if not np.all(np.isfinite(m)):
            return -np.inf
        windows = m + np.log(np.exp(terms - m[:, None]).sum(axis=1))
        return float(windows.sum() - 0.5 * theta @ theta / self.scale**2)


def sample_posterior(mdp: TabularMDP, log_emissions: np.ndarray | Emissions,
                     theta_start: np.ndarray, options: PosteriorOptions | None = None,
                     ) -> PosteriorSample:
    """Draw theta from its posterior (module docstring), the walkers started round
    ``theta_start (K,)`` (e.g. the fit's maximum). ``log_emissions``: as ``robust_irl``."""
    options = options or PosteriorOptions()
    t0 = time.perf_counter()
    model = _Model(mdp, prepare_emissions(mdp, log_emissions, factor_budget()),
                   options.prior_scale)
    rng = np.random.default_rng(options.seed)
    k = mdp.num_features
    count = options.walker_count(k)
    uniform = np.full(int(model.allowed.sum()), -np.log(model.allowed.sum()))
    theta = _initial_walkers(model, np.asarray(theta_start, dtype=np.float64), uniform,
                             count, rng)
    state = _Walkers(theta, list(model.log_b(theta)), np.tile(uniform, (count, 1)))
    state.refresh(model)
    burn = []
    for _ in range(options.burn_in):
        _stretch(model, state, rng)
        _gibbs_starts(model, state, rng)
        burn.append(state.theta.copy())
    proposal = _StudentProposal.fit(np.concatenate(burn[len(burn) // 2:]))
    steps: list[np.ndarray] = []
    targets: list[np.ndarray] = []
    accepted = 0
    for rounds in range(1, options.max_rounds + 1):  # noqa: B007  (the count is returned)
        for _ in range(options.steps):
            accepted += _independence(model, state, proposal, rng)
            _gibbs_starts(model, state, rng)
            steps.append(state.theta.copy())
            targets.append(state.target.copy())
        kept = np.array(steps)
        rhat = np.array([split_rhat(kept[:, :, j]) for j in range(k)])
        ess = np.array([effective_sample_size(kept[:, :, j]) for j in range(k)])
        converged = bool(np.all(rhat <= options.rhat_max) and np.all(ess >= options.ess_min))
        if converged:
            break
    start = np.zeros((count, mdp.num_states))
    start[:, model.allowed] = np.exp(state.log_p0)
    return PosteriorSample(kept, np.array(targets), start, rhat, ess, converged, rounds,
                           accepted / (kept.shape[0] * kept.shape[1]), model.evaluations,
                           time.perf_counter() - t0)


class _StudentProposal:
    """A multivariate Student t (``STUDENT_DOF`` degrees of freedom) with the burn-in's
    mean and covariance as its location and scale: its tails are heavier than the
    posterior's (which are at most the Gaussian prior's), so independence proposals from it
    keep the importance ratio bounded."""

    def __init__(self, mean: np.ndarray, scale: np.ndarray):
        self.mean = mean
        self.root = np.linalg.cholesky(scale)
        self.half_log_det = float(np.sum(np.log(np.diag(self.root))))

    @classmethod
    def fit(cls, points: np.ndarray) -> _StudentProposal:
        """From ``points (N, K)``; a covariance that is not positive definite (the walkers
        collapsed) is regularised by its largest eigenvalue's 1e-6."""
        cov = np.atleast_2d(np.cov(points, rowvar=False))
        ridge = 1e-6 * max(float(np.max(np.linalg.eigvalsh(cov))), 1e-12)
        return cls(points.mean(axis=0), cov + ridge * np.eye(cov.shape[0]))

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        k = self.mean.shape[0]
        g = rng.normal(size=(n, k)) @ self.root.T
        return self.mean + g / np.sqrt(rng.chisquare(STUDENT_DOF, size=n) / STUDENT_DOF)[:, None]

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """Up to a constant, at ``x (N, K)``."""
        k = self.mean.shape[0]
        y = np.linalg.solve(self.root, (x - self.mean).T)
        return -0.5 * (STUDENT_DOF + k) * np.log1p((y * y).sum(axis=0) / STUDENT_DOF)


def _independence(model: _Model, state: _Walkers, proposal: _StudentProposal,
                  rng: np.random.Generator) -> int:
    """One independence Metropolis-Hastings step of every walker (proposals from
    ``proposal``, all evaluated in one batch); returns how many were accepted."""
    count = state.theta.shape[0]
    draws = proposal.draw(rng, count)
    u = np.log(rng.random(count))
    q_new, q_old = proposal.log_density(draws), proposal.log_density(state.theta)
    accepted = 0
    for w, log_b in enumerate(model.log_b(draws)):
        target = model.log_target(draws[w], log_b, state.log_p0[w])
        if u[w] < target - state.target[w] + q_old[w] - q_new[w]:
            state.theta[w], state.log_b[w], state.target[w] = draws[w], log_b, target
            accepted += 1
    return accepted


class _Walkers:
    """The ensemble's state: ``theta (C, K)``, each walker's ``log b`` and ``log p0``, and
    its log target given its p0 ``(C,)``."""

    def __init__(self, theta: np.ndarray, log_b: list[np.ndarray], log_p0: np.ndarray):
        self.theta, self.log_b, self.log_p0 = theta, log_b, log_p0
        self.target = np.full(theta.shape[0], -np.inf)

    def refresh(self, model: _Model) -> None:
        self.target = np.array([model.log_target(t, b, p) for t, b, p in
                                zip(self.theta, self.log_b, self.log_p0)])


def _stretch(model: _Model, state: _Walkers, rng: np.random.Generator) -> int:
    """One stretch move of every walker, half against the other half (emcee's split);
    returns how many proposals were accepted."""
    count, k = state.theta.shape
    half = count // 2
    accepted = 0
    for moving, other in ((np.arange(half), np.arange(half, count)),
                          (np.arange(half, count), np.arange(half))):
        z = ((STRETCH - 1.0) * rng.random(half) + 1.0) ** 2 / STRETCH
        partner = other[rng.integers(half, size=half)]
        u = np.log(rng.random(half))
        proposals = state.theta[partner] + z[:, None] * (state.theta[moving]
                                                         - state.theta[partner])
        for i, (w, log_b) in enumerate(zip(moving, model.log_b(proposals))):
            target = model.log_target(proposals[i], log_b, state.log_p0[w])
            if u[i] < (k - 1) * np.log(z[i]) + target - state.target[w]:
                state.theta[w], state.log_b[w], state.target[w] = proposals[i], log_b, target
                accepted += 1
    return accepted


def _gibbs_starts(model: _Model, state: _Walkers, rng: np.random.Generator) -> None:
    """``z | theta, p0`` then ``p0 | z`` for every walker (steps 2 and 3), then each
    walker's target under its new p0."""
    n = state.log_p0.shape[1]
    for w in range(state.theta.shape[0]):
        terms = state.log_b[w] + state.log_p0[w]
        prob = np.exp(terms - terms.max(axis=1, keepdims=True))
        cum = np.cumsum(prob, axis=1)
        z = np.minimum((cum < rng.random(len(cum))[:, None] * cum[:, -1:]).sum(axis=1), n - 1)
        p0 = rng.dirichlet(1.0 + np.bincount(z, minlength=n))
        with np.errstate(divide="ignore"):
            state.log_p0[w] = np.log(p0)
    state.refresh(model)


def _initial_walkers(model: _Model, centre: np.ndarray, log_p0: np.ndarray, count: int,
                     rng: np.random.Generator) -> np.ndarray:
    """``count`` draws from the Laplace approximation at ``centre`` (the log target's
    Hessian there by central differences, its eigenvalues floored at the prior's
    precision so a flat direction spreads as the prior does): ``(count, K)``."""
    k = centre.shape[0]
    h = 1e-2 * max(1.0, float(np.max(np.abs(centre))))
    eye = np.eye(k) * h
    pairs = [(i, j) for i in range(k) for j in range(i, k)]
    points = np.array([centre + si * eye[i] + sj * eye[j] for i, j in pairs
                       for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1))])
    f = np.array([model.log_target(x, b, log_p0) for x, b in zip(points, model.log_b(points))])
    hess = np.empty((k, k))
    for n, (i, j) in enumerate(pairs):
        a, b, c, d = f[4 * n: 4 * n + 4]
        hess[i, j] = hess[j, i] = (a - b - c + d) / (4 * h * h)
    if not np.all(np.isfinite(hess)):
        hess = -np.eye(k) / model.scale**2
    values, vectors = np.linalg.eigh(-hess)
    values = np.maximum(values, 1.0 / model.scale**2)
    root = vectors / np.sqrt(values)  # covariance = root @ root.T
    return centre + rng.normal(size=(count, k)) @ root.T
