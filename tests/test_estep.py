"""The exact E-step against brute-force enumeration, the prior, and long windows."""

import numpy as np
import pytest
from brute_force import enumerate_posterior, random_mdp, random_policy

from robust_irl_cli.estep import (
    expected_feature_counts,
    log_likelihood,
    smooth,
    start_marginal,
)
from robust_irl_cli.planning import occupancy


def _case(seed, s, a, length, stationary):
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, s, a)
    policy = random_policy(rng, s, a, None if stationary else length)
    dense = rng.normal(scale=2.0, size=(length, s, a, s))
    p0 = rng.random(s) + 0.1
    return mdp, policy, dense, p0 / p0.sum()


CASES = [(seed, s, a, length, stat)
         for seed, (s, a, length) in enumerate([(1, 1, 1), (2, 2, 3), (3, 2, 4), (3, 1, 4), (2, 2, 4)])
         for stat in (False, True)]


@pytest.fixture(params=["reduceat", "sparse"])
def summation(request, monkeypatch):
    """Run a test with each way of summing over the support (small / large arrays)."""
    import robust_irl_cli.estep as estep

    monkeypatch.setattr(estep, "_SMALL", 10**12 if request.param == "reduceat" else -1)
    return request.param


@pytest.mark.parametrize("seed,s,a,length,stationary", CASES)
def test_smooth_equals_brute_force(seed, s, a, length, stationary, summation):
    mdp, policy, dense, p0 = _case(seed, s, a, length, stationary)
    marg, ll, trans, _, _ = enumerate_posterior(mdp, policy, dense, p0)
    ss, aa, nn = mdp.support()
    support_form = dense[:, ss, aa, nn]
    for le in (dense, support_form):
        post = smooth(mdp, policy, le, p0)
        np.testing.assert_allclose(post.marginals, marg, rtol=0, atol=1e-10)
        assert abs(post.log_likelihood - ll) < 1e-10
        np.testing.assert_allclose(post.transition_counts, trans[ss, aa, nn], atol=1e-10)
        assert abs(log_likelihood(mdp, policy, le, p0) - ll) < 1e-10
        lean = smooth(mdp, policy, le, p0, transition_counts=False)
        assert lean.transition_counts is None
        np.testing.assert_allclose(lean.marginals, marg, rtol=0, atol=1e-10)
        assert abs(lean.log_likelihood - ll) < 1e-10


def test_batched_equals_per_window(summation):
    rng = np.random.default_rng(7)
    mdp = random_mdp(rng, 3, 2)
    policy = random_policy(rng, 3, 2, 4)
    les = rng.normal(size=(5, 4, mdp.nnz)) * 3
    post = smooth(mdp, policy, les)
    for w in range(5):
        single = smooth(mdp, policy, les[w])
        np.testing.assert_allclose(post.marginals[w], single.marginals, atol=1e-12)
        assert abs(post.log_likelihood[w] - single.log_likelihood) < 1e-10
        marg, ll, _, _, _ = enumerate_posterior(
            mdp, policy, _dense(mdp, les[w]), mdp.initial)
        np.testing.assert_allclose(post.marginals[w], marg, atol=1e-10)
        assert abs(post.log_likelihood[w] - ll) < 1e-10
    feats = expected_feature_counts(mdp, post)
    expect = np.mean([np.einsum("isa,sak->k", post.marginals[w], mdp.features) for w in range(5)], axis=0)
    np.testing.assert_allclose(feats, expect, atol=1e-12)
    np.testing.assert_allclose(start_marginal(post), post.marginals[:, 0].sum(-1).mean(0), atol=1e-12)


def _dense(mdp, le):
    s, a, n = mdp.support()
    out = np.full((le.shape[0], mdp.num_states, mdp.num_actions, mdp.num_states), -7.0)
    out[:, s, a, n] = le
    return out


