"""The posterior over theta (irl/posterior.py) against what cannot be argued with: a
brute-force grid posterior on a tiny problem, with the start distribution integrated out
exactly by enumerating every window's start state under its Dirichlet prior; simulation-based
calibration (ranks of the true theta among the draws, over datasets drawn from the prior);
the batched planning and backward passes against the single-theta ones."""

from __future__ import annotations

import itertools
from math import lgamma

import numpy as np
import pytest

from robust_irl_cli.core.mdp import TabularMDP
from robust_irl_cli.core.planning import soft_backup
from robust_irl_cli.inference.batched import soft_policies, start_log_likelihoods
from robust_irl_cli.inference.start_profile import start_log_likelihood
from robust_irl_cli.irl.posterior import PosteriorOptions, sample_posterior
from tests.brute_force import random_mdp


def dense_soft_policies(t, phi, thetas, horizon):
    """The soft backup written densely and independently: ``(G, H, S, A)``."""
    r = np.einsum("sak,gk->gsa", phi, thetas)
    v = np.zeros((len(thetas), t.shape[0]))
    out = np.empty((len(thetas), horizon) + t.shape[:2])
    for i in range(horizon - 1, -1, -1):
        q = r + np.einsum("sat,gt->gsa", t, v)
        v = np.log(np.exp(q).sum(axis=2))
        out[:, i] = np.exp(q - v[:, :, None])
    return out


def dense_start_likelihood(t, policies, dense_e):
    """``b_w(s) = P(o^w | s_0 = s)`` ``(G, W, S)``, densely: ``dense_e (W, L, S, A, S)`` the
    emission probabilities."""
    m = t[None, None] * dense_e  # (W, L, S, A, S)
    length = dense_e.shape[1]
    beta = np.einsum("wsat->wsa", m[:, -1])[None].repeat(len(policies), axis=0)
    for i in range(length - 2, -1, -1):
        u = np.einsum("gwta,gta->gwt", beta, policies[:, i + 1])
        beta = np.einsum("wsat,gwt->gwsa", m[:, i], u)
    return np.einsum("gwsa,gsa->gws", beta, policies[:, 0])


def dirichlet_multinomial_log(counts, alpha=1.0):
    """``log E_{p ~ Dir(alpha)}[prod_s p_s^{c_s}]``."""
    n, total = len(counts), int(sum(counts))
    return (lgamma(n * alpha) - lgamma(n * alpha + total)
            + sum(lgamma(alpha + c) - lgamma(alpha) for c in counts))


def exact_log_evidence(b, allowed):
    """``log int prod_w (p0 . b_w) Dir(p0) dp0`` ``(G,)`` by enumerating every start
    assignment ``z in allowed^W``: ``b (G, W, S)``."""
    states = np.flatnonzero(allowed)
    w_count = b.shape[1]
    terms = []
    for z in itertools.product(range(len(states)), repeat=w_count):
        counts = np.bincount(z, minlength=len(states))
        lb = sum(np.log(b[:, w, states[z[w]]]) for w in range(w_count))
        terms.append(lb + dirichlet_multinomial_log(counts))
    terms = np.array(terms)
    m = terms.max(axis=0)
    return m + np.log(np.exp(terms - m).sum(axis=0))


def tiny_problem(seed: int, windows: int = 6, length: int = 4):
    """Seed 4 is one where the start distribution matters: integrating p0 out rather than
    fixing it uniform moves the posterior mean by 0.21 and 0.12 posterior sd."""
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, 3, 2, k=2)
    mdp = TabularMDP(mdp.dense_transitions(), mdp.features, np.array([0.4, 0.3, 0.3]))
    dense_e = np.exp(rng.normal(scale=2.5, size=(windows, length, 3, 2, 3)))
    return mdp, dense_e


def grid_posterior(mdp, dense_e, scale, half_width, n):
    axis = np.linspace(-half_width, half_width, n)
    grid = np.array(list(itertools.product(axis, axis)))
    pol = dense_soft_policies(mdp.dense_transitions(), mdp.features, grid, dense_e.shape[1])
    b = dense_start_likelihood(mdp.dense_transitions(), pol, dense_e)
    log_post = exact_log_evidence(b, mdp.initial > 0) - 0.5 * (grid**2).sum(1) / scale**2
    w = np.exp(log_post - log_post.max())
    return grid, w / w.sum()


def test_dense_helpers_agree_with_the_package():
    """The test's own dense backward pass is the package's start likelihood (so the grid
    below checks the sampler, not a shared bug in two copies)."""
    mdp, dense_e = tiny_problem(0)
    theta = np.array([[0.7, -1.3]])
    pol = dense_soft_policies(mdp.dense_transitions(), mdp.features, theta, 4)
    np.testing.assert_allclose(pol[0], soft_backup(mdp, theta[0], 4).policy, atol=1e-12)
    b = dense_start_likelihood(mdp.dense_transitions(), pol, dense_e)
    ref = start_log_likelihood(mdp, pol[0], np.log(dense_e))
    np.testing.assert_allclose(np.log(b[0]), ref, atol=1e-10)


def test_batched_passes_equal_the_single_theta_ones():
    rng = np.random.default_rng(3)
    mdp = random_mdp(rng, 5, 3, k=3)
    le = rng.normal(scale=3.0, size=(4, 6, 5, 3, 5))
    thetas = rng.normal(scale=4.0, size=(7, 3))
    pols = soft_policies(mdp, thetas, 6)
    lb = start_log_likelihoods(mdp, pols, le)
    for j, theta in enumerate(thetas):
        single = soft_backup(mdp, theta, 6).policy
        np.testing.assert_allclose(pols[j], single, atol=1e-13)
        np.testing.assert_allclose(lb[j], start_log_likelihood(mdp, single, le), atol=1e-9)


