"""Smoothing under the best start distribution, and the profile likelihood L-BFGS climbs:
brute-force enumeration, an independent optimiser, finite differences, several starts."""

import warnings

import numpy as np
import pytest
from brute_force import enumerate_posterior, random_mdp, random_policy
from scipy.optimize import check_grad, minimize

from robust_irl_cli.core.planning import soft_backup
from robust_irl_cli.inference.smoothing import prepare_emissions, smooth
from robust_irl_cli.inference.start_profile import best_start, smooth_best_start
from robust_irl_cli.irl.marginal import marginal_objective


def _mixture_value(log_b, p):
    with np.errstate(divide="ignore"):
        return float(np.sum(np.log(np.exp(log_b) @ p)))


@pytest.mark.parametrize("seed", range(6))
def test_best_start_beats_an_independent_optimiser(seed):
    rng = np.random.default_rng(seed)
    w, s = rng.integers(2, 9), rng.integers(2, 7)
    log_b = rng.normal(scale=3.0, size=(w, s))
    log_b[rng.random((w, s)) < 0.2] = -np.inf  # some starts excluded by some windows
    log_b[:, 0] = np.maximum(log_b[:, 0], -5.0)  # every window has an allowed start
    allowed = np.ones(s, dtype=bool)
    allowed[rng.integers(1, s)] = False
    p = best_start(log_b, allowed)
    assert p[~allowed].sum() == 0 and abs(p.sum() - 1) < 1e-12 and np.all(p >= 0)

    def neg(eta):  # softmax over the allowed states, by L-BFGS from many starts
        q = np.zeros(s)
        e = np.exp(eta - eta.max())
        q[allowed] = e / e.sum()
        return -_mixture_value(log_b, q)

    best = min(minimize(neg, rng.normal(size=allowed.sum()), method="L-BFGS-B",
                        options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 10_000}).fun
               for _ in range(5))
    assert _mixture_value(log_b, p) >= -best - 1e-8
    # KKT: every allowed start's gradient is <= 1, and = 1 where it has mass
    grad = (np.exp(log_b) / (np.exp(log_b) @ p)[:, None]).mean(axis=0)
    assert np.all(grad[allowed] <= 1 + 1e-6)
    np.testing.assert_allclose(grad[allowed & (p > 1e-8)], 1.0, atol=1e-6)


def test_best_start_revives_a_start_its_guess_excluded():
    log_b = np.log(np.array([[1.0, 0.1], [0.1, 1.0], [0.1, 1.0]]))
    p = best_start(log_b, np.ones(2, dtype=bool), guess=np.array([1.0, 0.0]))
    assert p[1] > 0.5


def test_best_start_from_a_guess_that_gives_a_window_probability_zero():
    """A warm start (the last fit's p0) that is zero on every start a window can have come
    from: the fixed point could never leave it; the maximum is found from uniform instead,
    without a division by zero."""
    with np.errstate(divide="ignore"):
        log_b = np.log(np.array([[1.0, 0.0, 0.2], [0.0, 1.0, 0.0], [0.5, 0.0, 1.0]]))
    allowed = np.ones(3, dtype=bool)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = best_start(log_b, allowed, guess=np.array([1.0, 0.0, 0.0]))
    want = best_start(log_b, allowed)
    np.testing.assert_allclose(p, want, atol=1e-8)
    assert p[1] > 0.3  # window 1 can only have started in state 1


@pytest.mark.parametrize("seed", range(5))
def test_smooth_best_start_equals_brute_force(seed):
    rng = np.random.default_rng(100 + seed)
    s, a, length, windows = 3, 2, 3, 4
    mdp = random_mdp(rng, s, a)
    policy = random_policy(rng, s, a, length)
    dense = rng.normal(scale=2.0, size=(windows, length, s, a, s))
    allowed = np.array([True, True, seed % 2 == 0])
    # P(o^w | s_0 = s) by enumeration: the likelihood under a start that is surely s
    log_b = np.array([[enumerate_posterior(mdp, policy, dense[w], np.eye(s)[j])[1]
                       for j in range(s)] for w in range(windows)])
    got = smooth_best_start(mdp, policy, dense, allowed)
    np.testing.assert_allclose(got.log_start_likelihood, log_b, atol=1e-10)
    want_p0 = best_start(log_b, allowed)
    np.testing.assert_allclose(got.initial, want_p0, atol=1e-9)
    for w in range(windows):
        marg, ll, *_ = enumerate_posterior(mdp, policy, dense[w], got.initial)
        np.testing.assert_allclose(got.posterior.marginals[w], marg, atol=1e-9)
        assert abs(got.posterior.log_likelihood[w] - ll) < 1e-9
    # and no start distribution on the allowed states does better
    for _ in range(20):
        q = rng.random(s) * allowed
        q /= q.sum()
        assert smooth(mdp, policy, dense, q).log_likelihood.sum() <= \
            got.posterior.log_likelihood.sum() + 1e-9


