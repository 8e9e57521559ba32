"""Log-emissions kept per distinct motion (``inference.motion_form``) read as the support
form, and every consumer gives the support form's results to the last bit: the exact
E-step (probability and log space, blocks and threads, the start profile), the Viterbi
decoder, the baselines, the fit, the bootstrap's window resampling; the learn stage keeps
its emissions in this form (a quarter of the memory on a real floor)."""

import numpy as np
import pytest
from paths import CONFIGS, DATA

from robust_irl_cli.core.planning import soft_backup
from robust_irl_cli.domains import build_domain
from robust_irl_cli.inference.motion_form import MotionLogEmissions, observed_epochs
from robust_irl_cli.inference.smoothing import (
    forward_messages,
    log_likelihood,
    pair_marginals,
    prepare_emissions,
    smooth,
)
from robust_irl_cli.inference.start_profile import best_start_summary
from robust_irl_cli.inference.summary import smooth_summary
from robust_irl_cli.inference.viterbi import viterbi
from robust_irl_cli.irl.baselines import most_likely_trajectory, viterbi_irl
from robust_irl_cli.irl.fit import robust_irl
from robust_irl_cli.irl.options import FitOptions
from robust_irl_cli.sensors.observation import support_motions
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
from robust_irl_cli.stages.learn import epoch_log_emissions, learning_data


@pytest.fixture(scope="module")
def patrol(tmp_path_factory):
    """The bundled noisy patrol log's fused emissions, per motion and in support form."""
    cfg = load_config(CONFIGS / "patrol_noisy.yaml")
    domain = build_domain(cfg.domain)
    cache = Cache(tmp_path_factory.mktemp("motion_form"))
    ing = load_ingest(ingest_logs([DATA / "patrol_noisy.mcap"], cfg, cache))
    data = learning_data(domain, ing, cfg, "fused")
    return domain, cfg, ing, data.log_emissions


def test_reads_as_the_support_form_it_stands_for():
    rng = np.random.default_rng(0)
    index = np.r_[np.arange(5), rng.integers(0, 5, 7)]
    rng.shuffle(index)
    e = MotionLogEmissions(rng.normal(size=(3, 4, 5)), index)
    full = e.per_motion[..., index]
    assert e.shape == full.shape == (3, 4, 12) and e.ndim == 3 and len(e) == 3
    np.testing.assert_array_equal(np.asarray(e), full)
    for key in (1, (slice(None), 2), (slice(None), -1), (np.array([2, 0]), 1),
                (slice(0, 2), slice(1, 3)), (slice(None), 1, slice(2, 9)),
                (np.array([[0], [2]]), np.array([[1, 3]]), np.array([[4, 11]]))):
        np.testing.assert_array_equal(e[key], full[key], err_msg=str(key))
    for key in (slice(1, 3), np.array([2, 2, 0])):
        sub = e[key]
        assert isinstance(sub, MotionLogEmissions)
        np.testing.assert_array_equal(np.asarray(sub), full[key])
    np.testing.assert_array_equal(e.epoch_max(), full.max(axis=2))
    e.per_motion[1, 2] = 0.0
    np.testing.assert_array_equal(observed_epochs(e), observed_epochs(np.asarray(e)))
    assert not observed_epochs(e)[1, 2] and observed_epochs(e).sum() == 11


@pytest.mark.parametrize("bad, message", [
    (dict(per_motion=np.zeros((2, 3))), r"\(W, L, M\)"),
    (dict(per_motion=np.zeros((2, 3, 4), dtype=np.int64)), "float32 or float64"),
    (dict(index=np.array([0, 1, 2, 4])), r"motions must lie in \[0, 4\)"),
    (dict(index=np.array([0, 1, 1, 2])), "every motion"),
    (dict(index=np.array([0.0, 1, 2, 3])), "integers"),
])
def test_refuses_what_is_not_a_motion_form(bad, message):
    args = dict(per_motion=np.zeros((2, 3, 4)), index=np.array([0, 1, 2, 3, 3]))
    args.update(bad)
    with pytest.raises(ValueError, match=message):
        MotionLogEmissions(**args)


