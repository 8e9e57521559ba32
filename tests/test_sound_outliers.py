"""The room model's outlier component (``sensors.sound_outliers``): the background is a
proper density of an epoch's readings, the mixture caps an epoch's veto, EM's share is the
mixture likelihood's maximum, and the predictive check stays calibrated with it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import multivariate_normal
from test_model_check import _draw, _paths, _posterior

from robust_irl_cli.sensors.model_check import predictive_check, summarise
from robust_irl_cli.sensors.sound_outliers import (
    Background,
    background_log_density,
    background_model,
    outlier_responsibility,
    with_outliers,
)
from robust_irl_cli.sensors.sound_room import RoomSound, pad_samples, room_log_likelihood
from robust_irl_cli.sensors.sound_room_fit import room_m_step

ROOM = RoomSound((2.0, 1.2, 0.6), floor=0.01, reverb=0.02, exponent=1.7, wall=0.6,
                 reverb_wall=0.5, noise=0.25, epoch_noise=0.4, trend_noise=0.6, law="power")


@pytest.mark.parametrize("law", ["power", "additive"])
def test_background_is_the_integrated_normal_of_the_readings(law):
    rng = np.random.default_rng(3)
    tau = np.sort(rng.random((5, 7)), axis=1)
    y = rng.uniform(0.5, 2.0, tau.shape)
    samples = pad_samples(list(tau), list(y), law)
    bg = Background(level=0.1, spread=0.7, slope=1.3, noise=0.2)
    got = background_log_density(samples, bg)
    for i in range(5):
        c = tau[i] - tau[i].mean()
        cov = bg.noise ** 2 * np.eye(7) + bg.spread ** 2 + bg.slope ** 2 * np.outer(c, c)
        z = np.log(y[i]) if law == "power" else y[i]
        want = multivariate_normal(np.full(7, bg.level), cov).logpdf(z)
        if law == "power":
            want -= np.log(y[i]).sum()  # the density of y, not of log y
        assert got[i] == pytest.approx(want, rel=1e-10)


def test_background_model_recovers_its_moments():
    rng = np.random.default_rng(5)
    l_count, n = 4000, 12
    tau = np.sort(rng.random((l_count, n)), axis=1)
    c = tau - tau.mean(axis=1, keepdims=True)
    truth = Background(level=-3.0, spread=0.8, slope=1.5, noise=0.3)
    z = (truth.level + rng.normal(0, truth.spread, (l_count, 1))
         + rng.normal(0, truth.slope, (l_count, 1)) * c + rng.normal(0, truth.noise, tau.shape))
    bg = background_model(pad_samples(list(tau), list(np.exp(z)), "power"))
    assert bg.level == pytest.approx(truth.level, abs=0.05)
    assert bg.spread == pytest.approx(truth.spread, rel=0.05)
    assert bg.slope == pytest.approx(truth.slope, rel=0.1)
    assert bg.noise == pytest.approx(truth.noise, rel=0.02)
    assert background_model(pad_samples([tau[0]], [np.exp(z[0])], "power")) is None


def test_mixture_is_the_weighted_sum_and_caps_a_veto():
    room_ll = np.array([[-3.0, -80.0, -np.inf], [0.0, -1.0, -2.0]])
    bg = np.array([[-10.0], [-0.5]])
    eps = 0.1
    got = with_outliers(room_ll, bg, eps)
    want = np.log((1 - eps) * np.exp(room_ll) + eps * np.exp(bg))
    feasible = np.isfinite(room_ll)
    assert np.allclose(got[feasible], want[feasible])
    assert np.isneginf(got[0, 2])  # an infeasible motion stays impossible
    # the motion the room model puts 77 nats below the best is now at most this far below
    cap = math.log1p((1 - eps) / eps * math.exp(-3.0 - -10.0))
    assert got[0, 0] - got[0, 1] <= cap + 1e-12
    assert room_ll[0, 0] - room_ll[0, 1] > cap + 60
    assert np.array_equal(with_outliers(room_ll, bg, 0.0), room_ll)
    gamma = outlier_responsibility(room_ll, bg, eps)
    assert np.allclose(gamma[feasible], (eps * np.exp(bg) / np.exp(want))[feasible])
    assert gamma[0, 2] == 0.0


def _outlier_data(rng, share: float, l_count: int = 300):
    """Epochs at known motions, a ``share`` of them replaced by background draws."""
    paths = _paths(rng)
    post = np.zeros((l_count, len(paths.kind)))
    post[np.arange(l_count), rng.integers(0, len(paths.kind), l_count)] = 1.0
    samples = _draw(rng, paths, ROOM, post, per_epoch=10)
    out = rng.random(l_count) < share
    y = samples.y.copy()
    c = samples.tau - samples.tau.mean(axis=1, keepdims=True)
    noise = (rng.normal(0, 1.0, (l_count, 1)) + rng.normal(0, 2.0, (l_count, 1)) * c
             + rng.normal(0, 0.6, y.shape))
    y[out] = np.exp(np.log(np.median(y)) + noise[out])
    samples = pad_samples(list(samples.tau), list(y), "power")
    return samples, paths, post


def test_em_share_is_the_mixture_likelihoods_maximum():
    """With the room fixed, EM's fixed point in the share is the argmax of
    ``sum_i log((1 - eps) p_room + eps p_bg)``, found here by a fine grid; and every EM step
    raises that likelihood."""
    rng = np.random.default_rng(11)
    samples, paths, post = _outlier_data(rng, 0.2)
    bg_ll = background_log_density(samples, background_model(samples))
    truth_ll = room_log_likelihood(samples, paths, ROOM)[post > 0]

    def mixture(eps):
        return float(with_outliers(truth_ll, bg_ll, eps).sum())

    room, values = replace(ROOM, outlier=0.05), []
    for _ in range(200):
        values.append(mixture(room.outlier))
        room = room_m_step(samples, paths, room, post, free=("outlier",), background=bg_ll).room
    assert np.all(np.diff(values) >= -1e-9)
    grid = np.linspace(1e-4, 0.5, 5001)
    best = grid[np.argmax([mixture(e) for e in grid])]
    assert room.outlier == pytest.approx(best, abs=2e-4)
    assert 0.1 < room.outlier < 0.3  # and the data's share is about where it was put (0.2)


def test_check_with_the_background_is_calibrated_where_the_mixture_is_right():
    """Readings drawn from the mixture (a share from the background itself) fall inside
    their 95% band about 95% of the time under the mixture's check."""
    rng = np.random.default_rng(26)
    paths = _paths(rng)
    l_count = 600
    post = _posterior(rng, l_count, len(paths.kind))
    samples = _draw(rng, paths, ROOM, post, per_epoch=6)
    bg = Background(level=float(np.log(np.median(samples.y))), spread=1.0, slope=2.0,
                    noise=0.5)
    out = rng.random(l_count) < 0.25
    c = samples.tau - samples.tau.mean(axis=1, keepdims=True)
    z = (bg.level + rng.normal(0, bg.spread, (l_count, 1))
         + rng.normal(0, bg.slope, (l_count, 1)) * c + rng.normal(0, bg.noise, c.shape))
    y = np.where(out[:, None], np.exp(z), samples.y)
    samples = pad_samples(list(samples.tau), list(y), "power")
    room = replace(ROOM, outlier=0.25)
    mixed = summarise(predictive_check(samples, paths, room, post, background=bg))
    assert 0.93 <= mixed.inside <= 0.97
    without = summarise(predictive_check(samples, paths, ROOM, post))
    assert without.inside < 0.9  # the room model alone does not explain the background's
    with pytest.raises(ValueError, match="background"):
        predictive_check(samples, paths, room, post)
