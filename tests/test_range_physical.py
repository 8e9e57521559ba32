"""A sighting's likelihood integrates the expert's position over its cell (issue 26, item 2):
``range.extent: cell`` scores the mean sighting by a uniform cell-sized square around the
point of the motion's path, seen through the sensor's Gaussian noise. Checked against a
numerical integral, on a robot that drives continuously and is never on a cell centre
(where the point likelihood of the paper, ``range.extent: point``, loses it), in its limits
(a vanishing square is the point likelihood; far sightings stay finite and ordered), and
with several sightings of one position (only the noise averages out, not the square)."""

import math

import numpy as np
import pytest
from paths import PATROL_YAML
from scipy import integrate
from scipy.stats import multivariate_normal

from robust_irl_cli.domains import build_domain
from robust_irl_cli.inference.smoothing import smooth
from robust_irl_cli.logs.simulate import expert_policy, expert_run
from robust_irl_cli.sensors.observation import (
    in_view_fraction,
    log_box_gaussian,
    range_emissions,
    range_motion_emissions,
    support_motions,
)
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.learn import range_extent

FALSE_ALARM = -20.0


@pytest.fixture(scope="module")
def patrol():
    cfg = load_config(PATROL_YAML)
    dom = build_domain(cfg.domain)
    return cfg, dom, support_motions(dom)


def _box_integral(d, half, sigma):
    """``int_{[-half, half]^2} N(d; u, sigma^2 I) du / (2 half)^2`` by adaptive quadrature."""
    def f(uy, ux):
        return math.exp(-((d[0] - ux) ** 2 + (d[1] - uy) ** 2) / (2 * sigma**2)) / (
            2 * math.pi * sigma**2)
    val, _ = integrate.dblquad(f, -half, half, -half, half, epsabs=0, epsrel=1e-10)
    return val / (2 * half) ** 2


@pytest.mark.parametrize("d", [(0.0, 0.0), (0.1, -0.2), (0.5, 0.0), (0.5, 0.5), (-0.52, 0.3),
                               (0.7, 0.1), (1.0, -0.9)])
@pytest.mark.parametrize("sigma", [0.05, 0.3])
def test_the_closed_form_is_the_integral_over_the_square(d, sigma):
    """Inside, on an edge, at a corner, just outside and a few sigma away (where the
    quadrature still resolves the density): the error-function form to 1e-6 relative."""
    half = 0.5
    want = _box_integral(d, half, sigma)
    got = np.exp(log_box_gaussian(np.array(d), half, sigma))
    assert got == pytest.approx(want, rel=1e-6)


def _axis_integral(d, half, sigma):
    """``log int_{-half}^{half} N(d; u, sigma^2) du / (2 half)`` by quadrature, the integrand
    scaled by its largest value (at the nearest point of the interval) so that densities far
    below double precision's range are resolved."""
    near = min(max(d, -half), half)
    peak = -((d - near) ** 2) / (2 * sigma**2)
    val, _ = integrate.quad(lambda u: math.exp(-((d - u) ** 2) / (2 * sigma**2) - peak),
                            -half, half, points=[near], epsabs=0, epsrel=1e-12, limit=200)
    return math.log(val) + peak - 0.5 * math.log(2 * math.pi * sigma**2) - math.log(2 * half)


def test_the_closed_form_is_the_integral_far_away():
    """Beyond the 2-D quadrature's reach (densities of 1e-15 and far less): the square's
    integral of an isotropic Gaussian is the product of its two axes' integrals, each by
    rescaled quadrature; the closed form agrees to 1e-6 relative in the log and 1e-6
    relative in the density."""
    half, sigma = 0.5, 0.05
    for d in ((0.9, 0.2), (1.5, -0.6), (3.0, 0.0), (-20.0, 7.0)):
        want = _axis_integral(d[0], half, sigma) + _axis_integral(d[1], half, sigma)
        got = float(log_box_gaussian(np.array(d), half, sigma))
        assert math.isfinite(got) and got < -30
        assert got == pytest.approx(want, rel=1e-6)
        assert abs(got - want) < 1e-6  # the density itself to 1e-6 relative


def test_a_vanishing_square_is_the_point_likelihood():
    rng = np.random.default_rng(3)
    d = rng.normal(0.0, 0.2, size=(50, 2))
    sigma = 0.07
    point = multivariate_normal(np.zeros(2), sigma**2 * np.eye(2)).logpdf(d)
    np.testing.assert_allclose(log_box_gaussian(d, 0.0, sigma), point, rtol=1e-12)
    halves = (1e-3, 1e-4, 1e-5, 1e-6)
    errors = np.array([np.abs(log_box_gaussian(d, half, sigma) - point).max()
                       for half in halves])
    # second order in the square's side (the samples reach 9.5 sigma, where it bites most)
    np.testing.assert_allclose(errors[1:] / errors[:-1], 1e-2, rtol=0.05)
    assert errors[-1] < 1e-8, errors


