import numpy as np
import pytest
from paths import CORRIDOR_YAML, PATROL_YAML

from robust_irl_cli.core.planning import value_iteration
from robust_irl_cli.domains import build_domain, greedy_route
from robust_irl_cli.domains.grid import parse_map
from robust_irl_cli.errors import ConfigError
from robust_irl_cli.settings import config_from_mapping, load_config


def _route(config):
    dom = build_domain(load_config(config).domain)
    sol = value_iteration(dom.mdp, dom.theta_true, dom.discount)
    return dom, greedy_route(dom, sol.policy)


def test_corridor_drone_patrols_end_to_end():
    dom, (prefix, cycle) = _route(CORRIDOR_YAML)
    names = dom.mdp.state_names
    n = 20
    assert dom.mdp.num_states == 2 * n and dom.mdp.num_actions == 3
    # the cycle visits every cell in both headings ...
    assert sorted(names[s] for s, _ in cycle) == sorted(names)
    # ... moving forward everywhere except a U-turn at each end
    turns = {names[s] for s, a in cycle if dom.mdp.action_names[a] != "forward"}
    assert turns == {f"c{n - 1}+", "c0-"}
    assert all(dom.mdp.action_names[a] == "turn_around" for s, a in cycle if names[s] in turns)


def test_patrol_walks_the_whole_ring_passing_the_goal():
    dom, (prefix, cycle) = _route(PATROL_YAML)
    cells = {tuple(dom.cells[s]) for s, _ in cycle}
    hallway = {tuple(c) for c in np.argwhere(dom.grid.walkable)}
    assert cells == hallway and dom.grid.goal in cells
    turns = [dom.mdp.action_names[a] for _, a in cycle if dom.mdp.action_names[a] != "forward"]
    assert len(turns) == 4 and len(set(turns)) == 1  # one turn per corner, always the same way
    assert len(cycle) == len(hallway) + 4


def test_patrol_geometry_and_field_of_view():
    dom = build_domain(load_config(PATROL_YAML).domain)
    g = dom.geometry
    assert g.positions.shape == (dom.mdp.num_states, 2)
    np.testing.assert_allclose(g.listener, [14.5, 1.5])
    seen = {tuple(c) for c in dom.cells[g.in_view]}
    assert (5, 13) in seen and (5, 9) in seen and (1, 7) not in seen
    dist = np.linalg.norm(g.positions[g.in_view] - g.listener, axis=1)
    assert dist.max() <= 5.0
    # features: forward into a wall does not count as moving forward
    s = dom.mdp.state_names.index("r5c13E")
    assert dom.mdp.features[s, 0, 0] == 0.0 and dom.most_likely_successor(s, 0) == s


def test_slip_rule_puts_point_nine_on_the_intended_action():
    dom = build_domain(load_config(CORRIDOR_YAML).domain)
    t = dom.mdp.dense_transitions()
    s = dom.mdp.state_names.index("c5+")
    assert t[s, 0, dom.mdp.state_names.index("c6+")] == pytest.approx(0.9)
    assert t[s, 0, dom.mdp.state_names.index("c5-")] == pytest.approx(0.05)
    assert t[s, 0, s] == pytest.approx(0.05)


@pytest.mark.parametrize(
    "mapping, key",
    [
        ({"domain": {"kind": "corridor", "bogus": 1}}, "domain.bogus: unknown key"),
        ({"domain": {"kind": "corridor", "slip": "high"}}, "domain.slip: must be a number"),
        ({"domain": {"kind": "corridor", "slip": 1.5}}, "domain.slip: must be <= 1"),
        ({"domain": {"kind": "maze"}}, "domain.kind: must be one of"),
        ({"domain": {"kind": "corridor", "corridor": {"length": 1}}}, "domain.corridor.length"),
        ({"domain": {"kind": "corridor", "patrol": {}}}, "domain.patrol: given"),
        ({"domain": {"kind": "patrol", "patrol": {"map": "###\n#.#\n###"}}}, "hiding spot"),
        ({"domain": {"kind": "patrol", "patrol": {"map": "#H#\n#.x\n#G#"}}},
         "unknown map character"),
        ({"domain": {}}, "domain.kind: required"),
        ({"domains": {}}, "domains: unknown key"),
    ],
)
def test_config_errors_name_the_key(mapping, key):
    """Bad keys are refused when the config is read; a bad map when the domain is built
    (settings do not import the map parser), both naming the key."""
    with pytest.raises(ConfigError, match=key.replace(".", r"\.").replace("(", r"\(")):
        build_domain(config_from_mapping(mapping).domain)


@pytest.mark.parametrize("key, shown", [("sl\nip", r"'sl\nip'"), ("sl\tip", r"'sl\tip'")])
@pytest.mark.parametrize("where, mapping, message", [
    ("top level", lambda k: {k: 1}, "{}: unknown key (known keys: attack, domain,"),
    ("section", lambda k: {"domain": {"kind": "corridor", k: 1}}, "domain.{}: unknown key"),
    ("mapping", lambda k: {"domain": {"kind": "corridor", "reward": {k: "x"}}},
     "domain.reward.{}: must be a number, got 'x'"),
])
def test_a_control_character_in_a_key_gives_a_one_line_error_naming_it_escaped(
        key, shown, where, mapping, message):
    with pytest.raises(ConfigError) as err:
        config_from_mapping(mapping(key))
    msg = str(err.value)
    assert msg.isprintable(), msg  # no newline, no tab: one line
    assert msg.startswith(message.format(shown)), msg


def test_bad_map_names_its_key():
    cfg = config_from_mapping({"domain": {"kind": "patrol", "patrol": {"map": "###\n#.#\n###"}}})
    with pytest.raises(ConfigError, match=r"^domain\.patrol\.map: .*hiding spot"):
        build_domain(cfg.domain)


def test_unknown_reward_feature_is_an_error():
    cfg = config_from_mapping({"domain": {"kind": "corridor", "reward": {"speed": 1.0}}})
    with pytest.raises(ConfigError, match="domain.reward.speed: unknown feature"):
        build_domain(cfg.domain)


def test_overrides_apply_and_validate():
    cfg = load_config(CORRIDOR_YAML, ["domain.corridor.length=5", "domain.slip=0"])
    dom = build_domain(cfg.domain)
    assert dom.mdp.num_states == 10
    assert set(np.unique(dom.mdp.transitions.data)) == {1.0}
    with pytest.raises(ConfigError, match="expected key=value"):
        load_config(CORRIDOR_YAML, ["domain.slip"])


def test_yaml_is_loaded_safely(tmp_path):
    bad = tmp_path / "evil.yaml"
    bad.write_text("domain: !!python/object/apply:os.system ['echo hacked']\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_config(bad)


def test_map_with_a_disconnected_hallway_is_rejected():
    with pytest.raises(ConfigError, match="connected"):
        parse_map("#####\n#.#G#\n#H###\n#####")


@pytest.mark.parametrize("override", ["a\nb", "domain.sl\nip=0.1", "domain.slip.x\ty=1"])
def test_set_overrides_with_control_characters_fail_on_one_line(override):
    with pytest.raises(ConfigError) as err:
        load_config(CORRIDOR_YAML, [override])
    assert "\n" not in str(err.value) and "\t" not in str(err.value)


def test_an_unknown_reward_key_with_a_newline_fails_on_one_line():
    cfg = config_from_mapping({"domain": {"kind": "corridor", "reward": {"spe\ned": 1.0}}})
    with pytest.raises(ConfigError, match="unknown feature") as err:
        build_domain(cfg.domain)
    assert "\n" not in str(err.value)
