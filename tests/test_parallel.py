"""Work across processes and what a fit keeps between E-steps: the same results whatever
the number of workers, threads or kept factors (issue 28, item 5)."""

import dataclasses
import os
import subprocess

import numpy as np
import pytest
from brute_force import random_mdp

from robust_irl_cli.core import parallel
from robust_irl_cli.core.parallel import ordered_map, resolve_jobs
from robust_irl_cli.irl.bootstrap import BootstrapOptions
from robust_irl_cli.irl.fit import robust_irl
from robust_irl_cli.irl.methods import bootstrap_method, method_refit, run_method
from robust_irl_cli.irl.options import FitOptions

needs_fork = pytest.mark.skipif(not parallel.can_fork(), reason="no fork start method")


def _square_with_pid(x):
    return x * x, os.getpid()


@needs_fork
def test_ordered_map_keeps_the_order_and_uses_other_processes():
    big = np.arange(10**6)  # inherited by the forked workers, not pickled

    def task(i):
        return int(big[i * 1000]), os.getpid()

    out = ordered_map(task, range(40), jobs=2)
    assert [v for v, _ in out] == [i * 1000 for i in range(40)]
    assert os.getpid() not in {pid for _, pid in out}
    serial = ordered_map(task, range(40), jobs=1)
    assert [v for v, _ in serial] == [v for v, _ in out]
    assert {pid for _, pid in serial} == {os.getpid()}


@needs_fork
def test_a_worker_s_own_map_runs_in_the_worker_and_errors_come_back():
    def nested(i):
        return [pid for _, pid in ordered_map(_square_with_pid, range(3), jobs=2)], os.getpid()

    for inner, worker in ordered_map(nested, range(4), jobs=2):
        assert set(inner) == {worker}  # no second level of processes

    def fails(i):
        if i == 5:
            raise KeyError("refit 5")
        return i

    with pytest.raises(KeyError, match="refit 5"):
        ordered_map(fails, range(10), jobs=2)
    assert parallel._TASK is None  # the next map starts clean


def _resolved_in_a_worker(jobs):
    return resolve_jobs(jobs)


def test_jobs_zero_means_one_inside_a_pool_s_worker():
    """A sweep's Dask workers are daemonic, as a multiprocessing pool's: the pool has the
    cores, so 0 resolves to one there, and a number given stays as given."""
    import multiprocessing as mp

    with mp.get_context("fork").Pool(1) as pool:
        assert pool.map(_resolved_in_a_worker, [0, 3]) == [1, 3]


def test_jobs_zero_means_one_per_core():
    assert resolve_jobs(0) == parallel.available_cores() >= 1
    assert resolve_jobs(3) == 3
    with pytest.raises(ValueError, match="jobs"):
        resolve_jobs(-1)


def _problem(seed=3, windows=8, length=6):
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, 5, 2)
    return mdp, rng.normal(scale=0.6, size=(windows, length, mdp.nnz))


@needs_fork
@pytest.mark.parametrize("method", ["robust", "mlt"])
def test_the_bootstrap_is_the_same_in_one_and_two_processes(method):
    mdp, le = _problem()
    opts = FitOptions(l2=0.1, restarts=0)
    out = run_method(mdp, le, method, opts)
    runs = [bootstrap_method(mdp, le, method, opts, out, 0.9,
                             BootstrapOptions(resamples=12, seed=4, jobs=j)) for j in (1, 2)]
    np.testing.assert_array_equal(runs[0].theta_draws, runs[1].theta_draws)
    np.testing.assert_array_equal(runs[0].theta_low, runs[1].theta_low)
    assert runs[0].stability == runs[1].stability
    assert runs[0].unconverged == runs[1].unconverged
    # and each refit is the one of its own resample, whatever worker ran it
    again = bootstrap_method(mdp, le, method, opts, out, 0.9,
                             BootstrapOptions(resamples=3, seed=4, jobs=2))
    np.testing.assert_array_equal(again.theta_draws, runs[1].theta_draws[:3])


