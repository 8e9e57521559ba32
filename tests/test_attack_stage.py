"""The penetration experiment end to end on short patrols: reproducible by seed, independent
across runs, the same whatever --jobs is, cached per run, with honest outcomes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from paths import CORRIDOR_YAML, PATROL_YAML
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.domains import build_domain
from robust_irl_cli.domains import penetration as attack
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.attack import run_attack, run_seed, summarise, timing
from robust_irl_cli.stages.cache import Cache

CONFIG = PATROL_YAML
FAST = ["attack.budget_seconds=240", "attack.observe_seconds=100", "learn.max_iter=15"]
METHODS = ["robust", "mlt", "random", "oracle"]


@pytest.fixture(scope="module")
def fast_cfg():
    return load_config(CONFIG, FAST)


@pytest.fixture(scope="module")
def experiment(fast_cfg, tmp_path_factory):
    root = tmp_path_factory.mktemp("cache")
    records = run_attack(fast_cfg, 3, 5, METHODS, Cache(root))
    return root, records


def test_each_record_is_an_honest_outcome_on_the_true_patrol(fast_cfg, experiment):
    _, records = experiment
    domain = build_domain(fast_cfg.domain)
    tm = timing(fast_cfg, domain)
    assert [r["method"] for r in records] == METHODS * 3
    assert [r["run"] for r in records] == [0] * 4 + [1] * 4 + [2] * 4
    for r in records:
        assert r["outcome"] in ("success", "seen")  # at_deadline: go never times out
        assert tm["observe"] <= r["departure_epoch"] <= tm["last_departure"]
        assert (r["outcome"] == "seen") == (r["seen_epoch"] >= 0)
        if r["method"] != "random":
            assert 0.0 <= r["predicted_unseen"] <= 1.0
            assert r["threshold_met"] == (r["predicted_unseen"] >= fast_cfg.attack.threshold)
        else:
            assert r["predicted_unseen"] is None
    summary = summarise(records, METHODS)
    for s in summary:
        assert s["success"] + s["seen"] + s["out_of_time"] == s["runs"] == 3
        assert s["ci_low"] <= s["success_rate"] <= s["ci_high"]


def test_rerun_is_a_cache_hit_with_identical_records(fast_cfg, experiment):
    root, records = experiment
    again = run_attack(fast_cfg, 3, 5, METHODS, Cache(root))
    assert all(r["cache_hit"] for r in again)
    strip = lambda rs: [{k: v for k, v in r.items() if k not in ("cache_hit", "learn_seconds")}
                        for r in rs]
    assert strip(again) == strip(records)


def test_same_seed_same_outcomes_from_scratch_and_with_two_jobs(fast_cfg, experiment, tmp_path):
    _, records = experiment
    fresh = run_attack(fast_cfg, 3, 5, METHODS, Cache(tmp_path), jobs=2)
    assert not any(r["cache_hit"] for r in fresh)
    strip = lambda rs: [{k: v for k, v in r.items() if k not in ("cache_hit", "learn_seconds")}
                        for r in rs]
    assert strip(fresh) == strip(records)


def test_runs_are_independent_patrols(fast_cfg):
    seeds = {run_seed(5, r) for r in range(200)}
    assert len(seeds) == 200
    assert run_seed(5, 0) != run_seed(6, 0)


def test_oracle_learner_waits_for_a_safe_moment_where_random_does_not(fast_cfg, experiment):
    """The oracle's departure is one the true model rates at least the threshold, or its
    forced last chance; the filtered belief it used is a distribution."""
    _, records = experiment
    oracle = [r for r in records if r["method"] == "oracle"]
    assert all(r["threshold_met"] or r["departure_epoch"] == timing(
        fast_cfg, build_domain(fast_cfg.domain))["last_departure"] for r in oracle)


def test_cli_table_json_and_files(tmp_path):
    runner = CliRunner()
    args = ["attack", CONFIG, "--runs", "2", "-m", "random", "-m", "oracle", "--seed", "1",
            "--cache-dir", str(tmp_path / "c"), "--out", str(tmp_path / "out"), "-q"]
    for s in FAST:
        args += ["--set", s]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert res.stdout.splitlines()[0].split()[:3] == ["method", "runs", "success"]
    doc = json.loads((tmp_path / "out" / "attack.json").read_text())
    assert [s["method"] for s in doc["summary"]] == ["random", "oracle"]
    assert len(doc["runs"]) == 4 and doc["noise_std"] == 0.02
    assert (tmp_path / "out" / "runs.csv").read_text().startswith("run,method,outcome")
    res = runner.invoke(app, args + ["--json"])
    assert res.exit_code == 0
    assert json.loads(res.stdout)["summary"] == doc["summary"]


@pytest.mark.parametrize("config, extra, message", [
    (CORRIDOR_YAML, [], "needs the patrol domain"),
    (CONFIG, ["--set", "attack.observe_seconds=1799"], "does not fit"),
    (CONFIG, ["--set", "attack.observe_seconds=20"], "less than one learning window"),
    (CONFIG, ["-m", "psychic"], "unknown method 'psychic'"),
])
def test_bad_setups_get_one_line_and_exit_2(tmp_path, config, extra, message):
    res = CliRunner().invoke(app, ["attack", config, "--runs", "1",
                                   "--cache-dir", str(tmp_path)] + extra)
    assert res.exit_code == 2
    assert message in res.stderr and "Traceback" not in res.output
    assert len(res.stderr.strip().splitlines()) == 1


def test_timing_counts_epochs(fast_cfg):
    tm = timing(fast_cfg, build_domain(fast_cfg.domain))
    assert tm == {"epoch_seconds": 2.0, "budget": 120, "observe": 50, "route": 11,
                  "last_departure": 109, "route_cells": 11}
    route = attack.plan_route(build_domain(fast_cfg.domain), 0.5, 2.0)
    assert np.all(np.diff([o[-1] for o in route.occupied]) >= 0)


def test_report_pools_attack_runs_once_with_wilson_intervals(tmp_path):
    runner = CliRunner()
    base = ["attack", CONFIG, "-m", "random", "--seed", "2", "--cache-dir", str(tmp_path / "c"),
            "-q"]
    for s in FAST:
        base += ["--set", s]
    for name, runs, noise in (("a", 3, 0.02), ("b", 5, 0.02), ("c", 2, 0.5)):
        res = runner.invoke(app, base + ["--runs", str(runs), "--out", str(tmp_path / name),
                                         "--set", f"sound.noise_std={noise}"])
        assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["report", str(tmp_path / "a"), str(tmp_path / "b"),
                              str(tmp_path / "c"), "--out", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    assert "3 results repeat a point" in res.stderr  # runs 0-2 of b are a's
    import pandas as pd

    table = pd.read_csv(tmp_path / "rep" / "success_table.csv")
    assert table["noise"].tolist() == [0.02, 0.5] and table["runs"].tolist() == [5, 2]
    docs = [json.loads((tmp_path / n / "attack.json").read_text()) for n in ("b", "c")]
    for row, doc in zip(table.itertuples(), docs):
        k = sum(r["outcome"] == "success" for r in doc["runs"])
        assert row.success == k
        # the CSV holds 6 significant digits
        assert (row.ci_low, row.ci_high) == pytest.approx(attack.wilson_interval(k, row.runs),
                                                          abs=1e-5)
    assert (tmp_path / "rep" / "success_vs_noise_hallway-patrol_fused.png").stat().st_size > 10_000
    assert "| hallway-patrol |" in res.stdout


def test_report_on_an_attack_cache_counts_learn_results_not_run_records(experiment, tmp_path):
    from robust_irl_cli.stages.report import write_report

    root, _ = experiment
    summary = write_report([root], tmp_path / "rep")
    assert summary["results"] == 6  # robust and mlt learned on each of 3 patrols
    assert summary["attack_runs"] == 0  # outcomes are counted from attack.json only
    assert any(s.startswith("12 attack run records") for s in summary["skipped"])


def test_a_learner_with_the_true_policy_decides_as_the_oracle(fast_cfg, experiment):
    """Under attack.model=optimal the learner's model is the optimal policy of its learned
    reward: where that equals the true policy, it leaves when the oracle does."""
    import dataclasses

    from robust_irl_cli.logs.simulate import expert_policy

    _, records = experiment
    domain = build_domain(fast_cfg.domain)
    truth = expert_policy(domain, fast_cfg)
    checked = 0
    for r in records:
        if r["method"] not in ("robust", "mlt"):
            continue
        theta = np.array([r["theta"][n] for n in domain.mdp.feature_names])
        mine = expert_policy(dataclasses.replace(domain, theta_true=theta), fast_cfg)
        oracle = next(o for o in records if o["run"] == r["run"] and o["method"] == "oracle")
        if np.array_equal(mine, truth):
            checked += 1
            assert (r["departure_epoch"], r["outcome"]) == (oracle["departure_epoch"],
                                                            oracle["outcome"])
            assert r["predicted_unseen"] == pytest.approx(oracle["predicted_unseen"], abs=1e-12)
    assert checked >= 1


def test_soft_model_is_another_experiment(fast_cfg, experiment):
    root, records = experiment
    soft = load_config(CONFIG, FAST + ["attack.model=soft"])
    again = run_attack(soft, 1, 5, ["robust"], Cache(root))
    assert not again[0]["cache_hit"]  # its own cache entry, from the same learned reward
    assert again[0]["theta"] == records[0]["theta"]


def test_the_posterior_planner_averages_its_draws_models(fast_cfg, tmp_path):
    """``posterior`` plans against 20 posterior draws: its chance of getting through is the
    mean of theirs, with the spread at the departure; where every draw acts as the posterior
    mean does, it leaves when robust-IRL with the posterior mean does."""
    cfg = load_config(CONFIG, FAST + ["learn.estimate=posterior_mean"])
    records = run_attack(cfg, 2, 5, ["robust", "posterior"], Cache(tmp_path))
    for run in (0, 1):
        robust, post = (r for r in records if r["run"] == run)
        assert post["models"] == 20 and 0.0 <= post["predicted_unseen"] <= 1.0
        lo, hi = post["predicted_unseen_range"]
        assert lo - 1e-12 <= post["predicted_unseen"] <= hi + 1e-12
        assert post["predicted_unseen_sd"] >= 0
        assert post["theta"] == robust["theta"]  # the same learn entry: the posterior mean
        if post["predicted_unseen_sd"] == 0:
            assert post["departure_epoch"] == robust["departure_epoch"]
    summary = summarise(records, ["robust", "posterior"])
    assert summary[1]["mean_predicted_unseen_sd"] is not None
    assert summary[0]["mean_predicted_unseen_sd"] is None
