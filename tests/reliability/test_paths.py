"""Config and paths: relative paths resolve against the config file; rirl refuses to
overwrite its inputs (the config, a recorded log, a log that is an ingest input)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from paths import CORRIDOR_YAML, PATROL_YAML
from typer.testing import CliRunner

from robust_irl_cli.cli import app

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT / "tests" / "data" / "real-mcap"
runner = CliRunner()
ENV = {"COLUMNS": "200", "TERM": "dumb"}


def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args], env=ENV)


def _one_line(res, *needles):
    assert res.exit_code == 2, (res.exit_code, res.output)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("rirl: error:"), res.stderr
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def test_simulate_refuses_to_overwrite_its_config(tmp_path):
    cfg = tmp_path / "patrol.yaml"
    shutil.copy(ROOT / "configs" / "patrol.yaml", cfg)
    before = cfg.read_bytes()
    _one_line(_invoke("simulate", cfg, "--epochs", "2", "--out", cfg), "is the config file")
    assert cfg.read_bytes() == before


def test_simulate_refuses_to_overwrite_a_recorded_log(tmp_path):
    log = tmp_path / "field.mcap"
    shutil.copy(REAL / "talker.mcap", log)
    before = log.read_bytes()
    _one_line(_invoke("simulate", PATROL_YAML, "--epochs", "2", "--out", log),
              "refusing to overwrite", "mcap go")
    assert log.read_bytes() == before


def test_simulate_refuses_to_overwrite_other_files_but_may_redo_its_own_log(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("field notes\n")
    _one_line(_invoke("simulate", PATROL_YAML, "--epochs", "2", "--out", notes), "refusing")
    assert notes.read_text() == "field notes\n"
    log = tmp_path / "sim.mcap"
    assert _invoke("simulate", PATROL_YAML, "--epochs", "3", "--out", log).exit_code == 0
    first = log.read_bytes()
    assert _invoke("simulate", PATROL_YAML, "--epochs", "3", "--out", log).exit_code == 0
    assert log.read_bytes() == first  # same command, same bytes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "sim.mcap"]  # no temporaries


def test_ingest_out_may_not_overwrite_an_input_log(tmp_path):
    log = tmp_path / "sim.mcap"
    assert _invoke("simulate", CORRIDOR_YAML, "--epochs", "3", "--out", log).exit_code == 0
    named = tmp_path / "epochs.csv"  # a log that happens to carry an artifact's name
    shutil.copy(log, named)
    before = named.read_bytes()
    _one_line(_invoke("ingest", named, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "c",
                      "--out", tmp_path), "would overwrite the input log")
    assert named.read_bytes() == before
    _one_line(_invoke("ingest", log, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "c",
                      "--out", log), "is a file (an input log)")
    assert log.read_bytes() == before


def test_relative_paths_resolve_against_the_config_file(tmp_path, monkeypatch):
    from robust_irl_cli.settings import load_config
    from robust_irl_cli.stages.run import resolve

    d = tmp_path / "exp" / "configs"
    d.mkdir(parents=True)
    text = (ROOT / "configs" / "corridor.yaml").read_text()
    cfg_path = d / "c.yaml"
    cfg_path.write_text(text)
    cfg = load_config(cfg_path, ["run.logs=[../logs/a.mcap]", "run.out=../report"])
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert resolve(cfg_path, cfg.run.logs[0]) == tmp_path / "exp" / "logs" / "a.mcap"
    assert resolve(cfg_path, cfg.run.out) == tmp_path / "exp" / "report"
    # rirl run names the log where it looked for it: next to the config, not in the cwd
    res = runner.invoke(app, ["run", str(cfg_path), "--set", "run.logs=[../logs/a.mcap]"], env=ENV)
    _one_line(res, str(tmp_path / "exp" / "logs" / "a.mcap"))
    assert not list(elsewhere.iterdir())


def test_set_values_are_parsed_safely(tmp_path):
    res = _invoke("simulate", CORRIDOR_YAML, "--out", tmp_path / "x.mcap",
                  "--set", "domain.name=!!python/object/apply:os.system ['touch pwned']")
    # the value is not constructed: at most it is a (strange) name
    assert not (Path.cwd() / "pwned").exists() and not (tmp_path / "pwned").exists()
    assert "Traceback" not in res.output
    res = _invoke("simulate", CORRIDOR_YAML, "--out", tmp_path / "x.mcap",
                  "--set", "domain.slip=!!python/object/apply:os.system ['touch pwned']")
    _one_line(res, "domain.slip")
    assert not os.path.exists("pwned")
