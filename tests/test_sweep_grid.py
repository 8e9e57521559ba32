"""Grid files of ``rirl sweep``: their expansion to points (pure), the bundled grids against
the shell sweeps they replaced, and every grid-file error as one line with exit code 2."""

from __future__ import annotations

import textwrap

import pytest
from paths import CONFIGS, PIPELINES
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.sweep.grid import GridError, Point, parse_part, point_name, value_label
from robust_irl_cli.sweep.gridfile import read_grid
from robust_irl_cli.sweep.plan import make_plan, with_overrides

runner = CliRunner()
BASE = str(CONFIGS.parent / "pipelines")


def part(text: str):
    import yaml

    return parse_part(yaml.safe_load(textwrap.dedent(text)), "g.yaml", BASE)


def points(text: str, fast: bool = False) -> list[Point]:
    from robust_irl_cli.sweep.grid import Grid

    p = part(text)
    return Grid(p.name, (p,)).points(fast)


SIMPLE = """
    configs:
      - ../configs/corridor.yaml
      - {config: ../configs/patrol.yaml, set: {learn.observation: fused}}
    set: {learn.bootstrap: 0, learn.observation: sound}
    axes:
      sound.noise_std: [0.001, 0.5]
      learn.estep: [exact, gibbs]
    seeds: 2
    methods: [robust, mlt]
    fast:
      seeds: [7]
      set: {simulate.epochs: 60}
      axes: {sound.noise_std: [1.0]}
"""


def test_points_are_the_product_of_blocks_axes_and_seeds_in_order():
    ps = points(SIMPLE)
    assert len(ps) == 2 * 2 * 2 * 2
    assert [p.name for p in ps[:4]] == [
        "corridor-sound.noise_std=0.001-learn.estep=exact-seed0",
        "corridor-sound.noise_std=0.001-learn.estep=exact-seed1",
        "corridor-sound.noise_std=0.001-learn.estep=gibbs-seed0",
        "corridor-sound.noise_std=0.001-learn.estep=gibbs-seed1",
    ]
    first = ps[0]
    assert first.config == str(CONFIGS / "corridor.yaml") and first.methods == ("robust", "mlt")
    assert first.overrides == (("learn.bootstrap", 0), ("learn.observation", "sound"),
                               ("sound.noise_std", 0.001), ("learn.estep", "exact"))
    assert dict(first.coords) == {"sound.noise_std": "0.001", "learn.estep": "exact"}
    # the block's set comes after the grid's: the later one wins when applied in order
    patrol = [p for p in ps if p.block == "patrol"][0]
    assert dict(patrol.overrides)["learn.observation"] == "fused"
    assert patrol.overrides.index(("learn.observation", "fused")) > \
        patrol.overrides.index(("learn.observation", "sound"))


def test_the_fast_subset_replaces_axes_by_name_seeds_and_adds_its_set():
    ps = points(SIMPLE, fast=True)
    assert len(ps) == 2 * 1 * 2 * 1
    assert {p.seed for p in ps} == {7}
    assert {dict(p.overrides)["sound.noise_std"] for p in ps} == {1.0}
    assert all(dict(p.overrides)["simulate.epochs"] == 60 for p in ps)
    assert [a for a, _ in ps[0].coords] == ["sound.noise_std", "learn.estep"]  # in place


def test_a_named_axis_sets_several_keys_and_labels_its_values():
    ps = points("""
        configs: [../configs/patrol.yaml]
        axes:
          model:
            - {learn.observation: sound, sound.likelihood: params}
            - {learn.observation: fused, sound.likelihood: samples, label: both}
        seeds: [3]
        methods: [robust]
    """)
    assert [p.name for p in ps] == ["patrol-model=sound-params-seed3", "patrol-model=both-seed3"]
    assert dict(ps[1].overrides) == {"learn.observation": "fused", "sound.likelihood": "samples"}


def test_block_axes_seeds_and_methods_override_the_grids():
    ps = points("""
        configs:
          - {config: ../configs/corridor.yaml, seeds: [5], methods: [oracle],
             axes: {sound.noise_std: [0.2]}}
          - {config: ../configs/patrol.yaml, name: other}
        axes: {sound.noise_std: [0.1, 0.3]}
        seeds: 1
        methods: [mlt]
    """)
    corridor = [p for p in ps if p.block == "corridor"]
    assert [(p.seed, p.methods, dict(p.overrides)["sound.noise_std"]) for p in corridor] == \
        [(5, ("oracle",), 0.2)]
    assert [p.name for p in ps if p.block == "other"] == [
        "other-sound.noise_std=0.1-seed0", "other-sound.noise_std=0.3-seed0"]


