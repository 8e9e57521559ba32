"""The room sound model (sensors.sound_room, sound_room_fit): its epoch density against the
multivariate normal it integrates to, its reduction to the ideal model, the walls on the
patrol map, and the M-step recovering a room from samples drawn from it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import check_grad
from scipy.stats import multivariate_normal

from robust_irl_cli.sensors.sound import motion_curve
from robust_irl_cli.sensors.sound_gains import sound_statistics, statistics_log_likelihood
from robust_irl_cli.sensors.sound_room import (
    EpochSums,
    RoomSound,
    epoch_log_density,
    pad_samples,
    pair_geometry,
    room_log_likelihood,
    room_paths,
    walls_crossed,
)
from robust_irl_cli.sensors.sound_room_fit import (
    FREE,
    _layout,
    _objective,
    _pack,
    expected_log_likelihood,
    floor_start,
    noise_start,
    posterior_pairs,
    room_m_step,
)


@pytest.mark.parametrize("n,s,tau,kappa", [(1, 0.3, 0.0, 0.5), (2, 0.3, 0.4, 0.5),
                                         (5, 0.3, 0.7, 0.0), (40, 0.05, 0.2, 0.9)])
def test_epoch_density_is_the_integrated_normal(n, s, tau, kappa):
    rng = np.random.default_rng(n)
    r = rng.normal(0.2, 0.5, size=n)
    t = np.sort(rng.uniform(0, 1, size=n))
    c = t - t.mean()
    cov = s * s * np.eye(n) + tau * tau * np.ones((n, n)) + kappa * kappa * np.outer(c, c)
    want = multivariate_normal(np.zeros(n), cov).logpdf(r)
    sums = EpochSums(n, r.sum(), (r * r).sum(), (c * r).sum(), (c * c).sum())
    got = epoch_log_density(sums, s, tau, kappa)
    assert got == pytest.approx(want, rel=1e-10, abs=1e-10)


def _motions(rng, m_count=12):
    p0 = rng.uniform(-5, 5, size=(m_count, 2))
    p1 = p0 + rng.integers(-1, 2, size=(m_count, 2))
    listener = np.array([0.3, -7.0])
    kind = np.where(np.any(p1 != p0, axis=1), 0, rng.integers(1, 3, size=m_count))
    return motion_curve(p0, p1, listener), kind


def test_ideal_room_is_the_ideal_model():
    rng = np.random.default_rng(0)
    curves, kind = _motions(rng)
    taus = [np.sort(rng.uniform(0, 1, size=n)) for n in (0, 5, 17, 30)]
    ys = [rng.normal(0.02, 0.01, size=len(t)) for t in taus]
    gains = np.array([1.0, 0.6, 0.3])
    room = RoomSound(tuple(gains), noise=0.01, law="additive")
    got = room_log_likelihood(pad_samples(taus, ys, "additive"), room_paths(curves, kind), room)
    want = statistics_log_likelihood(sound_statistics(curves, taus, ys), gains[kind], 0.01)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-8)


def test_power_law_adds_its_jacobian_and_skips_non_positive():
    rng = np.random.default_rng(1)
    curves, kind = _motions(rng, 3)
    tau = np.linspace(0.05, 0.95, 10)
    y = rng.uniform(0.001, 0.01, size=10)
    y_bad = y.copy()
    y_bad[3] = -1.0
    room = RoomSound((1.0, 0.6, 0.3), floor=1e-3, reverb=0.01, noise=0.4, epoch_noise=0.3,
                     trend_noise=0.5)
    ll = room_log_likelihood(pad_samples([tau, np.delete(tau, 3)], [y_bad, np.delete(y, 3)],
                                         "power"), room_paths(curves, kind), room)
    np.testing.assert_allclose(ll[0], ll[1])
    d2 = (curves[:, 0, None] * tau + curves[:, 1, None]) * tau + curves[:, 2, None]
    mu = np.array([1.0, 0.6, 0.3])[kind][:, None] * (1 / d2 + 0.01) + 1e-3
    keep = np.arange(10) != 3
    r = np.log(y[keep]) - np.log(mu[:, keep])
    c = tau[keep] - tau[keep].mean()
    cov = 0.16 * np.eye(9) + 0.09 + 0.25 * np.outer(c, c)
    want = [multivariate_normal(np.zeros(9), cov).logpdf(ri) - np.log(y[keep]).sum() for ri in r]
    np.testing.assert_allclose(ll[0], want, rtol=1e-10)


def test_walls_on_the_patrol_map():
    from paths import CONFIGS

    from robust_irl_cli.domains import build_domain
    from robust_irl_cli.settings import load_config

    domain = build_domain(load_config(CONFIGS / "patrol.yaml").domain)
    opaque = domain.grid.opaque()
    listener = domain.geometry.listener
    points = np.array([listener + [-3.0, 0.0],   # along the bottom hallway: clear
                       listener + [-7.0, 4.0],   # the top hallway, behind the central block
                       listener + [0.0, 0.0] + [-13.0, 2.0]])
    walls = walls_crossed(opaque, domain.cell_at, points, listener, domain.cell_size)
    assert walls[0] == 0
    assert walls[1] >= 1
    assert walls.dtype == np.int64


def _draw(room: RoomSound, curves, kind, truth, rng, n=30):
    """Samples from ``room`` along the motions ``truth (L,)``: the model's own law."""
    taus, ys = [], []
    for u in truth:
        tau = np.sort(rng.uniform(0, 1, size=n))
        d2 = (curves[u, 0] * tau + curves[u, 1]) * tau + curves[u, 2]
        mu = room.gains[kind[u]] * (d2 ** (-room.exponent / 2) + room.reverb) + room.floor
        delta = rng.normal(0, room.epoch_noise)
        trend = rng.normal(0, room.trend_noise) * (tau - tau.mean())
        ys.append(mu * np.exp(delta + trend + rng.normal(0, room.noise, size=n)))
        taus.append(tau)
    return taus, ys


