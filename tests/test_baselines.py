"""Baselines: Viterbi against brute force, most likely trajectory, oracle moment matching."""

import numpy as np
import pytest
from brute_force import enumerate_posterior, random_mdp, random_policy

from robust_irl_cli.core.planning import expected_features, soft_backup
from robust_irl_cli.core.rollout import sample_trajectories
from robust_irl_cli.irl.baselines import (
    feature_counts,
    most_likely_trajectory,
    oracle,
    viterbi,
    viterbi_irl,
)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("stationary", [False, True])
def test_viterbi_equals_brute_force(seed, stationary):
    rng = np.random.default_rng(seed)
    s, a, length = 3, 2, 4
    mdp = random_mdp(rng, s, a)
    policy = random_policy(rng, s, a, None if stationary else length)
    dense = rng.normal(scale=2.0, size=(length, s, a, s))
    p0 = rng.dirichlet(np.ones(s))
    _, _, _, (bs, ba), blp = enumerate_posterior(mdp, policy, dense, p0)
    for le in (dense, dense[:, *mdp.support()]):
        path = viterbi(mdp, policy, le, p0)
        np.testing.assert_array_equal(path.states, bs)
        np.testing.assert_array_equal(path.actions, ba)
        assert abs(path.log_prob - blp) < 1e-10


def test_viterbi_batched():
    rng = np.random.default_rng(9)
    mdp = random_mdp(rng, 3, 2, sparsity=0.6)
    policy = random_policy(rng, 3, 2, 3)
    les = rng.normal(scale=3.0, size=(4, 3, mdp.nnz))
    path = viterbi(mdp, policy, les)
    for w in range(4):
        one = viterbi(mdp, policy, les[w])
        np.testing.assert_array_equal(path.states[w], one.states)
        assert path.log_prob[w] == one.log_prob


def test_most_likely_trajectory_per_epoch_argmax_and_skip():
    rng = np.random.default_rng(4)
    mdp = random_mdp(rng, 4, 3)
    le = rng.normal(scale=2.0, size=(2, 5, mdp.nnz))
    le[1, 2] = 0.0  # no observation
    res = most_likely_trajectory(mdp, le)
    t = mdp.dense_transitions()
    dense = np.full((2, 5, 4, 3, 4), -np.inf)
    s, a, n = mdp.support()
    dense[:, :, s, a, n] = le
    target = np.zeros(mdp.num_features)
    count = 0
    for w in range(2):
        for i in range(5):
            if w == 1 and i == 2:
                assert res.states[w, i] == -1 and res.actions[w, i] == -1
                continue
            p = np.einsum("xay,xay->xa", t, np.exp(dense[w, i]))
            bs, ba = np.unravel_index(np.argmax(p), p.shape)
            assert (res.states[w, i], res.actions[w, i]) == (bs, ba)
            target += mdp.features[bs, ba]
            count += 1
    np.testing.assert_allclose(res.target, 5 * target / count, atol=1e-12)
    np.testing.assert_allclose(res.start_distribution,
                               np.bincount(res.states[:, 0], minlength=4) / 2)


def test_feature_counts_and_oracle_moment_matching():
    rng = np.random.default_rng(0)
    mdp = random_mdp(rng, 5, 3)
    length = 6
    theta = np.array([1.0, -0.5, 0.3])
    pi = soft_backup(mdp, theta, length).policy
    traj = sample_trajectories(mdp, pi, 40, np.random.default_rng(1))
    fc = feature_counts(mdp, traj.states, traj.actions)
    loop = np.mean([sum(mdp.features[traj.states[w, i], traj.actions[w, i]] for i in range(length))
                    for w in range(40)], axis=0)
    np.testing.assert_allclose(fc, loop, atol=1e-12)
    res = oracle(mdp, traj.states, traj.actions, l2=0.0, tol=1e-10)
    model = expected_features(mdp, res.theta, length, res.start_distribution)
    np.testing.assert_allclose(model, fc, atol=1e-6)
    reg = oracle(mdp, traj.states, traj.actions)
    np.testing.assert_allclose(reg.fit.feature_gap, -1e-2 * reg.theta, atol=1e-6)


def test_viterbi_irl_uses_the_viterbi_chain():
    rng = np.random.default_rng(2)
    mdp = random_mdp(rng, 4, 2)
    le = rng.normal(scale=3.0, size=(3, 5, mdp.nnz))
    uniform = np.full((4, 2), 0.5)
    one = viterbi_irl(mdp, le, max_iter=1)
    path = viterbi(mdp, uniform, le)
    np.testing.assert_array_equal(one.states, path.states)
    np.testing.assert_allclose(one.target, feature_counts(mdp, path.states, path.actions))
    many = viterbi_irl(mdp, le, max_iter=10)
    assert 1 <= many.iterations <= 10
    # at a fixed point the chain is the Viterbi chain under the fitted reward's policy
    if many.iterations < 10:
        again = viterbi(mdp, soft_backup(mdp, many.theta, 5).policy, le)
        np.testing.assert_array_equal(again.states, many.states)
