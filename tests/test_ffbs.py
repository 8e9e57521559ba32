"""FFBS: exact posterior draws of whole chains (against enumeration), convergence, seeding."""

from collections import Counter

import numpy as np
import pytest
import scipy.stats as st
from brute_force import chains, joint, random_mdp, random_policy

from robust_irl_cli.inference.ffbs import ffbs_feature_expectations, sample_chains
from robust_irl_cli.inference.smoothing import expected_feature_counts, smooth


def _problem(seed, s=3, a=2, length=5, windows=3, stationary=False):
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, s, a, sparsity=0.4)
    policy = random_policy(rng, s, a, None if stationary else length)
    le = rng.normal(scale=1.5, size=(windows, length, mdp.nnz))
    return mdp, policy, le


def _chain_probabilities(mdp, policy, le):
    """``{(s_0..s_{L-1}, a_0..a_{L-1}): P(chain | o)}`` by enumeration, ``le (L, nnz)``."""
    length = le.shape[0]
    s, a, n = mdp.support()
    dense = np.full((length,) + (mdp.num_states, mdp.num_actions, mdp.num_states), -np.inf)
    dense[:, s, a, n] = le
    p = {tuple(x) + tuple(y): joint(mdp, policy, dense, mdp.initial, x, y)
         for x, y in chains(mdp, length)}
    total = sum(p.values())
    return {k: v / total for k, v in p.items()}


@pytest.mark.parametrize("stationary", [False, True])
def test_chain_distribution_matches_enumeration(stationary):
    mdp, policy, le = _problem(1, s=2, a=2, length=3, windows=2, stationary=stationary)
    draws = 20_000
    states, actions = sample_chains(mdp, policy, le, draws=draws, seed=0)
    assert states.shape == actions.shape == (draws, 2, 3)
    for w in range(2):
        probs = _chain_probabilities(mdp, policy, le[w])
        seen = Counter(tuple(x) + tuple(y) for x, y in zip(states[:, w], actions[:, w]))
        assert all(probs[k] > 0 for k in seen), "a chain of probability 0 was drawn"
        keys = [k for k, p in probs.items() if p > 0]
        assert len(keys) > 10  # the test has teeth: many chains possible
        observed = np.array([seen.get(k, 0) for k in keys])
        expected = np.array([probs[k] for k in keys]) * draws
        rare = expected < 5  # pooled: the chi-square law needs expected counts >= 5
        observed = np.r_[observed[~rare], observed[rare].sum()]
        expected = np.r_[expected[~rare], expected[rare].sum()]
        assert st.chisquare(observed, expected).pvalue > 1e-3


def test_single_window_shapes():
    mdp, policy, le = _problem(2, windows=1)
    states, actions = sample_chains(mdp, policy, le[0], draws=4)
    assert states.shape == actions.shape == (4, 5)
    res = ffbs_feature_expectations(mdp, policy, le[0], threshold=1e-2)
    assert res.marginals.shape == (5, 3, 2) and res.states.shape == (5,)


def test_agrees_with_exact_within_monte_carlo_error():
    mdp, policy, le = _problem(4, length=6, windows=4)
    post = smooth(mdp, policy, le)
    exact = expected_feature_counts(mdp, post)
    res = ffbs_feature_expectations(mdp, policy, le, threshold=2e-5, seed=1)
    assert res.converged
    trace = res.draw_features
    se = trace.std(axis=0, ddof=1) / np.sqrt(len(trace))  # i.i.d. draws
    assert np.all(np.abs(res.feature_expectation - exact) <= 3 * se + 1e-12), (
        res.feature_expectation, exact, se)
    np.testing.assert_allclose(res.marginals.sum(axis=(2, 3)), 1.0)
    np.testing.assert_allclose(
        np.einsum("wisa,sak->k", res.marginals, mdp.features) / 4, res.feature_expectation,
        atol=1e-10)
    # empirical marginals within 4 binomial standard errors of the exact ones
    n = len(trace)
    sd = np.sqrt(post.marginals * (1 - post.marginals) / n)
    assert np.all(np.abs(res.marginals - post.marginals) <= 4 * sd + 1e-3)


def test_same_seed_same_result_and_seed_matters():
    mdp, policy, le = _problem(2, stationary=True)
    a = ffbs_feature_expectations(mdp, policy, le, threshold=1e-3, seed=5)
    b = ffbs_feature_expectations(mdp, policy, le, threshold=1e-3, seed=5)
    c = ffbs_feature_expectations(mdp, policy, le, threshold=1e-3, seed=6)
    np.testing.assert_array_equal(a.draw_features, b.draw_features)
    np.testing.assert_array_equal(a.marginals, b.marginals)
    assert a.draws == b.draws
    assert not np.array_equal(a.draw_features[:20], c.draw_features[:20])


def test_stopping_rule_and_cap():
    mdp, policy, le = _problem(0)
    for batch in (1, 7):
        moves = []
        res = ffbs_feature_expectations(mdp, policy, le, threshold=1e-3, seed=0, patience=4,
                                        batch=batch, callback=lambda sweep, d, m=moves: m.append(d))
        assert res.converged and res.draws == len(res.draw_features) == len(moves) + 1
        assert all(d < 1e-3 for d in moves[-4:]) and not moves[-5] < 1e-3
        np.testing.assert_allclose(res.feature_expectation, res.draw_features.mean(axis=0),
                                   atol=1e-10)
    capped = ffbs_feature_expectations(mdp, policy, le, threshold=1e-9, seed=0, max_sweeps=30,
                                       batch=8)
    assert not capped.converged and capped.draws == 30 == len(capped.draw_features)


def test_huge_epoch_offsets_do_not_change_the_draws():
    """The posterior ignores a constant added to an epoch's log-emissions, however large."""
    mdp, policy, le = _problem(6)
    offsets = np.random.default_rng(0).uniform(-3000, 3000, size=le.shape[:2])
    a = sample_chains(mdp, policy, le, draws=50, seed=2)
    b = sample_chains(mdp, policy, le + offsets[..., None], draws=50, seed=2)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_em_with_the_ffbs_estep():
    """``robust_irl(estep="ffbs")``: its E-step estimates the exact feature expectations
    (within Monte Carlo error), and EM runs on it."""
    from robust_irl_cli.core.planning import soft_backup
    from robust_irl_cli.irl.fit import robust_irl
    from robust_irl_cli.irl.options import FitOptions

    mdp, _, le = _problem(5, length=6, windows=4)
    first = robust_irl(mdp, le, FitOptions(estep="ffbs", max_iter=0, gibbs_threshold=1e-4,
                                            seed=2, restarts=0))  # the E-step at theta = 0
    policy = soft_backup(mdp, np.zeros(mdp.num_features), 6).policy
    exact = expected_feature_counts(mdp, smooth(mdp, policy, le))
    res = ffbs_feature_expectations(mdp, policy, le, threshold=1e-4)
    se = res.draw_features.std(axis=0, ddof=1) / np.sqrt(len(res.draw_features))
    assert np.all(np.abs(first.feature_expectation - exact) <= 4 * se)
    fit = robust_irl(mdp, le, FitOptions(estep="ffbs", max_iter=5, gibbs_threshold=1e-3, seed=2))
    assert fit.iterations == 5 and np.all(np.isfinite(fit.theta))
    assert np.all(np.isfinite(fit.log_likelihood))
