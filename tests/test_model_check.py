"""The posterior predictive check of the sound model (issue 26, item 4;
``sensors.model_check``): about 95% of readings inside their 95% band where the data come
from the model, clearly fewer (and a warning) where they do not, and the record through
``rirl learn``."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from paths import PATROL_YAML, RIRL

from robust_irl_cli.sensors.model_check import (
    ideal_room,
    posterior_pairs,
    predictive_check,
    summarise,
)
from robust_irl_cli.sensors.sound_room import RoomSound, pad_samples, room_paths

ROOM = RoomSound((2.0, 1.2, 0.6), floor=0.01, reverb=0.02, exponent=1.7, wall=0.6,
                 reverb_wall=0.5, noise=0.25, epoch_noise=0.4, trend_noise=0.6, law="power")


def _paths(rng: np.random.Generator, m_count: int = 12):
    """Random motions 1-6 m from the listener, some behind a wall over part of their path."""
    p0 = rng.uniform(-5.0, 5.0, (m_count, 2))
    p0 += np.sign(p0) * 1.0
    step = rng.normal(0.0, 0.5, (m_count, 2))
    d = step
    e = p0
    curves = np.stack([(d * d).sum(1), 2 * (d * e).sum(1), (e * e).sum(1)], axis=1)
    walls = (rng.random((m_count, 8)) < 0.3).astype(np.int64)
    return room_paths(curves, np.arange(m_count) % 3, walls)


def _draw(rng, paths, room: RoomSound, posterior: np.ndarray, per_epoch: int = 4):
    """Readings of epochs whose motion is drawn from ``posterior (L, M)`` (so the posterior
    is the truth's), under ``room``; returns the padded samples."""
    from robust_irl_cli.sensors.sound_room import pair_geometry, pair_mean

    l_count = len(posterior)
    motion = np.array([rng.choice(posterior.shape[1], p=p) for p in posterior])
    tau = np.sort(rng.random((l_count, per_epoch)), axis=1)
    dummy = pad_samples(list(tau), list(np.ones_like(tau)), room.law)
    geom = pair_geometry(dummy, paths, np.arange(l_count), motion)
    mu = pair_mean(geom, room)[2]
    c = tau - tau.mean(axis=1, keepdims=True)
    r = (rng.normal(0, room.epoch_noise, (l_count, 1))
         + rng.normal(0, room.trend_noise, (l_count, 1)) * c
         + rng.normal(0, room.noise, tau.shape))
    y = mu * np.exp(r) if room.law == "power" else mu + r
    return pad_samples(list(tau), list(y), room.law)


def _posterior(rng, l_count: int, m_count: int, spread: int = 3) -> np.ndarray:
    """Each epoch's posterior on ``spread`` random motions, plus a crumb below the
    threshold on one more."""
    post = np.zeros((l_count, m_count))
    for i in range(l_count):
        pick = rng.choice(m_count, spread + 1, replace=False)
        post[i, pick[:spread]] = rng.dirichlet(np.ones(spread))
        post[i, pick[spread]] = 1e-6
        post[i] /= post[i].sum()
    return post


@pytest.mark.parametrize("room", [
    ROOM,
    RoomSound((2.0, 1.2, 0.6), floor=0.01, reverb=0.02, exponent=2.3, noise=0.02,
              epoch_noise=0.03, trend_noise=0.05, law="additive"),
    ideal_room((1.0, 0.6, 0.3), 0.02),
], ids=["room-power", "room-additive", "ideal"])
def test_where_the_model_is_right_about_95_percent_are_inside(room):
    rng = np.random.default_rng(26)
    paths = _paths(rng)
    post = _posterior(rng, 1500, len(paths.kind))
    samples = _draw(rng, paths, room, post)
    check = predictive_check(samples, paths, room, post)
    s = summarise(check)
    assert s.readings == 6000
    assert 0.93 <= s.inside <= 0.97
    assert s.explained and not s.reasons
    assert s.epochs == 1500 and 0.93 <= s.epoch_inside <= 0.97
    assert np.nanmax(np.abs(s.bin_residual)) < 0.3
    assert abs(s.trend) < 0.1
    # uniform PIT: each tail holds about 2.5%
    assert 0.01 <= s.below <= 0.04 and 0.01 <= s.above <= 0.04


def test_the_motions_below_the_threshold_are_left_out():
    post = np.array([[0.7, 0.3 - 1e-5, 1e-5], [0.0, 0.0, 1.0]])
    pairs = posterior_pairs(post)
    np.testing.assert_array_equal(pairs.epoch, [0, 0, 1])
    np.testing.assert_array_equal(pairs.motion, [0, 1, 2])
    np.testing.assert_allclose(pairs.weight, [0.7 / (1 - 1e-5), (0.3 - 1e-5) / (1 - 1e-5), 1])


def test_one_motion_known_the_pit_is_the_normal_cdf():
    from scipy.stats import norm

    paths = room_paths(np.array([[0.0, 0.0, 4.0]]), np.array([0]))
    room = ideal_room((1.0, 1.0, 1.0), 0.1)
    y = np.array([0.25, 0.25 + 0.1, 0.25 - 0.2])
    samples = pad_samples([np.array([0.1, 0.5, 0.9])], [y], "additive")
    check = predictive_check(samples, paths, room, np.ones((1, 1)))
    np.testing.assert_allclose(check.pit[0], norm.cdf([0.0, 1.0, -2.0]))
    np.testing.assert_allclose(check.residual[0], [0.0, 1.0, -2.0])
    np.testing.assert_allclose(check.distance[0], 2.0)


@pytest.mark.parametrize("truth,scored", [
    # a floor the model lacks: far readings louder than it says
    (RoomSound((2.0, 1.2, 0.6), floor=0.05, noise=0.2, epoch_noise=0.2, law="power"),
     RoomSound((2.0, 1.2, 0.6), noise=0.2, epoch_noise=0.2, law="power")),
    # the power falls as 1/d^1.2, scored as 1/d^2 at the gain that fits the mean level
    (RoomSound((2.0, 1.2, 0.6), exponent=1.2, noise=0.2, epoch_noise=0.2, law="power"),
     RoomSound((2.0 * 3.0 ** 0.8, 1.2 * 3.0 ** 0.8, 0.6 * 3.0 ** 0.8), exponent=2.0,
               noise=0.2, epoch_noise=0.2, law="power")),
], ids=["floor", "exponent"])
def test_a_misspecified_model_is_said(truth, scored):
    rng = np.random.default_rng(7)
    paths = _paths(rng)
    post = _posterior(rng, 1000, len(paths.kind))
    samples = _draw(rng, paths, truth, post)
    s = summarise(predictive_check(samples, paths, scored, post))
    assert s.inside < 0.85
    assert not s.explained and s.reasons
    assert "predictive band" in s.reasons[0]
    right = summarise(predictive_check(samples, paths, truth, post))
    assert right.explained and right.inside > 0.93


def test_the_residuals_trend_with_distance_when_a_floor_is_missing():
    rng = np.random.default_rng(8)
    paths = _paths(rng)
    post = _posterior(rng, 1000, len(paths.kind))
    truth = RoomSound((2.0, 1.2, 0.6), floor=0.05, noise=0.2, epoch_noise=0.2, law="power")
    samples = _draw(rng, paths, truth, post)
    scored = RoomSound((2.0, 1.2, 0.6), noise=0.2, epoch_noise=0.2, law="power")
    s = summarise(predictive_check(samples, paths, scored, post))
    assert s.trend > 0.3  # louder than the model says, the more so the farther
    assert s.bin_residual[-1] > s.bin_residual[0] + 1.0
    assert any("distance" in r for r in s.reasons)


def test_a_model_error_across_epochs_left_out_is_seen_in_the_epoch_means():
    # each epoch's readings share an error the scored model lacks (its noise as wide as the
    # truth's marginal): single readings stay in their bands, epoch means do not
    rng = np.random.default_rng(9)
    paths = _paths(rng)
    post = _posterior(rng, 1000, len(paths.kind))
    truth = RoomSound((2.0, 1.2, 0.6), noise=0.2, epoch_noise=0.4, law="power")
    scored = RoomSound((2.0, 1.2, 0.6), noise=float(np.hypot(0.2, 0.4)), law="power")
    samples = _draw(rng, paths, truth, post, per_epoch=20)
    s = summarise(predictive_check(samples, paths, scored, post))
    assert s.inside > 0.93 and s.epochs == 1000
    assert s.epoch_inside < 0.8
    assert not s.explained and "epochs' mean readings" in s.reasons[0]
    right = summarise(predictive_check(samples, paths, truth, post))
    assert right.explained and 0.93 <= right.epoch_inside <= 0.97


# ------------------------------------------------------------------ through the CLI


LOUD = ["--set", "sound.k_move=2.0", "--set", "sound.k_turn=1.2", "--set", "sound.k_stop=0.6"]


def _simulate(out, *extra):
    subprocess.run([*RIRL, "simulate", "-c", PATROL_YAML, "-o", str(out), "--seed", "5", "-q",
                    "--epochs", "120", *extra], check=True)
    return out


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A patrol log as configs/patrol.yaml says, and one of a robot twice as loud."""
    d = tmp_path_factory.mktemp("check")
    return _simulate(d / "patrol.mcap"), _simulate(d / "loud.mcap", *LOUD)


def _learn(log, cache, *extra):
    return subprocess.run([*RIRL, "learn", str(log), "-c", PATROL_YAML, "-m", "robust",
                           "--set", "ingest.window=20", *extra],
                          capture_output=True, text=True,
                          env={**os.environ, "RIRL_CACHE_DIR": str(cache)})


def test_learn_records_and_prints_the_check(logs, tmp_path):
    proc = _learn(logs[0], tmp_path / "cache", "--json", "-q", "--set", "learn.bootstrap=0")
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)[0]
    check = r["model_check"]
    assert check["computed"] and check["model"] == "ideal"
    (log,) = check["logs"]
    assert log["path"].endswith("patrol.mcap")
    assert log["readings"] > 1000 and log["epochs"] == 120
    assert 0.9 <= log["epoch_inside_band"] <= 1.0
    assert 0.9 <= log["inside_band"] <= 1.0  # simulated from the ideal model itself
    assert log["explained"] and not log["warnings"]
    assert len(log["residual_by_distance"]["mean"]) == 10
    assert len(log["residual_by_distance"]["edges"]) == 11
    assert log["clipped_share"] is None  # Float32 intensity: nothing can clip
    assert log["non_positive_share"] is not None
    stored = json.loads((Path(r["entry"]) / "result.json").read_text())
    assert stored["model_check"] == check
    text = _learn(logs[0], tmp_path / "cache", "--set", "learn.bootstrap=0")
    assert text.returncode == 0, text.stderr
    lines = [x for x in text.stdout.splitlines() if x.startswith("model check")]
    assert len(lines) == 1 and "inside their 95% predictive band" in lines[0]
    assert "not explained" not in text.stderr


def test_learn_warns_when_the_log_is_not_explained(logs, tmp_path):
    # a robot twice as loud as configured, learned at the configured gains
    proc = _learn(logs[1], tmp_path / "cache", "--set", "learn.bootstrap=4")
    assert proc.returncode == 0, proc.stderr
    assert "not explained" in proc.stderr and "predictive band" in proc.stderr
    assert "too narrow" in proc.stderr
    row = next(x for x in proc.stdout.splitlines() if x.startswith("robust"))
    assert "model does not fit" in row  # beside the bootstrap intervals
    r = json.loads(_learn(logs[1], tmp_path / "cache", "--set", "learn.bootstrap=4",
                          "--json", "-q").stdout)[0]
    assert r["cache_hit"]
    log = r["model_check"]["logs"][0]
    assert log["inside_band"] < 0.9 and not log["explained"]
    assert not r["model_check"]["explained"]
    from robust_irl_cli.stages.report import write_report

    write_report([tmp_path / "cache" / "learn"], tmp_path / "report")
    table = (tmp_path / "report" / "model_check_table.md").read_text()
    assert "loud.mcap" in table and "| NO |" in table
    assert "Model check" in (tmp_path / "report" / "index.html").read_text()
