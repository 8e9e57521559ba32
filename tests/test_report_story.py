"""The report of a log without ground truth tells the whole story and says it one way
(issue 28, item 4): on a log from an external simulator (tests/data/roomsim, no ground
truth topic), ``rirl run`` with robust-IRL and the baseline, calibrated gains, one learn
for the module (bootstrap and restarts off: a few seconds).

Each method's route is drawn, from where the posterior puts the patroller first; the
posterior is the one at the calibrated sound; the calibrated gains, the floors and the clock
verdict are in the report; "no ground truth" is said in the same words on stdout, in the
Markdown and in index.html; every link stays in the report's folder; a calibrated fit's
iterations are those of its reward steps; ILE is explained only where there is ground
truth.
"""

from __future__ import annotations

import html
import json
import re
from pathlib import Path

import numpy as np
import pytest
from paths import ROOT
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.stages.words import ILE_MEANING, NO_TRUTH, ONE_SEED

LOGS = ROOT / "tests" / "data" / "roomsim"
DOMAIN = "hallway-roomsim"
runner = CliRunner()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """``rirl run`` on the hallway log, then ``rirl report`` of its cache's learn entries:
    ``(run stdout, report stdout, report folder, {method: (result, entry)})``."""
    tmp = tmp_path_factory.mktemp("story")
    res = runner.invoke(app, ["run", str(LOGS / "hallway-s1-intensity.yaml"), "--cache-dir",
                              str(tmp / "c"), "--out", str(tmp / "r"),
                              "--set", "learn.bootstrap=0", "--set", "learn.restarts=0"])
    assert res.exit_code == 0, res.output
    rep = runner.invoke(app, ["report", str(tmp / "c" / "learn"), "--out", str(tmp / "r2")])
    assert rep.exit_code == 0, rep.output
    entries = {}
    for f in (tmp / "c" / "learn").glob("*/result.json"):
        r = json.loads(f.read_text())
        entries[r["method"]] = (r, f.parent)
    assert sorted(entries) == ["mlt", "robust"]
    return res.stdout, rep.stdout, tmp / "r", entries


def _benchmark_posterior():
    """benchmarks/roomsim/score.posterior: the state posterior of a learn entry at the
    emissions it learned from, written apart from the report's."""
    import sys

    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from benchmarks.roomsim.score import posterior

    return posterior


def _figures(page: str) -> list[str]:
    return re.findall(r"<figcaption>([^<]+)</figcaption>", page)


def test_every_method_s_route_is_drawn(run):
    stdout, _, out, _ = run
    page = (out / "index.html").read_text()
    for name in (f"route_{DOMAIN}.png", f"route_mlt_{DOMAIN}.png"):
        assert (out / name).is_file() and name in _figures(page), name
        assert f"plot: {out / name}" in stdout


def test_the_route_starts_where_the_posterior_says_the_patroller_started(run):
    """The route's first state is the posterior's most probable state at the log's first
    epoch, at the emissions the entry learned from, computed here by the benchmark's own
    code (benchmarks/roomsim/score.posterior), not state 0."""
    from robust_irl_cli.stages.posterior import learned_route, position_posterior

    posterior = _benchmark_posterior()

    for method, (result, entry) in run[3].items():
        probs, _, _, _ = posterior(entry)
        assert len(probs) == result["windows"] * result["window_length"]
        start = int(np.argmax(probs[0]))
        post = position_posterior(entry)
        _, route = learned_route(entry)
        assert post.start_state == start == route[0][0] == post.route[0][0], method
        assert route == post.route
        assert 0.0 <= post.on_route <= 1.0


def test_the_report_s_posterior_is_at_the_calibrated_sound(run):
    """The posterior the report draws is the smoother's at the calibrated gains and noise
    (``calibration.recorded_emissions``), not at the configured ones, which give another."""
    from robust_irl_cli.inference.smoothing import smooth
    from robust_irl_cli.settings import config_from_mapping
    from robust_irl_cli.stages.cache import Cache
    from robust_irl_cli.stages.ingest import load_ingest
    from robust_irl_cli.stages.learn import learning_data
    from robust_irl_cli.stages.posterior import _state_posterior, learned_model

    result, entry = run[3]["robust"]
    assert result["sound_calibration"]["calibrated"]
    model = learned_model(entry)
    drawn, _ = _state_posterior(entry, model)
    cache, manifest = Cache.of_entry(entry)
    ing = load_ingest(cache.lookup("ingest", manifest["inputs"][0]))
    part = manifest["config"]
    cfg = config_from_mapping({k: part[k] for k in ("domain", "sound", "range", "learn")})
    configured = learning_data(model.domain, ing, cfg, "fused").log_emissions
    at_config = smooth(model.domain.mdp, model.soft, configured, model.initial,
                       transition_counts=False).marginals.sum(axis=-1)
    at_config = at_config.reshape(drawn.shape)
    assert np.abs(drawn - at_config).max() > 0.1  # the configured gains tell another story
    assert np.allclose(drawn, _benchmark_posterior()(entry)[0])


