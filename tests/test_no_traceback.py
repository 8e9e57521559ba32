"""Bad input that used to end in a traceback (issue 25, item 3) is one line on stderr and exit
code 2: a sweep point's name too long for the file system (refused when the sweep is
planned, before any work), an empty, non-JSON or foreign ``--scheduler-file``, OS errors on
output paths (``--out`` naming a file, ``rirl init /dev/null/x``), and ``--jobs 0`` (a Rich
error box before)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from paths import CONFIGS, RIRL

GRID = f"""
name: names
configs: [{{config: {CONFIGS / "corridor.yaml"}, name: NAME}}]
set: {{learn.bootstrap: 0, simulate.epochs: 60, ingest.window: 20, learn.observation: sound}}
seeds: 1
methods: [mlt]
"""


def rirl(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_")}
    return subprocess.run([*RIRL, *map(str, args)], capture_output=True, text=True,
                          timeout=300, cwd=cwd, env={**env, "RIRL_PROGRESS_INTERVAL": "0"})


def one_line_error(res: subprocess.CompletedProcess, *words: str) -> str:
    """The one line of a user error (exit 2, no traceback, no Rich box), holding ``words``."""
    assert res.returncode == 2, (res.returncode, res.stderr[-3000:])
    assert "Traceback" not in res.stderr and "╭" not in res.stderr, res.stderr[-3000:]
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rirl: error: "), res.stderr[-3000:]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def grid_file(tmp: Path, name: str) -> Path:
    grid = tmp / "names.yaml"
    grid.write_text(GRID.replace("NAME", name))
    return grid


# --- a point name too long for the file system --------------------------------------------


def test_a_point_name_over_name_max_is_refused_when_the_sweep_is_planned(tmp_path):
    grid = grid_file(tmp_path, "x" * 300)
    out, cache = tmp_path / "out", tmp_path / "cache"
    res = rirl("sweep", grid, "--out", out, "--cache-dir", cache, "-q")
    line = one_line_error(res, "too long", "255")
    assert "x" * 300 not in line  # the name is cut in the message
    assert not out.exists() and not cache.exists()  # nothing simulated, learned or written


def test_a_name_that_fits_alone_but_not_with_its_temporary_is_refused_too(tmp_path):
    """``write_json`` writes ``.<name>.json.<8 random>.tmp`` first: the name must leave room."""
    grid = grid_file(tmp_path, "y" * 240)  # 240 + len("-seed0.json") fits 255; the temporary not
    out = tmp_path / "out"
    one_line_error(rirl("sweep", grid, "--out", out, "--cache-dir", tmp_path / "c", "-q"),
                   "too long")
    assert not out.exists()


def test_a_results_path_over_path_max_is_refused_when_the_sweep_is_planned(tmp_path):
    grid = grid_file(tmp_path, "p" * 100)
    deep = tmp_path.joinpath(*["d" * 250] * 17)  # each part fits NAME_MAX, the whole not
    one_line_error(rirl("sweep", grid, "--out", deep, "--cache-dir", tmp_path / "c", "-q"),
                   "too long", "4096")
    assert not (tmp_path / ("d" * 250)).exists()


# --- --scheduler-file ------------------------------------------------------------------------


@pytest.mark.parametrize("text, why", [
    ("", "empty"), ("not json {", "not JSON"), ('{"foo": 1}', "no scheduler address"),
    ("[1, 2]", "no scheduler address"), ('{"address": 5}', "no scheduler address"),
])
def test_an_empty_non_json_or_foreign_scheduler_file_is_one_line(tmp_path, text, why):
    f = tmp_path / "scheduler.json"
    f.write_text(text)
    grid = grid_file(tmp_path, "ok")
    res = rirl("sweep", grid, "--scheduler-file", f, "--out", tmp_path / "out", "-q")
    one_line_error(res, str(f), why)
    assert not (tmp_path / "out").exists()


def test_a_scheduler_file_that_is_a_folder_is_one_line(tmp_path):
    grid = grid_file(tmp_path, "ok")
    res = rirl("sweep", grid, "--scheduler-file", tmp_path, "--out", tmp_path / "out", "-q")
    one_line_error(res, str(tmp_path))


# --- OS errors on output paths -------------------------------------------------------------


def test_rirl_init_under_a_file_names_the_path_and_the_reason():
    one_line_error(rirl("init", "/dev/null/x"), "/dev/null/x", "Not a directory")


def test_rirl_init_where_the_system_refuses_names_the_path_and_the_reason():
    one_line_error(rirl("init", "/proc/rirl-no-such"), "/proc/rirl-no-such")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a 0500 folder")
def test_rirl_init_in_an_unwritable_folder_names_the_path_and_the_reason(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    one_line_error(rirl("init", ro / "x"), str(ro / "x"), "Permission denied")


def test_sweep_out_naming_a_file_is_one_line_before_any_work(tmp_path):
    grid = grid_file(tmp_path, "ok")
    out = tmp_path / "a-file"
    out.write_text("mine\n")
    cache = tmp_path / "cache"
    one_line_error(rirl("sweep", grid, "--out", out, "--cache-dir", cache, "-q"), str(out))
    assert out.read_text() == "mine\n" and not cache.exists()


def test_report_out_under_a_file_is_one_line(tmp_path):
    results = tmp_path / "r.json"
    results.write_text('[{"kind": "learn_result", "method": "mlt", "domain": "d"}]')
    one_line_error(rirl("report", results, "--out", "/dev/null/report"), "/dev/null/report",
                   "Not a directory")


# --- --jobs 0 --------------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["sweep", "learn", "ingest", "run", "attack"])
def test_jobs_0_is_the_one_line_error_of_other_bad_input(tmp_path, command):
    target = grid_file(tmp_path, "ok") if command == "sweep" else CONFIGS / "corridor.yaml"
    one_line_error(rirl(command, target, "--jobs", "0"), "--jobs", "0")


def test_sweep_retries_below_0_is_one_line_too(tmp_path):
    one_line_error(rirl("sweep", grid_file(tmp_path, "ok"), "--retries", "-1"), "--retries")
