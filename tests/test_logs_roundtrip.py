"""simulate -> ingest round trips on both domains: geometric truth, calibration, noise
estimate, ground truth joined, same seed same bytes, cache hits."""

from __future__ import annotations

import hashlib
import warnings

import numpy as np
import pytest
from paths import CONFIGS, CORRIDOR_YAML, PATROL_YAML

from robust_irl_cli.domains import build_domain
from robust_irl_cli.logs.simulate import (
    expert_policy,
    expert_run,
    motion_loudness,
    motion_types,
    write_log,
)
from robust_irl_cli.sensors.sound import expected_fit_params
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_entry, ingest_logs, load_ingest


def _truth(cfg, result):
    """Expected fitted (a, b, c) of each epoch's true motion (loudness-rescaled to k_move)."""
    dom = build_domain(cfg.domain)
    g = dom.geometry
    s = result.epochs["true_state"].to_numpy()
    s2 = result.epochs["true_next_state"].to_numpy()
    k = motion_loudness(cfg, motion_types(dom, s, s2))
    return expected_fit_params(g.positions[s], g.positions[s2], g.listener, k, cfg.sound.k_move)


def _run(tmp_path, domain, overrides, epochs, seed=5, name="log.mcap"):
    cfg = load_config(str(CONFIGS / f"{domain}.yaml"), overrides)
    log = tmp_path / name
    write_log(cfg, seed, log, epochs=epochs)
    entry = ingest_logs([log], cfg, Cache(tmp_path / "cache"))
    return cfg, log, entry, load_ingest(entry)


@pytest.mark.parametrize("domain", ["corridor", "patrol"])
def test_noise_free_full_coverage_fits_equal_geometry(tmp_path, domain):
    cfg, log, entry, res = _run(tmp_path, domain, ["sound.coverage=1.0", "sound.noise_std=0"], 120)
    df = res.epochs
    assert len(df) == 120 and res.has_ground_truth
    p = df[["a", "b", "c"]].to_numpy()
    assert np.isfinite(p).all(), "every epoch has a fit"
    t = _truth(cfg, res)
    rel = np.abs(p - t) / t[:, 2:3]
    assert rel.max() < 1e-6
    # all three motion kinds occur, so the loudness rescaling is exercised
    dom = build_domain(cfg.domain)
    kinds = set(motion_types(dom, df["true_state"].to_numpy(), df["true_next_state"].to_numpy()))
    assert {0, 1} <= kinds
    assert (df["n_sound"] == int(cfg.sound.sample_rate_hz * cfg.simulate.epoch_seconds)).all()