def test_the_learn_stage_keeps_the_motion_form_of_its_emissions(patrol):
    domain, cfg, ing, le = patrol
    assert isinstance(le, MotionLogEmissions)
    assert le.motions == len(support_motions(domain).kind) < domain.mdp.nnz
    rows = np.concatenate([r for _, _, r in ing.windows() if len(r) == le.shape[1]])
    want = epoch_log_emissions(domain, ing, cfg, "fused", rows).reshape(le.shape)
    np.testing.assert_array_equal(np.asarray(le), want)


def _policy(domain, length):
    return soft_backup(domain.mdp, domain.theta_true, length).policy


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("implementation", ["scaled", "log"])
def test_the_exact_e_step_gives_the_support_forms_bits(patrol, dtype, implementation):
    domain, _, _, le = patrol
    mdp = domain.mdp
    le = MotionLogEmissions(le.per_motion.astype(dtype), le.index)
    full = np.asarray(le)
    pi = _policy(domain, le.shape[1])
    got, want = (smooth(mdp, pi, x, implementation=implementation) for x in (le, full))
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(log_likelihood(mdp, pi, le, implementation=implementation),
                                  log_likelihood(mdp, pi, full, implementation=implementation))
    for a, b in zip(forward_messages(mdp, pi, le), forward_messages(mdp, pi, full)):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(pair_marginals(mdp, pi, le), pair_marginals(mdp, pi, full)):
        np.testing.assert_array_equal(a, b)


def test_blocks_threads_prepared_factors_and_the_start_profile_give_the_same_bits(patrol):
    domain, _, _, le = patrol
    mdp, full = domain.mdp, np.asarray(le)
    pi = _policy(domain, le.shape[1])
    window_bytes = le.shape[1] * mdp.num_states * mdp.num_actions * 8
    for kwargs in (dict(), dict(block_bytes=2 * window_bytes, threads=2),
                   dict(block_bytes=window_bytes // 3)):  # the last one checkpointed
        got = smooth_summary(mdp, pi, prepare_emissions(mdp, le), transition_counts=True,
                             **kwargs)
        want = smooth_summary(mdp, pi, full, transition_counts=True, **kwargs)
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
    allowed = np.ones(mdp.num_states, dtype=bool)
    got = best_start_summary(mdp, pi, prepare_emissions(mdp, le), allowed, mdp.initial)
    want = best_start_summary(mdp, pi, prepare_emissions(mdp, full), allowed, mdp.initial)
    np.testing.assert_array_equal(got.initial, want.initial)
    for a, b in zip(got.summary, want.summary):
        np.testing.assert_array_equal(a, b)


def test_decoders_baselines_and_fits_give_the_same_results(patrol):
    domain, _, _, le = patrol
    mdp, full = domain.mdp, np.asarray(le)
    pi = _policy(domain, le.shape[1])
    for a, b in zip(viterbi(mdp, pi, le), viterbi(mdp, pi, full)):
        np.testing.assert_array_equal(a, b)
    for method in (most_likely_trajectory, viterbi_irl):
        np.testing.assert_array_equal(method(mdp, le).theta, method(mdp, full).theta)
    for options in (FitOptions(), FitOptions(optimizer="em", max_iter=5),
                    FitOptions(optimizer="em", estep="ffbs", max_iter=2)):
        got, want = robust_irl(mdp, le, options), robust_irl(mdp, full, options)
        np.testing.assert_array_equal(got.theta, want.theta)
        np.testing.assert_array_equal(got.log_likelihood, want.log_likelihood)
    rows = np.array([3, 0, 3, 4, 1])  # a bootstrap resample of windows
    np.testing.assert_array_equal(robust_irl(mdp, le[rows]).theta,
                                  robust_irl(mdp, full[rows]).theta)
