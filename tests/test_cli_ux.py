"""The CLI as a new user meets it (issue 15): progress lines, ignored --set keys, --help,
one way to give CONFIG, strict JSON, file modes, string values of --set."""

import io
import json
import os
import re
import stat
import subprocess
import sys

import pytest
from paths import CORRIDOR_YAML, DATA, PATROL_YAML, RIRL
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.cli.common import json_ready, print_json
from robust_irl_cli.cli.overrides import dotted_keys, ignored, ingest_keys, is_read
from robust_irl_cli.settings import load_config, parse_override
from robust_irl_cli.stages.progress import Progress, duration, em_reporter

runner = CliRunner()
COMMANDS = ["init", "domain", "simulate", "info", "ingest", "learn", "report", "run", "attack",
            "sweep", "cache", "cache ls", "cache show", "cache clear"]


def _invoke(*args, env=None):
    return runner.invoke(app, [str(a) for a in args], env=env)


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


# ------------------------------------------------------------------------------ 1. progress

def test_progress_prints_a_line_every_interval_when_not_a_terminal():
    clock, out = FakeClock(), io.StringIO()
    p = Progress("attack", "runs", 20, stream=out, interval=5, clock=clock, tty=False)
    clock.t += 1
    p.update(1)
    assert out.getvalue() == ""  # not due yet
    clock.t += 4
    p.update(2)  # 5 s in: 2 done, 0.4/s, 18 left -> 45 s
    assert out.getvalue() == "attack: 2/20 runs, 2.5 s each, about 45s left, 5s elapsed\n"
    clock.t += 1
    p.update(3)
    assert out.getvalue().count("\n") == 1
    clock.t += 5
    p.update(8)
    lines = out.getvalue().splitlines()
    assert lines[-1].startswith("attack: 8/20 runs, ") and "about 16s left" in lines[-1]
    clock.t += 2
    p.update(20)
    p.close()
    assert out.getvalue().splitlines()[-1] == "attack: 20/20 runs, 13s elapsed"


def test_progress_on_a_terminal_rewrites_one_line_and_clears_it():
    clock, out = FakeClock(), io.StringIO()
    with Progress("learn", "methods", 2, stream=out, clock=clock, tty=True) as p:
        clock.t += 2
        p.update(1, "robust: iteration 3")
        p.update(2)
    text = out.getvalue()
    assert "\n" not in text and text.count("\r") >= 3
    assert "learn: 1/2 methods" in text and "(robust: iteration 3)" in text
    assert text.endswith("\r")  # cleared


def test_quiet_progress_and_a_short_run_print_nothing():
    clock, out = FakeClock(), io.StringIO()
    with Progress("x", "runs", 3, stream=out, clock=clock, tty=False, quiet=True) as p:
        clock.t += 60
        p.update(1)
    with Progress("x", "runs", 3, stream=out, clock=clock, tty=False, interval=5) as p:
        p.update(3)  # done before the first line was due: no closing line either
    assert out.getvalue() == ""


def test_em_reporter_counts_methods_and_shows_the_iteration():
    from robust_irl_cli.irl.records import FitProgress

    out = io.StringIO()
    p = Progress("learn", "methods", 2, stream=out, interval=0, clock=FakeClock(), tty=False)
    cb = em_reporter(p)
    cb("robust", FitProgress(0, 7, -12.5, -13.0, None))
    cb("mlt", FitProgress(0, 1, -3.0, -3.0, None))
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("learn: 0/2 methods")
    assert "(robust: restart 0, iteration 7, log-likelihood -12.5)" in lines[0]
    assert lines[1].startswith("learn: 1/2 methods")


def test_duration():
    assert [duration(x) for x in (9, 75, 3700, 90000, float("nan"))] == [
        "9s", "1m15s", "1h01m", "1d01h", "?"]