def test_the_calibrated_gains_floor_and_clock_verdict_are_in_the_report(run):
    _, _, out, entries = run
    result, entry = entries["robust"]
    meta_dir = next((entry.parent.parent / "ingest").glob("*/meta.json"))
    meta = json.loads(meta_dir.read_text())
    verdict = meta["sources"][0]["clock_check"]["verdict"]
    floor = meta["sound_health"]["floor_n0_by_log"][0]
    md = (out / "calibration_table.md").read_text()
    page = (out / "index.html").read_text()
    [row] = md.splitlines()[2:]
    assert "| robust, mlt |" in row and "ideal, calibrated" in row
    for k in ("k_move", "k_turn", "k_stop"):
        assert f"| {result['sound_gains'][k]:.4g} |" in row, k
    assert f"| {result['sound_calibration']['noise_std']:.4g} |" in row
    assert f"| {floor:.3g} |" in row
    assert f"hallway-s1-intensity.mcap: {verdict}" in row
    assert "Sound model (calibrated gains, noise, floor) and clock check" in page
    assert f"hallway-s1-intensity.mcap: {verdict}" in page


def test_no_ground_truth_is_said_one_way(run):
    """The same words on stdout (rirl run's table, rirl report's), in the Markdown tables
    and on the page, and never "one seed" or '-' where ILE would be."""
    run_out, report_out, out, _ = run
    page = (out / "index.html").read_text()
    ile_md = (out / "ile_table.md").read_text()
    assert f"ILE, EVD, agree: {NO_TRUTH} in this log" in run_out
    for text in (report_out, ile_md):
        rows = [ln for ln in text.splitlines() if ln.startswith(f"| {DOMAIN} |")]
        assert len(rows) == 2 and all(ln.endswith(f"| {NO_TRUTH} | {NO_TRUTH} | {NO_TRUTH} |")
                                      for ln in rows), text
        assert ONE_SEED not in text
    ile = page.split('<h2 id="ile">')[1].split("</table>")[0]
    cells = re.findall(r"<td[^>]*>([^<]*)</td>", ile)
    assert cells.count(NO_TRUTH) == 6 and ONE_SEED not in ile
    results = page.split('<h2 id="results">')[1]
    assert results.count(f"<td>{NO_TRUTH}</td>") == 2


def test_every_link_stays_in_the_report_folder(run):
    out = run[2].resolve()
    page = (out / "index.html").read_text()
    links = re.findall(r'href="([^"]*)"', page)
    assert links
    for link in links:
        target = (out / link).resolve()
        assert target.is_relative_to(out) and target.is_file(), link
    for src in re.findall(r'src="([^"]*)"', page):
        assert src.startswith("data:image/"), src[:40]


def test_a_calibrated_fit_counts_its_reward_steps_iterations(run):
    """Robust-IRL's last fit, warm-started at the calibration's reward, takes 0 or 1
    iterations; its result and the table count the reward steps' iterations in all, and
    the baseline shows its MaxEnt fit's, not its one round."""
    stdout, _, out, entries = run
    robust, _ = entries["robust"]
    mlt, _ = entries["mlt"]
    cal = robust["sound_calibration"]
    assert len(cal["fit_iterations"]) == cal["rounds"] + 1 and cal["rounds"] >= 1
    assert robust["iterations"] == sum(cal["fit_iterations"]) > 1
    table = {ln.split()[0]: ln.split() for ln in stdout.splitlines()[1:3]}
    assert table["robust"][5] == str(robust["iterations"])
    assert table["mlt"][5] == str(mlt["details"]["mstep_iterations"]) != "1"
    assert f"{sum(cal['fit_iterations'])} reward-fit iterations in all" in stdout
    md = (out / "calibration_table.md").read_text()
    assert f"| {cal['rounds']} | {sum(cal['fit_iterations'])} |" in md


def test_ile_is_explained_only_where_there_is_ground_truth(run, tmp_path):
    stdout, report_out, out, _ = run
    assert ILE_MEANING not in stdout
    assert html.escape(ILE_MEANING) not in (out / "index.html").read_text()
    truth = {"kind": "learn_result", "method": "robust", "domain": "d", "observation": "fused",
             "estep": "exact", "noise_std_config": 0.1, "log_seeds": [1], "theta": {"f": 1.0},
             "theta_true": {"f": 1.0}, "ile": 0.0, "evd": 0.0, "policy_agreement": 1.0,
             "log_likelihood": [-2.0, -1.0], "iterations": 2, "seconds": 0.1}
    (tmp_path / "r.json").write_text(json.dumps(truth))
    res = runner.invoke(app, ["report", str(tmp_path / "r.json"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert html.escape(ILE_MEANING) in Path(tmp_path / "o" / "index.html").read_text()
