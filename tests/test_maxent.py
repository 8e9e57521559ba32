import numpy as np
import pytest
from paths import CORRIDOR_YAML, PATROL_YAML
from tiny import random_mdp

from robust_irl_cli.core.metrics import ile
from robust_irl_cli.core.planning import expected_features, soft_backup
from robust_irl_cli.core.rollout import feature_counts, sample_next_states, sample_trajectories
from robust_irl_cli.domains import build_domain
from robust_irl_cli.irl.maxent import maxent_irl
from robust_irl_cli.settings import load_config


@pytest.mark.parametrize("seed", range(4))
def test_lbfgs_matches_target_moments_at_convergence(seed):
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, 4, 3, k=3)
    theta_star = rng.normal(size=3)
    target = expected_features(mdp, theta_star, 6)
    res = maxent_irl(mdp, target, 6, tol=1e-9)
    assert res.converged
    np.testing.assert_allclose(expected_features(mdp, res.theta, 6), target, atol=1e-6)
    np.testing.assert_allclose(res.feature_gap, 0.0, atol=1e-6)


def test_l2_optimum_has_gap_minus_l2_theta():
    rng = np.random.default_rng(11)
    mdp = random_mdp(rng, 4, 3, k=2)
    target = expected_features(mdp, np.array([1.0, -1.0]), 5)
    res = maxent_irl(mdp, target, 5, l2=0.5, tol=1e-9)
    assert res.converged
    np.testing.assert_allclose(res.feature_gap, -0.5 * res.theta, atol=1e-7)


def test_warm_start_from_the_optimum_needs_no_iterations():
    rng = np.random.default_rng(12)
    mdp = random_mdp(rng, 4, 2, k=2)
    target = expected_features(mdp, np.array([0.3, 0.7]), 4)
    first = maxent_irl(mdp, target, 4, tol=1e-9)
    again = maxent_irl(mdp, target, 4, tol=1e-6, initial=first.theta)
    assert again.converged and again.iterations <= 1
    np.testing.assert_allclose(again.theta, first.theta, atol=1e-6)


def test_expgrad_reaches_the_lbfgs_optimum():
    rng = np.random.default_rng(13)
    mdp = random_mdp(rng, 4, 3, k=2)
    target = expected_features(mdp, np.array([0.8, -0.4]), 5)
    exact = maxent_irl(mdp, target, 5, tol=1e-9)
    eg = maxent_irl(mdp, target, 5, method="expgrad", tol=1e-6, max_iter=20_000, step_size=2.0)
    np.testing.assert_allclose(eg.theta, exact.theta, atol=1e-3)
    assert eg.gradient_norm < 1e-4


def test_bad_arguments_raise():
    rng = np.random.default_rng(14)
    mdp = random_mdp(rng, 3, 2, k=2)
    with pytest.raises(ValueError, match="target_features"):
        maxent_irl(mdp, np.zeros(3), 3)
    with pytest.raises(ValueError, match="method"):
        maxent_irl(mdp, np.zeros(2), 3, method="newton")


def test_next_state_sampler_matches_transition_probabilities():
    rng = np.random.default_rng(15)
    mdp = random_mdp(rng, 3, 2, k=1)
    n = 200_000
    s = np.full(n, 1)
    a = np.full(n, 0)
    freq = np.bincount(sample_next_states(mdp, s, a, rng), minlength=3) / n
    expected = mdp.dense_transitions()[1, 0]
    assert np.all(np.abs(freq - expected) < 4 * np.sqrt(expected * (1 - expected) / n) + 1e-12)


@pytest.mark.parametrize("config", [CORRIDOR_YAML, PATROL_YAML])
def test_demonstrations_from_the_soft_optimal_policy_give_back_the_reward(config):
    dom = build_domain(load_config(config).domain)
    mdp, horizon = dom.mdp, 30
    rng = np.random.default_rng(0)
    policy = soft_backup(mdp, dom.theta_true, horizon).policy
    demos = sample_trajectories(mdp, policy, 4000, rng)
    target = feature_counts(mdp, demos.states, demos.actions)
    start = np.bincount(demos.states[:, 0], minlength=mdp.num_states) / 4000
    res = maxent_irl(mdp, target, horizon, start_distribution=start, tol=1e-8)
    assert res.converged
    np.testing.assert_allclose(
        expected_features(mdp, res.theta, horizon, initial=start), target, atol=1e-6
    )
    assert ile(mdp, dom.theta_true, res.theta, dom.discount) == 0.0
    # 4000 demonstrations pin the weights down to a few percent
    np.testing.assert_allclose(res.theta, dom.theta_true, rtol=0.1, atol=0.05)
