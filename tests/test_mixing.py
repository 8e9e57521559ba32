"""The mixture-weight solver behind ``best_start`` (``inference.mixing``): its objective against
the accelerated EM it replaced, KKT, the certified gap, and a grid over the simplex."""

import itertools

import numpy as np
import pytest

import robust_irl_cli.inference.mixing as mixing
from robust_irl_cli.inference.start_profile import _best_start_squarem, _mixture_inputs, best_start


def _value(log_b, p):
    """``sum_w log sum_s p(s) b_w(s)`` from ``log_b``, each row shifted by its maximum."""
    m = log_b.max(axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        return float(np.sum(np.log(np.exp(log_b - m) @ p)))


def _gradient(log_b, allowed, p):
    """``g_s = mean_w b_w(s) / (p . b_w)`` on the allowed states."""
    b, _ = _mixture_inputs(log_b, allowed, None)
    return (b / (b @ p[allowed])[:, None]).mean(axis=0)


def _case(rng, w, s, zeros=0.0, ties=False, rank=None, scale=3.0):
    log_b = rng.normal(scale=scale, size=(w, s))
    if rank is not None:  # b = U V, rank-deficient: many maxima in p, one in B p
        log_b = np.log(rng.random((w, rank)) @ rng.random((rank, s)))
    first = np.maximum(log_b[:, 0], log_b.max(axis=1) - 20)  # every window explained
    log_b[rng.random((w, s)) < zeros] = -np.inf
    log_b[:, 0] = first
    if ties and s > 2:
        log_b[:, 1] = log_b[:, -1] = log_b[:, 0]
    return log_b


CASES = {
    "one window": dict(w=1, s=12),
    "few windows": dict(w=3, s=30),
    "corridor shape": dict(w=10, s=40),
    "many windows": dict(w=400, s=25),
    "many states": dict(w=10, s=300),
    "zeros in b": dict(w=20, s=30, zeros=0.6),
    "ties": dict(w=15, s=20, ties=True),
    "low rank": dict(w=30, s=40, rank=2),
    "flat": dict(w=10, s=40, scale=0.05),
    "steep": dict(w=10, s=40, scale=40.0),
}


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("seed", range(4))
def test_at_least_the_old_fixed_points_objective_and_kkt(name, seed):
    rng = np.random.default_rng(seed)
    log_b = _case(rng, **CASES[name])
    s = log_b.shape[1]
    allowed = rng.random(s) < 0.85
    allowed[0] = True
    guesses = [None, rng.random(s) * (rng.random(s) < 0.3)]  # the second: a guess with zeros
    for guess in guesses:
        p = best_start(log_b, allowed, guess)
        assert np.all(p >= 0) and p[~allowed].sum() == 0 and abs(p.sum() - 1) < 1e-12
        old = _best_start_squarem(log_b, allowed, guess)
        assert _value(log_b, p) >= _value(log_b, old) - 1e-9
        g = _gradient(log_b, allowed, p)
        assert np.all(g <= 1 + 1e-9)
        np.testing.assert_allclose(g[p[allowed] > 0], 1.0, atol=1e-9)
        b, _ = _mixture_inputs(log_b, allowed, None)
        assert mixing.certified_gap(b, p[allowed]) <= 1e-10


def test_a_guess_that_is_a_vertex_the_maximum_leaves():
    rng = np.random.default_rng(3)
    log_b = _case(rng, 20, 15)
    allowed = np.ones(15, dtype=bool)
    guess = np.eye(15)[0]
    p = best_start(log_b, allowed, guess)
    assert _value(log_b, p) >= _value(log_b, best_start(log_b, allowed)) - 1e-9
    assert _value(log_b, p) >= _value(log_b, _best_start_squarem(log_b, allowed, guess)) - 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_no_point_of_a_grid_over_the_simplex_does_better(seed):
    """n = 2 on a grid of 10^5 + 1 points, n = 3 on one of step 1/300."""
    rng = np.random.default_rng(50 + seed)
    for n, steps in ((2, 100_000), (3, 300)):
        log_b = _case(rng, int(rng.integers(1, 12)), n, zeros=0.2 * (seed % 2))
        allowed = np.ones(n, dtype=bool)
        p = best_start(log_b, allowed)
        grid = np.array([c for c in itertools.product(range(steps + 1), repeat=n - 1)
                         if sum(c) <= steps], dtype=float) / steps
        grid = np.column_stack([grid, 1 - grid.sum(axis=1)])
        m = log_b.max(axis=1, keepdims=True)
        with np.errstate(divide="ignore"):
            values = np.log(np.exp(log_b - m) @ grid.T).sum(axis=0)
        assert values.max() <= _value(log_b, p) + 1e-9


def test_two_identical_windows_and_one_window_put_the_mass_on_the_best_start():
    log_b = np.log(np.array([[0.2, 0.9, 0.5]]))
    np.testing.assert_allclose(best_start(log_b, np.ones(3, dtype=bool)), [0, 1, 0])
    p = best_start(np.repeat(log_b, 2, axis=0), np.array([True, False, True]))
    np.testing.assert_allclose(p, [0, 0, 1])


def test_the_accelerated_em_takes_over_where_a_step_cannot_be_computed(monkeypatch):
    def out_of_iterations(*args, **kwargs):
        raise RuntimeError("Maximum number of iterations reached.")

    rng = np.random.default_rng(9)
    log_b = _case(rng, 10, 20)
    allowed = np.ones(20, dtype=bool)
    want = _best_start_squarem(log_b, allowed)
    monkeypatch.setattr(mixing, "nnls", out_of_iterations)
    np.testing.assert_array_equal(best_start(log_b, allowed), want)


def test_the_certified_gap_bounds_the_distance_to_the_maximum():
    rng = np.random.default_rng(4)
    b, _ = _mixture_inputs(_case(rng, 12, 10), np.ones(10, dtype=bool), None)
    best = mixing.mixture_value(b, mixing.sqp_weights(b, np.full(10, 0.1)))
    for _ in range(50):
        q = rng.dirichlet(np.full(10, 0.5))
        gap = mixing.certified_gap(b, q)
        assert gap >= 0 and best - mixing.mixture_value(b, q) <= gap + 1e-9


def test_a_warm_start_with_a_weight_of_1e_177_where_the_maximum_wants_most():
    """The fit's last p0 can hold such weights. The old fixed point multiplies one by at most
    its gradient per step, so each step gains ~1e-177 nats and it stopped at once, 3.3 nats
    short here (on a patrol log 0.73 nats short of max_p0 J: L-BFGS took it for a maximum)."""
    log_b = np.log(np.array([[1.0, 0.1, 0.3], [0.1, 1.0, 0.3], [0.1, 1.0, 0.3],
                             [0.1, 1.0, 0.2]]))
    allowed = np.ones(3, dtype=bool)
    guess = np.array([0.5, 1e-177, 0.5])
    p = best_start(log_b, allowed, guess)
    np.testing.assert_allclose(p, [7 / 36, 29 / 36, 0], atol=1e-12)
    np.testing.assert_allclose(p, best_start(log_b, allowed), atol=1e-12)
    assert _value(log_b, _best_start_squarem(log_b, allowed, guess)) < _value(log_b, p) - 3
