"""The bootstrap over windows: its resampling and percentiles against a direct computation,
its coverage where the answer is known, threads, and what the learn stage and the report
make of it."""

import json

import numpy as np
import pytest
from brute_force import random_mdp, random_policy

from robust_irl_cli.irl.bootstrap import (
    BootstrapOptions,
    bootstrap,
    covers,
    directions,
    resample_windows,
)
from robust_irl_cli.stages.report import write_report
from robust_irl_cli.stages.theta_table import theta_table, to_markdown


def _mean_refit(values):
    def refit(rows):
        return values[rows].mean(axis=0), True
    return refit


def test_resamples_are_seeded_and_drawn_with_replacement():
    a, b = resample_windows(7, 50, 3), resample_windows(7, 50, 3)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (50, 7) and a.min() >= 0 and a.max() <= 6
    assert any(len(set(row)) < 7 for row in a)  # some windows drawn twice
    assert not np.array_equal(a, resample_windows(7, 50, 4))


def test_percentiles_are_those_of_the_refits():
    rng = np.random.default_rng(0)
    values = rng.normal(size=(12, 3))
    opts = BootstrapOptions(resamples=200, level=0.9, seed=5, interval="percentile")
    res = bootstrap(_mean_refit(values), 12, lambda t: np.array([t[0] > 0]), values.mean(0),
                    opts)
    means = np.stack([values[r].mean(axis=0) for r in resample_windows(12, 200, 5)])
    np.testing.assert_array_equal(res.theta_draws, means)
    np.testing.assert_allclose(res.theta_low, np.quantile(means, 0.05, axis=0))
    np.testing.assert_allclose(res.theta_high, np.quantile(means, 0.95, axis=0))
    unit = means / np.linalg.norm(means, axis=1, keepdims=True)
    np.testing.assert_allclose(res.direction_low, np.quantile(unit, 0.05, axis=0))
    same = np.mean((means[:, 0] > 0) == (values.mean(0)[0] > 0))
    assert res.stability == pytest.approx(same)
    assert res.unconverged == 0


def test_the_t_interval_is_the_estimate_plus_minus_t_times_the_widened_spread():
    from scipy.stats import t as student

    rng = np.random.default_rng(0)
    values = rng.normal(size=(12, 3))
    est = values.mean(0)
    res = bootstrap(_mean_refit(values), 12, lambda t: np.array([t[0] > 0]), est,
                    BootstrapOptions(resamples=200, level=0.9, seed=5))
    means = np.stack([values[r].mean(axis=0) for r in resample_windows(12, 200, 5)])
    half = student.ppf(0.95, 11) * means.std(axis=0, ddof=1) * np.sqrt(12 / 11)
    np.testing.assert_allclose(res.theta_low, est - half)
    np.testing.assert_allclose(res.theta_high, est + half)
    unit = means / np.linalg.norm(means, axis=1, keepdims=True)
    d_half = student.ppf(0.95, 11) * unit.std(axis=0, ddof=1) * np.sqrt(12 / 11)
    d_est = est / np.linalg.norm(est)
    np.testing.assert_allclose(res.direction_low, np.maximum(d_est - d_half, -1.0))
    np.testing.assert_allclose(res.direction_high, np.minimum(d_est + d_half, 1.0))
    with pytest.raises(ValueError, match="interval"):
        BootstrapOptions(interval="bca")


def test_threads_give_the_same_refits():
    values = np.random.default_rng(1).normal(size=(9, 2))
    runs = [bootstrap(_mean_refit(values), 9, lambda t: t > 0, values.mean(0),
                      BootstrapOptions(resamples=40, threads=t)) for t in (1, 3)]
    np.testing.assert_array_equal(runs[0].theta_draws, runs[1].theta_draws)


