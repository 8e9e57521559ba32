"""R-hat and the effective sample size against chains whose answers are known: independent
draws, an AR(1) chain (integrated autocorrelation time (1 + rho) / (1 - rho)), chains that
disagree."""

import numpy as np

from robust_irl_cli.irl.mcmc_diagnostics import effective_sample_size, integrated_time, split_rhat


def ar1(rng, rho, n, chains):
    x = np.zeros((n, chains))
    e = rng.normal(size=(n, chains))
    x[0] = e[0] / np.sqrt(1 - rho**2)
    for t in range(1, n):
        x[t] = rho * x[t - 1] + e[t]
    return x


def test_independent_draws():
    x = np.random.default_rng(0).normal(size=(4000, 8))
    assert abs(split_rhat(x) - 1) < 0.005
    assert 0.85 * x.size < effective_sample_size(x) < 1.15 * x.size


def test_ar1_time():
    rng = np.random.default_rng(1)
    for rho in (0.5, 0.8, 0.9):
        tau = integrated_time(ar1(rng, rho, 20_000, 8))
        assert abs(tau / ((1 + rho) / (1 - rho)) - 1) < 0.15, (rho, tau)


def test_disagreeing_chains_and_a_trend():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(1000, 8))
    x[:, 0] += 3.0  # one chain elsewhere
    assert split_rhat(x) > 1.1
    y = rng.normal(size=(1000, 8)) + np.linspace(0, 3, 1000)[:, None]  # all drifting
    assert split_rhat(y) > 1.1  # only the split halves see it


def test_degenerate_chains():
    assert split_rhat(np.ones((100, 4))) == 1.0
    stuck = np.ones((100, 4))
    stuck[:, 1] = 2.0
    assert split_rhat(stuck) == np.inf
    assert np.isnan(split_rhat(np.ones((3, 4))))