def test_rirl_attack_prints_progress_lines_when_stderr_is_a_pipe(tmp_path):
    env = {**os.environ, "RIRL_PROGRESS_INTERVAL": "0", "RIRL_CACHE_DIR": str(tmp_path),
           "COLUMNS": "200"}
    res = subprocess.run([*RIRL, "attack", "-c", PATROL_YAML, "--runs", "2", "-m", "random",
                          "--set", "attack.observe_seconds=120"],
                         capture_output=True, text=True, env=env, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if re.match(r"attack: \d/2 runs", ln)]
    assert lines[0].startswith("attack: 1/2 runs, ") and " left, " in lines[0]
    assert lines[-1].startswith("attack: 2/2 runs, ") and "elapsed" in lines[-1]
    assert "\r" not in res.stderr


# ------------------------------------------------------------------- 3. ignored --set keys

def test_is_read_matches_keys_sections_and_mapping_fields():
    used = {"domain.reward", "ingest.window", "sound.k_move"}
    assert is_read("domain.reward.moved_forward", used)  # inside a mapping-valued key
    assert is_read("ingest", used) and is_read("ingest.window", used)
    assert not is_read("ingest.windows", used) and not is_read("sound.noise_std", used)


def test_the_ingest_reads_part_of_sound_and_range_and_the_epoch_seconds():
    keys = ingest_keys(load_config(CORRIDOR_YAML))
    assert {"ingest.window", "simulate.epoch_seconds", "sound.k_move", "domain.reward",
            "topics.sound"} <= keys
    assert "sound.noise_std" not in keys and not any(k.startswith("learn.") for k in keys)
    assert dotted_keys({"simulate_epoch_seconds": 2.0}) == {"simulate.epoch_seconds"}


def test_ignored_names_the_key_and_why():
    lines = ignored(["learn.l2=0.3", "ingest.window=5"], {"ingest.window"}, "ingest",
                    {"learn.l2": "because"})
    assert lines == ["warning: --set learn.l2 is ignored: because"]
    assert ignored(["x.y=1"], set(), "info", {"*": "only topics"}) == [
        "warning: --set x.y is ignored: only topics"]


def test_rirl_ingest_warns_about_a_learn_key(tmp_path):
    res = _invoke("ingest", DATA / "corridor.mcap", "-c", CORRIDOR_YAML, "--cache-dir", tmp_path,
                  "--set", "learn.l2=0.5", "--set", "ingest.window=10")
    assert res.exit_code == 0, res.stderr
    assert "ingest: warning: --set learn.l2 is ignored: rirl ingest does not read it" in res.stderr
    assert "ingest.window is ignored" not in res.stderr


def test_rirl_learn_warns_about_ingest_keys_only_for_an_ingest_directory(tmp_path):
    entry = _invoke("ingest", DATA / "corridor.mcap", "-c", CORRIDOR_YAML, "--cache-dir",
                    tmp_path, "-q").stdout.strip()
    res = _invoke("learn", entry, "-c", CORRIDOR_YAML, "-m", "mlt", "--cache-dir", tmp_path,
                  "--set", "ingest.window=10", "--set", "learn.estep=gibbs",
                  "--set", "learn.l2=0.01")
    assert res.exit_code == 0, res.stderr
    assert "--set ingest.window is ignored: the input is an ingest directory" in res.stderr
    assert "--set learn.estep is ignored: the methods run do not read it" in res.stderr
    assert "learn.l2" not in res.stderr  # the baselines read l2
    res = _invoke("learn", DATA / "corridor.mcap", "-c", CORRIDOR_YAML, "-m", "mlt",
                  "--cache-dir", tmp_path, "--set", "ingest.window=10")
    assert res.exit_code == 0, res.stderr
    assert "ignored" not in res.stderr  # a log is ingested with it


def test_attack_keys_follow_the_methods():
    from robust_irl_cli.cli.overrides import attack_keys

    cfg = load_config(PATROL_YAML)
    oracle = attack_keys(cfg, ["oracle"])
    assert "learn.observation" in oracle and "learn.estep" not in oracle
    assert "simulate.seed" not in oracle and "attack.threshold" in oracle
    assert "learn.estep" in attack_keys(cfg, ["robust"])
    assert "learn.observation" not in attack_keys(cfg, ["random"])


def test_the_oracle_attack_outcome_is_keyed_by_the_observation_model():
    from robust_irl_cli.stages.attack import config_part

    cfg = load_config(PATROL_YAML)
    assert config_part(cfg, "oracle")["learn"] == {"observation": cfg.learn.observation}
    assert "learn" not in config_part(cfg, "random")


