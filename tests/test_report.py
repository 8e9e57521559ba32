import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.stages.report import (
    aggregate,
    collect_results,
    confidence_interval,
    result_frame,
)

runner = CliRunner()


def _result(method, noise, seed, ile, estep="exact", obs="fused"):
    return {"kind": "learn_result", "method": method, "domain": "d",
            "observation": obs if method != "oracle" else "truth",
            "estep": estep if method == "robust" else None, "sound_likelihood": "samples",
            "noise_std_config": noise, "log_seeds": [seed], "theta": {"f": 1.0},
            "theta_true": {"f": 1.0}, "ile": ile, "evd": ile / 10,
            "policy_agreement": 1 - ile / 100,
            "log_likelihood": [-3.0, -2.0, -1.5], "iterations": 3, "seconds": 0.1 * seed,
            "gibbs_threshold": None, "epochs_used": 40}


def test_confidence_interval_is_a_percentile_bootstrap_over_seeds():
    x = np.array([1.0, 2.0, 4.0, 7.0])
    mean, lo, hi = confidence_interval(x)
    rows = np.random.default_rng(0).integers(0, 4, size=(10_000, 4))
    want = np.quantile(x[rows].mean(axis=1), [0.025, 0.975])
    assert (mean, lo, hi) == pytest.approx((3.5, *want))
    assert np.isnan(confidence_interval(np.array([2.0]))[1])  # one seed: no interval


def test_intervals_stay_inside_the_metric_s_range():
    """ILE is >= 0: a heavy-tailed sample (one seed far out) must not give a negative bound,
    which the Student-t interval did (442.9 [-5184, 6070] in a sweep); all zeros give
    [0, 0]."""
    ile = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4429.0])
    mean, lo, hi = confidence_interval(ile)
    assert 0.0 <= lo <= mean <= hi <= ile.max()
    half = stats.t.ppf(0.975, 9) * ile.std(ddof=1) / np.sqrt(10)
    assert mean - half < 0  # what the old interval said
    assert confidence_interval(np.zeros(5))[1:] == (0.0, 0.0)
    agree = np.array([1.0, 1.0, 0.9, 1.0])
    assert confidence_interval(agree)[2] <= 1.0


def test_tables_group_over_seeds(tmp_path):
    results = [_result(m, n, s, ile) for m, base in (("robust", 0.0), ("mlt", 10.0))
               for n in (0.1, 1.0) for s, ile in enumerate([base * n + k for k in (0, 1, 2)])]
    t = aggregate(result_frame(results), "ile")
    assert list(t.columns) == ["domain", "observation", "estep", "method", "noise", "settings",
                               "n_seeds",
                               "ile_mean", "ile_ci_low", "ile_ci_high"]
    row = t[(t.method == "mlt") & (t.noise == 1.0)].iloc[0]
    assert row.n_seeds == 3 and row.ile_mean == pytest.approx(11.0)
    assert row.ile_ci_low < 11.0 < row.ile_ci_high


