"""The learn stage's emissions are summed per distinct motion and spread onto the support
once: the same numbers as the per-support sum of each sensor's emissions, in about one
(L, nnz) array of memory instead of one per sensor."""

import math
import tracemalloc

import numpy as np
from paths import CONFIGS, DATA

from robust_irl_cli.domains import Motion, build_domain
from robust_irl_cli.sensors.observation import (
    in_view_fraction,
    range_emissions,
    sound_samples_emissions,
    support_motions,
)
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
from robust_irl_cli.stages.learn import _sighting_summary, epoch_log_emissions


def test_fused_emissions_are_the_per_support_sum_in_one_array(tmp_path):
    cfg = load_config(CONFIGS / "patrol_noisy.yaml")
    domain = build_domain(cfg.domain)
    ing = load_ingest(ingest_logs([DATA / "patrol_noisy.mcap"], cfg, Cache(tmp_path)))
    rows = np.arange(len(ing.epochs))
    tracemalloc.start()
    got = epoch_log_emissions(domain, ing, cfg, "fused", rows)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    motions = support_motions(domain)
    loud = tuple(getattr(cfg.sound, m.gain_key) for m in Motion)
    sigma = float(ing.meta["pooled_noise_std"])
    samples = [ing.sound(int(r)) for r in rows]
    want = np.zeros((len(rows), domain.mdp.nnz))
    want += sound_samples_emissions(motions, np.asarray(ing.meta["listener"]), loud,
                                    [s[0] for s in samples], [s[1] for s in samples], sigma)
    n, xy, tau = _sighting_summary(ing, rows)
    want += range_emissions(motions, in_view_fraction(motions, domain), n, xy, tau,
                            noise_std=max(cfg.range.noise_std, 1e-3),
                            detect_prob=cfg.range.detect_prob,
                            frames_per_epoch=cfg.range.rate_hz * ing.meta["epoch_seconds"],
                            unseen=cfg.range.unseen)
    np.testing.assert_array_equal(got, want)
    assert math.isfinite(got.sum())
    assert peak < 1.6 * got.nbytes, (peak, got.nbytes)  # one support array, not three
