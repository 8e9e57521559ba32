import numpy as np
import pytest
from paths import PATROL_YAML
from scipy.stats import norm

from robust_irl_cli.domains import build_domain
from robust_irl_cli.sensors.observation import (
    in_view_fraction,
    range_emissions,
    sound_params_emissions,
    sound_samples_emissions,
    support_motions,
)
from robust_irl_cli.sensors.sound import motion_curve
from robust_irl_cli.sensors.sound_fit import fit_sound_curve
from robust_irl_cli.settings import load_config

LOUD = (1.0, 0.6, 0.3)


@pytest.fixture(scope="module")
def patrol():
    dom = build_domain(load_config(PATROL_YAML).domain)
    return dom, support_motions(dom)


def _samples(motion_start, motion_end, listener, k, rng, sigma, n=40):
    tau = np.sort(rng.random(n)) * 0.6
    a, b, c = motion_curve(motion_start, motion_end, listener)
    return tau, k / (a * tau**2 + b * tau + c) + sigma * rng.normal(size=n)


def test_motions_group_support_entries_by_geometry(patrol):
    dom, m = patrol
    s, _, s2 = dom.mdp.support()
    np.testing.assert_array_equal(m.start[m.index], dom.geometry.positions[s])
    np.testing.assert_array_equal(m.end[m.index], dom.geometry.positions[s2])
    moved = np.any(dom.geometry.positions[s] != dom.geometry.positions[s2], axis=1)
    np.testing.assert_array_equal(m.kind[m.index] == 0, moved)


def test_samples_emission_is_the_gaussian_likelihood_and_peaks_at_the_true_motion(patrol):
    dom, m = patrol
    rng = np.random.default_rng(0)
    listener, sigma = dom.geometry.listener, 1e-4
    j = int(np.flatnonzero(m.kind[m.index] == 0)[7])  # a forward move, far from the listener
    mi = m.index[j]
    tau, y = _samples(m.start[mi], m.end[mi], listener, LOUD[0], rng, sigma)
    e = sound_samples_emissions(m, listener, LOUD, [tau, np.array([])], [y, np.array([])], sigma)
    assert e.shape == (2, dom.mdp.nnz)
    np.testing.assert_array_equal(e[1], 0.0)  # no samples: no information
    a, b, c = motion_curve(m.start[mi], m.end[mi], listener)
    direct = norm.logpdf(y, LOUD[0] / (a * tau**2 + b * tau + c), sigma).sum()
    assert e[0, j] == pytest.approx(direct, rel=1e-12)
    best = np.flatnonzero(e[0] == e[0].max())
    assert mi in set(m.index[best])


def test_params_emission_peaks_at_the_true_motion(patrol):
    dom, m = patrol
    rng = np.random.default_rng(1)
    listener = dom.geometry.listener
    mi = m.index[int(np.flatnonzero(m.kind[m.index] == 0)[3])]
    tau = np.linspace(0, 0.99, 60)
    a, b, c = motion_curve(m.start[mi], m.end[mi], listener)
    y = LOUD[0] / (a * tau**2 + b * tau + c) + 1e-4 * rng.normal(size=60)
    fit = fit_sound_curve(tau, y, LOUD[0])
    assert fit.ok
    e = sound_params_emissions(m, listener, LOUD, LOUD[0], fit.params[None], fit.cov[None],
                               np.eye(3) * 1e-6)
    assert m.index[int(np.argmax(e[0]))] == mi or np.allclose(
        m.start[m.index[int(np.argmax(e[0]))]], m.start[mi]
    )


def test_range_emission_seen_unseen_and_negative_information(patrol):
    dom, m = patrol
    frac = in_view_fraction(m, dom)
    assert frac.max() == 1.0 and frac.min() == 0.0
    mi = int(np.flatnonzero((frac == 1.0) & (m.kind == 0))[0])
    mid = 0.5 * (m.start[mi] + m.end[mi])
    n = np.array([3, 0])
    xy = np.array([mid, [np.nan, np.nan]])
    tau = np.array([0.5, np.nan])
    kw = dict(noise_std=0.1, detect_prob=0.8, frames_per_epoch=10.0)
    none = range_emissions(m, frac, n, xy, tau, unseen="none", **kw)
    neg = range_emissions(m, frac, n, xy, tau, unseen="negative", **kw)
    assert m.index[int(np.argmax(none[0]))] in np.flatnonzero(np.all(np.isclose(
        0.5 * (m.start + m.end), mid), axis=1))
    np.testing.assert_array_equal(none[1], 0.0)
    # unseen: motions in full view are penalised by 10 missed frames at p=0.8
    entries = np.flatnonzero(frac[m.index] == 1.0)
    np.testing.assert_allclose(neg[1, entries], 10 * np.log(0.2))
    np.testing.assert_array_equal(neg[1, frac[m.index] == 0.0], 0.0)
    np.testing.assert_array_equal(neg[0], none[0])
