"""EM: the exact M-step's gradient, monotone objective, informative emissions match the oracle."""

import warnings

import numpy as np
import pytest
from brute_force import random_mdp
from scipy.optimize import check_grad

from robust_irl_cli.core.metrics import ile
from robust_irl_cli.core.planning import dual_and_gradient, soft_backup, value_iteration
from robust_irl_cli.core.rollout import sample_trajectories
from robust_irl_cli.domains import build_domain
from robust_irl_cli.inference.smoothing import expected_feature_counts, smooth, start_marginal
from robust_irl_cli.irl.baselines import oracle
from robust_irl_cli.irl.em import (
    ConvergenceMonitor,
    LogLikelihoodDecreaseWarning,
    exact_mstep,
    expected_complete_log_likelihood,
)
from robust_irl_cli.irl.fit import robust_irl
from robust_irl_cli.irl.maxent import maxent_irl
from robust_irl_cli.irl.options import FitOptions
from robust_irl_cli.settings import config_from_mapping


def _posterior_problem(seed, deterministic, s=4, a=2, length=5, windows=3):
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, s, a, deterministic=deterministic)
    le = rng.normal(scale=2.0, size=(windows, length, mdp.nnz))
    pi = soft_backup(mdp, rng.normal(size=mdp.num_features), length).policy
    return mdp, smooth(mdp, pi, le), le, rng


@pytest.mark.parametrize("seed", range(3))
def test_exact_mstep_gradient(seed):
    mdp, post, _, rng = _posterior_problem(seed, deterministic=False)
    gamma = post.marginals.mean(axis=0)
    f = lambda th: expected_complete_log_likelihood(mdp, th, gamma)[0]
    g = lambda th: expected_complete_log_likelihood(mdp, th, gamma)[1]
    for _ in range(3):
        theta = rng.normal(scale=2.0, size=mdp.num_features)
        err = check_grad(f, g, theta, epsilon=1e-6)
        assert err <= 1e-5 * max(1.0, np.linalg.norm(g(theta))), err


@pytest.mark.parametrize("seed", range(3))
def test_maxent_dual_is_the_em_mstep_for_deterministic_transitions(seed):
    mdp, post, _, rng = _posterior_problem(seed, deterministic=True)
    gamma = post.marginals.mean(axis=0)
    target, p0 = expected_feature_counts(mdp, post), start_marginal(post)
    for _ in range(3):
        theta = rng.normal(size=mdp.num_features)
        q, dq = expected_complete_log_likelihood(mdp, theta, gamma)
        dual, grad, _ = dual_and_gradient(mdp, theta, target, 5, p0)
        assert abs(q + dual) < 1e-10
        np.testing.assert_allclose(dq, -grad, atol=1e-10)


def test_maxent_mstep_is_not_the_em_mstep_for_stochastic_transitions():
    mdp, post, _, _ = _posterior_problem(0, deterministic=False)
    gamma = post.marginals.mean(axis=0)
    target, p0 = expected_feature_counts(mdp, post), start_marginal(post)
    th_exact = exact_mstep(mdp, gamma, np.zeros(mdp.num_features), l2=1e-2)
    th_maxent = maxent_irl(mdp, target, 5, l2=1e-2, start_distribution=p0, tol=1e-10).theta
    q = lambda th: expected_complete_log_likelihood(mdp, th, gamma)[0] - 0.005 * th @ th
    assert q(th_exact) > q(th_maxent) + 1e-6
    # and the exact M-step is a stationary point of its objective
    _, g = expected_complete_log_likelihood(mdp, th_exact, gamma)
    np.testing.assert_allclose(g - 1e-2 * th_exact, 0.0, atol=1e-6)


def _assert_monotone(objective):
    drops = np.diff(objective)
    scale = np.maximum(1.0, np.abs(objective[:-1]))
    assert np.all(drops >= -1e-9 * scale), drops.min()


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("mstep,deterministic",
                         [("exact", False), ("exact", True), ("maxent", True)])
def test_em_objective_never_decreases(seed, mstep, deterministic):
    rng = np.random.default_rng(50 + seed)
    mdp = random_mdp(rng, 4, 2, deterministic=deterministic)
    le = rng.normal(scale=2.0, size=(3, 6, mdp.nnz))
    with warnings.catch_warnings():
        warnings.simplefilter("error", LogLikelihoodDecreaseWarning)
        for l2, iters in ((1e-2, 25), (0.0, 10)):  # l2 = 0: theta may run off, keep it short
            seen = []
            res = robust_irl(mdp, le, FitOptions(optimizer="em", mstep=mstep, l2=l2,
                                                 max_iter=iters, tol=1e-12, mstep_max_iter=100,
                                                 restarts=0),  # one run's trace
                             callback=seen.append)
            _assert_monotone(res.objective)
            assert res.objective[-1] > res.objective[0]
            penalty = np.array([3 * l2 / 2 * p.theta @ p.theta for p in seen])
            np.testing.assert_allclose(res.objective, res.log_likelihood - penalty, atol=1e-12)
    # the trace is the model's likelihood at the returned parameters
    ll = smooth(mdp, res.policy, le, res.initial).log_likelihood.sum()
    assert abs(ll - res.log_likelihood[-1]) < 1e-9