@pytest.mark.parametrize("interval,windows", [("t", 40), ("percentile", 40), ("t", 8)])
def test_a_mean_s_interval_covers_the_truth_at_its_level(interval, windows):
    """Calibration where the answer is known: the mean of W N(mu, 1) windows, 300 datasets;
    a 90% interval should cover mu in about 270 (binomial sd ~5). With 8 windows only the t
    interval is expected to (the percentile one shrinks by sqrt(7/8) and uses z)."""
    rng = np.random.default_rng(2)
    hits = 0
    for k in range(300):
        values = rng.normal(loc=0.7, size=(windows, 1))
        res = bootstrap(_mean_refit(values), windows, lambda t: t > 0, values.mean(0),
                        BootstrapOptions(resamples=200, level=0.9, seed=k, interval=interval))
        hits += bool(covers(res, np.array([0.7]))[0])
    assert 255 <= hits <= 288, hits


def test_unconverged_refits_are_counted_and_directions_of_zero_are_nan():
    calls = iter(range(1000))

    def refit(rows):
        return np.zeros(2) if next(calls) % 2 else np.ones(2), False

    res = bootstrap(refit, 4, lambda t: t > 0, np.ones(2), BootstrapOptions(resamples=10))
    assert res.unconverged == 10
    assert np.isnan(directions(np.zeros(2))).all()
    assert np.isfinite(res.direction_low).all()  # NaN rows are left out of the quantiles


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match="level"):
        BootstrapOptions(level=1.0)
    with pytest.raises(ValueError, match="threads"):
        BootstrapOptions(threads=0)


def test_robust_refits_are_warm_started_and_converge():
    from robust_irl_cli.core.planning import value_iteration
    from robust_irl_cli.irl.methods import bootstrap_method, run_method
    from robust_irl_cli.irl.options import FitOptions

    rng = np.random.default_rng(3)
    mdp = random_mdp(rng, 4, 2)
    random_policy(rng, 4, 2)
    le = rng.normal(scale=0.5, size=(6, 5, mdp.nnz))
    opts = FitOptions(l2=0.1)
    out = run_method(mdp, le, "robust", opts)
    boot = bootstrap_method(mdp, le, "robust", opts, out, 0.9, BootstrapOptions(resamples=8))
    assert boot.unconverged == 0 and boot.theta_draws.shape == (8, mdp.num_features)
    greedy = value_iteration(mdp, out.theta, 0.9).policy
    stable = np.mean([np.array_equal(value_iteration(mdp, t, 0.9).policy, greedy)
                      for t in boot.theta_draws])
    assert boot.stability == pytest.approx(stable)


def _result(method, intervals, truth=True):
    return {"kind": "learn_result", "method": method, "domain": "d", "observation": "fused",
            "estep": "exact" if method == "robust" else None, "sound_likelihood": "samples",
            "noise_std_config": 0.1, "log_seeds": [3], "theta": {"f": 2.0, "g": -1.0},
            "theta_true": {"f": 1.0, "g": -0.5} if truth else None,
            "ile": 0.0 if truth else None, "evd": 0.0 if truth else None,
            "policy_agreement": 1.0 if truth else None, "log_likelihood": [-2.0, -1.0],
            "iterations": 2, "seconds": 0.1, "gibbs_threshold": None, "intervals": intervals}


INTERVALS = {"computed": True, "level": 0.95, "resamples": 50, "unconverged": 2,
             "stability": 0.9, "theta": {"f": [1.5, 2.5], "g": [-1.4, -0.2]},
             "direction": {"f": [0.8, 0.95], "g": [-0.6, -0.1]}}


def test_the_theta_table_has_intervals_or_says_why_not():
    results = [_result("robust", INTERVALS),
               _result("mlt", {"computed": False, "why": "learn.bootstrap is 0"}, truth=False)]
    t = theta_table(results)
    assert list(t["feature"]) == ["f", "g", "f", "g"] and list(t["method"])[0] == "mlt"
    row = t[(t["method"] == "robust") & (t["feature"] == "g")].iloc[0]
    assert (row.ci_low, row.ci_high, row.stability, row.true) == (-1.4, -0.2, 0.9, -0.5)
    assert row.direction == pytest.approx(-1 / np.sqrt(5))
    md = to_markdown(t)
    assert "| [-1.4, -0.2] |" in md and "50 refits (2 unconverged)" in md
    assert "not computed: learn.bootstrap is 0" in md and "no ground truth" in md


