"""Wall time of a sub-grid of the paper's sweep: the previous release's shell sweeps
(``xargs -P``, one ``rirl`` process per point) against ``rirl sweep`` (in-process on a
local Dask cluster), and ``rirl sweep``'s points per minute with 1 and 2 workers.

The sub-grid is ``pipelines/paper.yaml`` (noise sweep, threshold sweep, observation models)
with ``--seeds N`` of its 10 seeds (the shell scripts' ``SEEDS=10`` edited the same way), or
its ``--fast`` subset. Each run starts from an empty cache; the old scripts come from git
(``--old-rev``, the last release with them), run from a temporary folder. It prints the
machine, the load, each run's wall time, the speed-up, whether the tables are the same, and
what share of the workers' time learning took (by method and E-step):

    python benchmarks/bench_sweep.py --seeds 2            # about 15 minutes on 2 cores
    python benchmarks/bench_sweep.py --fast --jobs-list 2 # the smoke grid only
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
RIRL = [sys.executable, "-m", "robust_irl_cli"]
GRIDS = ("noise_sweep", "threshold_sweep", "observation_models")
OLD_REV = "60839c6"  # the last commit whose pipelines/*.sh ran the points with xargs -P
TABLES = ("ile_table.csv", "evd_table.csv", "agreement_table.csv")


def machine() -> str:
    """CPU model, cores, memory, load, Python and Dask versions."""
    import dask

    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text()
                .splitlines() if ln.startswith("model name")), platform.processor())
    mem = next((ln.split()[1] for ln in Path("/proc/meminfo").read_text().splitlines()
                if ln.startswith("MemTotal")), "0")
    return (f"{cpu}, {os.cpu_count()} cores, {int(mem) / 2**20:.1f} GiB; "
            f"Python {platform.python_version()}, dask {dask.__version__}; load {load()}")


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def new_grids(work: Path, seeds: int) -> Path:
    """pipelines/*.yaml with ``seeds`` seeds (configs by absolute path) in ``work``."""
    for name in GRIDS:
        data = yaml.safe_load((ROOT / "pipelines" / f"{name}.yaml").read_text())
        data["seeds"] = seeds
        for block in data["configs"]:
            block["config"] = str((ROOT / "pipelines" / block["config"]).resolve())
        (work / f"{name}.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    paper = work / "paper.yaml"
    paper.write_text(yaml.safe_dump({"name": "paper", "include": [f"{g}.yaml" for g in GRIDS]}))
    return paper


def old_scripts(work: Path, rev: str, seeds: int) -> Path:
    """The shell sweeps of ``rev`` in ``work/pipelines`` (``SEEDS=10`` -> ``seeds``), beside a
    link to configs/; returns paper.sh."""
    (work / "pipelines").mkdir(parents=True)
    (work / "configs").symlink_to(ROOT / "configs")
    for name in ("common", "paper", *GRIDS):
        text = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:pipelines/{name}.sh"],
                              check=True, capture_output=True, text=True).stdout
        script = work / "pipelines" / f"{name}.sh"
        script.write_text(text.replace("SEEDS=10", f"SEEDS={seeds}"))
        script.chmod(0o755)  # paper.sh runs the others as commands
    return work / "pipelines" / "paper.sh"


def timed(cmd: list[str], env: dict | None = None) -> float:
    print(f"  $ {shlex.join(cmd)}   (load {load()})", flush=True)
    start = time.monotonic()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if res.returncode != 0:
        sys.exit(f"failed: {res.stderr[-3000:]}")
    return time.monotonic() - start


def learning_share(out: Path, wall: float, jobs: int) -> list[str]:
    """Per method (and E-step): learning seconds of the entries this run computed, and their
    share of ``wall * jobs`` worker-seconds."""
    seconds: dict[str, float] = {}
    seen: set[str] = set()
    for f in sorted(out.glob("*/results/*.json")):
        for r in json.loads(f.read_text()):
            if r.get("cache_hit") or r["entry"] in seen:
                continue
            seen.add(r["entry"])
            label = r["method"] + (f" ({r['estep']})" if r.get("estep") else "")
            seconds[label] = seconds.get(label, 0.0) + r["seconds"]
    budget = wall * jobs
    lines = [f"    {k:<18} {v:8.1f} s  {v / budget:6.1%}"
             for k, v in sorted(seconds.items(), key=lambda kv: -kv[1])]
    total = sum(seconds.values())
    return lines + [f"    {'learning, all':<18} {total:8.1f} s  {total / budget:6.1%} of "
                    f"{budget:.0f} worker-seconds"]


def same_tables(a: Path, b: Path) -> bool:
    return all((a / t).read_bytes() == (b / t).read_bytes() for t in TABLES)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2, help="seeds of the 10 (default 2)")
    ap.add_argument("--fast", action="store_true", help="the grids' fast subset instead")
    ap.add_argument("--old-rev", default=OLD_REV, help="git revision of the shell sweeps")
    ap.add_argument("--skip-old", action="store_true", help="time rirl sweep only")
    ap.add_argument("--jobs-list", default="2,1", help="rirl sweep's worker counts")
    ap.add_argument("--work", type=Path, help="keep the runs here (default: a temporary)")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="rirl-bench-sweep-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"machine: {machine()}")
    fast = ["--fast"] if args.fast else []
    (work / "grids").mkdir()
    grid = new_grids(work / "grids", args.seeds)
    from robust_irl_cli.sweep.gridfile import read_grid

    points = len(read_grid(grid)[0].points(bool(fast)))
    what = "fast subset" if fast else f"{args.seeds} seeds of 10"
    print(f"grid: pipelines/paper.yaml, {what}: {points} points")
    walls = {}
    if not args.skip_old:
        paper = old_scripts(work / "old", args.old_rev, args.seeds)
        env = {**os.environ, "RIRL": shlex.join(RIRL)}
        walls["shell"] = timed(["bash", str(paper), "--jobs", "2", "--out",
                                str(work / "out-shell"), *fast], env)
        print(f"shell (xargs -P 2, {args.old_rev}): {walls['shell']:.1f} s", flush=True)
    for jobs in (int(j) for j in args.jobs_list.split(",")):
        out = work / f"out-sweep-{jobs}"
        walls[jobs] = timed([*RIRL, "sweep", str(grid), "--jobs", str(jobs), "--out", str(out),
                             "--cache-dir", str(out / "cache"), "-q", *fast])
        print(f"rirl sweep --jobs {jobs}: {walls[jobs]:.1f} s, "
              f"{points / walls[jobs] * 60:.1f} points per minute", flush=True)
        print("  learning's share of the workers' time:")
        print("\n".join(learning_share(out, walls[jobs], jobs)))
    _compare(work, walls)
    print(f"runs kept in {work}; load now {load()}")


def _compare(work: Path, walls: dict) -> None:
    reports = {k: work / ("out-shell" if k == "shell" else f"out-sweep-{k}") / "report"
               for k in walls}
    if "shell" in walls and 2 in walls:
        print(f"speed-up, rirl sweep --jobs 2 against the shell's --jobs 2: "
              f"{walls['shell'] / walls[2]:.2f}x")
    keys = list(reports)
    for k in keys[1:]:
        print(f"tables ({', '.join(TABLES)}) of {keys[0]} and {k} the same: "
              f"{same_tables(reports[keys[0]], reports[k])}")


if __name__ == "__main__":
    main()
