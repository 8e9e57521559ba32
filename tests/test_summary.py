"""The fit's E-step in bounded memory: windows in blocks, the posterior summed over windows,
float32 emissions. Checked against the full ``smooth`` (to the last bit where the same
arithmetic runs), brute-force enumeration, and ``smooth_best_start``."""

import tracemalloc

import numpy as np
import pytest
from brute_force import enumerate_posterior, random_mdp, random_policy

from robust_irl_cli.inference.smoothing import (
    expected_feature_counts,
    prepare_emissions,
    smooth,
    start_marginal,
)
from robust_irl_cli.inference.start_profile import best_start_summary, smooth_best_start
from robust_irl_cli.inference.summary import (
    smooth_summary,
    summarise,
    summary_feature_counts,
    summary_start_marginal,
    window_blocks,
)


def _case(seed, w=5, s=4, a=2, length=6):
    rng = np.random.default_rng(seed)
    mdp = random_mdp(rng, s, a)
    policy = random_policy(rng, s, a, length)
    le = rng.normal(scale=2.0, size=(w, length, mdp.nnz))
    return mdp, policy, le


def _window_bytes(mdp, length):
    return length * mdp.num_states * mdp.num_actions * 8


def _assert_same(got, want, exact=True):
    check = np.testing.assert_array_equal if exact else (
        lambda x, y: np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-12))
    check(got.epoch_marginals, want.epoch_marginals)
    check(got.start_marginals, want.start_marginals)
    check(got.log_likelihood, want.log_likelihood)
    if want.transition_counts is None:
        assert got.transition_counts is None
    else:
        check(got.transition_counts, want.transition_counts)


def test_window_blocks_cover_every_window_once():
    for w_count, per in ((1, 1), (7, 1), (7, 3), (7, 7), (7, 100)):
        blocks = window_blocks(w_count, 10, 10 * per)
        covered = np.concatenate([np.arange(w_count)[b] for b in blocks])
        assert covered.tolist() == list(range(w_count))
        assert max(b.stop - b.start for b in blocks) == min(per, w_count)
    assert len(window_blocks(3, 10, 1)) == 3  # a block holds at least one window


@pytest.mark.parametrize("per_block", [1, 2, 3, 5])
@pytest.mark.parametrize("counts", [False, True])
@pytest.mark.parametrize("threads", [1, 2, 3])
def test_blocks_and_threads_give_the_full_smooth_to_the_last_bit(per_block, counts, threads):
    mdp, policy, le = _case(0)
    want = summarise(smooth(mdp, policy, le, transition_counts=counts))
    budget = per_block * _window_bytes(mdp, le.shape[1])
    for emissions in (le, prepare_emissions(mdp, le)):
        got = smooth_summary(mdp, policy, emissions, transition_counts=counts,
                             block_bytes=budget, threads=threads)
        _assert_same(got, want)


def test_threads_must_be_positive():
    mdp, policy, le = _case(0)
    with pytest.raises(ValueError, match="threads"):
        smooth_summary(mdp, policy, le, threads=0)


def test_summary_against_brute_force_and_the_posterior_helpers():
    mdp, policy, le = _case(1, w=3, s=3, a=2, length=4)
    s, a, n = mdp.support()
    got = smooth_summary(mdp, policy, le, block_bytes=1)
    total = np.zeros((le.shape[1], mdp.num_states, mdp.num_actions))
    for w in range(le.shape[0]):
        dense = np.full((le.shape[1], mdp.num_states, mdp.num_actions, mdp.num_states), -np.inf)
        dense[:, s, a, n] = le[w]
        marg, ll, _, _, _ = enumerate_posterior(mdp, policy, dense, mdp.initial)
        total += marg
        assert abs(got.log_likelihood[w] - ll) < 1e-10
        np.testing.assert_allclose(got.start_marginals[w], marg[0].sum(axis=-1), atol=1e-12)
    np.testing.assert_allclose(got.epoch_marginals, total, atol=1e-12)
    post = smooth(mdp, policy, le)
    np.testing.assert_allclose(summary_feature_counts(mdp, got),
                               expected_feature_counts(mdp, post), rtol=1e-12)
    np.testing.assert_allclose(summary_start_marginal(got), start_marginal(post), rtol=1e-12)


