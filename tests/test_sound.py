"""Sound curve math: geometry, the per-epoch fit, its calibration, and the emissions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from robust_irl_cli.sensors.sound import (
    SoundFit,
    curve_intensity,
    expected_fit_params,
    log_likelihood_params,
    log_likelihood_samples,
    motion_curve,
    pooled_noise_std,
)
from robust_irl_cli.sensors.sound_fit import fit_sound_curve

LISTENER = np.array([0.5, -0.5])
MOVES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [0.0, 0.0]])


def random_motion(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A one-cell move (or a hover) between cell centres 1..15 m from the listener."""
    while True:
        p0 = rng.integers(-10, 11, size=2) + 0.5
        p1 = p0 + MOVES[rng.integers(len(MOVES))]
        d0, d1 = np.linalg.norm(p0 - LISTENER), np.linalg.norm(p1 - LISTENER)
        if 1.0 <= min(d0, d1) and max(d0, d1) <= 15.0:
            return p0, p1


def peak_intensity(truth: np.ndarray, k: float = 1.0) -> float:
    return float(np.max(curve_intensity(np.linspace(0.0, 1.0, 1001), truth, k)))


# ---------------------------------------------------------------- geometry


def test_motion_curve_matches_distance_along_path():
    rng = np.random.default_rng(1)
    p0 = rng.normal(size=(5, 4, 2)) * 5
    p1 = p0 + rng.normal(size=(5, 4, 2))
    params = motion_curve(p0, p1, LISTENER)
    assert params.shape == (5, 4, 3)
    tau = np.linspace(0.0, 1.0, 7)
    pos = p0[..., None, :] + tau[:, None] * (p1 - p0)[..., None, :]
    r2 = np.sum((pos - LISTENER) ** 2, axis=-1)
    np.testing.assert_allclose(curve_intensity(tau, params, 2.0), 2.0 / r2, rtol=1e-12)


def test_stationary_motion_has_a_b_zero():
    p = np.array([3.0, 4.0])
    np.testing.assert_array_equal(motion_curve(p, p, np.zeros(2)), [0.0, 0.0, 25.0])


def test_expected_fit_params_rescales_by_loudness():
    rng = np.random.default_rng(2)
    p0, p1 = random_motion(rng)
    truth = motion_curve(p0, p1, LISTENER)
    tau = np.linspace(0.0, 0.99, 50)
    intensity = curve_intensity(tau, truth, 3.0)  # a motion of loudness 3
    fit = fit_sound_curve(tau, intensity, k=1.5)  # fitted with k_ref = 1.5
    expected = expected_fit_params(p0, p1, LISTENER, 3.0, 1.5)
    np.testing.assert_allclose(fit.params, expected, rtol=0, atol=1e-9 * expected[2])


# ---------------------------------------------------------------- fit: round trip


def test_round_trip_zero_noise_full_coverage():
    rng = np.random.default_rng(3)
    tau = np.arange(100) / 100.0
    kinds = set()
    for _ in range(300):
        p0, p1 = random_motion(rng)
        truth = motion_curve(p0, p1, LISTENER)
        kinds.add("stationary" if truth[0] == 0 else ("toward" if truth[1] < 0 else "away"))
        fit = fit_sound_curve(tau, curve_intensity(tau, truth, 1.0), 1.0)
        assert fit.ok, fit.reason
        assert fit.n == tau.size
        np.testing.assert_allclose(fit.params, truth, rtol=0, atol=1e-6 * truth[2])
        assert fit.rmse < 1e-9 * peak_intensity(truth)
    assert kinds == {"stationary", "toward", "away"}


def test_round_trip_passing_by_close():
    # Passing 0.5 m from the listener: a sharp peak mid-epoch.
    q = np.zeros(2)
    p0, p1 = np.array([-1.5, 0.5]), np.array([1.5, 0.5])
    truth = motion_curve(p0, p1, q)
    tau = np.arange(200) / 200.0
    fit = fit_sound_curve(tau, curve_intensity(tau, truth, 1.0), 1.0)
    assert fit.ok
    np.testing.assert_allclose(fit.params, truth, rtol=0, atol=1e-6 * truth[2])


