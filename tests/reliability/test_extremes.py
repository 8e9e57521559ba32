"""Extreme inputs: finite results or one clear error, and no NaN or infinity in result.json
unflagged; determinism across repeated runs and cache hit vs miss."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from paths import CORRIDOR_YAML, PATROL_YAML
from typer.testing import CliRunner

from robust_irl_cli.cli import app

runner = CliRunner()
ENV = {"COLUMNS": "200", "TERM": "dumb"}
FAST = ["--set", "learn.max_iter=5", "--set", "learn.bootstrap=0"]  # no intervals: not tested here


def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args], env=ENV)


def _strict_json(path: Path):
    """Parse refusing NaN / Infinity (which json.dumps writes by default, and which are not
    JSON)."""
    def bad(token):
        raise AssertionError(f"{path}: non-finite number {token} in JSON")

    return json.loads(path.read_text(), parse_constant=bad)


def _finite_or_flagged(r: dict) -> None:
    flagged = set(r.get("non_finite", []))
    for k in ("ile", "normalized_ile", "evd", "policy_agreement"):
        v = r.get(k)
        assert v is None and k in flagged or v is None or math.isfinite(v), (k, v)
    for k, v in r["theta"].items():
        assert math.isfinite(v) or "theta" in flagged, (k, v)


def _learn(tmp_path, log, config, *sets):
    res = _invoke("learn", log, "--config", config, "--cache-dir", tmp_path / "c",
                  "--method", "robust", "--method", "mlt", "--json", *FAST, *sets)
    return res


def _simulate(tmp_path, config, epochs, *sets):
    log = tmp_path / "x.mcap"
    res = _invoke("simulate", config, "--epochs", epochs, "--out", log, *sets)
    assert res.exit_code == 0, res.output
    return log


@pytest.mark.parametrize("k", ["1e-30", "1e30"])
def test_intensities_from_1e_30_to_1e30(tmp_path, k):
    sets = ["--set", f"sound.k_move={k}", "--set", f"sound.k_turn={k}",
            "--set", f"sound.k_stop={k}", "--set", f"sound.noise_std={float(k) * 0.01}"]
    log = _simulate(tmp_path, CORRIDOR_YAML, 20, *sets)
    res = _learn(tmp_path, log, CORRIDOR_YAML, *sets, "--set", "ingest.window=10")
    assert res.exit_code == 0, res.output
    for r in json.loads(res.stdout):
        _finite_or_flagged(_strict_json(Path(r["entry"]) / "result.json"))
        assert r["fits_ok"] if "fits_ok" in r else True


def test_a_log_of_one_epoch(tmp_path):
    log = _simulate(tmp_path, PATROL_YAML, 1)
    res = _learn(tmp_path, log, PATROL_YAML)  # windows of 40: none complete
    assert res.exit_code == 2
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("rirl: error:")]
    assert len(errors) == 1 and "no complete window" in errors[0] and "Traceback" not in res.output
    res = _learn(tmp_path, log, PATROL_YAML, "--set", "ingest.window=1")
    assert res.exit_code == 0, res.output
    for r in json.loads(res.stdout):
        _finite_or_flagged(_strict_json(Path(r["entry"]) / "result.json"))


ONE_CELL = """\
domain:
  kind: patrol
  reward: {moved_forward: 1.0, turned: -0.5}
  patrol:
    map: |
      ####
      #GH#
      ####
