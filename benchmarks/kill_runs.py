"""Killed and concurrent runs: SIGKILL `rirl ingest`, `rirl learn` and the --fast noise sweep
at random moments (until >= 20 kills each really interrupted the process), then check that no partial cache entry is ever read and
that the next run gives the same artifacts as an uninterrupted one; then 4 processes computing
the same ingest and learn entries at once, and 2 sweeps sharing one cache.

Trials alternate between a fresh cache (the kill interrupts a first computation) and one cache
shared by all trials of a kind, killed under --force (an existing entry is being replaced).
Printed: per kind, kills, how many hit before the process ended by itself, bad entries
(entries without manifest or with wrong checksums: must be 0), dot-named temporaries left
behind (never read), runs that gave other results than the reference (must be 0).

    python benchmarks/kill_runs.py [--kills 20] [--kinds ingest learn sweep] [--seed 0] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import random
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests" / "reliability"))
sys.path.insert(0, str(ROOT))

import killrun  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--kinds", nargs="+", default=["ingest", "learn", "sweep"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--no-concurrency", action="store_true")
    args = ap.parse_args()
    work = args.workdir or Path(tempfile.mkdtemp(prefix="rirl-kill-"))
    work.mkdir(parents=True, exist_ok=True)
    rng = random.Random(args.seed)
    log = killrun.make_log(work)
    failures = 0
    refs, spans = {}, {}
    t = time.perf_counter()
    refs["ingest"] = killrun.ingest_digest(killrun.run(killrun.ingest_cmd(log, work / "ref-cache")).stdout)
    spans["ingest"] = time.perf_counter() - t
    t = time.perf_counter()
    refs["learn"] = killrun.learn_digest(killrun.run(killrun.learn_cmd(log, work / "ref-cache2")).stdout)
    spans["learn"] = time.perf_counter() - t
    if "sweep" in args.kinds:
        t = time.perf_counter()
        killrun.run(killrun.sweep_cmd(work / "ref-sweep"))
        refs["sweep"] = killrun.sweep_digest(work / "ref-sweep")
        spans["sweep"] = time.perf_counter() - t
    print("uninterrupted: " + ", ".join(f"{k} {v:.1f} s" for k, v in spans.items()), flush=True)
    for kind in args.kinds:
        shared = work / f"shared-{kind}"
        rows = []
        span = spans[kind] * 0.9
        i = 0
        # until --kills trials really interrupted the process (a trial whose process ended
        # before its kill still checks the cache, but does not count; the window then shrinks)
        while sum(not r["finished_before_kill"] for r in rows) < args.kills and i < 4 * args.kills:
            fresh = i % 2 == 0
            tw = work / f"{kind}-{i}"
            r = killrun.trial(kind, tw, log, rng, span, refs[kind], shared, fresh)
            rows.append(r)
            i += 1
            if r["finished_before_kill"]:
                span *= 0.8
            if r["bad"] or not r["same"]:
                failures += 1
                print(f"  FAIL {kind} #{i}: {r}", flush=True)
            if kind == "sweep" or fresh:
                shutil.rmtree(tw, ignore_errors=True)
        early = sum(r["finished_before_kill"] for r in rows)
        print(f"{kind:<7} trials {len(rows)}, real kills {len(rows) - early} (delays {min(r['delay'] for r in rows):.2f}-"
              f"{max(r['delay'] for r in rows):.2f} s; {early} ended before the kill), bad entries "
              f"{sum(len(r['bad']) for r in rows)}, temporaries left {sum(r['temporaries'] for r in rows)}, "
              f"results differing from uninterrupted {sum(not r['same'] for r in rows)}", flush=True)
    if not args.no_concurrency:
        for kind, make, dig in (("ingest", killrun.ingest_cmd, killrun.ingest_digest),
                                ("learn", killrun.learn_cmd, killrun.learn_digest)):
            cache = work / f"conc-{kind}"
            res = killrun.concurrent([make(log, cache) for _ in range(4)])
            codes = [r.returncode for r in res]
            same = [r.returncode == 0 and dig(r.stdout) == refs[kind] for r in res]
            state = killrun.check_cache(cache)
            ok = all(same) and not state["bad"]
            failures += not ok
            print(f"4 concurrent {kind}: exit codes {codes}, same as a single run {sum(same)}/4, entries "
                  f"{state['entries']}, bad {len(state['bad'])}, temporaries {state['temporaries']}", flush=True)
        if "sweep" in args.kinds:
            shared = work / "conc-sweep-cache"
            res = killrun.concurrent([killrun.sweep_cmd(work / f"conc-sweep-{i}", cache=shared) for i in range(2)])
            same = [r.returncode == 0 and killrun.sweep_digest(work / f"conc-sweep-{i}") == refs["sweep"]
                    for i, r in enumerate(res)]
            state = killrun.check_cache(shared)
            ok = all(same) and not state["bad"]
            failures += not ok
            print(f"2 concurrent sweeps, one cache: exit codes {[r.returncode for r in res]}, reports same as a "
                  f"single sweep {sum(same)}/2, entries {state['entries']}, bad {len(state['bad'])}", flush=True)
    print(f"failures: {failures}")
    if not args.workdir:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