def test_m_step_recovers_the_room_from_its_own_samples():
    rng = np.random.default_rng(3)
    curves, kind = _motions(rng, 40)
    truth = rng.integers(0, 40, size=600)
    room = RoomSound((2.0, 0.7, 0.2), floor=2e-3, reverb=0.02, exponent=1.4, noise=0.3,
                     epoch_noise=0.25, trend_noise=0.8)
    taus, ys = _draw(room, curves, kind, truth, rng)
    samples = pad_samples(taus, ys, "power")
    posterior = np.eye(40)[truth]  # the motions known: the M-step alone
    start = RoomSound((1.0, 1.0, 1.0), floor=floor_start(samples), reverb=0.1,
                      noise=noise_start(samples, "power"), epoch_noise=0.1, trend_noise=0.1)
    step = room_m_step(samples, room_paths(curves, kind), start, posterior,
                       free=("gains", "floor", "reverb", "exponent", "noise", "epoch_noise",
                             "trend_noise"))
    got = step.room
    assert step.objective[1] > step.objective[0]
    # the maximum: at least as likely as the truth that drew the samples
    epochs, motions, weights, _ = posterior_pairs(posterior, samples.count)
    geom = pair_geometry(samples, room_paths(curves, kind), epochs, motions)
    assert (expected_log_likelihood(geom, weights, got)[0]
            >= expected_log_likelihood(geom, weights, room)[0])
    np.testing.assert_allclose(got.gains, room.gains, rtol=0.15)
    assert got.exponent == pytest.approx(1.4, abs=0.1)
    assert got.noise == pytest.approx(0.3, rel=0.05)
    assert got.epoch_noise == pytest.approx(0.25, rel=0.15)
    assert got.trend_noise == pytest.approx(0.8, rel=0.15)
    assert got.reverb == pytest.approx(0.02, rel=0.3)
    # the floor trades against the far motions' direct path here: within a factor of 2
    assert 1e-3 < got.floor < 4e-3


@pytest.mark.parametrize("law", ["power", "additive"])
def test_m_step_gradient_is_exact(law):
    rng = np.random.default_rng(4)
    curves, kind = _motions(rng, 40)
    truth = rng.integers(0, 40, size=150)
    room = RoomSound((2.0, 0.7, 0.2), floor=2e-3, reverb=0.02, exponent=1.4, wall=0.5,
                     reverb_wall=0.3, noise=0.3, epoch_noise=0.25, trend_noise=0.6, law=law)
    taus, ys = _draw(room, curves, kind, truth, rng)
    samples = pad_samples(taus, ys, law)
    paths = room_paths(curves, kind, rng.integers(0, 3, size=(40, 8)))
    posterior = np.eye(40)[truth] * 0.7 + 0.3 / 40
    epochs, motions, weights, _ = posterior_pairs(posterior, samples.count)
    geom = pair_geometry(samples, paths, epochs, motions)
    layout = _layout(room, FREE, np.ones(3, dtype=bool), 0.01)
    x = _pack(room, layout) + rng.normal(0, 0.1, size=len(layout.names))
    value = lambda v: _objective(v, geom, weights, room, layout, 1.0)[0]  # noqa: E731
    grad = lambda v: _objective(v, geom, weights, room, layout, 1.0)[1]  # noqa: E731
    err = check_grad(value, grad, x, epsilon=1e-7)
    assert err < 1e-5 * np.linalg.norm(grad(x))


def test_room_sound_refuses_what_is_not_a_room():
    with pytest.raises(ValueError, match="floor"):
        RoomSound((1.0, 1.0, 1.0), floor=-1.0)
    with pytest.raises(ValueError, match="gains"):
        RoomSound((1.0, 0.0, 1.0))
    assert math.isclose(RoomSound((1.0, 2.0, 3.0)).scaled(10).gains[2], 30.0)
