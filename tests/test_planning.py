import itertools

import numpy as np
import pytest
from tiny import enumerate_trajectories, random_mdp

from robust_irl_cli.core.planning import (
    dual_and_gradient,
    expected_features,
    occupancy,
    policy_evaluation,
    soft_backup,
    value_iteration,
)

CASES = [(s, a, h, seed) for s in (1, 2, 4) for a in (1, 3) for h in (1, 2, 4) for seed in (0, 1)]


def _small_cases():
    for s, a, h, seed in CASES:
        if s ** (h + 1) * a**h <= 40_000:
            yield s, a, h, seed


@pytest.mark.parametrize("s,a,h,seed", list(_small_cases()))
def test_occupancy_and_features_equal_brute_force_enumeration(s, a, h, seed):
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, s, a, k=3)
    theta = rng.normal(size=3) * 2
    back = soft_backup(mdp, theta, h)
    d = occupancy(mdp, back.policy)
    brute_d = np.zeros((h, s, a))
    brute_f = np.zeros(3)
    total = 0.0
    for states, actions, p in enumerate_trajectories(mdp, back.policy, h):
        total += p
        for i in range(h):
            brute_d[i, states[i], actions[i]] += p
            brute_f += p * mdp.features[states[i], actions[i]]
    assert total == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(d, brute_d, atol=1e-10, rtol=0)
    np.testing.assert_allclose(expected_features(mdp, theta, h), brute_f, atol=1e-10, rtol=0)


@pytest.mark.parametrize("seed", range(4))
def test_deterministic_mdp_trajectory_distribution_is_exp_reward_over_z(seed):
    rng = np.random.default_rng(seed)
    s, a, h = 3, 2, 4
    mdp = random_mdp(rng, s, a, k=2, deterministic=True)
    theta = rng.normal(size=2) * 1.5
    back = soft_backup(mdp, theta, h)
    t = mdp.dense_transitions()
    for s0 in range(s):
        weights, probs = [], []
        for actions in itertools.product(range(a), repeat=h):
            state, ret, p = s0, 0.0, 1.0
            for i, act in enumerate(actions):
                ret += theta @ mdp.features[state, act]
                p *= back.policy[i, state, act]
                state = int(np.argmax(t[state, act]))
            weights.append(ret)
            probs.append(p)
        weights = np.array(weights)
        log_z = back.v[0, s0]
        np.testing.assert_allclose(np.array(probs), np.exp(weights - log_z), atol=1e-10, rtol=0)
        assert log_z == pytest.approx(np.log(np.exp(weights).sum()), abs=1e-10)


def test_soft_backup_shapes_terminal_condition_and_partition():
    rng = np.random.default_rng(3)
    mdp = random_mdp(rng, 4, 3, k=2)
    theta = np.array([0.5, -1.0])
    back = soft_backup(mdp, theta, 5)
    assert back.q.shape == (5, 4, 3) and back.v.shape == (5, 4) and back.policy.shape == (5, 4, 3)
    np.testing.assert_allclose(back.policy.sum(axis=2), 1.0, atol=1e-12)
    # V_H = 0: the last epoch's Q is the immediate reward
    np.testing.assert_allclose(back.q[-1], mdp.reward(theta), atol=0)
    assert back.log_partition == pytest.approx(mdp.initial @ back.v[0], abs=1e-14)


def test_soft_backup_is_stable_for_large_rewards():
    rng = np.random.default_rng(4)
    mdp = random_mdp(rng, 4, 3, k=2)
    back = soft_backup(mdp, np.array([800.0, -900.0]), 30)
    assert np.all(np.isfinite(back.v)) and np.all(np.isfinite(back.policy))
    np.testing.assert_allclose(back.policy.sum(axis=2), 1.0, atol=1e-12)


def test_stationary_policy_occupancy_matches_repeated_time_varying():
    rng = np.random.default_rng(5)
    mdp = random_mdp(rng, 4, 3, k=1)
    pi = rng.random((4, 3))
    pi /= pi.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(
        occupancy(mdp, pi, horizon=6), occupancy(mdp, np.broadcast_to(pi, (6, 4, 3))), atol=1e-15
    )
    with pytest.raises(ValueError, match="horizon"):
        occupancy(mdp, pi)


def test_dual_gradient_passes_check_grad():
    import scipy.optimize as opt

    rng = np.random.default_rng(6)
    mdp = random_mdp(rng, 4, 3, k=3)
    target = rng.random(3) * 3
    for l2 in (0.0, 0.3):
        f = lambda th, l2=l2: dual_and_gradient(mdp, th, target, 5, l2=l2)[0]  # noqa: E731
        g = lambda th, l2=l2: dual_and_gradient(mdp, th, target, 5, l2=l2)[1]  # noqa: E731
        for _ in range(3):
            x = rng.normal(size=3)
            assert opt.check_grad(f, g, x, epsilon=1e-6) < 1e-5


@pytest.mark.parametrize("seed", range(5))
def test_value_iteration_agrees_with_policy_evaluation_of_its_greedy_policy(seed):
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, 6, 3, k=2)
    theta = rng.normal(size=2)
    sol = value_iteration(mdp, theta, 0.9)
    v_pi = policy_evaluation(mdp, sol.policy, theta, 0.9)
    np.testing.assert_allclose(sol.v, v_pi, atol=1e-9)
    # Bellman optimality holds
    q = mdp.reward(theta) + 0.9 * mdp.expected_next(sol.v)
    np.testing.assert_allclose(sol.v, q.max(axis=1), atol=1e-9)


def test_policy_evaluation_of_a_stochastic_policy_matches_a_dense_solve():
    rng = np.random.default_rng(7)
    mdp = random_mdp(rng, 5, 2, k=2)
    pi = rng.random((5, 2))
    pi /= pi.sum(axis=1, keepdims=True)
    theta = np.array([1.0, -2.0])
    t = mdp.dense_transitions()
    p = np.einsum("sa,sat->st", pi, t)
    r = (pi * mdp.reward(theta)).sum(axis=1)
    dense = np.linalg.solve(np.eye(5) - 0.8 * p, r)
    np.testing.assert_allclose(policy_evaluation(mdp, pi, theta, 0.8), dense, atol=1e-12)


def test_bad_arguments_raise():
    rng = np.random.default_rng(8)
    mdp = random_mdp(rng, 3, 2, k=2)
    with pytest.raises(ValueError, match="discount"):
        value_iteration(mdp, np.zeros(2), 1.0)
    with pytest.raises(ValueError, match="horizon"):
        soft_backup(mdp, np.zeros(2), 0)
    with pytest.raises(ValueError, match="theta"):
        soft_backup(mdp, np.zeros(3), 2)
