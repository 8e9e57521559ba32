import numpy as np
import pytest
from paths import CORRIDOR_YAML, PATROL_YAML

from robust_irl_cli.core.metrics import evd, ile, normalized_ile, policy_agreement, score
from robust_irl_cli.core.planning import policy_evaluation, value_iteration
from robust_irl_cli.domains import build_domain
from robust_irl_cli.settings import load_config


@pytest.fixture(scope="module", params=[CORRIDOR_YAML, PATROL_YAML])
def domain(request):
    return build_domain(load_config(request.param).domain)


@pytest.mark.parametrize("scale", [1e-3, 0.5, 1.0, 7.0, 1e3])
def test_ile_is_zero_for_positive_rescalings_of_the_true_reward(domain, scale):
    s = score(domain.mdp, domain.theta_true, scale * domain.theta_true, domain.discount)
    assert s.ile == 0.0 and s.normalized_ile == 0.0 and s.evd == 0.0
    assert s.policy_agreement == 1.0


def test_ile_is_positive_for_a_reward_that_changes_the_optimal_policy(domain):
    mdp, gamma = domain.mdp, domain.discount
    wrong = -domain.theta_true  # prefers turning and standing still
    assert ile(mdp, domain.theta_true, wrong, gamma) > 1.0
    assert 0.0 < normalized_ile(mdp, domain.theta_true, wrong, gamma) <= 2.0
    assert evd(mdp, domain.theta_true, wrong, gamma) > 0.0
    assert policy_agreement(mdp, domain.theta_true, wrong, gamma) < 0.5


def test_ile_matches_its_definition(domain):
    mdp, gamma = domain.mdp, domain.discount
    learned = np.array([0.2, 0.5])
    v_star = value_iteration(mdp, domain.theta_true, gamma).v
    pi_l = value_iteration(mdp, learned, gamma).policy
    v_l = policy_evaluation(mdp, pi_l, domain.theta_true, gamma)
    expected = np.abs(v_star - v_l).sum()
    assert ile(mdp, domain.theta_true, learned, gamma) == pytest.approx(expected, rel=1e-9)
    assert ile(mdp, domain.theta_true, learned, gamma, p=2) == pytest.approx(
        np.linalg.norm(v_star - v_l), rel=1e-9
    )
    assert evd(mdp, domain.theta_true, learned, gamma) == pytest.approx(
        mdp.initial @ (v_star - v_l), rel=1e-9, abs=1e-12
    )
    # suboptimal policies never beat V*
    assert np.all(v_star - v_l >= -1e-9)
