"""The LaserScan and raw-audio paths, and PointStamped sightings, against the simulated truth."""

from __future__ import annotations

import numpy as np
import pytest
from paths import CORRIDOR_YAML, PATROL_YAML

from robust_irl_cli.domains import build_domain
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest


def _ingest(tmp_path, over, epochs, seed=3, name="l.mcap"):
    cfg = load_config(PATROL_YAML, over)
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
    scans_per_epoch = cfg.simulate.epoch_seconds * cfg.range.rate_hz
    assert res.meta["sources"][0]["scans"]["read"] == int(150 * scans_per_epoch)
    n = len(res.range_tau)
    assert n > 50
    truth = _true_positions(cfg, res, _flat_rows(res.range_offsets), res.range_tau)
    err = np.hypot(*(res.range_xy - truth).T)
    assert np.median(err) < 0.05 and np.quantile(err, 0.95) < 0.15
    # one body, one sighting per scan (also when it stands on the scan's seam, due west)
    rows = _flat_rows(res.range_offsets)
    scan_index = rows * 1000 + np.rint(res.range_tau * scans_per_epoch)
    assert np.unique(scan_index).size == n
    # with scan_range_max = view_range the scanner sees what the domain's field of view says
    g = build_domain(cfg.domain).geometry
    s = res.epochs["true_state"].to_numpy()[rows]
    s2 = res.epochs["true_next_state"].to_numpy()[rows]
    assert np.where(res.range_tau < 0.5, g.in_view[s], g.in_view[s2]).mean() > 0.97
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
    cfg_a = load_config(PATROL_YAML, over + ["ingest.sound_source=audio"])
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


def test_audio_with_another_definition_goes_through_the_generic_decoder(tmp_path):
    """Same wire layout, other field names (an older Audio.msg): decoded from the file's own
    definition, to the same intensities as the fast path."""
    from mcap.writer import Writer

    from robust_irl_cli.logs import ros2
    from robust_irl_cli.logs.mcap_read import scan_log

    cfg = load_config(CORRIDOR_YAML, ["sound.raw_audio=true", "ingest.sound_source=audio"])
    log = tmp_path / "a.mcap"
    write_log(cfg, 1, log, epochs=10)
    variant = ros2.DEFINITIONS[ros2.AUDIO_STAMPED].replace("AudioData audio_data",
                                                           "AudioData samples")
    assert variant != ros2.DEFINITIONS[ros2.AUDIO_STAMPED]
    copy = tmp_path / "variant.mcap"
    with open(copy, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        ids = {}

        def on_channel(ch, schema):
            data = variant.encode() if ch.topic == "/rirl/audio" else schema.data
            sid = w.register_schema(schema.name, schema.encoding, data)
            ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid)
            return lambda t, pt, payload: w.add_message(ids[ch.id], t, bytes(payload), pt)

        scan_log(log, on_channel)
        w.finish()
    a = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c")))
    b = load_ingest(ingest_logs([copy], cfg, Cache(tmp_path / "c")))
    assert a.path != b.path and len(a.sound_intensity) > 100
    assert np.array_equal(a.sound_intensity, b.sound_intensity)
    assert np.array_equal(a.sound_tau, b.sound_tau)


def test_jobs_do_not_change_the_artifacts(tmp_path):
    cfg = load_config(PATROL_YAML, ["range.laser_scan=true"])
    log = tmp_path / "l.mcap"
    write_log(cfg, 4, log, epochs=120)
    e1 = ingest_logs([log], cfg, Cache(tmp_path / "c1"), jobs=1)
    e2 = ingest_logs([log], cfg, Cache(tmp_path / "c2"), jobs=2)
    for name in ("epochs.csv", "samples.npz", "meta.json"):
        assert (e1 / name).read_bytes() == (e2 / name).read_bytes(), name
