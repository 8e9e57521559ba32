"""Whole rirl commands with one BLAS thread (the CLI's default, ``cli/_threads.py``) against
two (``OPENBLAS_NUM_THREADS=2``, what OpenBLAS takes on this 2-core machine unasked), run
alternately in one session: wall and user CPU seconds, medians of ``--repeats``.

    python benchmarks/bench_blas_threads.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = {
    "learn corridor (robust, 20 refits)": ["learn", "data/corridor.mcap", "-c",
                                          "configs/corridor.yaml", "-m", "robust", "--set",
                                          "learn.bootstrap=20"],
    "learn patrol_noisy (robust + mlt, 20 refits)": [
        "learn", "data/patrol_noisy.mcap", "-c", "configs/patrol_noisy.yaml", "--set",
        "learn.bootstrap=20"],
}


def timed(args: list[str], threads: str, cache: str) -> tuple[float, float]:
    env = dict(os.environ, OPENBLAS_NUM_THREADS=threads)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "robust_irl_cli", *args, "--cache-dir", cache,
                    "--force", "-q"], cwd=ROOT, env=env, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime - before.ru_utime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, python "
          f"{platform.python_version()}, load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as cache:
        for name, cmd in COMMANDS.items():
            subprocess.run([sys.executable, "-m", "robust_irl_cli", *cmd, "--cache-dir", cache,
                            "-q"], cwd=ROOT, check=True, capture_output=True)  # ingest once
            runs: dict[str, list[tuple[float, float]]] = {"1": [], "2": []}
            for _ in range(args.repeats):
                for threads in ("2", "1"):
                    runs[threads].append(timed(cmd, threads, cache))
            med = {t: (statistics.median(w for w, _ in r), statistics.median(u for _, u in r))
                   for t, r in runs.items()}
            print(f"{name}: 1 thread {med['1'][0]:.1f} s wall, {med['1'][1]:.1f} s user; "
                  f"2 threads {med['2'][0]:.1f} s wall, {med['2'][1]:.1f} s user "
                  f"(wall x{med['2'][0] / med['1'][0]:.2f})")


if __name__ == "__main__":
    main()
