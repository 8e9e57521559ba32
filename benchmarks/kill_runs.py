"""Killed and concurrent runs: SIGKILL `rirl ingest`, `rirl learn` and the --fast noise sweep
at random moments (until >= 20 kills each really interrupted the process), then check that no
partial cache entry is ever read and that the next run gives the same artifacts as an
uninterrupted one; then 4 processes computing the same ingest and learn entries at once, and 2
sweeps sharing one cache.

rirl runs as ``python -m robust_irl_cli`` of this interpreter (the sweep gets it through
``RIRL``, see pipelines/common.sh), never the ``rirl`` on PATH.

Trials alternate between a fresh cache (the kill interrupts a first computation) and one cache
shared by all trials of a kind, killed under --force (an existing entry is being replaced).
A trial whose process ended before its kill tested nothing: it does not count, and the window
of kill moments shrinks. A kind that does not reach --kills real kills in 4 * --kills trials
is a failure.
Printed: per kind, kills, how many hit before the process ended by itself, bad entries
(entries without manifest or with wrong checksums: must be 0), dot-named temporaries left
behind (never read), runs that gave other results than the reference (must be 0).

    python benchmarks/kill_runs.py [--kills 20] [--kinds ingest learn sweep] [--seed 0]
                                   [--workdir DIR] [--no-concurrency]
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


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def references(work: Path, log: Path, kinds: list[str]) -> tuple[dict, dict]:
    """Each kind's uninterrupted artifacts (digests) and how long it took."""
    refs, spans = {}, {}
    refs["ingest"], spans["ingest"] = _timed(lambda: killrun.ingest_digest(
        killrun.run(killrun.ingest_cmd(log, work / "ref-cache")).stdout))
    refs["learn"], spans["learn"] = _timed(lambda: killrun.learn_digest(
        killrun.run(killrun.learn_cmd(log, work / "ref-cache2")).stdout))
    if "sweep" in kinds:
        _, spans["sweep"] = _timed(lambda: killrun.run(killrun.sweep_cmd(work / "ref-sweep")))
        refs["sweep"] = killrun.sweep_digest(work / "ref-sweep")
    return refs, spans


def kill_kind(kind: str, work: Path, log: Path, rng: random.Random, span: float, reference,
              kills: int) -> int:
    """Trials of one kind until ``kills`` of them interrupted the process (at most 4 * kills
    trials); prints a summary row, returns the number of failures."""
    shared = work / f"shared-{kind}"
    rows, failures = [], 0
    span *= 0.9
    while sum(not r["finished_before_kill"] for r in rows) < kills and len(rows) < 4 * kills:
        fresh = len(rows) % 2 == 0
        tw = work / f"{kind}-{len(rows)}"
        r = killrun.trial(kind, tw, log, rng.uniform(0.05, span), reference, shared, fresh)
        rows.append(r)
        if r["finished_before_kill"]:
            span = max(0.1, span * 0.8)  # the process ended first: kill earlier
        if r["bad"] or not r["same"]:
            failures += 1
            print(f"  FAIL {kind} #{len(rows)}: {r}", flush=True)
        if kind == "sweep" or fresh:
            shutil.rmtree(tw, ignore_errors=True)
    early = sum(r["finished_before_kill"] for r in rows)
    real = len(rows) - early
    if real < kills:
        failures += 1
        print(f"  FAIL {kind}: only {real} of {len(rows)} kills landed mid-run (wanted {kills})",
              flush=True)
    delays = [r["delay"] for r in rows]
    print(f"{kind:<7} trials {len(rows)}, real kills {real} (delays {min(delays):.2f}-"
          f"{max(delays):.2f} s; {early} ended before the kill), bad entries "
          f"{sum(len(r['bad']) for r in rows)}, temporaries left "
          f"{sum(r['temporaries'] for r in rows)}, results differing from uninterrupted "
          f"{sum(not r['same'] for r in rows)}", flush=True)
    return failures


def concurrency(work: Path, log: Path, refs: dict, kinds: list[str]) -> int:
    """4 processes computing the same ingest and learn entries, 2 sweeps sharing one cache;
    returns the number of failures."""
    failures = 0
    for kind, make, dig in (("ingest", killrun.ingest_cmd, killrun.ingest_digest),
                            ("learn", killrun.learn_cmd, killrun.learn_digest)):
        cache = work / f"conc-{kind}"
        res = killrun.concurrent([make(log, cache) for _ in range(4)])
        codes = [r.returncode for r in res]
        same = [r.returncode == 0 and dig(r.stdout) == refs[kind] for r in res]
        state = killrun.check_cache(cache)
        failures += not (all(same) and not state["bad"])
        print(f"4 concurrent {kind}: exit codes {codes}, same as a single run {sum(same)}/4, "
              f"entries {state['entries']}, bad {len(state['bad'])}, "
              f"temporaries {state['temporaries']}", flush=True)
    if "sweep" in kinds:
        shared = work / "conc-sweep-cache"
        outs = [work / f"conc-sweep-{i}" for i in range(2)]
        res = killrun.concurrent([killrun.sweep_cmd(out, cache=shared) for out in outs])
        same = [r.returncode == 0 and killrun.sweep_digest(out) == refs["sweep"]
                for r, out in zip(res, outs)]
        state = killrun.check_cache(shared)
        failures += not (all(same) and not state["bad"])
        print(f"2 concurrent sweeps, one cache: exit codes {[r.returncode for r in res]}, "
              f"reports same as a single sweep {sum(same)}/2, entries {state['entries']}, "
              f"bad {len(state['bad'])}", flush=True)
    return failures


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
    refs, spans = references(work, log, args.kinds)
    print("uninterrupted: " + ", ".join(f"{k} {v:.1f} s" for k, v in spans.items()), flush=True)
    failures = sum(kill_kind(kind, work, log, rng, spans[kind], refs[kind], args.kills)
                   for kind in args.kinds)
    if not args.no_concurrency:
        failures += concurrency(work, log, refs, args.kinds)
    print(f"failures: {failures}")
    if not args.workdir:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