def test_the_baseline_s_refit_from_the_decoding_is_the_refit_on_the_windows():
    mdp, le = _problem(seed=5, windows=7)
    opts = FitOptions(l2=0.1)
    refit = method_refit(mdp, le, "mlt", opts, None, np.zeros(mdp.num_features))
    for rows in (np.array([0, 0, 3, 6, 2, 2, 1]), np.array([4, 5, 5, 5, 0, 1, 6])):
        theta, ok = refit(rows)
        direct = run_method(mdp, le[rows], "mlt", opts)
        np.testing.assert_array_equal(theta, direct.theta)
        assert ok == direct.converged


def test_a_warm_start_reaches_the_cold_start_s_maximum():
    mdp, le = _problem(seed=7, windows=10, length=8)
    opts = FitOptions(l2=0.1, restarts=0)
    estimate = robust_irl(mdp, le, opts).theta
    rows = np.random.default_rng(1).integers(0, 10, 10)
    cold = robust_irl(mdp, le[rows], opts)
    warm = robust_irl(mdp, le[rows], opts, theta0=estimate)
    assert warm.converged and cold.converged
    assert warm.objective[-1] == pytest.approx(cold.objective[-1], abs=1e-6)
    np.testing.assert_allclose(warm.theta, cold.theta, atol=1e-3)
    assert warm.evaluations <= cold.evaluations + 2


def test_kept_factors_threads_and_recomputed_ones_give_the_same_fit():
    mdp, le = _problem(seed=9, windows=9, length=7)
    fits = [robust_irl(mdp, le, FitOptions(l2=0.1, restarts=1, factor_bytes=b, threads=t))
            for b, t in ((0, 1), (None, 1), (None, 2), (0, 3))]
    for f in fits[1:]:
        np.testing.assert_array_equal(f.theta, fits[0].theta)
        np.testing.assert_array_equal(f.objective, fits[0].objective)
        np.testing.assert_array_equal(f.initial, fits[0].initial)
    with pytest.raises(ValueError, match="factor_bytes"):
        FitOptions(factor_bytes=-1)


def test_the_factor_budget_is_at_least_the_per_call_one():
    from robust_irl_cli.inference import kernels

    assert kernels.factor_budget() >= kernels.STORE_BYTES


def test_learn_jobs_is_not_in_the_cache_key():
    from paths import PATROL_YAML

    from robust_irl_cli.settings import load_config
    from robust_irl_cli.stages.learn import config_part, fit_options

    cfg = load_config(PATROL_YAML)
    assert cfg.learn.jobs == 0  # one per core by default
    two = dataclasses.replace(cfg, learn=dataclasses.replace(cfg.learn, jobs=2))
    for method in ("robust", "mlt"):
        assert config_part(cfg, method) == config_part(two, method)
    assert fit_options(two).threads == 2
    assert dataclasses.replace(fit_options(two), threads=1) == \
        dataclasses.replace(fit_options(cfg), threads=1)


@needs_fork
def test_rirl_learn_gives_the_same_result_with_one_and_two_jobs(tmp_path):
    """The whole learn stage (sound calibration from two starts, the fit, 8 refits of each
    method, more than the two workers so each takes several) with learn.jobs 1 and 2, each
    in a cache of its own."""
    import json

    from paths import PATROL_YAML, RIRL

    log = tmp_path / "loud.mcap"
    subprocess.run([*RIRL, "simulate", "-c", PATROL_YAML, "-o", str(log), "--seed", "3", "-q",
                    "--set", "sound.k_move=2.0", "--epochs", "80"], check=True)
    results = []
    for jobs in (1, 2):
        proc = subprocess.run(
            [*RIRL, "learn", str(log), "-c", PATROL_YAML, "--json", "-q", "-m", "robust",
             "-m", "mlt", "--set", "sound.calibrate=true", "--set", "learn.bootstrap=8",
             "--set", "learn.restarts=1", "--set", f"learn.jobs={jobs}",
             "--cache-dir", str(tmp_path / f"cache{jobs}")],
            capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        results.append(json.loads(proc.stdout))
    for one, two in zip(*results):
        assert one["intervals"]["computed"]
        for key in ("theta", "intervals", "sound_gains", "log_likelihood", "identification"):
            assert one[key] == two[key], key
        assert one["sound_calibration"]["objective"] == two["sound_calibration"]["objective"]