@pytest.mark.parametrize("scale", [1e-30, 1e-12, 1.0, 1e12, 1e30])
def test_round_trip_extreme_magnitudes(scale):
    rng = np.random.default_rng(4)
    p0, p1 = random_motion(rng)
    truth = motion_curve(p0, p1, LISTENER)
    tau = np.arange(50) / 50.0
    # Intensity scaled with the loudness: same parameters.
    fit = fit_sound_curve(tau, curve_intensity(tau, truth, scale), scale)
    assert fit.ok, fit.reason
    np.testing.assert_allclose(fit.params, truth, rtol=0, atol=1e-6 * truth[2])
    # Intensity scaled, loudness not: parameters divide by the scale.
    fit = fit_sound_curve(tau, curve_intensity(tau, truth, scale), 1.0)
    assert fit.ok, fit.reason
    np.testing.assert_allclose(fit.params * scale, truth, rtol=0, atol=1e-6 * truth[2])


# ---------------------------------------------------------------- fit: noise


def noisy_epochs(rng, n_epochs, *, coverage, n_samples, noise_frac, random_window):
    """Yield (truth, tau, intensity, sigma): samples over a window of the epoch."""
    for _ in range(n_epochs):
        p0, p1 = random_motion(rng)
        truth = motion_curve(p0, p1, LISTENER)
        start = rng.uniform(0.0, 1.0 - coverage) if random_window else 0.0
        tau = start + coverage * np.arange(n_samples) / n_samples
        sigma = noise_frac * peak_intensity(truth)
        intensity = curve_intensity(tau, truth, 1.0) + sigma * rng.normal(size=n_samples)
        yield truth, tau, intensity, sigma


@pytest.mark.parametrize(
    "random_window,noise_frac", [(False, 0.05), (True, 0.05), (True, 0.10)]
)
def test_partial_coverage_unbiased_and_calibrated(random_window, noise_frac):
    rng = np.random.default_rng(10 + int(random_window) + int(100 * noise_frac))
    z = []
    for truth, tau, intensity, _ in noisy_epochs(
        rng, 400, coverage=0.3, n_samples=100, noise_frac=noise_frac,
        random_window=random_window,
    ):
        fit = fit_sound_curve(tau, intensity, 1.0)
        assert fit.ok, fit.reason
        z.append((fit.params - truth) / np.sqrt(np.diag(fit.cov)))
    z = np.asarray(z)
    n = len(z)
    # Unbiased: the mean standardised error is within 4 standard errors of 0.
    se = z.std(axis=0, ddof=1) / math.sqrt(n)
    assert np.all(np.abs(z.mean(axis=0)) < 4 * se), (z.mean(axis=0), se)
    # Calibrated: about 95% of the truths within 2 standard errors, per parameter.
    coverage = np.mean(np.abs(z) < 2.0, axis=0)
    assert np.all((coverage >= 0.90) & (coverage <= 0.99)), coverage


def test_fixed_motion_unbiased_in_parameter_units():
    # One motion, many noise draws: the mean error against its standard error.
    rng = np.random.default_rng(20)
    p0, p1 = np.array([2.5, 3.5]), np.array([3.5, 3.5])
    truth = motion_curve(p0, p1, LISTENER)
    tau = 0.3 * np.arange(100) / 100
    sigma = 0.05 * peak_intensity(truth)
    errs, ses = [], []
    for _ in range(500):
        fit = fit_sound_curve(tau, curve_intensity(tau, truth, 1.0) + sigma * rng.normal(size=100),
                              1.0)
        errs.append(fit.params - truth)
        ses.append(np.sqrt(np.diag(fit.cov)))
    errs = np.asarray(errs)
    mean_se = errs.std(axis=0, ddof=1) / math.sqrt(len(errs))
    assert np.all(np.abs(errs.mean(axis=0)) < 4 * mean_se)
    # The reported standard error matches the spread of the estimates (within 15%).
    np.testing.assert_allclose(np.mean(ses, axis=0), errs.std(axis=0, ddof=1), rtol=0.15)


def test_pooled_noise_std_within_5_percent():
    rng = np.random.default_rng(30)
    sigma = 0.02  # one microphone: the same noise in every epoch
    fits = []
    for _ in range(2000):
        p0, p1 = random_motion(rng)
        truth = motion_curve(p0, p1, LISTENER)
        tau = rng.uniform(0.0, 0.7) + 0.3 * np.arange(30) / 30
        intensity = curve_intensity(tau, truth, 1.0) + sigma * rng.normal(size=tau.size)
        fits.append(fit_sound_curve(tau, intensity, 1.0))
    fits.append(fit_sound_curve(np.arange(3) / 3, np.ones(3), 1.0))  # no fit: ignored
    # The farthest epochs have a peak 4x below the noise: a few may have no fit.
    failed = [f.reason for f in fits[:-1] if not f.ok]
    assert len(failed) <= 20 and set(failed) <= {"signal below noise"}, failed
    est = pooled_noise_std(fits)
    assert abs(est / sigma - 1.0) < 0.05, est


