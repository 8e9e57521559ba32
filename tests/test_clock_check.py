"""The ingest's clock check (issue 13 item 2): does the sound fit the configured epoch grid?

The math on synthetic samples (sensors.epoch_grid), then simulated logs ingested with a start
half an epoch off or 2.0 s epochs on a 2.5 s log (a warning naming the better grid and its
``--set``, exit 0), and correctly clocked logs, bundled and simulated, in both domains (no
warning)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from paths import CONFIGS, CORRIDOR_YAML, DATA, PATROL_YAML
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.sensors.epoch_grid import (
    GridResiduals,
    Grids,
    grid_residuals,
    grid_verdict,
    loud_blocks,
    nearby_grids,
    noise_floor,
    scan_grids,
)
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages import clock_check as cc
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest

T0 = 1_700_000_000.0
SIGMA = 0.02


# --- the math, on samples of piecewise-constant loudness (a stop per epoch) -----------------


def _stops(d_true=2.0, start=0.0, epochs=60, rate=20.0, seed=0):
    """Samples ``(times, values)`` of a source that stands still at another loudness in each
    epoch ``[start + j d_true, ...)``, plus noise ``SIGMA``; no sample on a boundary."""
    rng = np.random.default_rng(seed)
    t = start + (np.arange(int(epochs * d_true * rate)) + 0.5) / rate
    level = rng.uniform(0.3, 1.5, epochs)
    y = level[np.floor((t - start) / d_true).astype(int)] + rng.normal(0, SIGMA, t.size)
    return t, y


def test_the_right_grid_fits_to_the_noise_and_every_grid_cuts_the_same_samples():
    t, y = _stops()
    spans = np.array([[0, 10], [20, 30], [40, 50], [60, 70]], float)
    res = grid_residuals(t, y, spans, [0.0, 1.0, 0.0], [2.0, 2.0, 2.5], 1.0)
    assert res.rss.shape == res.dof.shape == res.epochs.shape == (3, 4)
    variance = res.rss.sum(axis=1) / res.dof.sum(axis=1)
    assert variance[0] == pytest.approx(SIGMA ** 2, rel=0.2)
    assert np.all(variance[1:] > 20 * SIGMA ** 2)
    # each counted epoch of n samples has n - 3 degrees of freedom: the grids share the samples
    used = res.dof + 3 * res.epochs
    in_blocks = sum(np.count_nonzero((t >= a) & (t < b)) for a, b in spans)
    assert np.all(used.sum(axis=1) == in_blocks)
    assert np.all(res.fitted <= res.epochs)


def test_the_noise_floor_is_grid_free_and_ignores_jumps():
    rng = np.random.default_rng(1)
    t = np.arange(2000) / 20.0
    smooth = 1.0 / (1.0 + (t - 50.0) ** 2 / 50.0)
    assert noise_floor(t, smooth + rng.normal(0, 0.03, t.size)) == pytest.approx(0.03, rel=0.1)
    _, y = _stops(seed=2)
    assert noise_floor(np.arange(y.size) / 20.0, y) == pytest.approx(SIGMA, rel=0.15)
    assert np.isnan(noise_floor(t[:5], smooth[:5]))


def test_loud_blocks_are_the_loudest_tiles_in_time_order():
    epoch = np.repeat(np.arange(50), 10)
    values = np.full(epoch.size, 0.1)
    values[(epoch >= 35) & (epoch < 40)] = 2.0
    values[(epoch >= 15) & (epoch < 20)] = 1.0
    spans = loud_blocks(epoch, values, 50, 2.0, 2, 5)
    assert spans.tolist() == [[30.0, 40.0], [70.0, 80.0]]
    assert loud_blocks(epoch[:0], values[:0], 50, 2.0, 3, 5).shape == (0, 2)


def _residuals(rss_rows):
    rss = np.array(rss_rows, float)
    dof = np.full(rss.shape, 100.0)
    return GridResiduals(rss, dof, np.ones(rss.shape, int), np.ones(rss.shape, int))


def test_a_grid_must_be_better_by_the_margin_and_consistently():
    grids = Grids(np.zeros(5), np.array([2.0, 2.0, 2.0, 1.0, 2.0]), tuple("abcde"))
    res = _residuals([
        [200] * 6,  # configured
        [100] * 6,  # better in every block
        [200, 200, 200, 200, 20, 20],  # 30% lower, but decisively better in 2 blocks only
        [100] * 6,  # as good as b, half its epochs: b is preferred
        [185] * 6,  # consistently but only 7.5% better: within the margin
    ])
    v = grid_verdict(res, grids, floor_var=1.0)
    assert v.best == 1 and v.better
    assert v.wins.tolist()[:3] == [0, 6, 2] and v.losses[1] == 0
    assert v.ratio[4] == pytest.approx(0.925)
    mixed = _residuals([[200] * 6, [100, 100, 100, 300, 300, 100]])  # wins 4, loses 2
    assert not grid_verdict(mixed, Grids(np.zeros(2), np.full(2, 2.0), ("a", "b"))).better


@pytest.mark.parametrize(("start", "d_true", "want_start", "want_d"),
                         [(1.0, 2.0, 1.0, 2.0), (0.0, 2.5, 0.0, 2.5), (0.7, 2.0, 0.7, 2.0)])
def test_the_scan_finds_the_grid_the_samples_were_cut_by(start, d_true, want_start, want_d):
    t, y = _stops(d_true=d_true, start=start, epochs=80)
    t, y = t[t >= 0], y[t >= 0]
    spans = np.array([[a, a + 10.0] for a in (10, 40, 70, 100, 130)], float)
    floor = noise_floor(t, y)
    scan = scan_grids(t, y, spans, 2.0, 1.0, floor)
    b = scan.verdict.best
    assert scan.verdict.better and scan.verdict.fits_noise(cc.DEFAULT_THRESHOLDS)
    length = scan.grids.lengths[b]
    assert length == pytest.approx(want_d)
    phase = (scan.grids.starts[b] - want_start) % length
    assert min(phase, length - phase) < 0.05  # within one sampling interval
    assert scan.grids.labels[0] == "configured" and len(nearby_grids(2.0).labels) == 20


# --- simulated logs -----------------------------------------------------------------------

# a continuous microphone (the bundled logs sample half of each epoch: see docs/clock.md)
MIC = ["sound.coverage=1.0", "sound.noise_std=0.05", "topics.ground_truth="]


def _log(tmp_path, yaml=PATROL_YAML, over=(), seed=3, epochs=120, name="l.mcap"):
    path = tmp_path / name
    write_log(load_config(yaml, [*MIC, *over]), seed, path, epochs=epochs)
    return path


def _check(tmp_path, log, yaml=PATROL_YAML, over=()):
    cfg = load_config(yaml, [*MIC, *over])
    meta = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c"))).meta["sources"][0]
    return meta["clock_check"], meta["notes"]


def _as_overrides(suggestion):
    """``--set a=1 --set b=2`` -> ``["a=1", "b=2"]``."""
    return [w for w in suggestion.split() if w != "--set"]


def _suggested(record, key):
    m = re.search(rf"--set ingest\.{key}=(\S+)", record["suggestion"] or "")
    return float(m.group(1)) if m else None


@pytest.fixture(scope="module")
def patrol_log(tmp_path_factory):
    return _log(tmp_path_factory.mktemp("clock"))


@pytest.mark.parametrize("start", [T0 + 1.0, T0 - 1.0])  # half an epoch late, early
def test_a_start_half_an_epoch_off_is_named_with_its_set(tmp_path, patrol_log, start):
    record, notes = _check(tmp_path, patrol_log, over=[f"ingest.start_time={start}"])
    assert record["verdict"] == cc.BETTER
    assert _suggested(record, "start_time") == pytest.approx(T0, abs=0.05)
    assert _suggested(record, "epoch_seconds") is None
    (note,) = [n for n in notes if "epoch grid" in n]
    assert record["suggestion"] in note and "fits another epoch grid clearly better" in note
    best = min(record["candidates"][1:], key=lambda c: c["residual_std"])
    assert best["residual_std"] < 0.8 * record["candidates"][0]["residual_std"]
    # ingested as suggested, the log passes
    again, notes = _check(tmp_path, patrol_log, over=_as_overrides(record["suggestion"]))
    assert again["verdict"] in (cc.FITS, cc.NO_BETTER)
    assert not any("epoch grid" in n for n in notes)


def test_epochs_of_2_5_s_cut_into_2_s_are_named_with_their_set(tmp_path):
    log = _log(tmp_path, over=["simulate.epoch_seconds=2.5"], epochs=100)
    record, notes = _check(tmp_path, log, over=["ingest.epoch_seconds=2.0"])
    assert record["verdict"] == cc.BETTER
    assert record["suggestion"] == "--set ingest.epoch_seconds=2.5"
    assert any("--set ingest.epoch_seconds=2.5" in n for n in notes)
    again, notes = _check(tmp_path, log, over=_as_overrides(record["suggestion"]))
    assert again["verdict"] in (cc.FITS, cc.NO_BETTER)
    assert not any("epoch grid" in n for n in notes)


def test_the_check_can_be_turned_off(tmp_path, patrol_log):
    record, notes = _check(tmp_path, patrol_log,
                           over=[f"ingest.start_time={T0 + 1.0}", "ingest.check_clock=false"])
    assert record["verdict"] == cc.OFF and record["candidates"] == []
    assert not any("epoch grid" in n for n in notes)


@pytest.mark.parametrize("name", ["patrol", "corridor", "patrol_noisy"])
def test_the_bundled_logs_pass(tmp_path, name):
    cfg = load_config(CONFIGS / f"{name}.yaml")
    meta = load_ingest(ingest_logs([DATA / f"{name}.mcap"], cfg, Cache(tmp_path))).meta
    record = meta["sources"][0]["clock_check"]
    assert record["verdict"] == cc.FITS  # the quick path: nothing scanned
    assert record["excess"] < 1.1 and not meta["sources"][0]["notes"]


@pytest.mark.parametrize(("yaml", "over", "seed"), [
    (PATROL_YAML, [], 1), (PATROL_YAML, ["sound.noise_std=0.02"], 2),
    (PATROL_YAML, ["sound.coverage=0.5", "sound.coverage_mode=random"], 4),
    (CORRIDOR_YAML, [], 1), (CORRIDOR_YAML, ["sound.noise_std=0.02"], 2),
    (CORRIDOR_YAML, ["sound.coverage=0.5"], 5),
])
def test_correctly_clocked_simulated_logs_pass(tmp_path, yaml, over, seed):
    log = _log(tmp_path, yaml, over, seed=seed, epochs=160)
    record, notes = _check(tmp_path, log, yaml, over)
    assert record["verdict"] in (cc.FITS, cc.NO_BETTER), record
    assert not any("epoch grid" in n for n in notes)


def test_rirl_ingest_warns_on_stderr_and_exits_0(tmp_path, patrol_log):
    args = ["ingest", str(patrol_log), "--config", PATROL_YAML, "--cache-dir",
            str(tmp_path / "c")]
    for kv in [*MIC, f"ingest.start_time={T0 + 1.0}"]:
        args += ["--set", kv]
    res = CliRunner().invoke(app, args, env={"COLUMNS": "200", "TERM": "dumb"})
    assert res.exit_code == 0, res.output
    (line,) = [ln for ln in res.stderr.splitlines() if "epoch grid" in ln]
    assert line.startswith(f"ingest: warning: {patrol_log}: the sound fits another epoch grid")
    assert re.search(r"--set ingest\.start_time=1700000000\.0\b", line), line
    assert Path(res.stdout.strip()).is_dir()  # the entry, as always
