import json

from paths import CORRIDOR_YAML, PATROL_YAML
from typer.testing import CliRunner

from robust_irl_cli.cli import app

runner = CliRunner()


def test_domain_prints_sizes_and_the_optimal_route():
    res = runner.invoke(app, ["domain", CORRIDOR_YAML])
    assert res.exit_code == 0, res.output
    assert "states               40" in res.stdout
    assert "nonzeros of T        354" in res.stdout
    assert "c19+:turn_around" in res.stdout


def test_domain_json_is_machine_readable():
    res = runner.invoke(app, ["domain", PATROL_YAML, "--json"])
    info = json.loads(res.stdout)
    assert info["states"] == 128 and info["actions"][0] == "forward"
    assert info["true_reward"] == {"moved_forward": 1.0, "turned": -0.5}


def test_domain_plot_writes_png_and_byte_stable_svg(tmp_path):
    png = tmp_path / "map.png"
    res = runner.invoke(app, ["domain", PATROL_YAML, "--plot", str(png)])
    assert res.exit_code == 0, res.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svgs = []
    for name in ("a.svg", "b.svg"):
        runner.invoke(app, ["domain", CORRIDOR_YAML, "--plot", str(tmp_path / name)])
        svgs.append((tmp_path / name).read_bytes())
    assert svgs[0] == svgs[1] and b"<svg" in svgs[0]


def _one_line_error(args):
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in res.output
    return lines[0]


def test_bad_config_gets_one_line_and_exit_2(tmp_path):
    assert "not found" in _one_line_error(["domain", str(tmp_path / "missing.yaml")])
    assert "domain.slip" in _one_line_error(["domain", CORRIDOR_YAML, "--set", "domain.slip=x"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("domain:\n  kind: corridor\n  colour: red\n")
    assert "domain.colour: unknown key" in _one_line_error(["domain", str(bad)])
    bad.write_text("domain: [unclosed\n")
    assert "invalid YAML" in _one_line_error(["domain", str(bad)])
    assert "unsupported plot format" in _one_line_error(
        ["domain", CORRIDOR_YAML, "--plot", str(tmp_path / "x.gif")]
    )


def test_a_newline_or_tab_in_a_config_key_gives_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text('domain:\n  kind: corridor\n  "col\\nour": red\n  reward: {"a\\tb": x}\n')
    assert "domain.'col\\nour': unknown key" in _one_line_error(["domain", str(bad)])
    bad.write_text('domain:\n  kind: corridor\n  reward: {"a\\tb": x}\n')
    assert "domain.reward.'a\\tb': must be a number" in _one_line_error(["domain", str(bad)])


def test_version_and_help_list_several_commands():
    assert runner.invoke(app, ["--version"]).stdout.startswith("rirl ")
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0 and "domain" in res.stdout
