"""``learn.estimate: posterior_mean`` through the learn stage and the CLI: the answer is the
mean of the stored draws, the maximum is kept beside it, the credible intervals come from
the draws, the cache key reads the posterior's settings only where they matter, and the
identification warning fires where the stability is low."""

import json

import numpy as np
import pytest
from paths import CORRIDOR_YAML, RIRL

from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.learn import learn
from robust_irl_cli.stages.uncertainty import identification_record, warnings_of

SETS = ["simulate.epochs=160", "ingest.window=40", "learn.bootstrap=0", "learn.restarts=1"]


@pytest.fixture(scope="module")
def corridor(tmp_path_factory):
    d = tmp_path_factory.mktemp("posterior")
    cfg = load_config(CORRIDOR_YAML, SETS)
    write_log(cfg, 5, d / "c.mcap")
    return d


def _robust(d, sets):
    cfg = load_config(CORRIDOR_YAML, SETS + sets)
    (result, entry, hit), = learn(d / "c.mcap", cfg, ["robust"], Cache(d / "cache"))
    return result, entry, hit


def test_posterior_mean_is_the_mean_of_the_stored_draws(corridor):
    result, entry, _ = _robust(corridor, ["learn.estimate=posterior_mean"])
    names = list(result["theta"])
    draws = np.load(entry / "policy.npz")["posterior_theta"]
    np.testing.assert_allclose([result["theta"][n] for n in names], draws.mean(axis=0))
    cred = result["credible"]
    assert cred["computed"] and cred["converged"] and cred["draws"] == len(draws)
    for j, n in enumerate(names):
        lo, hi = np.quantile(draws[:, j], [0.025, 0.975])
        np.testing.assert_allclose(cred["theta"][n], [lo, hi])
        assert cred["rhat"][n] <= 1.05 and cred["ess"][n] >= 200
    assert len(result["details"]["map_theta"]) == len(names)
    assert result["identification"]["source"] == "posterior"
    assert result["identification"]["stability"] == cred["stability"]
    assert "posterior" in result["details"]["phase_seconds"]


def test_map_keeps_its_cache_entry_whatever_the_prior(corridor):
    first, entry, _ = _robust(corridor, ["learn.estimate=map"])
    again, entry2, hit = _robust(corridor, ["learn.estimate=map", "learn.prior_scale=7"])
    assert hit and entry == entry2  # prior_scale is not read by the maximum
    assert first["credible"] == {"computed": False, "why": "learn.estimate is map"}
    other, entry3, hit3 = _robust(corridor, ["learn.estimate=posterior_mean",
                                             "learn.prior_scale=7"])
    assert not hit3 and entry3 != entry
    assert other["credible"]["prior_scale"] == 7


def test_a_tighter_prior_pulls_the_mean_in(corridor):
    wide, _, _ = _robust(corridor, ["learn.estimate=posterior_mean", "learn.prior_scale=30"])
    tight, _, _ = _robust(corridor, ["learn.estimate=posterior_mean", "learn.prior_scale=1"])
    norm = [np.linalg.norm(list(r["theta"].values())) for r in (wide, tight)]
    assert norm[1] < norm[0]


def test_identification_and_its_warning():
    low = {"computed": True, "stability": 0.3}
    rec = identification_record(low, {"computed": False})
    assert rec == {"identified": False, "source": "posterior", "stability": 0.3,
                   "threshold": 0.5}
    boot = identification_record({"computed": False}, {"computed": True, "stability": 0.9})
    assert boot["identified"] and boot["source"] == "bootstrap"
    assert identification_record({}, {"computed": False})["identified"] is None
    says = warnings_of({"method": "robust", "identification": rec})
    assert len(says) == 1 and "does not identify the reward" in says[0] and "30%" in says[0]


def test_cli_prints_the_posterior_and_json_has_it(corridor, tmp_path):
    import subprocess

    cmd = RIRL + ["learn", str(corridor / "c.mcap"), "-c", CORRIDOR_YAML, "--cache-dir",
                  str(corridor / "cache"), "--method", "robust"]
    for s in SETS + ["learn.estimate=posterior_mean"]:
        cmd += ["--set", s]
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "credible interval" in out.stdout and "posterior mean of" in out.stdout
    js = subprocess.run(cmd + ["--json"], capture_output=True, text=True)
    (rec,) = json.loads(js.stdout)
    assert rec["credible"]["computed"] and rec["identification"]["source"] == "posterior"


def test_learning_curve_points_files_and_a_skipped_share(corridor, tmp_path):
    from robust_irl_cli.stages.learning_curve import learning_curve, write_curve

    cfg = load_config(CORRIDOR_YAML, SETS + ["learn.estimate=posterior_mean"])
    cache = Cache(corridor / "cache")
    rows = learning_curve(corridor / "c.mcap", cfg, cache, fractions=(0.2, 0.5, 1.0))
    short, half, whole = rows
    assert short["skipped"] and "no complete window of 40 epochs" in short["skipped"]
    assert half["epochs"] == 80 and half["windows"] == 2 and half["skipped"] is None
    assert whole["windows"] == 4 and half["observed_seconds"] == 80 * 2.0
    (full, _, _), = learn(corridor / "c.mcap", cfg, ["robust"], cache)
    assert whole["stability"] == full["credible"]["stability"]  # the plain learn's entry
    assert whole["stability_of"] == "posterior" and whole["ile"] == full["ile"]
    paths = write_curve(rows, tmp_path / "curve", "test")
    assert [p.name for p in paths] == ["curve.csv", "curve.json", "curve.png"]
    assert paths[2].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(paths[1].read_text())[1]["epochs"] == 80


def test_an_unconverged_sampler_is_said_and_more_rounds_are_drawn_first():
    from robust_irl_cli.irl.posterior import PosteriorOptions, sample_posterior
    from tests.test_posterior import tiny_problem

    mdp, dense_e = tiny_problem(0)
    strict = PosteriorOptions(prior_scale=1.5, ess_min=1e9, max_rounds=3, steps=20)
    sample = sample_posterior(mdp, np.log(dense_e), np.zeros(2), strict)
    assert not sample.converged and sample.rounds == 3 and sample.chain.shape[0] == 60
    record = {"method": "robust", "credible": {
        "computed": True, "converged": False, "rounds": 3,
        "rhat": {"f": 1.2, "g": None}, "ess": {"f": 50.0, "g": 80.0}}}
    (line,) = warnings_of(record)
    assert "did not converge after 3 rounds" in line and "R-hat up to 1.200" in line
    assert "ESS down to 50" in line
