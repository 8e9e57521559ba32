"""Benchmark: each phase of ``rirl run`` on a 30-minute own-robot log and the building
floor's learn, for this checkout and a previous release's, in one run (issue 28, item 5).

The logs are written once, with this checkout:

* **own robot**: ``examples/own_robot/write_log.py --raw-audio --cell 0.7`` (raw audio on
  ``/mic/audio``, 1.75 s epochs, the hallway at 0.7 m cells: 344 states, the size of the
  issue's floor), ``--minutes`` 30 by default; learned with the example's config (robust
  and mlt, ``sound.calibrate``, 100 bootstrap refits, four restarts);
* **building**: ``bench_building.py``'s 60 m x 30 m office floor at 0.5 m cells (11,392
  states), a simulated patrol of each ``--building-minutes``, ingested once; its learn as
  ``bench_building.py`` runs it (``-m robust -m mlt``, no bootstrap, one start).

Then, for each checkout (``--prev``, then this one, alternately per workload), each command
in a fresh process (``python -m robust_irl_cli`` with that checkout first on PYTHONPATH,
its own cache): ``rirl ingest`` and ``rirl run`` of the own-robot log, ``rirl learn`` of the
building's ingest entry. Wall seconds and CPU seconds (the process and its workers) per
command; the phases from ``result.json``: the sound calibration, robust-IRL's fit, each
method's bootstrap, and the rest of the command (emissions, model check, report, plots).
The machine's cores and load average are printed with each row: on a shared machine the
load moves the seconds, and the ratios within one run are the figures.

    python benchmarks/bench_phases.py [--prev /path/to/previous/checkout] [--minutes 30]
        [--building-minutes 120] [--out DIR] [--skip-prev]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
OWN = ROOT / "examples" / "own_robot"
CELL, EPOCH = 0.7, 2.5 * 0.7  # the own-robot floor at 344 states, the patroller's 0.4 m/s
OWN_SET = ("--set", f"domain.cell_size={CELL}", "--set", f"ingest.epoch_seconds={EPOCH}",
           "--set", "topics.audio=/mic/audio")


class Timed(NamedTuple):
    """One command: wall and CPU seconds (its own and its workers'), stdout, load after."""

    wall: float
    cpu: float
    stdout: str
    load: tuple[float, float, float]


def machine() -> str:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return (f"machine: {os.cpu_count()} CPUs ({cores} usable), {mem:.1f} GiB RAM, python "
            f"{sys.version.split()[0]}, load average {load_text(os.getloadavg())}")


def load_text(load) -> str:
    return " ".join(f"{x:.2f}" for x in load)


def run(tree: Path, argv: list[str], cwd: Path) -> Timed:
    """``python -m robust_irl_cli ARGV`` with ``tree`` first on PYTHONPATH, timed."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "robust_irl_cli", *argv], cwd=cwd,
                                env=env, stdout=out, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        out.seek(0), err.seek(0)
        if os.waitstatus_to_exitcode(status) != 0:
            raise RuntimeError(f"{tree}: {' '.join(argv)} failed:\n{err.read()[-3000:]}")
        return Timed(wall, usage.ru_utime + usage.ru_stime, out.read(), os.getloadavg())


def write_own_log(work: Path, minutes: float) -> Path:
    """The own-robot example (map, config) in ``work/own`` and its raw-audio log."""
    own = work / "own"
    own.mkdir(parents=True, exist_ok=True)
    for name in ("config.yaml", "map.yaml", "map.pgm"):
        (own / name).write_bytes((OWN / name).read_bytes())
    log = own / "robot.mcap"
    epochs = round(minutes * 60 / EPOCH)
    subprocess.run([sys.executable, str(OWN / "write_log.py"), str(log), "--epochs",
                    str(epochs), "--raw-audio", "--cell", str(CELL)], check=True,
                   env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.DEVNULL)
    return log


def building_entry(work: Path, minutes: float) -> tuple[Path, str]:
    """The building floor's config and the ingest entry of a ``minutes`` patrol."""
    from bench_building import EPOCH_SECONDS, make_building

    config = make_building(work / "building")
    log = work / "building" / f"patrol-{minutes:g}.mcap"
    cache = work / "building" / "cache"
    run(ROOT, ["simulate", str(config), "--out", str(log), "--epochs",
               str(round(minutes * 60 / EPOCH_SECONDS)), "--seed", "0", "-q"], config.parent)
    ingest = run(ROOT, ["ingest", str(log), "-c", str(config), "--cache-dir", str(cache), "-q"],
                 config.parent)
    return config, ingest.stdout.strip().splitlines()[-1]


def phases(results: list[dict]) -> dict:
    """Seconds per phase from the methods' ``result.json``: calibration, the fit, each
    method's bootstrap."""
    out = {}
    for r in results:
        p = r.get("details", {}).get("phase_seconds", {})
        cal = r.get("sound_calibration", {})
        if r["method"] == "robust":
            if cal.get("calibrated"):
                out["calibration (incl. fit)"] = cal["seconds"]
            else:
                out["robust fit"] = r["seconds"]
        out[f"{r['method']} bootstrap"] = p.get("bootstrap", 0.0)
    return out


def own_robot(tree: Path, log: Path, work: Path) -> dict:
    """ingest, then run (from the ingest's cache), of the own-robot log with ``tree``."""
    cache = work / f"cache-{tree.name}"
    config = log.parent / "config.yaml"
    ingest = run(tree, ["ingest", str(log), "-c", str(config), *OWN_SET, "--cache-dir",
                        str(cache), "--force", "-q"], log.parent)
    whole = run(tree, ["run", str(config), *OWN_SET, "--set", f"run.logs=[{log.name}]",
                       "--out", str(work / f"report-{tree.name}"), "--cache-dir", str(cache),
                       "--json", "-q"], log.parent)
    found = phases(json.loads(whole.stdout)["results"])
    row = {"ingest": ingest.wall, **found,
           "rest (emissions, model check, report, plots)": whole.wall - sum(found.values())}
    return {"rows": row, "total": ingest.wall + whole.wall, "cpu": ingest.cpu + whole.cpu,
            "load": whole.load, "theta": _thetas(json.loads(whole.stdout)["results"])}


def building(tree: Path, config: Path, entry: str, work: Path) -> dict:
    learn = run(tree, ["learn", entry, "-c", str(config), "-m", "robust", "-m", "mlt",
                       "--set", "learn.bootstrap=0", "--set", "learn.restarts=0",
                       "--cache-dir", str(work / f"bcache-{tree.name}"), "--force", "--json"],
                config.parent)
    results = json.loads(learn.stdout)
    found = phases(results)
    found["mlt"] = next(r["seconds"] for r in results if r["method"] == "mlt")
    found.pop("robust bootstrap", None), found.pop("mlt bootstrap", None)
    row = {**found, "rest (emissions, model check, files)": learn.wall - sum(found.values())}
    return {"rows": row, "total": learn.wall, "cpu": learn.cpu, "load": learn.load,
            "theta": _thetas(results)}


def _thetas(results: list[dict]) -> dict:
    return {r["method"]: r["theta"] for r in results}


def table(name: str, runs: dict[str, dict]) -> None:
    """Phases by checkout, and this one's ratio to the previous one."""
    names = list(runs)
    print(f"\n{name}")
    print(f"  {'phase':<46}" + "".join(f"{n:>14}" for n in names)
          + ("       ratio" if len(names) == 2 else ""))
    keys = list(dict.fromkeys(k for r in runs.values() for k in r["rows"]))
    lines = [(k, [runs[n]["rows"].get(k, float("nan")) for n in names]) for k in keys]
    lines += [("total wall s", [runs[n]["total"] for n in names]),
              ("CPU s (process and workers)", [runs[n]["cpu"] for n in names])]
    for k, vals in lines:
        ratio = f"{vals[0] / vals[1]:>11.2f}x" if len(vals) == 2 and vals[1] > 0 else ""
        print(f"  {k:<46}" + "".join(f"{v:>14.1f}" for v in vals) + ratio)
    for n in names:
        print(f"  {n}: load average after it {load_text(runs[n]['load'])}")
    if len(names) == 2:
        same = runs[names[0]]["theta"] == runs[names[1]]["theta"]
        print(f"  learned theta the same in both: {same}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prev", type=Path, default=Path("/work/prev-release"),
                    help="a checkout of the previous release")
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--building-minutes", type=float, nargs="*", default=[120.0])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--skip-prev", action="store_true")
    args = ap.parse_args()
    trees = {} if args.skip_prev else {"previous": args.prev.resolve()}
    trees["this"] = ROOT
    print(machine())
    print("checkouts: " + ", ".join(f"{k} {v}" for k, v in trees.items()))
    with tempfile.TemporaryDirectory() as tmp:
        work = args.out or Path(tmp)
        log = write_own_log(work, args.minutes)
        print(f"own-robot log: {args.minutes:g} min of raw audio, 344 states ({log})", flush=True)
        table(f"rirl run, own-robot log ({args.minutes:g} min, raw audio, 100 refits)",
              {k: own_robot(t, log, work) for k, t in trees.items()})
        for minutes in args.building_minutes:
            config, entry = building_entry(work, minutes)
            table(f"rirl learn, building floor ({minutes:g} min, 11,392 states)",
                  {k: building(t, config, entry, work) for k, t in trees.items()})
    print("\n" + machine())


if __name__ == "__main__":
    main()
