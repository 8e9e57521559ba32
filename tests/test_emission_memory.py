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
                            unseen=cfg.range.unseen, cell_size=domain.cell_size)
    np.testing.assert_array_equal(got, want)
    assert math.isfinite(got.sum())
    assert peak < 1.6 * got.nbytes, (peak, got.nbytes)  # one support array, not three


def test_the_baseline_scores_window_by_window_to_the_same_bits():
    """most_likely_trajectory scores log P(o_i | s, a) a chunk of windows at a time and keeps
    only each epoch's best pair (a building floor's batch made 4-5 copies of the whole
    (W, L, nnz) log-emissions, and its (W, L, S*A) scores were as large): the same scores as
    the batched computation, so the same pairs and the same baseline."""
    from brute_force import random_mdp

    import robust_irl_cli.irl.baselines as baselines
    from robust_irl_cli.inference.smoothing import last_epoch_log_factor
    from robust_irl_cli.irl.baselines import most_likely_trajectory

    rng = np.random.default_rng(0)
    mdp = random_mdp(rng, 30, 3)
    le = rng.normal(size=(9, 50, mdp.nnz))
    batched = last_epoch_log_factor(mdp, le)
    chunk = 2 * 50 * mdp.nnz  # two windows a chunk, each above kernels.SMALL
    assert chunk > 16_384
    baselines.CHUNK_ENTRIES, saved = chunk, baselines.CHUNK_ENTRIES
    try:
        np.testing.assert_array_equal(
            baselines.last_epoch_log_factor(mdp, le[2:4]), batched[2:4])  # a chunk's scores
        np.testing.assert_array_equal(baselines._epoch_best_pairs(mdp, le),
                                      np.argmax(batched, axis=2))
        res = most_likely_trajectory(mdp, le)
    finally:
        baselines.CHUNK_ENTRIES = saved
    best = np.argmax(batched, axis=2)
    np.testing.assert_array_equal(res.states, best // mdp.num_actions)
