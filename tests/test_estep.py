"""The exact E-step against brute-force enumeration, the prior, and long windows."""

import numpy as np
import pytest
from brute_force import enumerate_posterior, random_mdp, random_policy

from robust_irl_cli.core.planning import occupancy
from robust_irl_cli.inference.smoothing import (
    expected_feature_counts,
    forward_messages,
    log_likelihood,
    smooth,
    start_marginal,
)


def _case(seed, s, a, length, stationary):
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, s, a)
    policy = random_policy(rng, s, a, None if stationary else length)
    dense = rng.normal(scale=2.0, size=(length, s, a, s))
    p0 = rng.random(s) + 0.1
    return mdp, policy, dense, p0 / p0.sum()


CASES = [(seed, s, a, length, stat)
         for seed, (s, a, length)
         in enumerate([(1, 1, 1), (2, 2, 3), (3, 2, 4), (3, 1, 4), (2, 2, 4)])
         for stat in (False, True)]


@pytest.fixture(params=["fast", "fast-streamed", "log-reduceat", "log-sparse"])
def summation(request, monkeypatch):
    """Run a test with the probability-space path (emission factors stored for both passes,
    or recomputed in each), and with the log-space path with each way of summing over the
    support (small / large arrays)."""
    from functools import partial
    from types import SimpleNamespace

    import robust_irl_cli.inference.kernels as kernels

    implementation = "scaled"
    if request.param == "fast-streamed":
        monkeypatch.setattr(kernels, "STORE_BYTES", -1)
    elif request.param != "fast":
        implementation = "log"
        monkeypatch.setattr(kernels, "SMALL", 10**12 if request.param == "log-reduceat" else -1)
    return SimpleNamespace(
        name=request.param,
        smooth=partial(smooth, implementation=implementation),
        log_likelihood=partial(log_likelihood, implementation=implementation),
        forward_messages=partial(forward_messages, implementation=implementation))


@pytest.mark.parametrize("seed,s,a,length,stationary", CASES)
def test_smooth_equals_brute_force(seed, s, a, length, stationary, summation):
    mdp, policy, dense, p0 = _case(seed, s, a, length, stationary)
    marg, ll, trans, _, _ = enumerate_posterior(mdp, policy, dense, p0)
    ss, aa, nn = mdp.support()
    support_form = dense[:, ss, aa, nn]
    for le in (dense, support_form):
        post = summation.smooth(mdp, policy, le, p0)
        np.testing.assert_allclose(post.marginals, marg, rtol=0, atol=1e-10)
        assert abs(post.log_likelihood - ll) < 1e-10
        np.testing.assert_allclose(post.transition_counts, trans[ss, aa, nn], atol=1e-10)
        assert abs(summation.log_likelihood(mdp, policy, le, p0) - ll) < 1e-10
        lean = summation.smooth(mdp, policy, le, p0, transition_counts=False)
        assert lean.transition_counts is None
        np.testing.assert_allclose(lean.marginals, marg, rtol=0, atol=1e-10)
        assert abs(lean.log_likelihood - ll) < 1e-10


def test_batched_equals_per_window(summation):
    rng = np.random.default_rng(7)
    mdp = random_mdp(rng, 3, 2)
    policy = random_policy(rng, 3, 2, 4)
    les = rng.normal(size=(5, 4, mdp.nnz)) * 3
    post = summation.smooth(mdp, policy, les)
    for w in range(5):
        single = summation.smooth(mdp, policy, les[w])
        np.testing.assert_allclose(post.marginals[w], single.marginals, atol=1e-12)
        assert abs(post.log_likelihood[w] - single.log_likelihood) < 1e-10
        marg, ll, _, _, _ = enumerate_posterior(
            mdp, policy, _dense(mdp, les[w]), mdp.initial)
        np.testing.assert_allclose(post.marginals[w], marg, atol=1e-10)
        assert abs(post.log_likelihood[w] - ll) < 1e-10
    feats = expected_feature_counts(mdp, post)
    expect = np.mean([np.einsum("isa,sak->k", post.marginals[w], mdp.features) for w in range(5)],
                     axis=0)
    np.testing.assert_allclose(feats, expect, atol=1e-12)
    np.testing.assert_allclose(start_marginal(post), post.marginals[:, 0].sum(-1).mean(0),
                               atol=1e-12)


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