def test_one_window_input_gives_a_batched_summary():
    mdp, policy, le = _case(2, w=1)
    got = smooth_summary(mdp, policy, le[0])
    _assert_same(got, summarise(smooth(mdp, policy, le[0], transition_counts=False)))
    assert got.start_marginals.shape == (1, mdp.num_states)


def test_float32_emissions_are_read_without_a_float64_copy():
    """float32 input gives exactly the float64 result on the same (rounded) values."""
    mdp, policy, le = _case(3)
    le32 = le.astype(np.float32)
    want = summarise(smooth(mdp, policy, le32.astype(np.float64), transition_counts=True))
    got = smooth_summary(mdp, policy, le32, transition_counts=True, block_bytes=1)
    _assert_same(got, want)
    _assert_same(summarise(smooth(mdp, policy, le32, transition_counts=True)), want)


def test_a_window_redone_in_log_space_inside_a_block():
    """Window 1's emissions on motions of probability zero are +900 nats: its scaled pass
    underflows and it is redone in log space, within its block."""
    mdp, policy, le = _case(4, w=3, s=3, a=2, length=4)
    policy[..., 0], policy[..., 1] = 0.0, 1.0
    huge = le.copy()
    huge[1][:, mdp.support()[1] == 0] = 900.0
    want = summarise(smooth(mdp, policy, le, transition_counts=True))
    for per_block, threads in ((1, 1), (2, 1), (3, 1), (1, 2), (3, 3)):
        got = smooth_summary(mdp, policy, huge, transition_counts=True, threads=threads,
                             block_bytes=per_block * _window_bytes(mdp, le.shape[1]))
        _assert_same(got, want, exact=False)


def test_blocks_bound_the_memory(monkeypatch):
    """With one window per block, no (W, L, S, A) array is ever allocated (nor, with
    ``STORE_BYTES`` below one block's, any epoch's emission factors beyond the current)."""
    import robust_irl_cli.inference.kernels as kernels

    monkeypatch.setattr(kernels, "STORE_BYTES", -1)
    mdp, policy, le = _case(5, w=8, s=40, a=2, length=200)
    full = le.shape[0] * _window_bytes(mdp, le.shape[1])
    tracemalloc.start()
    smooth_summary(mdp, policy, le, block_bytes=1)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    # one block's marginals, the (L, S, A) sum, the policy's checks and per-epoch work
    assert peak < 0.6 * full, (peak, full)


@pytest.mark.parametrize("seed", range(3))
def test_best_start_summary_in_blocks_matches_smooth_best_start(seed):
    mdp, policy, le = _case(10 + seed, w=6)
    allowed = np.ones(mdp.num_states, dtype=bool)
    allowed[0] = False
    want = smooth_best_start(mdp, policy, le, allowed)
    for per_block in (1, 4, 6):
        got = best_start_summary(mdp, policy, le, allowed,
                                 block_bytes=per_block * _window_bytes(mdp, le.shape[1]))
        np.testing.assert_allclose(got.initial, want.initial, atol=1e-8)
        np.testing.assert_allclose(got.log_start_likelihood, want.log_start_likelihood,
                                   rtol=1e-10)
        _assert_same(got.summary, summarise(want.posterior), exact=False)


def test_best_start_summary_redoes_a_failed_window_in_log_space():
    mdp, policy, le = _case(20, w=3, s=3, a=2, length=4)
    policy[..., 0], policy[..., 1] = 0.0, 1.0
    huge = le.copy()
    huge[1][:, mdp.support()[1] == 0] = 900.0
    want = smooth_best_start(mdp, policy, le)
    got = best_start_summary(mdp, policy, huge, block_bytes=1)
    np.testing.assert_allclose(got.initial, want.initial, atol=1e-8)
    _assert_same(got.summary, summarise(want.posterior), exact=False)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("counts", [False, True])