def test_batched_backward_falls_back_where_messages_vanish():
    """Emissions 1e-300 apart per epoch underflow the scaled pass; the theta is redone in
    log space and agrees with the single-theta function."""
    rng = np.random.default_rng(4)
    mdp = random_mdp(rng, 4, 2, k=2)
    le = rng.normal(size=(2, 5, 4, 2, 4))
    le[:, :, :, :, 0] -= 800.0
    le[0, 2] = -1500.0
    le[0, 2, 1, 1, 2] = 0.0
    pols = soft_policies(mdp, np.array([[0.5, 1.0], [-2.0, 0.3]]), 5)
    lb = start_log_likelihoods(mdp, pols, le)
    for j in range(2):
        ref = start_log_likelihood(mdp, pols[j], le)
        finite = np.isfinite(ref)
        assert np.array_equal(finite, np.isfinite(lb[j]))
        np.testing.assert_allclose(lb[j][finite], ref[finite], rtol=1e-9)


@pytest.mark.parametrize("seed", [4, 0])
def test_draws_match_the_brute_force_grid_posterior(seed):
    scale = 1.5
    mdp, dense_e = tiny_problem(seed)
    grid, w = grid_posterior(mdp, dense_e, scale, 4 * scale + 1, 71)
    mean = w @ grid
    sd = np.sqrt(w @ (grid - mean) ** 2)
    sample = sample_posterior(mdp, np.log(dense_e), np.zeros(2),
                              PosteriorOptions(prior_scale=scale, seed=seed, steps=300))
    assert sample.converged and np.all(sample.rhat < 1.05)
    draws = sample.draws
    se = sd / np.sqrt(sample.ess)
    assert np.all(np.abs(draws.mean(0) - mean) < 4 * se + 0.01 * sd), (draws.mean(0), mean)
    np.testing.assert_allclose(draws.std(0), sd, rtol=0.1)
    for j in range(2):  # the 10% and 90% quantiles of each weight's marginal
        order = np.argsort(grid[:, j])
        cdf = np.cumsum(w[order])
        for q in (0.1, 0.9):
            exact = grid[order, j][np.searchsorted(cdf, q)]
            assert abs(np.quantile(draws[:, j], q) - exact) < 0.15 * sd[j] + 0.1


def test_same_seed_same_draws_and_seeds_differ():
    mdp, dense_e = tiny_problem(0)
    opts = PosteriorOptions(prior_scale=1.5, seed=7)
    a = sample_posterior(mdp, np.log(dense_e), np.zeros(2), opts)
    b = sample_posterior(mdp, np.log(dense_e), np.zeros(2), opts)
    assert np.array_equal(a.chain, b.chain) and np.array_equal(a.start, b.start)
    c = sample_posterior(mdp, np.log(dense_e), np.zeros(2),
                         PosteriorOptions(prior_scale=1.5, seed=8))
    assert not np.array_equal(a.chain, c.chain)


def simulate_dataset(rng, mdp, mu, scale, windows, length):
    """theta ~ N(0, s^2 I), p0 ~ Dir(1) on the allowed starts, each window's start from p0,
    its chain from the soft policy, one Gaussian reading per epoch of mean mu(s, a): returns
    theta and the log-emissions ``(W, L, S, A, S)`` of the readings."""
    theta = rng.normal(scale=scale, size=mdp.num_features)
    allowed = np.flatnonzero(mdp.initial > 0)
    p0 = rng.dirichlet(np.ones(len(allowed)))
    pi = soft_backup(mdp, theta, length).policy
    t = mdp.dense_transitions()
    le = np.empty((windows, length) + t.shape)
    for w in range(windows):
        s = allowed[rng.choice(len(allowed), p=p0)]
        for i in range(length):
            a = rng.choice(mdp.num_actions, p=pi[i, s])
            y = mu[s, a] + rng.normal()
            le[w, i] = (-0.5 * (y - mu) ** 2)[:, :, None]
            s = rng.choice(mdp.num_states, p=t[s, a])
    return theta, le


def test_simulation_based_calibration():
    """Talts et al. 2018: over datasets drawn from the prior, the rank of the true weight
    among (thinned) posterior draws is uniform. 40 datasets, 19 draws each (ranks 0..19),
    in 4 bins of 5 ranks; a chi-square test at 0.001, and the 80% central intervals' cover."""
    rng = np.random.default_rng(11)
    base = random_mdp(rng, 4, 2, k=2)
    mdp = TabularMDP(base.dense_transitions(), base.features, np.array([0.4, 0.3, 0.3, 0.0]))
    mu = rng.normal(scale=1.0, size=(4, 2))
    scale, datasets, thin = 1.0, 40, 19
    ranks = np.empty((datasets, 2), dtype=int)
    covered = np.zeros(2, dtype=int)
    for d in range(datasets):
        theta, le = simulate_dataset(rng, mdp, mu, scale, 3, 5)
        sample = sample_posterior(mdp, le, np.zeros(2),
                                  PosteriorOptions(prior_scale=scale, seed=d, steps=60))
        draws = sample.draws
        pick = draws[np.linspace(0, len(draws) - 1, thin).astype(int)]
        ranks[d] = (pick < theta).sum(axis=0)
        lo, hi = np.quantile(draws, [0.1, 0.9], axis=0)
        covered += (lo <= theta) & (theta <= hi)
    from scipy.stats import binom, chisquare

    for j in range(2):
        counts = np.bincount(ranks[:, j] // 5, minlength=4)
        assert chisquare(counts).pvalue > 1e-3, counts
        assert binom.cdf(covered[j], datasets, 0.8) > 1e-3, covered  # not too few
        assert binom.sf(covered[j] - 1, datasets, 0.8) > 1e-3, covered  # not too many
