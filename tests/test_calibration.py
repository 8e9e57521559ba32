"""Sensor gains learned with the reward: the per-epoch pairwise posterior against
enumeration, the sound's sufficient statistics against the samples likelihood, the closed-form
gain step against a numerical maximum, and the alternation's objective, monotone."""

import itertools
import json
import os
import subprocess

import numpy as np
import pytest
import scipy.optimize as opt
from brute_force import joint, random_mdp, random_policy

from robust_irl_cli.inference.smoothing import pair_marginals, smooth
from robust_irl_cli.sensors.sound import log_likelihood_samples
from robust_irl_cli.sensors.sound_gains import (
    gain_step,
    sound_statistics,
    statistics_log_likelihood,
)


def _enumerated_pairs(mdp, policy, dense, p0):
    """``P(s_i, a_i, s_{i+1} | o)`` ``(L, S, A, S)`` by enumerating every chain and s_L."""
    length = dense.shape[0]
    s_count, a_count = mdp.num_states, mdp.num_actions
    t = mdp.dense_transitions()
    out = np.zeros((length, s_count, a_count, s_count))
    sa = list(itertools.product(range(s_count), range(a_count)))
    for z in itertools.product(sa, repeat=length):
        states = np.array([x[0] for x in z])
        actions = np.array([x[1] for x in z])
        p = joint(mdp, policy, dense, p0, states, actions)
        for i in range(length - 1):
            out[i, states[i], actions[i], states[i + 1]] += p
        s, a = states[-1], actions[-1]
        w = t[s, a] * np.exp(dense[-1, s, a])
        out[-1, s, a] += p * w / w.sum()
    return out / out[0].sum()


@pytest.mark.parametrize("implementation", ["scaled", "log"])
@pytest.mark.parametrize("seed,s,a,length", [(0, 2, 2, 3), (1, 3, 1, 4), (2, 2, 2, 4)])
def test_pair_marginals_equal_enumeration(seed, s, a, length, implementation):
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, s, a)
    policy = random_policy(rng, s, a, length)
    dense = rng.normal(scale=2.0, size=(length, s, a, s))
    p0 = rng.random(s) + 0.1
    p0 /= p0.sum()
    ss, aa, nn = mdp.support()
    xi, ll = pair_marginals(mdp, policy, dense[:, ss, aa, nn], p0,
                            implementation=implementation)
    want = _enumerated_pairs(mdp, policy, dense, p0)[:, ss, aa, nn]
    np.testing.assert_allclose(xi[0], want, atol=1e-12)
    # summed over epochs they are smooth's transition counts; its log-likelihood too
    post = smooth(mdp, policy, dense[:, ss, aa, nn], p0)
    np.testing.assert_allclose(xi[0].sum(axis=0), post.transition_counts, atol=1e-12)
    assert ll[0] == pytest.approx(post.log_likelihood, abs=1e-10)


def _epochs(rng, count, n=12):
    taus = [np.sort(rng.random(n)) for _ in range(count)]
    ys = [rng.normal(0.3, 0.1, n) for _ in range(count)]
    return taus, ys


def test_statistics_give_the_samples_likelihood():
    rng = np.random.default_rng(3)
    curves = np.array([[1.0, -1.0, 2.0], [0.0, 0.0, 1.5], [2.0, 1.0, 0.5], [1.0, -2.0, 0.5]])
    taus, ys = _epochs(rng, 5)
    taus.append(np.array([]))  # an epoch without sound
    ys.append(np.array([]))
    ys[1][3] = np.nan  # a damaged sample, skipped by both
    k = np.array([1.0, 0.6, 0.3, 2.0])
    got = statistics_log_likelihood(sound_statistics(curves, taus, ys), k, 0.05)
    for i, (tau, y) in enumerate(zip(taus, ys)):
        want = log_likelihood_samples(tau, y, curves, k, 0.05) if len(tau) else np.zeros(4)
        # the last curve has r^2 < 0 inside [0, 1): -inf for both
        np.testing.assert_allclose(got[i], want, rtol=1e-10)
    assert np.all(np.isneginf(got[:5, 3])) and np.all(got[5] == 0)