def test_checkpointed_windows_give_the_full_smooth_to_the_last_bit(threads, counts):
    """Windows longer than the budget: checkpoints every k epochs (k = 4 here, with a short
    last segment), each segment's messages recomputed for the backward pass."""
    from robust_irl_cli.inference.checkpoint import segment_length

    mdp, policy, le = _case(30, w=5, s=3, a=2, length=50)
    k = segment_length(50, 6, mdp.nnz)
    assert 1 < k < 50 and 50 % k
    want = summarise(smooth(mdp, policy, le, transition_counts=counts))
    for emissions in (le, prepare_emissions(mdp, le), le.astype(np.float32)):
        got = smooth_summary(mdp, policy, emissions, transition_counts=counts, block_bytes=1,
                             threads=threads)
        if isinstance(emissions, np.ndarray) and emissions.dtype == np.float32:
            _assert_same(got, summarise(smooth(mdp, policy, emissions.astype(np.float64),
                                               transition_counts=counts)))
        else:
            _assert_same(got, want)


def test_a_backward_failure_in_a_checkpointed_block_starts_again_in_log_space(monkeypatch):
    """A window whose backward pass fails after part of its marginals were summed is redone
    from the start in log space (simulated here: window 2's backward is told it failed)."""
    import robust_irl_cli.inference.checkpoint as checkpoint
    import robust_irl_cli.inference.kernels as kernels

    mdp, policy, le = _case(31, w=4, s=3, a=2, length=20)
    real = kernels.backward_steps
    calls = []

    def failing(b, le_, shift, pi, marg, ok, *args, **kwargs):
        out = real(b, le_, shift, pi, marg, ok, *args, **kwargs)
        if le_.shape[0] == 1 and np.array_equal(le_[0], le[2]):  # window 2's block
            calls.append(1)
            if len(calls) == 2:  # its second segment, on the first pass only
                ok[0] = False
        return out

    monkeypatch.setattr(checkpoint.kernels, "backward_steps", failing)
    got = smooth_summary(mdp, policy, le, transition_counts=True, block_bytes=1)
    want = summarise(smooth(mdp, policy, le, transition_counts=True))
    _assert_same(got, want, exact=False)
    alone = smooth(mdp, policy, le[2:3], transition_counts=True, implementation="log")
    np.testing.assert_array_equal(got.transition_counts[2], alone.transition_counts[0])
    np.testing.assert_array_equal(got.log_likelihood[2], alone.log_likelihood[0])
    assert len(calls) > 2  # it started again


@pytest.mark.parametrize("threads", [2, 3])
def test_threads_do_not_change_the_profiled_start_or_the_fit(threads):
    """smooth_best_start, best_start_summary and a whole L-BFGS fit give the same bits
    with the E-step's windows split among threads."""
    from robust_irl_cli.irl.fit import robust_irl
    from robust_irl_cli.irl.options import FitOptions

    mdp, policy, le = _case(40, w=7)
    one = smooth_best_start(mdp, policy, le)
    many = smooth_best_start(mdp, policy, le, threads=threads)
    np.testing.assert_array_equal(many.posterior.marginals, one.posterior.marginals)
    np.testing.assert_array_equal(many.initial, one.initial)
    for emissions in (le, prepare_emissions(mdp, le)):
        got = best_start_summary(mdp, policy, emissions, threads=threads)
        _assert_same(got.summary, summarise(one.posterior))
    fits = [robust_irl(mdp, le, FitOptions(threads=t, max_iter=30)) for t in (1, threads)]
    np.testing.assert_array_equal(fits[1].theta, fits[0].theta)
    np.testing.assert_array_equal(fits[1].objective, fits[0].objective)
    em = [robust_irl(mdp, le, FitOptions(optimizer="em", threads=t, max_iter=10))
          for t in (1, threads)]
    np.testing.assert_array_equal(em[1].theta, em[0].theta)