def test_smooth_best_start_redoes_windows_it_cannot_scale_in_log_space(monkeypatch):
    import robust_irl_cli.inference.kernels as kernels

    redone = []
    log_smooth = kernels.log_smooth
    monkeypatch.setattr(kernels, "log_smooth",
                        lambda sup, le, *a, **kw: redone.append(list(a[2]))
                        or log_smooth(sup, le, *a, **kw))
    rng = np.random.default_rng(7)
    mdp = random_mdp(rng, 4, 2)
    policy = random_policy(rng, 4, 2, 6)
    le = rng.normal(size=(3, 6, mdp.nnz))
    s, _, s_next = mdp.support()
    # window 1: epoch 2 insists on arriving in state 0, epoch 3 on leaving state 1; only
    # e^-600 terms join them: the scaled normalisers fall below TINY, log space is exact
    le[1, 2] = np.where(s_next == 0, 0.0, -600.0)
    le[1, 3] = np.where(s == 1, 0.0, -600.0)
    got = smooth_best_start(mdp, policy, le)
    assert redone and all(windows == [1] for windows in redone)
    want = smooth(mdp, policy, le, got.initial, implementation="log")
    np.testing.assert_allclose(got.posterior.marginals, want.marginals, atol=1e-9)
    np.testing.assert_allclose(got.posterior.log_likelihood, want.log_likelihood, rtol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_profile_gradient_matches_finite_differences(seed):
    """dF/dtheta of F(theta) = max_p0 J(theta, p0) (envelope theorem) against finite
    differences of the exact F."""
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, 4, 2)
    em = prepare_emissions(mdp, rng.normal(scale=2.0, size=(5, 6, mdp.nnz)))
    allowed = np.ones(mdp.num_states, dtype=bool)
    p0 = np.full(mdp.num_states, 0.25)

    def f(th):
        return marginal_objective(mdp, em, th, p0, 0.01, allowed).objective

    def g(th):
        return marginal_objective(mdp, em, th, p0, 0.01, allowed).grad_theta

    for _ in range(3):
        theta = rng.normal(scale=1.5, size=mdp.num_features)
        err = check_grad(f, g, theta, epsilon=1e-6)
        assert err <= 1e-5 * max(1.0, np.linalg.norm(g(theta))), err
        # F is J at its own p0*, which beats J at a fixed p0
        fixed = marginal_objective(mdp, em, theta, p0, 0.01)
        assert f(theta) >= fixed.objective - 1e-9
        sb = soft_backup(mdp, theta, 6)
        assert fixed.policy.shape == sb.policy.shape


def _flat_corridor(seed: int, tmp_path):
    """A corridor log at sound noise 4x its loudest reading: a flat likelihood."""
    from paths import CONFIGS

    from robust_irl_cli.domains import build_domain
    from robust_irl_cli.logs.simulate import write_log
    from robust_irl_cli.settings import load_config
    from robust_irl_cli.stages.cache import Cache
    from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
    from robust_irl_cli.stages.learn import learning_data

    cfg = load_config(CONFIGS / "corridor.yaml", ["sound.noise_std=1.24"])
    log = tmp_path / f"corridor-{seed}.mcap"
    write_log(cfg, seed, log, epochs=320)
    domain = build_domain(cfg.domain)
    ing = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "cache")))
    return domain, learning_data(domain, ing, cfg, cfg.learn.observation).log_emissions


@pytest.mark.parametrize("seed", [1, 3])
def test_the_default_fit_reaches_the_maximum_on_a_flat_likelihood(seed, tmp_path):
    """The default fit (from theta = 0, its own p0, the configured ridge) ends within 0.01
    nats of the best of four starts, the truth among them. (EM from 0 stopped 0.17-0.56
    nats short on such logs; benchmarks/bench_fit.py --flat runs six seeds. Its seed 0 seemed
    to have two maxima 0.016 nats apart: the lower was a stop of the old fixed point for p0,
    where the exact gradient is 24 times L-BFGS's tolerance.)"""
    from robust_irl_cli.irl.fit import robust_irl
    from robust_irl_cli.irl.options import FitOptions

    domain, le = _flat_corridor(seed, tmp_path)
    default = robust_irl(domain.mdp, le)
    assert default.converged and default.optimizer == "lbfgs"
    starts = [domain.theta_true, np.array([2.0, -2.0]), np.array([-2.0, 2.0])]
    tight = FitOptions(tol=1e-9, max_iter=500)
    best = max(robust_irl(domain.mdp, le, tight, theta0=t).objective[-1] for t in starts)
    assert default.objective[-1] >= max(best, default.objective[-1]) - 0.01
    # the objective reported is J at the returned theta and its own p0
    check = marginal_objective(domain.mdp, prepare_emissions(domain.mdp, le), default.theta,
                               default.initial, 0.01)
    assert abs(check.objective - default.objective[-1]) < 1e-6