def test_far_sightings_stay_finite_and_decrease_with_distance():
    dist = np.array([0.0, 0.4, 0.6, 1.0, 3.0, 10.0, 100.0, 1e4, 1e6])
    for direction in (np.array([1.0, 0.0]), np.array([-0.6, 0.8])):
        ll = log_box_gaussian(dist[:, None] * direction, 0.5, 0.005)
        assert np.all(np.isfinite(ll)), ll
        assert np.all(np.diff(ll) < 0), ll
    # so a far sighting still loses against the false-alarm score, a near one wins
    assert log_box_gaussian(np.array([3.0, 0.0]), 0.5, 0.05) < FALSE_ALARM
    assert log_box_gaussian(np.array([0.45, 0.0]), 0.5, 0.05) > FALSE_ALARM


def test_the_square_follows_the_grid_yaw(patrol):
    """A sighting 0.4 m east and 0.4 m north of the path's point is inside the square of
    an unturned grid (a corner) and outside that of a grid turned by 45 degrees (0.57 m
    along its x axis); 0.3 m along that axis is inside it."""
    _, _, m = patrol
    frac = np.ones(len(m.kind))
    mi = int(np.flatnonzero(m.kind == 0)[0])
    c = 0.5 * (m.start[mi] + m.end[mi])
    xy = (c + np.array([0.4, 0.4]))[None]
    kw = dict(noise_std=0.01, detect_prob=0.9, frames_per_epoch=10.0, cell_size=1.0)
    plain = range_motion_emissions(m, frac, np.array([1]), xy, np.array([0.5]), **kw)[0, mi]
    turned = range_motion_emissions(m, frac, np.array([1]), xy, np.array([0.5]),
                                    grid_yaw=math.pi / 4, **kw)[0, mi]
    assert plain == pytest.approx(0.0, abs=1e-9)  # inside the unturned square: 1 / cell^2
    assert turned < -20.0  # 0.57 m along the turned square's x axis, 6.6 sigma past its edge
    # 0.3 m along the turned square's own x axis: inside it
    along = (c + 0.3 * np.array([1.0, 1.0]) / math.sqrt(2))[None]
    turned_in = range_motion_emissions(m, frac, np.array([1]), along, np.array([0.5]),
                                       grid_yaw=math.pi / 4, **kw)[0, mi]
    assert turned_in == pytest.approx(0.0, abs=1e-9)


def test_sightings_of_one_position_average_only_their_noise():
    """n sightings ``z_j = p + noise`` of one position ``p`` uniform in the square: their
    likelihood ``int prod_j N(z_j; p, sigma^2 I) U(p) dp`` is, up to a factor that does not
    depend on the square's place, the closed form of their mean with ``sigma^2 / n``, not
    with the square shrunk too."""
    rng = np.random.default_rng(5)
    half, sigma, n = 0.5, 0.1, 4
    z = np.array([0.42, -0.1]) + rng.normal(0.0, sigma, size=(n, 2))
    centres = np.array([[0.0, 0.0], [0.3, 0.1], [-0.2, 0.4]])
    exact = []
    for c in centres:
        per_axis = []
        for i in range(2):  # the likelihood factorises per axis, each by quadrature
            def f(u, i=i, c=c):
                return math.exp(-((z[:, i] - c[i] - u) ** 2).sum() / (2 * sigma**2))
            val, _ = integrate.quad(f, -half, half, epsabs=0, epsrel=1e-12, limit=200)
            per_axis.append(math.log(val))
        exact.append(sum(per_axis))
    closed = log_box_gaussian(z.mean(0) - centres, half, sigma / math.sqrt(n))
    np.testing.assert_allclose(np.diff(exact), np.diff(closed), rtol=1e-8)
    shrunk = log_box_gaussian(z.mean(0) - centres, half / math.sqrt(n), sigma / math.sqrt(n))
    assert np.abs(np.diff(exact) - np.diff(shrunk)).max() > 0.1


