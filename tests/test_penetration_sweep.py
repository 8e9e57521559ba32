"""pipelines/penetration.sh --fast: every point reported, resumable, the same with 1 or 2 jobs."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pandas as pd
import pytest
from paths import PIPELINES, sweep_env

SWEEP = PIPELINES / "penetration.sh"
pytestmark = pytest.mark.slow


def _run(out: Path, jobs: int, cache: Path | None = None) -> subprocess.CompletedProcess:
    args = ["bash", str(SWEEP), "--fast", "--jobs", str(jobs), "--out", str(out)]
    if cache is not None:
        args += ["--cache-dir", str(cache)]
    return subprocess.run(args, capture_output=True, text=True, cwd=out.parent, timeout=600,
                          env=sweep_env())


def test_fast_penetration_sweep(tmp_path):
    res = _run(tmp_path / "a", 2)
    assert res.returncode == 0, res.stderr
    table = pd.read_csv(tmp_path / "a" / "report" / "success_table.csv")
    assert sorted(set(table["noise"])) == [0.02, 1.0]
    assert sorted(set(table["method"])) == ["mlt", "oracle", "random", "robust"]
    assert (table["runs"] == 3).all()
    assert (table["success"] + table["seen"] + table["out_of_time"] == 3).all()
    assert (tmp_path / "a" / "report" / "success_vs_noise_hallway-patrol_fused.png").is_file()
    again = _run(tmp_path / "a", 2)  # everything done: nothing recomputed, same table
    assert again.returncode == 0 and again.stderr.count("done") == 2
    one = _run(tmp_path / "b", 1, cache=tmp_path / "a" / "cache")  # same cache, one job
    assert one.returncode == 0, one.stderr
    assert (tmp_path / "b" / "report" / "success_table.csv").read_bytes() == \
        (tmp_path / "a" / "report" / "success_table.csv").read_bytes()