def test_the_gain_step_maximises_the_expected_log_likelihood():
    rng = np.random.default_rng(4)
    curves = np.array([[1.0, -1.0, 2.0], [0.0, 0.0, 1.5], [0.5, 0.2, 1.0], [0.0, 0.0, 3.0]])
    kind = np.array([0, 1, 2, 2])
    taus, ys = _epochs(rng, 8)
    stats = sound_statistics(curves, taus, ys)
    xi = rng.random((8, 4))
    xi /= xi.sum(axis=1, keepdims=True)

    def minus_q(x):
        k, sigma = x[:3][kind], np.exp(x[3])
        return -float(np.sum(xi * statistics_log_likelihood(stats, k, sigma)))

    step = gain_step(stats, kind, xi, np.ones(3), min_mass=0.0)
    best = opt.minimize(minus_q, np.array([1.0, 1.0, 1.0, np.log(0.1)]), method="BFGS",
                        options={"gtol": 1e-10})
    np.testing.assert_allclose(step.gains, best.x[:3], rtol=1e-5)
    assert step.sigma == pytest.approx(np.exp(best.x[3]), rel=1e-5)
    assert minus_q(np.append(step.gains, np.log(step.sigma))) <= best.fun + 1e-9
    np.testing.assert_allclose(step.mass.sum(), 8.0)
    # a kind with too little posterior mass keeps its gain
    kept = gain_step(stats, kind, xi, np.array([5.0, 6.0, 7.0]), min_mass=1e6)
    np.testing.assert_array_equal(kept.gains, [5.0, 6.0, 7.0])
    assert not kept.updated.any()


def test_the_gain_step_in_blocks_of_windows_is_the_whole_one_to_the_bit():
    """The gain step makes the (W, L, nnz) pairwise posteriors a block of windows at a time
    and sums them per motion at once (a building floor's would be 4.75 GiB at 120 minutes):
    any block size gives the same motion posterior, so the same gains, bit for bit."""
    from types import SimpleNamespace

    import robust_irl_cli.irl.calibrate as calibrate
    from robust_irl_cli.core.planning import soft_backup

    rng = np.random.default_rng(6)
    mdp = random_mdp(rng, 6, 2)
    w_count, length, m_count = 5, 7, 9
    index = np.concatenate([np.arange(m_count), rng.integers(m_count, size=mdp.nnz - m_count)])
    taus, ys = _epochs(rng, w_count * length)
    curves = np.column_stack([rng.random(m_count), 0.1 * rng.random(m_count),
                              1.0 + rng.random(m_count)])
    model = calibrate.SoundEmissionModel(sound_statistics(curves, taus, ys),
                                         np.zeros((w_count * length, m_count)),
                                         rng.integers(3, size=m_count), index, w_count)
    log_e = model.log_emissions(np.array([1.0, 0.6, 0.3]), 0.1)
    fit = SimpleNamespace(policy=soft_backup(mdp, rng.normal(size=mdp.num_features),
                                             length).policy, initial=mdp.initial)
    whole = calibrate._gain_step(mdp, model, fit, log_e, np.ones(3), 0.0)
    one_window = 8 * length * (mdp.nnz + mdp.num_states * mdp.num_actions)
    saved = calibrate.PAIR_BLOCK_BYTES
    try:
        for block in (one_window, 2 * one_window):  # blocks of 1 and of 2 windows
            calibrate.PAIR_BLOCK_BYTES = block
            part = calibrate._gain_step(mdp, model, fit, log_e, np.ones(3), 0.0)
            np.testing.assert_array_equal(part.gains, whole.gains)
            np.testing.assert_array_equal(part.mass, whole.mass)
            assert part.sigma == whole.sigma
    finally:
        calibrate.PAIR_BLOCK_BYTES = saved
    assert whole.mass.sum() > 0


# ------------------------------------------------------------------ the alternation, a log

LOUD = ["--set", "sound.k_move=2.0", "--set", "sound.k_turn=1.2", "--set", "sound.k_stop=0.6"]


@pytest.fixture(scope="module")
def loud_log(tmp_path_factory):
    """A patrol log of a robot twice as loud as configs/patrol.yaml says (all three gains)."""
    from paths import PATROL_YAML, RIRL

    out = tmp_path_factory.mktemp("loud") / "loud.mcap"
    subprocess.run([*RIRL, "simulate", "-c", PATROL_YAML, "-o", str(out), "--seed", "3", "-q",
                    *LOUD], check=True)
    return out


