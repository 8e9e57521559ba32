"""Learning from an ingest entry made with another cell size is refused with both values
(issue 28, item 3: it ran 23 minutes silently and learned moved_forward < 0)."""

from __future__ import annotations

import os
import subprocess

from paths import DATA, PATROL_YAML, RIRL


def test_an_ingest_of_another_cell_size_is_refused(tmp_path):
    env = {**os.environ, "RIRL_CACHE_DIR": str(tmp_path / "cache")}
    out = tmp_path / "ingest"
    made = subprocess.run([*RIRL, "ingest", str(DATA / "patrol.mcap"), "-c", PATROL_YAML,
                           "--out", str(out), "-q", "--set", "domain.cell_size=0.5"],
                          capture_output=True, text=True, env=env)
    assert made.returncode == 0, made.stderr
    proc = subprocess.run([*RIRL, "learn", str(out), "-c", PATROL_YAML, "-m", "mlt", "-q",
                           "--set", "learn.bootstrap=0"], capture_output=True, text=True,
                          env=env)
    assert proc.returncode == 2
    assert "domain.cell_size 0.5" in proc.stderr and "1.0" in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    same = subprocess.run([*RIRL, "learn", str(out), "-c", PATROL_YAML, "-m", "mlt", "-q",
                           "--set", "learn.bootstrap=0", "--set", "domain.cell_size=0.5"],
                          capture_output=True, text=True, env=env)
    assert same.returncode == 0, same.stderr