def test_dense_off_support_entries_ignored():
    rng = np.random.default_rng(3)
    mdp = random_mdp(rng, 3, 2, sparsity=0.6)
    policy = random_policy(rng, 3, 2)
    le = rng.normal(size=(3, mdp.nnz))
    d1, d2 = _dense(mdp, le), _dense(mdp, le)
    d2[d2 == -7.0] = 123.0
    a, b = smooth(mdp, policy, d1), smooth(mdp, policy, d2)
    np.testing.assert_array_equal(a.marginals, b.marginals)


@pytest.mark.parametrize("stationary", [False, True])
def test_no_observation_gives_prior(stationary):
    rng = np.random.default_rng(11)
    mdp = random_mdp(rng, 6, 3)
    length = 12
    policy = random_policy(rng, 6, 3, None if stationary else length)
    post = smooth(mdp, policy, np.zeros((2, length, mdp.nnz)))
    occ = occupancy(mdp, policy, horizon=length)
    for w in range(2):
        np.testing.assert_allclose(post.marginals[w], occ, atol=1e-12)
    np.testing.assert_allclose(post.log_likelihood, 0.0, atol=1e-12)


def test_long_window_does_not_underflow():
    rng = np.random.default_rng(5)
    mdp = random_mdp(rng, 5, 2)
    policy = random_policy(rng, 5, 2)
    length = 10_000
    ss, aa, nn = mdp.support()
    # informative: emissions favour one random motion per epoch by 4 nats, log densities ~ -3
    le = -3.0 + rng.normal(size=(length, mdp.nnz))
    le[np.arange(length), rng.integers(0, mdp.nnz, length)] += 4.0
    post = smooth(mdp, policy, le)
    assert np.isfinite(post.log_likelihood) and post.log_likelihood < -1000
    assert np.all(np.isfinite(post.marginals))
    np.testing.assert_allclose(post.marginals.sum(axis=(1, 2)), 1.0, atol=1e-10)
    # the log-likelihood is additive over a split of the window's first half? check vs a
    # reference: the same chain scored with an epoch-constant shift adds L * shift
    shifted = smooth(mdp, policy, le - 1.5)
    assert abs(shifted.log_likelihood - (post.log_likelihood - 1.5 * length)) < 1e-6
    np.testing.assert_allclose(shifted.marginals, post.marginals, atol=1e-10)


def test_impossible_observations_raise():
    rng = np.random.default_rng(2)
    mdp = random_mdp(rng, 2, 2)
    le = np.full((3, mdp.nnz), -np.inf)
    with pytest.raises(ValueError, match="probability 0"):
        smooth(mdp, random_policy(rng, 2, 2), le)


def test_bad_shapes_raise():
    rng = np.random.default_rng(2)
    mdp = random_mdp(rng, 2, 2)
    with pytest.raises(ValueError, match="log_emissions"):
        smooth(mdp, random_policy(rng, 2, 2), np.zeros((3, mdp.nnz + 1)))
    with pytest.raises(ValueError, match="policy"):
        smooth(mdp, random_policy(rng, 2, 2, 5), np.zeros((3, mdp.nnz)))


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_or_plus_inf_emissions_raise(bad):
    rng = np.random.default_rng(2)
    mdp = random_mdp(rng, 2, 2)
    le = np.zeros((3, mdp.nnz))
    le[1, 0] = bad
    with pytest.raises(ValueError, match="NaN"):
        smooth(mdp, random_policy(rng, 2, 2), le)


@pytest.mark.parametrize("stationary", [False, True])
def test_long_window_equals_a_dense_textbook_forward_backward(stationary):
    from brute_force import dense_forward_backward

    rng = np.random.default_rng(21)
    mdp = random_mdp(rng, 4, 2)
    length = 300
    policy = random_policy(rng, 4, 2, None if stationary else length)
    dense = rng.normal(scale=3.0, size=(length, 4, 2, 4))
    marg, ll = dense_forward_backward(mdp, policy, dense, mdp.initial)
    post = smooth(mdp, policy, dense[:, *mdp.support()])
    np.testing.assert_allclose(post.marginals, marg, atol=1e-10)
    assert abs(post.log_likelihood - ll) < 1e-8 * abs(ll)