def _learn(log, *extra, cache, quiet=True):
    from paths import PATROL_YAML, RIRL

    proc = subprocess.run([*RIRL, "learn", str(log), "-c", PATROL_YAML, "--json",
                           *(["-q"] if quiet else []),
                           "--set", "learn.bootstrap=0", *extra],
                          capture_output=True, text=True, env={**os.environ,
                                                               "RIRL_CACHE_DIR": str(cache)})
    return proc


def test_a_robot_twice_as_loud_gets_its_gains_and_its_reward(loud_log, tmp_path):
    proc = _learn(loud_log, "-m", "robust", "-m", "mlt", "--set", "sound.calibrate=true",
                  cache=tmp_path / "cache")
    assert proc.returncode == 0, proc.stderr
    results = {r["method"]: r for r in json.loads(proc.stdout)}
    for method in ("robust", "mlt"):  # the baseline learns from the calibrated emissions
        r = results[method]
        gains = r["sound_gains"]
        assert gains["k_move"] == pytest.approx(2.0, rel=0.05)
        assert gains["k_turn"] == pytest.approx(1.2, rel=0.05)
        assert gains["k_stop"] == pytest.approx(0.6, rel=0.05)
        cal = r["sound_calibration"]
        assert cal["calibrated"] and cal["converged"]
        assert cal["noise_std"] == pytest.approx(0.02, rel=0.1)
        assert cal["configured"] == {"k_move": 1.0, "k_turn": 0.6, "k_stop": 0.3}
    assert results["robust"]["ile"] == pytest.approx(0.0, abs=1e-9)  # the expert's policy
    objective = np.array(results["robust"]["sound_calibration"]["objective"])
    assert np.all(np.diff(objective) >= -1e-6 * np.abs(objective[1:]))  # monotone


def test_uncalibrated_the_loud_robot_misleads_and_says_its_gains(loud_log, tmp_path):
    proc = _learn(loud_log, "-m", "robust", cache=tmp_path / "cache")
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)[0]
    assert r["sound_gains"] == {"k_move": 1.0, "k_turn": 0.6, "k_stop": 0.3}
    assert r["sound_calibration"] == {"calibrated": False}


def test_the_alternation_never_lowers_the_objective(loud_log, tmp_path):
    """From the configured gains (no screening), every reward step and gain step keeps J
    from falling, on sound alone and fused."""
    from paths import PATROL_YAML

    from robust_irl_cli.domains import build_domain
    from robust_irl_cli.irl.calibrate import CalibrationOptions, alternate
    from robust_irl_cli.settings import load_config
    from robust_irl_cli.stages.cache import Cache
    from robust_irl_cli.stages.calibration import configured_gains, emission_model
    from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
    from robust_irl_cli.stages.learn import _full_windows, _range_motion_part, fit_options

    cfg = load_config(PATROL_YAML)
    ing = load_ingest(ingest_logs([loud_log], cfg, Cache(tmp_path / "cache")))
    domain = build_domain(cfg.domain)
    full, _, _ = _full_windows(ing, cfg, None)
    rows = np.concatenate(full)
    for observation in ("sound", "fused"):
        model = emission_model(domain, ing, cfg, observation, rows, len(full),
                               lambda m: _range_motion_part(domain, ing, cfg, rows, m))
        run = alternate(domain.mdp, model, configured_gains(cfg), ing.meta["pooled_noise_std"],
                        fit_options(cfg), CalibrationOptions(max_rounds=8))
        j = run.objective
        assert len(j) == 2 * run.rounds + 1
        assert np.all(np.diff(j) >= -1e-7 * np.abs(j[1:])), (observation, j)
        assert j[-1] > j[0] + 1.0


@pytest.mark.parametrize("setting,why", [
    ("sound.likelihood=params", "needs sound.likelihood samples"),
    ("learn.estep=gibbs", "needs learn.estep exact"),
])
def test_calibration_is_refused_where_it_cannot_run(loud_log, tmp_path, setting, why):
    proc = _learn(loud_log, "--set", "sound.calibrate=true", "--set", setting,
                  cache=tmp_path / "cache")
    assert proc.returncode == 2
    assert why in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_calibration_with_the_range_finder_alone_is_said_to_be_ignored(loud_log, tmp_path):
    proc = _learn(loud_log, "-m", "robust", "--set", "sound.calibrate=true",
                  "--observation", "range", cache=tmp_path / "cache", quiet=False)
    assert proc.returncode == 0, proc.stderr
    assert "sound.calibrate is ignored" in proc.stderr
