"""What share of a sweep's worker time learning took, by method and E-step.

Reads the learn results a sweep wrote (``rirl learn --json`` files) and sums each learn
entry's ``seconds`` once (a point two sweeps share is one cache entry), against the
sweep's wall time times its number of workers:

    python benchmarks/sweep_share.py runs/paper/*/results --wall 1655 --jobs 2
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", type=Path, help="directories of result JSON files")
    ap.add_argument("--wall", type=float, required=True, help="the sweep's wall seconds")
    ap.add_argument("--jobs", type=int, required=True, help="its workers")
    args = ap.parse_args()
    seconds: dict[str, float] = {}
    seen: set[str] = set()
    for directory in args.results:
        for f in sorted(directory.glob("*.json")):
            for r in json.loads(f.read_text()):
                if r.get("entry") in seen or r.get("cache_hit"):
                    continue  # counted where it was computed
                seen.add(r.get("entry"))
                label = r["method"] + (f" ({r['estep']})" if r.get("estep") else "")
                seconds[label] = seconds.get(label, 0.0) + r["seconds"]
    budget = args.wall * args.jobs
    for label, s in sorted(seconds.items(), key=lambda kv: -kv[1]):
        print(f"  {label:<18} {s:8.1f} s  {s / budget:6.1%}")
    total = sum(seconds.values())
    print(f"  {'learning, all':<18} {total:8.1f} s  {total / budget:6.1%} of {budget:.0f} "
          f"worker-seconds")


if __name__ == "__main__":
    main()