def test_pooled_noise_std_formula_and_empty():
    a = SoundFit(np.zeros(3), np.eye(3), 2.0, 10, True, "")
    b = SoundFit(np.zeros(3), np.eye(3), 1.0, 5, True, "")
    no = SoundFit(np.full(3, np.nan), np.full((3, 3), np.nan), math.nan, 2, False,
                  "too few samples")
    assert a.rss == pytest.approx(40.0)
    assert pooled_noise_std([a, b, no]) == pytest.approx(math.sqrt((40.0 + 5.0) / (7 + 2)))
    assert math.isnan(pooled_noise_std([]))
    assert math.isnan(pooled_noise_std([no]))


def test_negative_samples_are_kept_for_the_refinement():
    # Far source, heavy noise: many negative readings; they must count in n and the fit.
    rng = np.random.default_rng(40)
    truth = motion_curve(np.array([8.5, 8.5]), np.array([9.5, 8.5]), LISTENER)
    tau = np.arange(200) / 200
    clean = curve_intensity(tau, truth, 1.0)
    intensity = clean + clean.max() * 0.8 * rng.normal(size=tau.size)
    assert np.sum(intensity <= 0) > 10
    fit = fit_sound_curve(tau, intensity, 1.0)
    assert fit.ok and fit.n == 200
    # The refinement minimised the residual over all samples: no feasible
    # perturbation of the solution does better.
    base = np.sum((intensity - curve_intensity(tau, fit.params, 1.0)) ** 2)
    assert fit.rss == pytest.approx(base, rel=1e-9)
    for d in np.eye(3):
        for s in (1e-4, -1e-4):
            p = fit.params + s * d * fit.params[2]
            if p[2] > 0 and np.all((p[0] * tau + p[1]) * tau + p[2] > 0):
                assert np.sum((intensity - curve_intensity(tau, p, 1.0)) ** 2) >= base * (1 - 1e-12)


# ---------------------------------------------------------------- fit: bad input


def test_no_fit_reasons():
    tau = np.arange(20) / 20
    good = curve_intensity(tau, np.array([1.0, 2.0, 9.0]), 1.0)
    cases = {
        "empty": (np.array([]), np.array([]), "too few samples"),
        "one": (tau[:1], good[:1], "too few samples"),
        "below min": (tau[:7], good[:7], "too few samples"),
        "all nan": (tau, np.full(20, np.nan), "too few samples"),
        "two times": (np.repeat([0.1, 0.2], 10), good, "degenerate"),
        "all negative": (tau, -good, "no positive signal"),
        "all zero": (tau, np.zeros(20), "no positive signal"),
    }
    for name, (t, i, reason) in cases.items():
        fit = fit_sound_curve(t, i, 1.0)
        assert not fit.ok and fit.reason == reason, (name, fit.reason)
        assert np.all(np.isnan(fit.params)) and np.all(np.isnan(fit.cov))
    assert fit_sound_curve(tau, good, 0.0).reason == "non-positive loudness"
    assert fit_sound_curve(tau[:7], good[:7], 1.0, min_samples=5).ok


def test_non_finite_samples_are_dropped_and_counted():
    tau = np.arange(40) / 40
    truth = np.array([1.0, -4.0, 16.0])
    intensity = curve_intensity(tau, truth, 1.0)
    intensity[[3, 10, 11]] = [np.nan, np.inf, -np.inf]
    fit = fit_sound_curve(tau, intensity, 1.0)
    assert fit.ok and fit.n == 37
    np.testing.assert_allclose(fit.params, truth, atol=1e-6 * truth[2])


def test_constant_intensity_is_a_hover():
    fit = fit_sound_curve(np.arange(30) / 30, np.full(30, 0.04), 1.0)
    assert fit.ok
    np.testing.assert_allclose(fit.params, [0.0, 0.0, 25.0], atol=1e-6 * 25.0)


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=300, deadline=None)
@given(
    data=st.data(),
    n=st.integers(0, 40),
)
def test_fit_never_raises_on_finite_input(data, n):
    tau = data.draw(hnp.arrays(np.float64, n, elements=finite))
    intensity = data.draw(hnp.arrays(np.float64, n, elements=finite))
    k = data.draw(st.floats(1e-30, 1e30))
    fit = fit_sound_curve(tau, intensity, k)
    assert isinstance(fit, SoundFit)
    assert fit.n == n
    if fit.ok:
        assert np.all(np.isfinite(fit.params)) and np.all(np.isfinite(fit.cov))
        assert fit.reason == ""
    else:
        assert fit.reason


