"""The sweeps in pipelines/ (thin wrappers over ``rirl sweep pipelines/<name>.yaml``): the
--fast noise sweep runs, is the same with --jobs 1 and 2, and resumes after a kill,
recomputing only what is missing."""

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from paths import PIPELINES, sweep_env

SWEEP = PIPELINES / "noise_sweep.sh"
pytestmark = pytest.mark.slow


def _run(out: Path, jobs: int) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SWEEP), "--fast", "--jobs", str(jobs), "--out", str(out)],
                          capture_output=True, text=True, timeout=900, cwd=out, env=sweep_env())


def _records(out: Path) -> list[dict]:
    """The sweep's record of each point (``sweep.json``, written when the sweep ends)."""
    return json.loads((out / "sweep.json").read_text())["records"]


def _computed(out: Path) -> set[str]:
    """The points the last sweep computed anything for (not all cache hits)."""
    return {r["name"] for r in _records(out) if r["status"] == "done" and not r["cache_hit"]}


@pytest.fixture(scope="module")
def two_jobs(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep2")
    res = _run(out, 2)
    assert res.returncode == 0, res.stderr[-2000:]
    return out, res


def test_fast_noise_sweep_reports_every_point(two_jobs):
    out, res = two_jobs
    records = _records(out)
    assert len(records) == 16 and {r["status"] for r in records} == {"done"}
    assert len(_computed(out)) == 16 == len(list((out / "results").glob("*.json")))
    assert {r["name"] + ".json" for r in records} == {p.name for p in (out / "results").iterdir()}
    table = (out / "report" / "ile_table.csv").read_text()
    assert table.startswith("domain,observation,estep,method,noise,settings,n_seeds,ile_mean")
    assert "3x20 epochs, l2 0.01" in table  # every point of the sweep: 60 epochs, windows of 20
    assert "hallway-patrol" in table and "drone-corridor" in table


def test_one_job_gives_the_same_table_as_two(two_jobs, tmp_path):
    out, _ = two_jobs
    res = _run(tmp_path, 1)
    assert res.returncode == 0, res.stderr[-2000:]
    for name in ("ile_table.csv", "evd_table.csv", "agreement_table.csv"):
        assert (tmp_path / "report" / name).read_bytes() == (out / "report" / name).read_bytes()


def test_a_killed_sweep_resumes_and_recomputes_only_what_is_missing(two_jobs, tmp_path):
    """Killed (client and workers at once) after 3 points: a rerun computes the missing
    points, finds every point finished before the kill in the cache (all hits), leaves no
    temporary behind and gives the uninterrupted sweep's table."""
    out, _ = two_jobs
    proc = subprocess.Popen(["bash", str(SWEEP), "--fast", "--jobs", "1", "--out", str(tmp_path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path, env=sweep_env(), start_new_session=True)
    deadline = time.time() + 600
    results = tmp_path / "results"
    while time.time() < deadline and proc.poll() is None and (
            not results.is_dir() or len(list(results.glob("*.json"))) < 3):
        time.sleep(0.1)
    assert proc.poll() is None, "the sweep ended before the kill: it tested nothing"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    finished = {p.stem for p in results.glob("*.json")}
    assert finished, "the sweep finished no point before the kill"
    assert len(finished) < 16, "the kill landed after the last point"
    assert not (tmp_path / "sweep.json").exists()  # the sweep's record: only when it ends
    res = _run(tmp_path, 1)
    assert res.returncode == 0, res.stderr[-2000:]
    again = _computed(tmp_path)
    assert again, "the resumed sweep recomputed nothing: the kill landed after the last point"
    assert not (again & finished)  # nothing finished before the kill was recomputed
    assert {r["name"] for r in _records(tmp_path)} >= again | finished
    assert len(_records(tmp_path)) == 16
    assert not list(results.glob(".*.tmp")) and not list((tmp_path / "logs").glob(".*.part"))
    table = "ile_table.csv"
    assert (tmp_path / "report" / table).read_bytes() == (out / "report" / table).read_bytes()
