"""The LaserScan and raw-audio paths, and PointStamped sightings, against the simulated truth."""

from __future__ import annotations

import numpy as np
import pytest

from robust_irl_cli.cache import Cache
from robust_irl_cli.config import load_config
from robust_irl_cli.domains import build_domain
from robust_irl_cli.logs.ingest import ingest_logs, load_ingest
from robust_irl_cli.logs.simulate import write_log


def _ingest(tmp_path, over, epochs, seed=3, name="l.mcap"):
    cfg = load_config("configs/patrol.yaml", over)
    log = tmp_path / name
    write_log(cfg, seed, log, epochs=epochs)
    return cfg, load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c")))


def _true_positions(cfg, res, rows, taus):
    g = build_domain(cfg.domain).geometry
    s = res.epochs["true_state"].to_numpy()[rows]
    s2 = res.epochs["true_next_state"].to_numpy()[rows]
    p0, p1 = g.positions[s], g.positions[s2]
    return p0 + taus[:, None] * (p1 - p0)


def _flat_rows(offsets):
    return np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))


def test_laser_scan_sightings_track_the_body(tmp_path):
    cfg, res = _ingest(tmp_path, ["range.laser_scan=true", "range.scan_noise_std=0.002"], 150)
    assert res.meta["sources"][0]["range_source"] == "scan"
    assert res.meta["sources"][0]["scans"]["read"] == int(150 * cfg.simulate.epoch_seconds * cfg.range.rate_hz)
    n = len(res.range_tau)
    assert n > 50
    truth = _true_positions(cfg, res, _flat_rows(res.range_offsets), res.range_tau)
    err = np.hypot(*(res.range_xy - truth).T)
    assert np.median(err) < 0.05 and np.quantile(err, 0.95) < 0.15
    # the per-epoch summary is the mean sighting and its mean time
    df = res.epochs
    i = int(np.flatnonzero(df["n_range"].to_numpy() > 1)[0])
    tau, xy = res.sightings(i)
    assert df.loc[i, "range_x"] == pytest.approx(xy[:, 0].mean())
    assert df.loc[i, "range_tau"] == pytest.approx(tau.mean())


def test_point_sightings_only_in_view(tmp_path):
    cfg, res = _ingest(tmp_path, ["range.noise_std=0.0", "range.detect_prob=1.0"], 150)
    rows = _flat_rows(res.range_offsets)
    truth = _true_positions(cfg, res, rows, res.range_tau)
    assert len(rows) > 20 and np.allclose(res.range_xy, truth, atol=1e-9)
    g = build_domain(cfg.domain).geometry
    s = res.epochs["true_state"].to_numpy()[rows]
    s2 = res.epochs["true_next_state"].to_numpy()[rows]
    in_view = np.where(res.range_tau < 0.5, g.in_view[s], g.in_view[s2])
    assert in_view.all()


def test_raw_audio_encodes_the_intensity(tmp_path):
    over = ["sound.raw_audio=true", "sound.noise_std=0", "sound.coverage=1.0"]
    cfg, res_f = _ingest(tmp_path, over + ["ingest.sound_source=intensity"], 80)
    cfg_a = load_config("configs/patrol.yaml", over + ["ingest.sound_source=audio"])
    res_a = load_ingest(ingest_logs([tmp_path / "l.mcap"], cfg_a, Cache(tmp_path / "c")))
    src = res_a.meta["sources"][0]
    assert src["sound_source"] == "audio" and src["audio_flavour"] == "typed"
    chunk_s = cfg.sound.audio_chunk / cfg.sound.audio_rate_hz
    expected = int(80 * cfg.simulate.epoch_seconds / chunk_s)
    assert abs(len(res_a.sound_tau) - expected) <= 1
    # the chunk's mean square is the noise-free curve at the chunk's middle, up to int16 rounding
    from robust_irl_cli.logs.simulate import intensity_at

    dom = build_domain(cfg.domain)
    rows = _flat_rows(res_a.sound_offsets)
    s = res_a.epochs["true_state"].to_numpy()[rows]
    s2 = res_a.epochs["true_next_state"].to_numpy()[rows]
    truth = intensity_at(dom, cfg, s, s2, res_a.sound_tau)
    assert np.allclose(res_a.sound_intensity, truth, rtol=2e-3)
    # fits from audio agree with fits from the Float32 stream
    pa = res_a.epochs[["a", "b", "c"]].to_numpy()
    pf = res_f.epochs[["a", "b", "c"]].to_numpy()
    assert np.allclose(pa, pf, rtol=0.05, atol=0.05 * np.abs(pf[:, 2:3]))