def test_the_theta_table_prefers_the_posterior_s_credible_interval():
    cred = {"computed": True, "level": 0.95, "draws": 1600, "stability": 0.75,
            "theta": {"f": [1.0, 3.0], "g": [-2.0, 0.1]},
            "direction": {"f": [0.7, 0.99], "g": [-0.7, 0.05]}}
    t = theta_table([{**_result("robust", INTERVALS), "credible": cred}])
    row = t[t["feature"] == "g"].iloc[0]
    assert (row.ci_low, row.ci_high, row.stability, row.interval) == (-2.0, 0.1, 0.75,
                                                                       "credible")
    assert "1600 posterior draws" in to_markdown(t)
    plain = theta_table([_result("robust", INTERVALS)])
    assert set(plain["interval"]) == {"bootstrap"}


def test_the_report_writes_the_theta_table_and_says_no_ground_truth(tmp_path):
    for k, r in enumerate([_result("robust", INTERVALS, truth=False)]):
        (tmp_path / f"r{k}.json").write_text(json.dumps(r))
    summary = write_report([tmp_path], tmp_path / "report")
    out = tmp_path / "report"
    assert (out / "theta_table.csv").is_file() and "theta" in summary["tables"]
    assert any(p.endswith("theta_d.png") for p in summary["plots"])
    ile = (out / "ile_table.md").read_text()
    assert "no ground truth" in ile and "| - |" not in ile.splitlines()[2]


def test_a_log_without_ground_truth_gets_a_report_with_intervals(tmp_path):
    """The own-robot case: no ground truth in the log. The report has the theta table with
    intervals, the ILE table says so, and the learned route, the posterior over the whole
    log and the visit frequencies are drawn."""
    import subprocess

    from paths import PATROL_YAML, RIRL

    sim = tmp_path / "sim.mcap"
    sets = ["--set", "topics.ground_truth=", "--set", "simulate.epochs=120",
            "--set", "sound.noise_std=0.05"]
    subprocess.run([*RIRL, "simulate", PATROL_YAML, "--out", str(sim), *sets, "-q"],
                   check=True, capture_output=True)
    log = _without_metadata(sim, tmp_path / "no_truth.mcap")  # no true reward either
    cache = tmp_path / "cache"
    learn = subprocess.run(
        [*RIRL, "learn", str(log), "--config", PATROL_YAML, *sets, "--set", "learn.bootstrap=12",
         "--method", "robust", "--method", "mlt", "--cache-dir", str(cache), "--json", "-q"],
        check=True, capture_output=True, text=True)
    results = json.loads(learn.stdout)
    assert all(r["theta_true"] is None and r["intervals"]["computed"] for r in results)
    assert all(r["intervals"]["resamples"] == 12 for r in results)
    summary = write_report([cache / "learn"], tmp_path / "report")
    out = tmp_path / "report"
    theta = (out / "theta_table.md").read_text()
    assert theta.count("no ground truth") == 4 and "not computed" not in theta
    assert "no ground truth" in (out / "ile_table.md").read_text()
    names = {p.rsplit("/", 1)[-1] for p in summary["plots"]}
    assert {"route_hallway-patrol.png", "posterior_hallway-patrol.png",
            "visits_hallway-patrol.png", "theta_hallway-patrol.png"} <= names


def _without_metadata(src, dst):
    """A copy of an MCAP log with its messages but no metadata records (a robot's log: the
    simulator's true reward and seed are gone)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader, writer = make_reader(f_in), Writer(f_out)
        writer.start()
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                            schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id],
                    channel.metadata)
            writer.add_message(channels[channel.id], message.log_time, message.data,
                               message.publish_time, message.sequence)
        writer.finish()
    return dst