@pytest.mark.parametrize("domain", ["corridor", "patrol"])
def test_ground_truth_is_the_simulated_run(tmp_path, domain):
    cfg, log, entry, res = _run(tmp_path, domain, [], 60, seed=11)
    dom = build_domain(cfg.domain)
    states, actions = expert_run(dom, expert_policy(dom, cfg), 60, None,
                                 np.random.default_rng(np.random.SeedSequence(11).spawn(5)[0]))
    df = res.epochs
    assert (df["true_state"].to_numpy() == states[:-1]).all()
    assert (df["true_action"].to_numpy() == actions).all()
    assert (df["true_next_state"].to_numpy() == states[1:]).all()
    assert (df["window"].to_numpy() == np.arange(60) // cfg.ingest.window).all()
    assert np.allclose(np.diff(df["t_start"].to_numpy()), cfg.simulate.epoch_seconds)
    meta = res.meta
    assert meta["true_reward"] == dict(cfg.domain.reward)
    assert meta["listener"] == [float(v) for v in dom.geometry.listener]
    assert meta["epoch_seconds"] == cfg.simulate.epoch_seconds
    assert meta["window"] == cfg.ingest.window
    src = meta["sources"][0]
    assert src["sha256"] == hashlib.sha256(log.read_bytes()).hexdigest()
    assert src["topics_used"]["sound"]["messages"] == res.sound_offsets[-1]


def test_partial_coverage_is_unbiased_and_calibrated(tmp_path):
    warnings.simplefilter("ignore")
    cfg, log, entry, res = _run(
        tmp_path, "patrol",
        ["sound.coverage=0.3", "sound.noise_std=0.001", "sound.sample_rate_hz=50",
         "sound.coverage_mode=random"], 700, seed=7,
    )
    df = res.epochs
    p = df[["a", "b", "c"]].to_numpy()
    ok = np.isfinite(p).all(axis=1)
    assert ok.mean() > 0.98
    t = _truth(cfg, res)
    se = np.sqrt(df[["cov_aa", "cov_bb", "cov_cc"]].to_numpy())
    z = ((p - t) / se)[ok]
    within = (np.abs(z) <= 2).mean(axis=0)
    assert np.all((within > 0.92) & (within < 0.985)), within
    assert np.all(np.abs(np.median(z, axis=0)) < 0.2), np.median(z, axis=0)
    # the pooled noise estimate on a long log
    assert res.meta["pooled_noise_std"] == pytest.approx(0.001, rel=0.05)
    # random windows: tau starts vary, all inside [0, 1)
    assert res.sound_tau.min() >= 0 and res.sound_tau.max() < 1
    firsts = res.sound_tau[res.sound_offsets[:-1]]
    assert firsts.std() > 0.1


def test_same_seed_same_bytes_and_cache_hit(tmp_path):
    cfg = load_config(PATROL_YAML, ["sound.raw_audio=true"])
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    write_log(cfg, 3, a, epochs=30)
    write_log(cfg, 3, b, epochs=30)
    write_log(cfg, 4, c, epochs=30)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    cache = Cache(tmp_path / "cache")
    e1, hit1 = ingest_entry([a], cfg, cache)
    assert hit1 is False
    e2, hit2 = ingest_entry([b], cfg, cache)  # same content, another file: same entry
    assert hit2 is True and e1 == e2
    # recomputing gives byte-identical artifacts
    e3 = ingest_logs([a], cfg, Cache(tmp_path / "cache2"))
    for name in ("epochs.csv", "samples.npz", "meta.json"):
        assert (e1 / name).read_bytes() == (e3 / name).read_bytes(), name
    assert cache.verify(e1) == []
    # a setting the ingest uses changes the key; one it does not use (noise) does not
    cfg_w = load_config(PATROL_YAML, ["sound.raw_audio=true", "ingest.window=10"])
    assert ingest_logs([a], cfg_w, cache) != e1
    cfg_n = load_config(PATROL_YAML, ["sound.raw_audio=true", "sound.noise_std=0.5"])
    assert ingest_entry([a], cfg_n, cache) == (e1, True)


def test_seed_changes_only_what_it_should(tmp_path):
    """Turning raw audio on does not change the trajectory or the intensity samples."""
    _, _, _, r1 = _run(tmp_path, "corridor", [], 40, seed=9, name="x.mcap")
    cfg = load_config(CORRIDOR_YAML, ["sound.raw_audio=true"])
    log = tmp_path / "y.mcap"
    write_log(cfg, 9, log, epochs=40)
    r2 = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c2")))
    assert (r1.epochs["true_state"] == r2.epochs["true_state"]).all()
    assert np.array_equal(r1.sound_intensity, r2.sound_intensity)


def test_several_logs_and_mismatched_domain(tmp_path):
    from robust_irl_cli.errors import UserError

    cfg = load_config(CORRIDOR_YAML)
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    write_log(cfg, 1, a, epochs=50)
    write_log(cfg, 2, b, epochs=30)
    res = load_ingest(ingest_logs([a, b], cfg, Cache(tmp_path / "c"), jobs=1))
    df = res.epochs
    assert list(df["log"].value_counts().sort_index()) == [50, 30]
    assert [s["path"] for s in res.meta["sources"]] == [str(a), str(b)]
    assert df[df["log"] == 1]["epoch"].tolist() == list(range(30))
    assert len(res.windows()) == 2 + 1  # 50 epochs -> windows 0, 1; 30 -> window 0
    assert res.sound_offsets[-1] == len(res.sound_tau) == df["n_sound"].sum()
    with pytest.raises(UserError, match="simulated in a corridor domain"):
        ingest_logs([a], load_config(PATROL_YAML), Cache(tmp_path / "c"))
    with pytest.raises(UserError, match="ground-truth states do not match"):
        ingest_logs([a], load_config(CORRIDOR_YAML, ["domain.corridor.length=5"]),
                    Cache(tmp_path / "c"))


def test_epoch_duration_comes_from_the_log(tmp_path):
    from robust_irl_cli.errors import UserError

    cfg1 = load_config(CORRIDOR_YAML, ["simulate.epoch_seconds=1.0"])
    log = tmp_path / "d1.mcap"
    write_log(cfg1, 1, log, epochs=20)
    plain = load_config(CORRIDOR_YAML)  # simulate.epoch_seconds is 2 here
    res = load_ingest(ingest_logs([log], plain, Cache(tmp_path / "c")))
    assert res.meta["epoch_seconds"] == 1.0 and len(res.epochs) == 20
    assert (res.epochs["n_sound"] == 10).all()  # 1 s * 20 Hz * coverage 0.5
    with pytest.raises(UserError, match="ground truth is per 1 s epoch"):
        ingest_logs([log], load_config(CORRIDOR_YAML, ["ingest.epoch_seconds=2"]),
                    Cache(tmp_path / "c"))