# ------------------------------------------------------------------------------- 4. --help

@pytest.mark.parametrize("command", COMMANDS)
def test_help_shows_flags_as_flags_and_takes_h(command):
    res = _invoke(*command.split(), "-h")
    assert res.exit_code == 0, res.output
    assert "Usage: rirl " + command in res.stdout
    assert "<bool>" not in res.stdout
    assert re.search(r"--help\s+-h", res.stdout)


def test_help_shows_the_defaults_that_come_from_the_config():
    text = _invoke("learn", "--help").stdout
    for expected in ("learn.estep: exact", "learn.observation: fused", "learn.seed: 0",
                     "learn.methods: robust, mlt"):
        assert expected in text
    assert "simulate.epochs: 400" in _invoke("simulate", "--help").stdout
    assert "attack.runs: 200" in _invoke("attack", "--help").stdout


@pytest.mark.parametrize("columns", [80, 120])
def test_rirl_help_wraps_descriptions_at_word_boundaries(columns):
    env = {**os.environ, "COLUMNS": str(columns)}
    out = subprocess.run([*RIRL, "--help"], capture_output=True, text=True, env=env).stdout
    panel = out[out.index("Commands"):]
    rows = [ln[2:-2] for ln in panel.splitlines() if ln.startswith("│")]
    assert rows and all(len(ln) <= columns for ln in out.splitlines())
    offset = len(rows[0]) - len(rows[0].split(None, 1)[1])  # where descriptions start
    width = len(rows[0]) - offset
    for line, nxt in zip(rows, rows[1:]):
        if nxt[:offset].strip():  # the next row is another command
            continue
        first_word = nxt[offset:].split()[0]
        # greedy wrapping: the next line's first word did not fit on this one
        assert len(line[offset:].rstrip()) + 1 + len(first_word) > width, (line, nxt)


@pytest.mark.parametrize("command",
                         ["learn", "ingest", "run", "attack", "info", "domain", "simulate"])
def test_config_is_given_as_dash_c_everywhere(command):
    assert re.search(r"--config\s+-c\s+PATH", _invoke(command, "--help").stdout)


@pytest.mark.parametrize("command", ["learn", "ingest", "run", "attack"])
def test_jobs_wherever_work_runs_in_parallel(command):
    assert re.search(r"--jobs\s+-j", _invoke(command, "--help").stdout)


def test_config_positional_and_option_are_the_same(tmp_path):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    assert _invoke("simulate", CORRIDOR_YAML, "--epochs", 20, "--out", a, "-q").exit_code == 0
    assert _invoke("simulate", "-c", CORRIDOR_YAML, "--epochs", 20, "--out", b,
                   "-q").exit_code == 0
    assert a.read_bytes() == b.read_bytes()
    res = _invoke("simulate", CORRIDOR_YAML, "-c", PATROL_YAML, "--out", a)
    assert res.exit_code == 2 and "two configs given" in res.stderr
    res = _invoke("attack", "--runs", 1)
    assert res.exit_code == 2
    assert res.stderr.strip() == "rirl: error: missing config: give --config PATH (or -c PATH)"


def test_a_flag_given_a_value_is_explained(tmp_path):
    res = _invoke("info", DATA / "corridor.mcap", "--json", "true")
    assert res.exit_code == 2 and "take no value" in res.stderr


def test_learn_jobs_gives_the_same_results(tmp_path):
    args = ["learn", DATA / "corridor.mcap", "-c", CORRIDOR_YAML, "-m", "mlt", "-m", "viterbi",
            "--json", "-q", "--set", "learn.max_iter=5", "--set", "learn.bootstrap=10"]
    one = json.loads(_invoke(*args, "--cache-dir", tmp_path / "a").stdout)
    two = json.loads(_invoke(*args, "--cache-dir", tmp_path / "b", "-j", 2).stdout)
    assert [r["method"] for r in two] == ["mlt", "viterbi"]
    assert [r["theta"] for r in one] == [r["theta"] for r in two]
    assert [r["intervals"] for r in one] == [r["intervals"] for r in two]  # refits too
    assert not any(r["cache_hit"] for r in two)