"""


def test_a_one_cell_map_simulates_and_learns(tmp_path):
    """One hallway cell (the goal; H beside it): 4 states (the headings), forward is always
    blocked. It is a valid map: simulate and learn succeed, and since no policy can do
    better than not turning, both methods' policies are optimal (ILE 0, agreement 1)."""
    cfg = tmp_path / "one.yaml"
    cfg.write_text(ONE_CELL)
    res = _invoke("domain", cfg, "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["states"] == 4
    log = _simulate(tmp_path, cfg, 5)
    res = _learn(tmp_path, log, cfg, "--set", "ingest.window=5")
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    assert sorted(r["method"] for r in rows) == ["mlt", "robust"]
    for r in rows:
        result = _strict_json(Path(r["entry"]) / "result.json")
        _finite_or_flagged(result)
        assert result["non_finite"] == []
        assert result["ile"] == 0 and result["policy_agreement"] == 1, result


def test_a_1e5_epoch_window_through_the_exact_e_step():
    from brute_force import random_mdp, random_policy

    from robust_irl_cli.inference.smoothing import smooth

    rng = np.random.default_rng(0)
    mdp = random_mdp(rng, 3, 2)
    le = rng.standard_normal((100_000, mdp.nnz)) * 50
    post = smooth(mdp, random_policy(rng, 3, 2), le, transition_counts=False)
    assert math.isfinite(float(post.log_likelihood))
    np.testing.assert_allclose(np.asarray(post.marginals).sum(axis=(-2, -1)), 1.0, atol=1e-9)


@pytest.mark.parametrize("theta", [0.0, 1e6, 1e150, -1e300])
def test_huge_or_zero_theta_plans_finitely(theta):
    from robust_irl_cli.core.planning import soft_backup, value_iteration
    from robust_irl_cli.domains import build_domain
    from robust_irl_cli.irl.methods import scores
    from robust_irl_cli.settings import load_config

    dom = build_domain(load_config(CORRIDOR_YAML).domain)
    th = np.full(dom.mdp.num_features, theta)
    vi = value_iteration(dom.mdp, th, dom.discount)
    assert np.all(np.isfinite(vi.v)) and np.all(np.isfinite(vi.q))
    soft = soft_backup(dom.mdp, th, 40).policy
    assert np.all(np.isfinite(soft)) and np.allclose(soft.sum(axis=-1), 1.0)
    m = scores(dom.mdp, dom.theta_true, th, dom.discount)
    assert all(v is None or math.isfinite(v) for v in m.values()), m


def test_all_zero_features_learn_finitely(tmp_path):
    from robust_irl_cli.core.mdp import TabularMDP
    from robust_irl_cli.irl.methods import run_method
    from robust_irl_cli.settings import load_config
    from robust_irl_cli.stages.learn import fit_options

    rng = np.random.default_rng(1)
    from brute_force import random_mdp

    base = random_mdp(rng, 4, 2)
    mdp = TabularMDP(base.transitions, np.zeros((4, 2, 3)), base.initial)
    le = rng.standard_normal((2, 6, mdp.nnz))
    cfg = load_config(CORRIDOR_YAML, ["learn.max_iter=5"])
    for method in ("robust", "mlt"):
        out = run_method(mdp, le, method, fit_options(cfg), None)
        assert np.all(np.isfinite(out.theta)), (method, out.theta)
        assert all(math.isfinite(x) for x in out.log_likelihood), (method, out.log_likelihood)


def test_learn_is_byte_identical_across_runs_and_cache_hit_vs_miss(tmp_path):
    log = _simulate(tmp_path, CORRIDOR_YAML, 20)
    a = _invoke("learn", log, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "a",
                "--json", *FAST, "--set", "ingest.window=10")
    b = _invoke("learn", log, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "b",
                "--json", *FAST, "--set", "ingest.window=10")
    hit = _invoke("learn", log, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "a",
                  "--json", *FAST, "--set", "ingest.window=10")
    assert a.exit_code == b.exit_code == hit.exit_code == 0, (a.output, b.output)

    def strip(res):
        out = []
        for r in json.loads(res.stdout):
            d = json.loads((Path(r["entry"]) / "result.json").read_text())
            d.pop("seconds")
            if isinstance(d.get("details"), dict):
                d["details"].pop("phase_seconds", None)
            out.append((d, (Path(r["entry"]) / "policy.npz").read_bytes()))
        return out

    assert strip(a) == strip(b) == strip(hit)
    assert all(r["cache_hit"] for r in json.loads(hit.stdout))
    # the reports built from either cache are byte-identical
    for cache in ("a", "b"):
        rep = _invoke("report", tmp_path / cache / "learn", "--out", tmp_path / f"rep-{cache}")
        assert rep.exit_code == 0, rep.output
    for f in sorted((tmp_path / "rep-a").glob("*.csv")):
        assert f.read_bytes() == (tmp_path / "rep-b" / f.name).read_bytes(), f.name
