"""The attack's math: route, sight, exact risk (brute force, Monte Carlo, hand cases),
the forward filter (brute force), the departure rule and the Wilson interval."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.sparse as sp
from brute_force import random_mdp, random_policy
from paths import PATROL_YAML

from robust_irl_cli.core.planning import policy_matrix
from robust_irl_cli.core.rollout import sample_next_states
from robust_irl_cli.domains import build_domain
from robust_irl_cli.domains import penetration as attack
from robust_irl_cli.inference.smoothing import support_log_emissions
from robust_irl_cli.settings import load_config

CONFIG = PATROL_YAML


@pytest.fixture(scope="module")
def patrol():
    return build_domain(load_config(CONFIG).domain)


@pytest.fixture(scope="module")
def still_patrol():
    """The patrol map without slip: actions happen as intended."""
    return build_domain(load_config(CONFIG, ["domain.slip=0"]).domain)


def _state(domain, row, col, heading):
    j = int(np.flatnonzero((domain.cells[::4] == (row, col)).all(axis=1))[0])
    return 4 * j + "NESW".index(heading)


def test_route_is_the_shortest_hallway_path_and_every_cell_is_passed(patrol):
    route = attack.plan_route(patrol, speed=0.5, epoch_seconds=2.0)
    assert tuple(route.cells[-1]) == patrol.grid.goal
    assert route.cells.tolist()[:2] == [[5, 13], [4, 13]]  # out of the doorway, then north
    steps = np.abs(np.diff(route.cells, axis=0)).sum(axis=1)
    assert np.all(steps == 1)  # 4-connected
    assert len(route.cells) == 11 and route.epochs == 11
    passed = np.concatenate(route.occupied)
    assert set(passed.tolist()) == set(range(11))
    fast = attack.plan_route(patrol, speed=1.0, epoch_seconds=2.0)  # two cells per epoch
    assert fast.epochs == 6
    assert set(np.concatenate(fast.occupied).tolist()) == set(range(11))
    slow = attack.plan_route(patrol, speed=0.125, epoch_seconds=2.0)  # a quarter cell per epoch
    assert slow.epochs == 44
    assert len(slow.occupied[0]) == 0 and slow.occupied[1].tolist() == []  # still in the doorway
    assert slow.occupied[2].tolist() == [0]


def test_sight_is_along_the_heading_and_stops_at_walls(patrol):
    sees = attack.sight_lines(patrol, 3.0).toarray()
    n_cols = patrol.grid.shape[1]
    s = _state(patrol, 1, 10, "W")
    cells = {(c // n_cols, c % n_cols) for c in np.flatnonzero(sees[s])}
    assert cells == {(1, 10), (1, 9), (1, 8), (1, 7)}
    s = _state(patrol, 1, 10, "S")  # facing the inner wall: only its own cell
    assert {(c // n_cols, c % n_cols) for c in np.flatnonzero(sees[s])} == {(1, 10)}
    s = _state(patrol, 5, 12, "E")  # the doorway H is clear: it sees into it
    assert (5, 14) in {(c // n_cols, c % n_cols) for c in np.flatnonzero(sees[s])}


def _brute_unseen(chain: np.ndarray, belief: np.ndarray, exposed: np.ndarray) -> float:
    k_count, s_count = exposed.shape
    total = 0.0
    for path in itertools.product(range(s_count), repeat=k_count + 1):
        p = belief[path[0]]
        for k in range(k_count):
            p *= chain[path[k], path[k + 1]]
            if exposed[k, path[k]] or exposed[k, path[k + 1]]:
                p = 0.0
        total += p
    return total


def test_unseen_probability_equals_enumeration_over_every_patrol_path():
    rng = np.random.default_rng(3)
    for _ in range(5):
        s_count, k_count = 4, 4
        chain = rng.random((s_count, s_count)) * (rng.random((s_count, s_count)) > 0.3) + 1e-3
        chain /= chain.sum(axis=1, keepdims=True)
        belief = rng.dirichlet(np.ones(s_count))
        exposed = rng.random((k_count, s_count)) < 0.3
        got = attack.unseen_probability(sp.csr_array(chain), belief, exposed)
        assert got == pytest.approx(_brute_unseen(chain, belief, exposed), abs=1e-12)
        many = attack.unseen_probability(sp.csr_array(chain), np.stack([belief, belief[::-1]]),
                                         exposed)
        assert many.shape == (2,) and many[0] == pytest.approx(got, abs=1e-15)


def test_unseen_probability_agrees_with_monte_carlo_on_the_patrol(patrol):
    rng = np.random.default_rng(7)
    mdp = patrol.mdp
    policy = random_policy(rng, mdp.num_states, mdp.num_actions)
    belief = rng.dirichlet(np.full(mdp.num_states, 0.3))
    route = attack.plan_route(patrol, 0.5, 2.0)
    exposed = attack.exposure(patrol, route, 3.0)
    exact = attack.unseen_probability(policy_matrix(mdp, policy), belief, exposed)
    n = 40_000
    s = rng.choice(mdp.num_states, size=n, p=belief)
    states = [s]
    for _ in range(route.epochs):
        u = rng.random(n)[:, None]
        a = (np.cumsum(policy[s], axis=1) < u).sum(axis=1).clip(max=mdp.num_actions - 1)
        s = sample_next_states(mdp, s, a, rng)
        states.append(s)
    states = np.stack(states, axis=1)  # (n, K+1)
    ks = np.arange(route.epochs)
    seen = (exposed[ks, states[:, :-1]] | exposed[ks, states[:, 1:]]).any(axis=1)
    mc = 1.0 - seen.mean()
    se = np.sqrt(mc * (1 - mc) / n)
    assert 0.05 < exact < 0.95  # a case where the answer is not trivially 0 or 1
    assert abs(exact - mc) < 3 * se
    assert all(attack.first_seen(states[i], exposed) >= 0 for i in np.flatnonzero(seen[:200]))
    assert all(attack.first_seen(states[i], exposed) == -1 for i in np.flatnonzero(~seen[:200]))


def test_hand_cases_a_patroller_that_never_comes_near_and_one_that_watches_the_goal(still_patrol):
    mdp = still_patrol.mdp
    route = attack.plan_route(still_patrol, 0.5, 2.0)
    exposed = attack.exposure(still_patrol, route, 3.0)
    forward = np.zeros((mdp.num_states, mdp.num_actions))
    forward[:, 0] = 1.0  # always forward: walks west along the bottom and stays at its wall
    away = np.zeros(mdp.num_states)
    away[_state(still_patrol, 5, 10, "W")] = 1.0
    assert attack.unseen_probability(policy_matrix(mdp, forward), away, exposed) == 1.0
    stop = np.zeros((mdp.num_states, mdp.num_actions))
    stop[:, 3] = 1.0
    watching = np.zeros(mdp.num_states)
    watching[_state(still_patrol, 1, 9, "E")] = 1.0  # sees the goal's row from the west
    assert attack.unseen_probability(policy_matrix(mdp, stop), watching, exposed) == 0.0


def test_forward_filter_equals_enumeration():
    rng = np.random.default_rng(11)
    for _ in range(3):
        mdp = random_mdp(rng, 3, 2)
        policy = random_policy(rng, 3, 2)
        length = 3
        dense = rng.normal(0, 1.5, size=(length, 3, 2, 3))
        log_e = support_log_emissions(mdp, dense)[0][0]
        got = attack.forward_filter(mdp, policy, log_e, mdp.initial)
        t = mdp.dense_transitions()
        want = np.zeros((length + 1, 3))
        want[0] = mdp.initial
        for i in range(1, length + 1):
            for states in itertools.product(range(3), repeat=i + 1):
                for actions in itertools.product(range(2), repeat=i):
                    p = mdp.initial[states[0]]
                    for k in range(i):
                        s, a, s2 = states[k], actions[k], states[k + 1]
                        p *= policy[s, a] * t[s, a, s2] * np.exp(dense[k, s, a, s2])
                    want[i, states[-1]] += p
            want[i] /= want[i].sum()
        np.testing.assert_allclose(got, want, atol=1e-12)


def test_forward_filter_survives_sharp_and_impossible_observations(patrol):
    mdp = patrol.mdp
    pi = np.full((mdp.num_states, mdp.num_actions), 1.0 / mdp.num_actions)
    log_e = np.zeros((500, mdp.nnz))
    log_e[::7] = -1e4 * np.random.default_rng(0).random((len(log_e[::7]), mdp.nnz))
    log_e[3] = -np.inf  # an observation no motion explains: kept uninformative
    b = attack.forward_filter(mdp, pi, log_e)
    assert np.all(np.isfinite(b))
    np.testing.assert_allclose(b.sum(axis=1), 1.0, atol=1e-12)


def test_departure_rule():
    p = np.array([0.2, 0.96, 0.99, 0.1])
    assert attack.choose_departure(p, 100, 0.95, "go") == (101, 0.96, True)
    assert attack.choose_departure(p, 100, 0.999, "go") == (103, 0.1, False)
    plan = attack.choose_departure(p, 100, 0.999, "stay")
    assert plan.departure == -1 and not plan.threshold_met


def test_wilson_interval_matches_the_textbook():
    lo, hi = attack.wilson_interval(7, 10)  # Newcombe (1998): 0.3968, 0.8922
    assert lo == pytest.approx(0.3968, abs=1e-4) and hi == pytest.approx(0.8922, abs=1e-4)
    assert attack.wilson_interval(0, 20)[0] == 0.0 and attack.wilson_interval(20, 20)[1] == 1.0
    for k in range(0, 21):  # the interval holds its estimate
        lo, hi = attack.wilson_interval(k, 20)
        assert lo <= k / 20 <= hi
