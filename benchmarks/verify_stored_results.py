"""Re-learn stored sweep points with this code and compare with the stored results.

A sweep's results (``pipelines/*.sh``: one JSON per point, named
``<domain>-noise<N>-seed<S>-<estep>-<observation>-<likelihood>-eps<T>.json``) were made by
some release; this re-learns the named points from the sweep's own logs, in a fresh cache,
and prints per method the stored and the new ILE and the largest change of a weight. Use it
to tell whether a release changes the published tables. The log is the one the results name
(``input``: ``rirl sweep`` names its logs by a hash), else ``logs/`` as the shell sweeps
named them.

    python benchmarks/verify_stored_results.py runs/paper/noise_sweep NAME.json... \
        [--epochs 400] [--window 40]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NAME = re.compile(r"(\w+)-noise([\d.]+)-seed(\d+)-(\w+)-(\w+)-(\w+)-eps([\d.]+)\.json")


def stored_log(sweep: Path, name: str, stored: list[dict]) -> Path:
    """The log a stored point learned from: its results' ``input`` (``rirl sweep`` names its
    logs by a hash of what they are simulated from), else the shell sweeps' layout."""
    given = {r.get("input") for r in stored} - {None}
    if len(given) == 1 and isinstance(path := given.pop(), str) and Path(path).is_file():
        return Path(path)
    domain, noise, seed = NAME.match(name).groups()[:3]
    return sweep / "logs" / f"{domain}-noise{noise}-seed{seed}.mcap"


def relearn(name: str, log: Path, epochs: int, window: int, cache: Path) -> dict:
    domain, noise, seed, estep, obs, lik, thr = NAME.match(name).groups()
    sets = [f"sound.noise_std={noise}", f"sound.likelihood={lik}", f"ingest.window={window}",
            f"simulate.epochs={epochs}", f"learn.gibbs_threshold={thr}", "learn.bootstrap=0"]
    cmd = [sys.executable, "-m", "robust_irl_cli", "learn", str(log),
           "--config", str(ROOT / "configs" / f"{domain}.yaml"),
           *[a for s in sets for a in ("--set", s)], "--estep", estep, "--observation", obs,
           "-m", "robust", "-m", "mlt", "-m", "oracle", "--cache-dir", str(cache), "--json",
           "-q"]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return {r["method"]: r for r in json.loads(out)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path, help="a sweep's output folder (results/, logs/)")
    ap.add_argument("names", nargs="+", help="result file names under results/")
    ap.add_argument("--epochs", type=int, default=400)
    ap.add_argument("--window", type=int, default=40)
    args = ap.parse_args()
    same_ile, worst = True, 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.names:
            stored = json.loads((args.sweep / "results" / name).read_text())
            log = stored_log(args.sweep, name, stored)
            new = relearn(name, log, args.epochs, args.window, Path(tmp))
            old = {r["method"]: r for r in stored}
            for method, a in old.items():
                b = new[method]
                dtheta = max(abs(a["theta"][k] - b["theta"][k]) for k in a["theta"])
                same_ile &= a["ile"] == b["ile"]
                worst = max(worst, dtheta)
                print(f"{name} {method}: ILE stored {a['ile']:.6g}, now {b['ile']:.6g}; "
                      f"largest weight change {dtheta:.2e}", flush=True)
    print(f"ILE the same in every fit: {same_ile}; largest weight change {worst:.2e}")


if __name__ == "__main__":
    main()
