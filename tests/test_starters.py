"""`rirl init` and the bundled examples work outside the repository (issue 13 items 6, 7)."""

import json
import os
import subprocess
import sys

import pytest
from paths import CONFIGS, DATA, RIRL, ROOT

from robust_irl_cli.domains import build_domain
from robust_irl_cli.stages.examples import EXAMPLES, example_config, example_log
from robust_irl_cli.stages.inputs import load_with_map


def _same_domain(a, b):
    import numpy as np

    assert a.mdp.state_names == b.mdp.state_names
    assert (a.mdp.transitions != b.mdp.transitions).nnz == 0
    np.testing.assert_array_equal(a.mdp.features, b.mdp.features)
    np.testing.assert_allclose(a.geometry.positions, b.geometry.positions, atol=1e-12)
    np.testing.assert_allclose(a.geometry.listener, b.geometry.listener, atol=1e-12)
    np.testing.assert_array_equal(a.geometry.in_view, b.geometry.in_view)


@pytest.mark.parametrize("domain,twin", [("patrol", "patrol"), ("corridor", "corridor")])
def test_init_writes_a_starter_whose_domain_is_the_bundled_one(tmp_path, domain, twin):
    out = tmp_path / "mine"
    proc = subprocess.run([*RIRL, "init", str(out), "--domain", domain], capture_output=True,
                          text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    written = proc.stdout.split()
    assert written[0] == str(out / "config.yaml")
    if domain == "patrol":  # a map_server map beside it, read as the ASCII hallway
        assert [p.rsplit("/", 1)[1] for p in written] == ["config.yaml", "map.yaml", "map.pgm"]
    assert "rirl run" in proc.stderr
    mine = build_domain(load_with_map(out / "config.yaml").domain)
    _same_domain(mine, build_domain(load_with_map(CONFIGS / f"{twin}.yaml").domain))


def test_init_keeps_what_exists_unless_forced(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "map.pgm").write_text("mine")
    proc = subprocess.run([*RIRL, "init", str(out)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f"rirl: error: {out / 'map.pgm'}: already exists; rirl init "
                                   "writes nothing over a file (pass --force to replace it)")
    assert sorted(p.name for p in out.iterdir()) == ["map.pgm"]
    proc = subprocess.run([*RIRL, "init", str(out), "--force"], capture_output=True, text=True)
    assert proc.returncode == 0 and (out / "map.pgm").read_bytes()[:2] == b"P5"
    bad = subprocess.run([*RIRL, "init", str(out), "--domain", "moon"], capture_output=True,
                         text=True)
    assert bad.returncode == 2 and "unknown domain 'moon'" in bad.stderr


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_the_bundled_configs_are_package_data(name):
    assert example_config(name).read_bytes() == (CONFIGS / f"{name}.yaml").read_bytes()


def test_an_example_log_is_the_repository_s_bundled_log(tmp_path):
    log = example_log("patrol_noisy", cache_dir=tmp_path)
    assert log.parent == tmp_path / "examples"
    assert log.read_bytes() == (DATA / "patrol_noisy.mcap").read_bytes()
    assert example_log("patrol_noisy", cache_dir=tmp_path) == log  # written once


def _readme_block(after: str) -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index("```python\n", text.index(after)) + len("```python\n")
    return text[start:text.index("```", start)]


def test_the_readme_api_snippets_run_from_any_directory(tmp_path):
    code = _readme_block("## Python API") + "\n" + _readme_block("To learn from a log")
    env = {**os.environ, "RIRL_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=tmp_path, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "ile" in proc.stdout


def test_learning_inputs_calibrates_as_rirl_learn_does(tmp_path):
    import yaml

    from robust_irl_cli import learning_inputs
    from robust_irl_cli.settings import config_from_mapping

    mapping = yaml.safe_load(example_config("patrol").read_text())
    mapping["sound"]["calibrate"] = True
    cfg = config_from_mapping(mapping)
    inputs = learning_inputs(DATA / "patrol.mcap", cfg, cache_dir=tmp_path)
    gains = inputs.info["sound_gains"]
    assert inputs.info["sound_calibration"]["calibrated"]
    assert gains["k_move"] == pytest.approx(1.0, rel=0.05)  # the simulator's gains
    assert json.dumps(gains)


@pytest.mark.slow
def test_the_wheel_carries_the_configs_and_the_starters(tmp_path):
    """What `pip install robust-irl` installs: the configs' contents (not links) and the
    starters, so that example_config, example_log and rirl init work outside a checkout."""
    import shutil
    import zipfile

    src = tmp_path / "src"  # a copy: building leaves build/ and *.egg-info beside the sources
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in ("robust_irl_cli", "configs"):
        shutil.copytree(ROOT / name, src / name, symlinks=True,
                        ignore=shutil.ignore_patterns("__pycache__"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-q", "-w",
                    str(tmp_path)], check=True, capture_output=True, cwd=tmp_path)
    (wheel,) = tmp_path.glob("robust_irl-*.whl")
    with zipfile.ZipFile(wheel) as z:
        for name in EXAMPLES:
            assert z.read(f"robust_irl_cli/configs/{name}.yaml") == \
                (CONFIGS / f"{name}.yaml").read_bytes()
        starters = {n.rsplit("/", 1)[1] for n in z.namelist() if "/starters/" in n}
    assert starters == {"patrol.yaml", "corridor.yaml", "hallway.yaml", "hallway.pgm"}