# ----------------------------------------------------------------------------- 5. outputs

def test_json_output_holds_no_nan_or_infinity(capsys):
    import numpy as np

    print_json({"a": float("nan"), "b": [1.0, float("inf"), np.float64("-inf")],
                "c": np.array([1.5, np.nan]), "d": np.int64(3)})
    out = capsys.readouterr().out
    assert "NaN" not in out and "Infinity" not in out
    assert json.loads(out) == {"a": None, "b": [1.0, None, None], "c": [1.5, None], "d": 3}
    assert json_ready({"x": (1, 2.0)}) == {"x": [1, 2.0]}


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


def _in_umask(mask, *cmd, cwd):
    code = (f"import os, sys, runpy; os.umask({mask:#o}); sys.argv = ['rirl'] + sys.argv[1:]; "
            "runpy.run_module('robust_irl_cli', run_name='__main__')")
    res = subprocess.run([sys.executable, "-c", code, *map(str, cmd)], capture_output=True,
                         text=True, cwd=cwd, env={**os.environ, "COLUMNS": "200"})
    assert res.returncode == 0, res.stderr
    return res.stdout


@pytest.mark.parametrize("mask,file_mode,dir_mode", [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700)])
def test_outputs_get_the_modes_of_normal_files(tmp_path, mask, file_mode, dir_mode):
    log = tmp_path / "x.mcap"
    _in_umask(mask, "simulate", "-c", CORRIDOR_YAML, "--epochs", 20, "--out", log, "-q",
              cwd=tmp_path)
    assert _mode(log) == file_mode
    entry = _in_umask(mask, "ingest", log, "-c", CORRIDOR_YAML, "--cache-dir", tmp_path / "c",
                      "-q", cwd=tmp_path).strip()
    assert _mode(entry) == dir_mode
    assert {_mode(p.path) for p in os.scandir(entry)} == {file_mode}


def test_set_takes_a_string_key_verbatim():
    assert parse_override("domain.patrol.map=##X##") == (["domain", "patrol", "map"], "##X##")
    assert parse_override("domain.name=0.5") == (["domain", "name"], "0.5")
    assert parse_override("learn.estep= gibbs")[1] == "gibbs"
    assert parse_override("domain.slip=0.25")[1] == 0.25  # a number is still a number
    assert parse_override("run.logs=[a.mcap, b.mcap]")[1] == ["a.mcap", "b.mcap"]
    assert parse_override("domain.reward.moved_forward=2")[1] == 2
    cfg = load_config(PATROL_YAML, ["domain.patrol.map=#####\n#G.H#\n#####", "domain.name=#1"])
    assert cfg.domain.patrol.map == "#####\n#G.H#\n#####" and cfg.domain.name == "#1"


def test_a_hash_in_a_map_given_with_set_reaches_the_domain():
    res = _invoke("attack", "-c", PATROL_YAML, "--runs", 1, "--set", "domain.patrol.map=##X##")
    assert res.exit_code == 2
    assert "got None" not in res.stderr and "domain.patrol.map" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------------------ 2. unconverged
def test_an_unconverged_fit_is_flagged_in_the_table_the_json_and_a_warning(tmp_path):
    log = tmp_path / "c.mcap"
    assert _invoke("simulate", CORRIDOR_YAML, "--epochs", 40, "--out", log, "-q").exit_code == 0
    args = ("learn", log, "-c", CORRIDOR_YAML, "-m", "robust", "--set", "learn.max_iter=2",
            "--set", "learn.bootstrap=0", "--set", "ingest.window=10",
            "--cache-dir", tmp_path / "cache")
    res = _invoke(*args)
    assert res.exit_code == 0, res.output
    row = next(line for line in res.stdout.splitlines() if line.startswith("robust"))
    assert row.split()[5] == "2*", row
    assert "* stopped at learn.max_iter" in res.stdout
    assert "robust stopped after 2 iterations without converging" in res.stderr
    out = _invoke(*args, "--json", "-q")
    assert json.loads(out.stdout)[0]["converged"] is False