def test_point_name_patterns_and_value_labels():
    assert value_label(0.001) == "0.001" and value_label(1.0) == "1.0"
    assert value_label(True) == "true" and value_label([1, "a"]) == '[1,"a"]'
    assert point_name("{block}-noise{sound.noise_std}-seed{seed}", "patrol", (),
                      {"sound.noise_std": 0.5}, 3) == "patrol-noise0.5-seed3"
    assert point_name(None, "b", (("domain.patrol.map", "a/b c"),), {}, 0) == \
        "b-domain.patrol.map=a_b_c-seed0"  # file-safe


def test_the_bundled_grids_have_the_shell_sweeps_points():
    """pipelines/*.yaml replace the shell loops of the previous release: the same number of
    points, named as the shell named them (so benchmarks/verify_stored_results.py's names and
    the stored results still match)."""
    counts = {"noise_sweep": (240, 16), "threshold_sweep": (120, 12),
              "observation_models": (300, 24), "paper": (660, 52)}
    for name, (full, fast) in counts.items():
        grid, texts = read_grid(PIPELINES / f"{name}.yaml")
        assert (len(grid.points()), len(grid.points(fast=True))) == (full, fast), name
        assert str(PIPELINES / f"{name}.yaml") in texts
    grid, _ = read_grid(PIPELINES / "noise_sweep.yaml")
    names = {p.name for p in grid.points()}
    assert "corridor-noise0.2-seed3-exact-sound-samples-eps0.01" in names
    assert "patrol-noise1.0-seed7-gibbs-fused-samples-eps0.01" in names
    paper, _ = read_grid(PIPELINES / "paper.yaml")
    assert [p.folder for p in paper.parts] == ["noise_sweep", "threshold_sweep",
                                               "observation_models"]
    by = {p.name: p for p in grid.points()}
    assert dict(by["patrol-noise0.05-seed2-gibbs-fused-samples-eps0.01"].overrides) == {
        "learn.observation": "fused", "learn.bootstrap": 0, "simulate.epochs": 400,
        "ingest.window": 40, "sound.likelihood": "samples", "learn.gibbs_threshold": 0.01,
        "range.extent": "point",  # the paper's sighting at the cell centre
        "sound.noise_std": 0.05, "learn.estep": "gibbs", "learn.restarts": 0}  # one start


def test_points_sharing_a_simulation_share_one_prep_task(tmp_path):
    grid, _ = read_grid(PIPELINES / "noise_sweep.yaml")
    ps = grid.points(fast=True)
    plan = make_plan(ps, {"": "noise_sweep.yaml"}, tmp_path / "logs", tmp_path / "cache", "t")
    assert len(plan.tasks) == 16 and len(plan.preps) == 8  # exact and gibbs share their log
    logs = {t.log for t in plan.tasks}
    assert len(logs) == 8 and all(log.startswith(str(tmp_path / "logs")) for log in logs)
    again = make_plan(ps, {}, tmp_path / "logs", tmp_path / "cache", "u")
    assert [t.log for t in again.tasks] == [t.log for t in plan.tasks]  # by content, not run


def test_with_overrides_sets_nested_keys_without_touching_the_input():
    data = {"sound": {"noise_std": 0.1}}
    out = with_overrides(data, [("sound.noise_std", 0.5), ("learn.estep", "gibbs")])
    assert out == {"sound": {"noise_std": 0.5}, "learn": {"estep": "gibbs"}}
    assert data == {"sound": {"noise_std": 0.1}}