def test_epoch_offsets_only_shift_the_log_likelihood(summation):
    """Adding a constant c[w, i] to every log-emission of window w, epoch i multiplies
    P(o^w) by exp(sum_i c[w, i]) and leaves the posterior alone, however large c is."""
    rng = np.random.default_rng(8)
    mdp = random_mdp(rng, 4, 2)
    policy = random_policy(rng, 4, 2, 6)
    le = rng.normal(scale=2.0, size=(3, 6, mdp.nnz))
    offsets = rng.uniform(-3000, 3000, size=(3, 6))
    base = summation.smooth(mdp, policy, le)
    moved = summation.smooth(mdp, policy, le + offsets[..., None])
    np.testing.assert_allclose(moved.marginals, base.marginals, atol=1e-12)
    np.testing.assert_allclose(moved.transition_counts, base.transition_counts, atol=1e-12)
    np.testing.assert_allclose(moved.log_likelihood, base.log_likelihood + offsets.sum(axis=1),
                               rtol=1e-12)


def _never_action_zero(seed, length):
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, 3, 2)
    policy = random_policy(rng, 3, 2, length)
    policy[..., 0], policy[..., 1] = 0.0, 1.0
    le = rng.normal(size=(2, length, mdp.nnz))
    return mdp, policy, le, mdp.support()[1] == 0


def test_huge_emissions_on_impossible_motions_fall_back_to_log_space():
    """Action 0 is never taken, so its transitions' emissions cannot matter; at +900 nats
    they leave every other motion below the probability-space range (a normaliser
    underflows), and the window is recomputed in log space."""
    import robust_irl_cli.inference.kernels as kernels

    mdp, policy, le, action0 = _never_action_zero(4, 4)
    huge = le.copy()
    huge[1][:, action0] = 900.0
    _, ok = kernels.prob_forward(kernels.blocks(mdp, 2), huge, kernels.epoch_shifts(huge),
                                 policy, mdp.initial)
    assert ok.tolist() == [True, False]
    got, want = smooth(mdp, policy, huge), smooth(mdp, policy, le)
    np.testing.assert_allclose(got.marginals, want.marginals, atol=1e-12)
    np.testing.assert_allclose(got.transition_counts, want.transition_counts, atol=1e-12)
    np.testing.assert_allclose(got.log_likelihood, want.log_likelihood, rtol=1e-12)
    marg, ll, _, _, _ = enumerate_posterior(mdp, policy, _dense(mdp, le[1]), mdp.initial)
    np.testing.assert_allclose(got.marginals[1], marg, atol=1e-10)
    assert abs(got.log_likelihood[1] - ll) < 1e-10


def test_unreachable_state_with_huge_emissions_caps_backward_messages(summation):
    """State 0 is never visited (not initial, no way in) and its self-loops emit +500 nats
    per epoch: its backward message grows ~1e217 per epoch past the cap, which must not
    disturb the posterior of the reachable states."""
    rng = np.random.default_rng(9)
    t = rng.random((3, 2, 3)) + 0.1
    t[:, :, 0] = 0.0
    t[0] = 0.0
    t[0, :, 0] = 1.0
    t /= t.sum(axis=2, keepdims=True)
    from robust_irl_cli.core.mdp import TabularMDP

    mdp = TabularMDP(t, (rng.random((3, 2, 2)) < 0.5).astype(float), np.array([0.0, 0.5, 0.5]))
    length = 5
    policy = random_policy(rng, 3, 2, length)
    le = rng.normal(size=(length, mdp.nnz))
    le[:, mdp.support()[0] == 0] = 500.0
    post = summation.smooth(mdp, policy, le)
    marg, ll, trans, _, _ = enumerate_posterior(mdp, policy, _dense(mdp, le), mdp.initial)
    np.testing.assert_allclose(post.marginals, marg, atol=1e-10)
    assert abs(post.log_likelihood - ll) < 1e-10 * abs(ll)
    ss, aa, nn = mdp.support()
    np.testing.assert_allclose(post.transition_counts, trans[ss, aa, nn], atol=1e-10)


def test_forward_messages_are_predictive_marginals(summation):
    """``alpha_i = P(z_i | o_0..o_{i-1})``: the last marginal of the window cut after epoch
    i with epoch i unobserved; and the log-likelihood is ``smooth``'s."""

    rng = np.random.default_rng(12)
    mdp = random_mdp(rng, 3, 2)
    length = 5
    policy = random_policy(rng, 3, 2, length)
    le = rng.normal(scale=2.0, size=(2, length, mdp.nnz))
    alpha, ll = summation.forward_messages(mdp, policy, le)
    assert alpha.shape == (2, length, 3, 2)
    np.testing.assert_allclose(ll, summation.smooth(mdp, policy, le).log_likelihood, rtol=1e-12)
    for i in range(length):
        cut = le[:, : i + 1].copy()
        cut[:, i] = 0.0
        np.testing.assert_allclose(alpha[:, i],
                                   summation.smooth(mdp, policy[: i + 1], cut).marginals[:, i],
                                   atol=1e-12)