def test_report_cli_writes_tables_and_plots_and_dedupes(tmp_path):
    results = [_result(m, n, s, float(s + (m == "mlt") * n * 5))
               for m in ("robust", "mlt", "oracle")
               for n in (0.01, 0.5) for s in range(3)]
    d = tmp_path / "res"
    d.mkdir()
    for i, r in enumerate(results):
        (d / f"r{i}.json").write_text(json.dumps(r))
    (d / "all.json").write_text(json.dumps(results))  # the same results again, as a list
    (d / "other.json").write_text(json.dumps({"hello": 1}))
    res = runner.invoke(app, ["report", str(d), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    assert "skipped" in res.stderr and "other.json" in res.stderr
    table = pd.read_csv(tmp_path / "out" / "ile_table.csv")
    assert table["n_seeds"].tolist() == [3] * len(table)  # duplicates counted once
    for name in ("ile_table.md", "evd_table.csv", "agreement_table.md", "ile_vs_noise_d.png",
                 "em_log_likelihood_d.png", "weights_d.png"):
        assert (tmp_path / "out" / name).is_file(), name
    first = (tmp_path / "out" / "ile_table.csv").read_bytes()
    runner.invoke(app, ["report", str(d), "--out", str(tmp_path / "out")])
    assert (tmp_path / "out" / "ile_table.csv").read_bytes() == first


def test_report_bad_input_is_one_line(tmp_path):
    res = runner.invoke(app, ["report", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "no such file" in res.stderr
    (tmp_path / "empty").mkdir()
    res = runner.invoke(app, ["report", str(tmp_path / "empty"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "no learn or attack results" in res.stderr
    assert collect_results([tmp_path / "empty"]) == ([], [])


def test_a_point_reached_twice_counts_once_and_the_first_found_is_kept(tmp_path):
    a = _result("robust", 0.5, 3, 10.0)
    b = {**_result("robust", 0.5, 3, 0.0), "log_likelihood": [-1.0, -0.5]}  # same point, rerun
    for name, r in (("a.json", a), ("b.json", b)):
        (tmp_path / name).write_text(json.dumps(r))
    frame = result_frame(collect_results([tmp_path])[0])
    assert len(frame) == 1 and frame.attrs["duplicates"] == 1
    assert frame["ile"].tolist() == [10.0]  # not the better of the two


def test_report_skips_a_tampered_cache_entry(tmp_path):
    import json
    import shutil

    from robust_irl_cli.stages.cache import Cache
    from robust_irl_cli.stages.report import collect_results

    cache = Cache(tmp_path / "c")
    result = {"kind": "learn_result", "method": "mlt", "theta": {"a": 1.0}, "domain": "d",
              "ile": 0.0}
    for key, ile in (("k1", 0.0), ("k2", 5.0)):
        cache.put("learn", key, lambda tmp, i=ile: (tmp / "result.json").write_text(
            json.dumps({**result, "ile": i})), version="1", config={}, seed=0, inputs=[])
    found, skipped = collect_results([tmp_path / "c"])
    assert len(found) == 2 and not skipped
    f = tmp_path / "c" / "learn" / "k2" / "result.json"
    f.write_text(f.read_text().replace("5.0", "0.5"))  # edited by hand
    found, skipped = collect_results([tmp_path / "c"])
    assert [r["ile"] for r in found] == [0.0]
    assert len(skipped) == 1 and "fails its checksums: result.json" in skipped[0]
    copy = tmp_path / "copy"
    shutil.copytree(tmp_path / "c" / "learn" / "k1", copy)  # a copied-out entry is still checked
    assert len(collect_results([copy])[0]) == 1


def test_one_seed_says_so_where_its_interval_would_be(tmp_path):
    from robust_irl_cli.stages.report import write_report

    (tmp_path / "r.json").write_text(json.dumps(_result("robust", 0.1, 1, 3.0)))
    write_report([tmp_path / "r.json"], tmp_path / "out")
    row = (tmp_path / "out" / "ile_table.md").read_text().splitlines()[2]
    assert row.endswith("| 1 | 3 | one seed | one seed |"), row


def test_results_of_different_settings_are_kept_apart_and_said(tmp_path):
    """The quickstart's log and rirl run's (different lengths) are not one curve."""
    from robust_irl_cli.stages.report import write_report

    a = [{**_result("robust", n, s, 1.0 * s), "windows": 10, "window_length": 40, "l2": 0.01}
         for n in (0.1, 0.3) for s in (1, 2)]
    b = [{**_result("robust", 0.3, 3, 50.0), "windows": 5, "window_length": 40, "l2": 0.01}]
    for k, r in enumerate(a + b):
        (tmp_path / f"r{k}.json").write_text(json.dumps(r))
    summary = write_report([tmp_path], tmp_path / "out")
    ile = summary["tables"]["ile"]
    at = ile[ile["noise"] == 0.3]
    assert sorted(at["settings"]) == ["10x40 epochs, l2 0.01", "5x40 epochs, l2 0.01"]
    assert sorted(at["n_seeds"]) == [1, 2]  # not one group of 3 seeds
    [warning] = summary["warnings"]
    assert "method=robust" in warning and "5x40 epochs" in warning