def test_monitor_warns_on_a_drop_and_converges():
    mon = ConvergenceMonitor(tol=1e-3)
    mon.report(-10.0)
    assert not mon.converged
    with pytest.warns(LogLikelihoodDecreaseWarning):
        mon.report(-10.5)
    mon.report(-10.4995)
    assert mon.converged
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mon.report(-11.0)  # a second drop is recorded, not warned about
    assert mon.drops == [1, 3]
    quiet = ConvergenceMonitor(tol=1e-3, warn=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        quiet.report(1.0)
        quiet.report(0.0)
    with pytest.raises(ValueError):
        FitOptions(estep="sampled")
    with pytest.raises(ValueError, match="lbfgs"):
        FitOptions(optimizer="lbfgs", estep="gibbs")
    assert FitOptions(estep="gibbs").resolved_optimizer == "em"
    assert FitOptions().resolved_optimizer == "lbfgs"


def _corridor(length=6, windows=8, epochs=20, seed=0):
    cfg = config_from_mapping({"domain": {
        "kind": "corridor", "slip": 0.1, "corridor": {"length": length},
        "reward": {"moved_forward": 1.0, "turned_around": -0.5}}})
    dom = build_domain(cfg.domain)
    mdp = dom.mdp
    greedy = value_iteration(mdp, dom.theta_true, dom.discount).policy
    pi = np.eye(mdp.num_actions)[greedy]
    traj = sample_trajectories(mdp, pi, windows, np.random.default_rng(seed), horizon=epochs)
    s, a, n = mdp.support()
    key = (s * mdp.num_actions + a) * mdp.num_states + n
    true = ((traj.states[:, :-1] * mdp.num_actions + traj.actions) * mdp.num_states
            + traj.states[:, 1:])
    le = np.where(true[..., None] == key, 0.0, -50.0)  # the true motion: log 0; others -50
    return dom, traj, le


@pytest.mark.parametrize("mstep,estep",
                         [("maxent", "exact"), ("exact", "exact"), ("maxent", "gibbs")])
def test_informative_emissions_recover_the_oracle(mstep, estep):
    dom, traj, le = _corridor()
    orc = oracle(dom.mdp, traj.states, traj.actions)
    assert ile(dom.mdp, dom.theta_true, orc.theta, dom.discount) == 0.0
    res = robust_irl(dom.mdp, le, FitOptions(optimizer="em", mstep=mstep, estep=estep,
                                             max_iter=20, tol=1e-8, gibbs_threshold=1e-2))
    assert ile(dom.mdp, dom.theta_true, res.theta, dom.discount) == 0.0
    np.testing.assert_allclose(res.feature_expectation, orc.target, rtol=1e-9)
    start = np.bincount(traj.states[:, 0], minlength=dom.mdp.num_states) / len(traj.states)
    np.testing.assert_allclose(res.initial, start, atol=1e-9)
    if mstep == "maxent":  # same target, same start distribution, same l2: the oracle's fit
        np.testing.assert_allclose(res.theta, orc.theta, rtol=1e-5)


def test_restarts_seeding_and_callback():
    rng = np.random.default_rng(3)
    mdp = random_mdp(rng, 4, 2)
    le = rng.normal(scale=2.0, size=(2, 5, mdp.nnz))
    seen = []
    options = FitOptions(optimizer="em", mstep="exact", restarts=2, seed=7, max_iter=6)
    a = robust_irl(mdp, le, options, callback=seen.append)
    b = robust_irl(mdp, le, options)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.objective, b.objective)
    assert a.restart_objectives.shape == (3,)
    assert a.objective[-1] == a.restart_objectives.max() == a.restart_objectives[a.best_restart]
    assert {p.restart for p in seen} == {0, 1, 2}
    best = [p.iteration for p in seen if p.restart == a.best_restart]
    assert best == list(range(a.iterations + 1))
    assert a.policy.shape == (5, 4, 2) and set(a.seconds) == {"planning", "estep", "mstep", "total"}
    with pytest.raises(ValueError, match="theta0"):
        robust_irl(mdp, le, options, theta0=np.zeros(7))


def test_gibbs_em_is_seeded():
    rng = np.random.default_rng(8)
    mdp = random_mdp(rng, 3, 2)
    le = rng.normal(scale=2.0, size=(2, 5, mdp.nnz))
    runs = [robust_irl(mdp, le, FitOptions(estep="gibbs", seed=s, max_iter=3,
                                           gibbs_threshold=1e-2))
            for s in (4, 4, 5)]
    np.testing.assert_array_equal(runs[0].theta, runs[1].theta)
    np.testing.assert_array_equal(runs[0].feature_expectation, runs[1].feature_expectation)
    assert not np.array_equal(runs[0].feature_expectation, runs[2].feature_expectation)


def test_maxent_mstep_can_decrease_the_likelihood_with_stochastic_transitions():
    # the finding behind mstep="exact": on this random MDP the first MaxEnt M-step
    # already lowers J, and the monitor says so
    rng = np.random.default_rng(51)
    mdp = random_mdp(rng, 4, 2)
    le = rng.normal(scale=2.0, size=(3, 6, mdp.nnz))
    with pytest.warns(LogLikelihoodDecreaseWarning):
        res = robust_irl(mdp, le, FitOptions(optimizer="em", mstep="maxent", max_iter=3,
                                             tol=1e-12, restarts=0))  # the run from 0
    assert res.objective[1] < res.objective[0]
    exact = robust_irl(mdp, le, FitOptions(optimizer="em", mstep="exact", max_iter=3, tol=1e-12,
                                           restarts=0))
    assert exact.objective[1] >= exact.objective[0]