@settings(max_examples=100, deadline=None)
@given(
    data=st.data(),
    n=st.integers(8, 60),
    noise=st.floats(0.0, 0.3),
    seed=st.integers(0, 2**32 - 1),
)
def test_fit_independent_of_sample_order(data, n, noise, seed):
    rng = np.random.default_rng(seed)
    p0, p1 = random_motion(rng)
    truth = motion_curve(p0, p1, LISTENER)
    tau = np.sort(rng.uniform(0, 1, n))
    intensity = curve_intensity(tau, truth, 1.0) * (1 + noise * rng.normal(size=n))
    perm = data.draw(st.permutations(range(n)))
    a = fit_sound_curve(tau, intensity, 1.0)
    b = fit_sound_curve(tau[list(perm)], intensity[list(perm)], 1.0)
    assert a.ok == b.ok and a.reason == b.reason and a.n == b.n
    np.testing.assert_array_equal(a.params, b.params)
    np.testing.assert_array_equal(a.cov, b.cov)


def test_fit_is_deterministic():
    rng = np.random.default_rng(50)
    tau = rng.uniform(0, 1, 50)
    intensity = rng.uniform(0.01, 0.1, 50)
    a, b = fit_sound_curve(tau, intensity, 1.0), fit_sound_curve(tau, intensity, 1.0)
    np.testing.assert_array_equal(a.params, b.params)
    assert a.rmse == b.rmse


# ---------------------------------------------------------------- emissions


def test_log_likelihood_samples_matches_scipy():
    rng = np.random.default_rng(60)
    tau = rng.uniform(0, 1, 37)
    params = np.stack([motion_curve(*random_motion(rng), LISTENER) for _ in range(9)])
    k = rng.uniform(0.5, 2.0, 9)
    intensity = curve_intensity(tau, params[0], k[0]) + 0.01 * rng.normal(size=37)
    got = log_likelihood_samples(tau, intensity, params, k, 0.01)
    want = [
        scipy.stats.norm.logpdf(intensity, loc=k[m] / np.polyval(params[m], tau), scale=0.01).sum()
        for m in range(9)
    ]
    np.testing.assert_allclose(got, want, rtol=1e-10)
    assert np.argmax(got) == 0
    # Scalar k, and no samples: no information.
    np.testing.assert_allclose(
        log_likelihood_samples(tau, intensity, params, 1.3, 0.02),
        [scipy.stats.norm.logpdf(intensity, 1.3 / np.polyval(p, tau), 0.02).sum() for p in params],
        rtol=1e-10,
    )
    np.testing.assert_array_equal(log_likelihood_samples([], [], params, k, 0.01), np.zeros(9))


def test_log_likelihood_params_matches_scipy():
    rng = np.random.default_rng(70)
    a = rng.normal(size=(3, 3))
    fit_cov = a @ a.T + 0.1 * np.eye(3)
    model_cov = 0.05 * np.eye(3)
    mu = rng.normal(size=(11, 3)) * 3
    x = rng.normal(size=3)
    got = log_likelihood_params(x, fit_cov, mu, model_cov)
    want = [scipy.stats.multivariate_normal.logpdf(x, mean=m, cov=fit_cov + model_cov) for m in mu]
    np.testing.assert_allclose(got, want, rtol=1e-10)
    nan_fit = log_likelihood_params(np.full(3, np.nan), np.full((3, 3), np.nan), mu, model_cov)
    np.testing.assert_array_equal(nan_fit, np.zeros(11))
    with pytest.raises(ValueError):
        log_likelihood_params(x, -np.eye(3), mu, np.zeros((3, 3)))


def test_params_likelihood_survives_a_numerically_indefinite_covariance():
    from robust_irl_cli.sensors.sound import log_likelihood_params

    # nearly collinear (a, b, c): the smallest eigenvalue has lost its sign to rounding
    v = np.array([1.0, -2.0, 3.0])
    cov = 1e6 * np.outer(v, v) - 1e-7 * np.eye(3)
    mu = np.array([[1.0, 2.0, 3.0], [1.5, 2.0, 3.0]])
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(cov)
    ll = log_likelihood_params(np.array([1.0, 2.0, 3.0]), cov, mu, np.zeros((3, 3)))
    assert np.all(np.isfinite(ll)) and ll[0] > ll[1]
