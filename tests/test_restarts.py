"""The likelihood has several maxima, on flat corridor logs and on noisy patrol logs alike
(``benchmarks/bench_restarts.py``); the default fit, with its up to four restarts, ends at
the highest of them found from several starts (the truth among them), where one start from
theta = 0 stops short. ``restart_patience`` can stop the restarts early, once that many
starts in a row find no higher maximum; it is off by default, as a later start can still
find the highest."""

from dataclasses import replace

import numpy as np
import pytest
from brute_force import random_mdp
from paths import CONFIGS

from robust_irl_cli.domains import build_domain
from robust_irl_cli.inference.smoothing import prepare_emissions
from robust_irl_cli.irl.fit import robust_irl
from robust_irl_cli.irl.options import RESTART_GAIN, FitOptions
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
from robust_irl_cli.stages.learn import fit_options, learning_data

LOGS = {  # (config, overrides, seed): logs where one start from 0 stops short
    # the corridor at sound noise 1.0, true reward (1, 0): maxima near (1.0, -2.7) (from 0
    # and from the truth), (1.3, -2.8) (from (2, -2); 0.09 nats higher) and (2.7, -2.2)
    # (from (-2, 2); 0.10 nats higher). (Seed 2's maxima near (0, -1.3) and (2.9, -1.6),
    # 0.57 nats apart, are both there, but since best_start is exact the fit from 0 reaches
    # the higher one; on seeds 4 and 12 it stops 0.46 and 0.28 nats short and so do the
    # default's restarts.)
    "corridor": ("corridor.yaml", ["sound.noise_std=1.0", "domain.reward.moved_forward=1",
                                   "domain.reward.turned_around=0"], 14),
    # (The patrol at sound noise 0.5, fused, seed 0, was here with "two maxima about 1 nat
    # apart": the lower one was the old fixed point's, which from a warm start with a
    # weight of 1e-177 where the maximum wants one stopped 0.73 nats below max_p0 J, and
    # L-BFGS stopped there; with best_start exact all four starts reach one maximum, as
    # they do on seeds 1-10. test_stopping_the_restarts_early has a patrol log whose
    # restarts find a higher maximum.)
}


@pytest.fixture(scope="module", params=sorted(LOGS))
def several_maxima(request, tmp_path_factory):
    name, sets, seed = LOGS[request.param]
    root = tmp_path_factory.mktemp("restarts")
    cfg = load_config(CONFIGS / name, sets + ["simulate.epochs=400", "ingest.window=40"])
    write_log(cfg, seed, root / "log.mcap")
    domain = build_domain(cfg.domain)
    data = learning_data(domain, load_ingest(ingest_logs([root / "log.mcap"], cfg,
                                                         Cache(root))), cfg,
                         cfg.learn.observation)
    return domain, cfg, prepare_emissions(domain.mdp, data.log_emissions)


def test_the_default_fit_reaches_the_highest_of_several_maxima(several_maxima):
    domain, cfg, emissions = several_maxima
    mdp, options = domain.mdp, fit_options(cfg)
    assert options.restarts == FitOptions().restarts == 4
    one = replace(options, restarts=0)
    starts = [np.zeros(2), domain.theta_true, np.array([2.0, -2.0]), np.array([-2.0, 2.0])]
    best = max(robust_irl(mdp, emissions, one, theta0=s).objective[-1] for s in starts)
    from_zero = robust_irl(mdp, emissions, one)
    assert from_zero.objective[-1] < best - 0.05  # several maxima: one start stops short
    fit = robust_irl(mdp, emissions, options)
    assert len(fit.restart_objectives) == 5 and fit.best_restart > 0
    assert fit.objective[-1] >= best - 0.01
    again = robust_irl(mdp, emissions, options)  # the restarts are seeded
    np.testing.assert_array_equal(again.theta, fit.theta)


@pytest.mark.parametrize("patience", [1, 2, 3])
def test_the_restarts_stop_after_patience_starts_without_a_gain(patience):
    rng = np.random.default_rng(19)  # a log whose third start finds a higher maximum
    mdp = random_mdp(rng, 5, 2, 3)
    le = rng.normal(scale=2.0, size=(3, 6, mdp.nnz))
    options = FitOptions(restarts=8, restart_patience=0, restart_scale=3.0, seed=19)
    every = robust_irl(mdp, le, options)
    assert len(every.restart_objectives) == 9
    fit = robust_irl(mdp, le, replace(options, restart_patience=patience))
    ran = len(fit.restart_objectives)
    # the same starts, in the same order: the first `ran` of the full run
    np.testing.assert_array_equal(fit.restart_objectives, every.restart_objectives[:ran])
    stale, best = [], -np.inf  # starts in a row without a gain of RESTART_GAIN, after each
    for j in every.restart_objectives:
        stale.append(0 if j > best + RESTART_GAIN else stale[-1] + 1)
        best = max(best, j)
    assert 0 in stale[1:]  # a later start gains: the count starts again
    stop = next((i + 1 for i, k in enumerate(stale) if k >= patience), 9)
    assert ran == stop
    assert fit.objective[-1] == fit.restart_objectives.max()


def test_stopping_the_restarts_early_can_miss_the_highest_maximum(tmp_path):
    """Why ``restart_patience`` is off by default: on this patrol log (the paper's ``params``
    sound likelihood, noise 0.1, the paper sweep's seed 1) the first four starts end at one
    maximum and only the last finds one more than 1 nat higher; stopping after two starts in a
    row without a gain misses it."""
    cfg = load_config(CONFIGS / "patrol.yaml", [
        "learn.observation=sound", "sound.likelihood=params", "sound.noise_std=0.1",
        "simulate.epochs=400", "ingest.window=40"])
    write_log(cfg, 1, tmp_path / "log.mcap")
    domain = build_domain(cfg.domain)
    data = learning_data(domain, load_ingest(ingest_logs([tmp_path / "log.mcap"], cfg,
                                                         Cache(tmp_path))), cfg,
                         cfg.learn.observation)
    emissions = prepare_emissions(domain.mdp, data.log_emissions)
    options = fit_options(cfg)
    assert options.restart_patience == FitOptions().restart_patience == 0
    every = robust_irl(domain.mdp, emissions, options)
    assert every.best_restart == 4
    assert every.objective[-1] > every.restart_objectives[:4].max() + 1.0
    early = robust_irl(domain.mdp, emissions, replace(options, restart_patience=2))
    assert len(early.restart_objectives) == 3
    assert early.objective[-1] < every.objective[-1] - 1.0