def drive(dom, cfg, epochs, noise, rng, frames=10, detect=0.9):
    """The expert's run with a robot that drives continuously: in each epoch it is anywhere
    in its cell (an offset uniform over the cell's square, the same for the whole epoch) and
    moves along the line between the cells' centres shifted by it; seen at ``frames``
    evenly spaced times, by the simulator's rule (the cell it is in is in view), with
    Gaussian noise ``noise``. Returns the states ``(epochs + 1,)``, the true motion of each
    epoch ``(epochs,)`` and the sightings' count, mean position and mean time."""
    states, _ = expert_run(dom, expert_policy(dom, cfg), epochs, None, rng)
    m = support_motions(dom)
    s, _, s2 = dom.mdp.support()
    motion_of = {(int(a), int(b)): int(k) for a, b, k in zip(s, s2, m.index)}
    g, cell = dom.geometry, dom.cell_size
    n = np.zeros(epochs, dtype=np.int64)
    xy = np.full((epochs, 2), np.nan)
    tau = np.full(epochs, np.nan)
    true = np.empty(epochs, dtype=np.int64)
    for e in range(epochs):
        a, b = int(states[e]), int(states[e + 1])
        true[e] = motion_of[(a, b)]
        offset = (rng.random(2) - 0.5) * cell
        t = (np.arange(frames) + rng.random()) / frames
        seen = g.in_view[np.where(t < 0.5, a, b)] & (rng.random(frames) < detect)
        if not seen.any():
            continue
        t = t[seen]
        p = g.positions[a] + t[:, None] * (g.positions[b] - g.positions[a]) + offset
        z = p + rng.normal(0.0, noise, size=p.shape)
        n[e], xy[e], tau[e] = len(t), z.mean(axis=0), t.mean()
    return states, true, n, xy, tau


def _cell_win_rate(dom, cfg, m, states, n, xy, tau, noise, window=40):
    """Share of the sighted epochs whose most probable cell (the range finder's emissions
    alone with ``cfg``'s ``range.extent``, smoothed with the expert's policy) is the
    expert's true cell."""
    e = range_emissions(m, in_view_fraction(m, dom), n, xy, tau, noise_std=noise,
                        detect_prob=0.9, frames_per_epoch=10.0, **range_extent(dom, cfg))
    w = len(n) // window
    post = smooth(dom.mdp, expert_policy(dom, cfg), e[:w * window].reshape(w, window, -1),
                  transition_counts=False)
    p_state = post.marginals.sum(axis=-1).reshape(w * window, -1)
    cell_id = dom.cells[:, 0] * dom.grid_shape[1] + dom.cells[:, 1]
    cells, of_state = np.unique(cell_id, return_inverse=True)
    p_cell = np.zeros((w * window, len(cells)))
    np.add.at(p_cell.T, of_state, p_state.T)
    sighted = n[:w * window] > 0
    best = cells[p_cell.argmax(axis=1)]
    return float(np.mean(best[sighted] == cell_id[states[:w * window]][sighted]))


def _with_extent(cfg, extent):
    import dataclasses

    return dataclasses.replace(cfg, range=dataclasses.replace(cfg.range, extent=extent))


def test_a_continuously_driving_robot_is_found_in_its_cell(patrol):
    """noise 0.05 m, the default: with the cell's square the true cell is the most probable
    in >= 90% of sighted epochs (measured 98.7%); the point likelihood pushes the sighted
    robot out of view (every in-view motion scores below the false alarm; measured 0.3%)."""
    cfg, dom, m = patrol
    states, true, n, xy, tau = drive(dom, cfg, 2000, 0.05, np.random.default_rng(0))
    assert (n > 0).sum() > 300
    cell = _cell_win_rate(dom, _with_extent(cfg, "cell"), m, states, n, xy, tau, 0.05)
    point = _cell_win_rate(dom, _with_extent(cfg, "point"), m, states, n, xy, tau, 0.05)
    assert cell >= 0.90, cell
    assert point < 0.2, point


def test_the_true_motion_explains_its_sightings(patrol):
    """Emissions alone, all motions as candidates: the true motion scores above the false
    alarm and within a factor 10 of the best motion in >= 90% of sighted epochs with the
    square (its density is flat over the square, so motions whose squares overlap tie); the
    point likelihood gives that in few."""
    cfg, dom, m = patrol
    _, true, n, xy, tau = drive(dom, cfg, 2000, 0.05, np.random.default_rng(1))
    seen = n > 0
    rates = {}
    for extent in ("cell", "point"):
        e = range_motion_emissions(m, in_view_fraction(m, dom), n, xy, tau, noise_std=0.05,
                                   detect_prob=0.9, frames_per_epoch=10.0,
                                   **range_extent(dom, _with_extent(cfg, extent)))[seen]
        mine = e[np.arange(len(e)), true[seen]]
        ok = (mine > FALSE_ALARM) & (mine >= e.max(axis=1) - math.log(10))
        rates[extent] = ok.mean()
    assert rates["cell"] >= 0.90, rates
    assert rates["point"] < 0.3, rates
