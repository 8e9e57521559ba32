import json
import warnings

import numpy as np
import pytest
from paths import CORRIDOR_YAML, DATA, PATROL_YAML
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.domains import build_domain
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.sensors.observation import support_motions
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
from robust_irl_cli.stages.learn import learn, learning_data

runner = CliRunner()
QUIET = ["--set", "sound.noise_std=0.0001", "--set", "ingest.window=20"]


@pytest.fixture(scope="module")
def patrol_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("learn")
    cfg = load_config(PATROL_YAML, ["sound.noise_std=0.0001", "ingest.window=20",
                                    "learn.bootstrap=0"])  # intervals: test_bootstrap.py
    write_log(cfg, 3, d / "patrol.mcap", epochs=100)
    return d, cfg


def test_emissions_have_one_row_per_epoch_on_the_support(patrol_log):
    d, cfg = patrol_log
    ing = load_ingest(ingest_logs([d / "patrol.mcap"], cfg, Cache(d / "cache")))
    dom = build_domain(cfg.domain)
    data = learning_data(dom, ing, cfg, "fused")
    assert data.log_emissions.shape == (5, 20, dom.mdp.nnz)
    assert data.info["epochs_skipped"] == 0 and data.truth is not None
    np.testing.assert_allclose(data.theta_true, dom.theta_true)
    # with little noise the true motion of each epoch is (nearly) the most likely one
    states, actions = data.truth
    m = support_motions(dom)
    s, a, s2 = dom.mdp.support()
    flat = np.asarray(data.log_emissions).reshape(100, -1)
    true_s, true_s2 = states[:, :-1].ravel(), states[:, 1:].ravel()
    true_motion = [m.index[np.flatnonzero((s == x) & (s2 == y))[0]]
                   for x, y in zip(true_s, true_s2)]
    best_motion = m.index[np.argmax(flat, axis=1)]
    same_geometry = [np.allclose(m.start[b], m.start[t]) and np.allclose(m.end[b], m.end[t])
                     for b, t in zip(best_motion, true_motion)]
    assert np.mean(same_geometry) > 0.9


def test_learn_matches_the_oracle_at_low_noise_and_caches(patrol_log):
    d, cfg = patrol_log
    cache = Cache(d / "cache")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        results = learn(d / "patrol.mcap", cfg, ["robust", "mlt", "oracle"], cache)
    by = {r["method"]: r for r, _, hit in results}
    assert not any(hit for _, _, hit in results)
    assert by["robust"]["ile"] == by["oracle"]["ile"] == 0.0
    assert by["robust"]["policy_agreement"] == 1.0
    trace = np.array(by["robust"]["log_likelihood"])
    assert trace.size >= 2 and np.all(np.isfinite(trace))
    for _, entry, _ in results:
        assert (entry / "result.json").is_file() and (entry / "policy.npz").is_file()
        assert Cache(d / "cache").verify(entry) == []
    again = learn(d / "patrol.mcap", cfg, ["robust", "mlt", "oracle"], cache)
    assert all(hit for _, _, hit in again)
    assert [r for r, _, _ in again] == [r for r, _, _ in results]


def test_cli_learn_prints_a_row_per_method_and_json(patrol_log):
    d, _ = patrol_log
    args = ["learn", str(d / "patrol.mcap"), "--config", PATROL_YAML, *QUIET,
            "--cache-dir", str(d / "cache"), "-m", "mlt", "-m", "oracle"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    rows = res.stdout.splitlines()
    assert rows[0].split()[:3] == ["method", "ILE", "nILE"]
    assert rows[1].startswith("mlt") and rows[2].startswith("oracle")
    res = runner.invoke(app, args + ["--json"])
    out = json.loads(res.stdout)
    assert [r["method"] for r in out] == ["mlt", "oracle"] and all(r["cache_hit"] for r in out)


def _error(args):
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("rirl: error")]
    assert len(lines) == 1 and "Traceback" not in res.output
    return lines[0]


def test_learn_bad_inputs_are_one_line_and_exit_2(patrol_log, tmp_path):
    d, _ = patrol_log
    base = ["--config", PATROL_YAML, "--cache-dir", str(tmp_path / "c")]
    assert "not an ingest result" in _error(["learn", str(tmp_path), *base])
    assert "unknown method" in _error(["learn", str(d / "patrol.mcap"), *base, "-m", "magic"])
    assert "learn.estep" in _error(["learn", str(d / "patrol.mcap"), *base, "--estep", "guess"])
    assert "window" in _error(["learn", str(d / "patrol.mcap"), *base,
                               "--set", "ingest.window=500"])


def test_non_finite_numbers_are_flagged_and_written_as_null(tmp_path):
    import json
    import math
    from types import SimpleNamespace

    import numpy as np

    from robust_irl_cli.domains import build_domain
    from robust_irl_cli.irl.methods import MethodOutcome
    from robust_irl_cli.settings import load_config
    from robust_irl_cli.stages.learn import LearningData, _result, _write

    cfg = load_config(CORRIDOR_YAML)
    domain = build_domain(cfg.domain)
    data = LearningData(np.zeros((1, 4, domain.mdp.nnz)), None, domain.theta_true,
                        {"windows": 1, "window_length": 4, "epochs_used": 4, "epochs_skipped": 0,
                         "pooled_noise_std": math.nan})
    outcome = MethodOutcome("robust", np.array([1.0, math.nan]), np.array([-3.0, math.inf]), 2,
                            False, 0.1, {})
    result = _result(domain, cfg, SimpleNamespace(meta={}), data, outcome, "x.mcap")
    assert {"theta", "log_likelihood"} <= set(result["non_finite"])
    _write(tmp_path, domain, data, outcome._replace(theta=np.array([1.0, 0.0])), result)
    text = (tmp_path / "result.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text)
    assert back["log_likelihood"] == [-3.0, None] and back["theta"]["turned_around"] is None


def test_ffbs_estep_is_recorded_with_its_threshold(tmp_path):
    import json

    from typer.testing import CliRunner

    from robust_irl_cli.cli import app
    from robust_irl_cli.stages.report import collect_results, result_frame

    res = CliRunner().invoke(app, ["learn", str(DATA / "patrol.mcap"), "--config", PATROL_YAML,
                                   "--estep", "ffbs", "-m", "robust", "--set", "learn.max_iter=3",
                                   "--set", "learn.gibbs_threshold=0.01",
                                   "--cache-dir", str(tmp_path), "--json", "-q"])
    assert res.exit_code == 0, res.output
    [r] = json.loads(res.stdout)
    assert r["estep"] == "ffbs" and r["gibbs_threshold"] == 0.01
    (tmp_path / "r.json").write_text(res.stdout)
    frame = result_frame(collect_results([tmp_path / "r.json"])[0])
    assert frame["estep"].tolist() == ["ffbs eps=0.01"]
