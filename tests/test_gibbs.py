"""The Gibbs E-step: exact full conditionals, convergence to the exact smoother, seeding."""

import numpy as np
import pytest
from brute_force import joint, random_mdp, random_policy

from robust_irl_cli.inference.gibbs import full_conditional, gibbs_feature_expectations
from robust_irl_cli.inference.smoothing import expected_feature_counts, smooth


def _problem(seed, s=3, a=2, length=5, windows=3, stationary=False):
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, s, a, sparsity=0.3)
    policy = random_policy(rng, s, a, None if stationary else length)
    le = rng.normal(scale=1.5, size=(windows, length, mdp.nnz))
    return mdp, policy, le


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("length", [1, 2, 4])
def test_full_conditional_equals_brute_force(seed, length):
    mdp, policy, le = _problem(seed, length=length, windows=1)
    rng = np.random.default_rng(100 + seed)
    s, a, n = mdp.support()
    dense = np.full((length, 3, 2, 3), -np.inf)
    dense[:, s, a, n] = le[0]
    # a chain of positive probability: from the prior
    from robust_irl_cli.core.rollout import sample_trajectories
    traj = sample_trajectories(mdp, policy, 1, rng)
    states, actions = traj.states[0, :length], traj.actions[0]
    for node in range(length):
        p = np.zeros((3, 2))
        for x in range(3):
            for y in range(2):
                st, ac = states.copy(), actions.copy()
                st[node], ac[node] = x, y
                p[x, y] = joint(mdp, policy, dense, mdp.initial, st, ac)
        p /= p.sum()
        got = full_conditional(mdp, policy, le[0], None, states, actions, node)
        np.testing.assert_allclose(got, p, atol=1e-12)


def test_agrees_with_exact_within_monte_carlo_error():
    mdp, policy, le = _problem(1, length=6, windows=4)
    exact = expected_feature_counts(mdp, smooth(mdp, policy, le))
    res = gibbs_feature_expectations(mdp, policy, le, threshold=2e-5, burn_in=50, seed=3,
                                     max_sweeps=200_000)
    assert res.converged
    trace = res.sweep_features
    batches = trace[: len(trace) // 25 * 25].reshape(25, -1, trace.shape[1]).mean(axis=1)
    se = batches.std(axis=0, ddof=1) / np.sqrt(25)
    assert np.all(np.abs(res.feature_expectation - exact) <= 4 * se + 1e-12), (
        res.feature_expectation, exact, se)
    assert res.marginals.shape == (4, 6, 3, 2)
    np.testing.assert_allclose(res.marginals.sum(axis=(2, 3)), 1.0)
    # the empirical marginals carry the same estimate
    np.testing.assert_allclose(
        np.einsum("wisa,sak->k", res.marginals, mdp.features) / 4, res.feature_expectation,
        atol=1e-10)


def test_same_seed_same_result_and_seed_matters():
    mdp, policy, le = _problem(2, stationary=True)
    a = gibbs_feature_expectations(mdp, policy, le, threshold=1e-3, seed=5)
    b = gibbs_feature_expectations(mdp, policy, le, threshold=1e-3, seed=5)
    c = gibbs_feature_expectations(mdp, policy, le, threshold=1e-3, seed=6)
    np.testing.assert_array_equal(a.feature_expectation, b.feature_expectation)
    np.testing.assert_array_equal(a.marginals, b.marginals)
    assert a.sweeps == b.sweeps
    assert not np.array_equal(a.sweep_features, c.sweep_features)


def test_tighter_threshold_is_closer_on_average():
    mdp, policy, le = _problem(4, length=5, windows=2)
    exact = expected_feature_counts(mdp, smooth(mdp, policy, le))
    errors = {}
    for threshold in (1e-2, 1e-4):
        errs = []
        for seed in range(8):
            res = gibbs_feature_expectations(mdp, policy, le, threshold=threshold, burn_in=10,
                                             seed=seed, init="prior")
            errs.append(np.abs(res.feature_expectation - exact).sum())
        errors[threshold] = np.mean(errs)
    assert errors[1e-4] < errors[1e-2]


def test_stopping_rule_and_cap():
    mdp, policy, le = _problem(0)
    moves = []
    res = gibbs_feature_expectations(mdp, policy, le, threshold=1e-3, burn_in=5, seed=0,
                                     patience=4, callback=lambda sweep, d: moves.append(d))
    assert res.converged and res.sweeps == 5 + len(res.sweep_features)
    assert all(d < 1e-3 for d in moves[-4:]) and not moves[-5] < 1e-3
    np.testing.assert_allclose(res.feature_expectation, res.sweep_features.mean(axis=0), atol=1e-10)
    capped = gibbs_feature_expectations(mdp, policy, le, threshold=1e-9, burn_in=5, seed=0,
                                        max_sweeps=30)
    assert not capped.converged and capped.sweeps == 30 and len(capped.sweep_features) == 25


def test_continuing_the_chain():
    mdp, policy, le = _problem(3)
    a = gibbs_feature_expectations(mdp, policy, le, threshold=1e-3, seed=1)
    assert a.states.shape == a.actions.shape == (3, 5)
    b = gibbs_feature_expectations(mdp, policy, le, threshold=1e-3, seed=2, burn_in=0,
                                   init=(a.states, a.actions))
    exact = expected_feature_counts(mdp, smooth(mdp, policy, le))
    both = np.vstack([a.sweep_features, b.sweep_features])
    batches = both[: len(both) // 10 * 10].reshape(10, -1, both.shape[1]).mean(axis=1)
    se = batches.std(axis=0, ddof=1) / np.sqrt(10)
    assert np.all(np.abs(both.mean(axis=0) - exact) <= 4 * se + 1e-12)