BAD = [
    ("configs: [../configs/corridor.yaml]\nseeds: 1\nmethods: [robust]\nfoo: 1\n",
     "unknown key 'foo'"),
    ("configs: [{config: ../configs/corridor.yaml, colour: red}]\nseeds: 1\nmethods: [mlt]\n",
     "configs[0]: unknown key 'colour'"),
    ("configs: [../configs/corridor.yaml]\nseeds: 1\nmethods: [mlt]\nfast: {runs: 3}\n",
     "fast: unknown key 'runs'"),
    ("configs: [../configs/corridor.yaml]\nseeds: 1\nmethods: [mlt]\n"
     "axes: {sound.noise_std: 0.1}\n", "axes: sound.noise_std: an axis takes a non-empty list"),
    ("configs: [../configs/corridor.yaml]\nseeds: 1\nmethods: [mlt]\naxes: {sound.nois: [1]}\n",
     "sound.nois: no such config key"),
    ("configs: [../configs/corridor.yaml]\nseeds: 1\nmethods: [mlt]\naxes: {noise: [1, 2]}\n",
     "noise is not a config key, so each value is a mapping"),
    ("configs: [../configs/corridor.yaml]\nseeds: 1\nmethods: [mlt]\naxes: {sound.noise_std: []}\n",
     "non-empty list"),
    ("configs: [../configs/corridor.yaml]\nseeds: 1\nmethods: [mlt]\n"
     "axes: {sound.noise_std: [0.1, 0.1]}\n", "the value '0.1' is given twice"),
    ("configs: [../configs/corridor.yaml]\nmethods: [mlt]\n", "no seeds given"),
    ("configs: [../configs/corridor.yaml]\nseeds: 2\n", "no methods given"),
    ("configs: [../configs/corridor.yaml]\nseeds: 2\nmethods: [random]\n",
     "methods: expected distinct methods"),
    ("configs: [../configs/corridor.yaml]\nseeds: -1\nmethods: [mlt]\n", "seeds: expected"),
    ("configs: [../configs/corridor.yaml]\nseeds: 1\nmethods: [mlt]\nset: {simulate.seed: 3}\n",
     "simulate.seed cannot be set here"),
    ("configs: [../configs/corridor.yaml, ../configs/corridor.yaml]\nseeds: 1\nmethods: [mlt]\n",
     "a second block named 'corridor'"),
    ("configs: [../configs/corridor.yaml]\nseeds: 2\nmethods: [mlt]\npoint_name: '{block}'\n",
     "two points are named 'corridor'"),
    ("configs: [../configs/corridor.yaml]\nseeds: 2\nmethods: [mlt]\n"
     "point_name: '{block}-{sound.noise_std}-{seed}'\n", "{sound.noise_std} is not a key"),
    ("configs: [../configs/missing.yaml]\nseeds: 1\nmethods: [mlt]\n",
     "missing.yaml: config file not found"),
    ("configs: []\n", "configs: expected a list"),
    ("- a\n- b\n", "a grid file is a mapping"),
    ("configs: [../configs/corridor.yaml\n", "invalid YAML at line"),
    ("include: [nowhere.yaml]\n", "include[0]: nowhere.yaml: grid file not found"),
    ("configs: [../configs/corridor.yaml]\nseeds: 1\nmethods: [mlt]\n"
     "set: {sound.noise_std: -1}\n", "point corridor-seed0"),
]


@pytest.mark.parametrize(("text", "message"), BAD)
def test_a_bad_grid_file_is_one_line_and_exit_2(tmp_path, text, message):
    grid = tmp_path / "sub" / "g.yaml"
    grid.parent.mkdir()
    (tmp_path / "configs").symlink_to(CONFIGS)
    grid.write_text(text)
    res = runner.invoke(app, ["sweep", str(grid), "--out", str(tmp_path / "o"), "-q"])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rirl: error: "), res.stderr
    assert message in lines[0], lines[0]
    assert "Traceback" not in res.output
    assert not (tmp_path / "o").exists()  # nothing started


def test_fast_without_a_fast_section_and_a_missing_grid_are_one_line(tmp_path):
    grid = tmp_path / "g.yaml"
    grid.write_text(f"configs: [{CONFIGS / 'corridor.yaml'}]\nseeds: 1\nmethods: [mlt]\n")
    res = runner.invoke(app, ["sweep", str(grid), "--fast", "-q"])
    assert res.exit_code == 2 and "--fast: the grid has no fast: section" in res.stderr
    res = runner.invoke(app, ["sweep", str(tmp_path / "none.yaml"), "-q"])
    assert res.exit_code == 2 and "none.yaml: grid file not found" in res.stderr


def test_grid_errors_raised_in_python_are_grid_errors():
    with pytest.raises(GridError, match="configs: expected a list"):
        part("configs: 3\n")
