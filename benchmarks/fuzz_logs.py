"""Fuzzer: `rirl info` and `rirl ingest` on >= 1000 damaged MCAP logs, outcomes counted.

The damaged files come from valid simulated logs (patrol and corridor, zstd / lz4 /
uncompressed / unchunked / CRC-less rewrites, LaserScan, raw audio, no ground truth) and
the real rosbag2 recordings in tests/data/real-mcap/ (all seven; a missing one is an error).
tests/fuzz/damage.py says how: truncations, bit flips in header / chunks / indexes /
summary, random spans, records duplicated / reordered / deleted, zero and huge length
fields, wrong encodings and schemas, absurd payloads and times. Every file is run in-process
through typer's CliRunner with a time bound and its peak-RSS growth measured; every
--sample-every'th file also through real `python -m robust_irl_cli` processes (real exit
codes, real tracebacks).

Outcomes: ok (exit 0, same result as the undamaged seed), ok-altered (exit 0, nothing
reported, result differs: only expected for seeds without CRCs, or for semantically altered
but well-formed files, whose per-channel status / ingest warnings say what is wrong),
salvaged (exit 0, damage reported), error (exit 2, one line), BAD:* (traceback, other exit,
multi-line error, hang, memory). Exit status 1 if any BAD.

    python benchmarks/fuzz_logs.py [--files 1200] [--seed 0] [--sample-every 25] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import collections
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests" / "fuzz"))

import damage  # noqa: E402


def _args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", type=int, default=1200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sample-every", type=int, default=25,
                    help="run every N-th file in subprocesses too")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--keep", action="store_true", help="keep the damaged files")
    return ap.parse_args()


def _references(seeds: list, work: Path) -> dict:
    """Each seed's undamaged outcome digests (the seeds themselves must be ok or one line)."""
    refs = {}
    for s in seeds:
        p = work / "seeds" / f"{s.name}.ref.mcap"
        p.write_bytes(s.data)
        outs = damage.run_in_process(p, s.config, work / "cache")
        refs[s.name] = {o.command: o.digest for o in outs}
        assert all(o.outcome in ("ok", "error") for o in outs), (
            s.name, [(o.command, o.outcome) for o in outs])
    return refs


class Tally:
    """Outcome counts over the damaged files, and the cases worth printing."""

    def __init__(self) -> None:
        self.counts = collections.Counter()
        self.by_kind = collections.defaultdict(collections.Counter)
        self.sub = collections.Counter()
        self.bad, self.altered = [], []
        self.worst_t, self.worst_mem = (0.0, ""), (0, "")

    def add(self, name: str, kind: str, size: int, outs: list) -> None:
        for o in outs:
            self.counts[(o.command, o.outcome)] += 1
            self.by_kind[kind][o.outcome] += 1
            self.worst_t = max(self.worst_t, (o.seconds, f"{name} {o.command}"))
            self.worst_mem = max(self.worst_mem, (o.peak_bytes, f"{name} {o.command} ({size} B)"))
            if o.outcome.startswith("BAD"):
                self.bad.append((name, o.command, o.outcome, o.detail))
            elif o.outcome == "ok-altered":
                self.altered.append((name, o.command))

    def add_subprocess(self, name: str, outs: list) -> None:
        for o in outs:
            self.sub[(o.command, o.outcome)] += 1
            if o.outcome.startswith("BAD"):
                self.bad.append((name, "subprocess " + o.command, o.outcome, o.detail))

    def print(self, args: argparse.Namespace, seconds: float) -> None:
        print(f"\n{args.files} damaged files (rng seed {args.seed}), {seconds:.0f} s; "
              f"time bound {damage.TIME_BOUND_S:g} s per command and file")
        print(f"{'outcome':<28}{'info':>8}{'ingest':>8}")
        for oc in sorted({k[1] for k in self.counts}):
            print(f"{oc:<28}{self.counts[('info', oc)]:>8}{self.counts[('ingest', oc)]:>8}")
        print(f"\nsubprocess sample (every {args.sample_every}th file):")
        for oc in sorted({k[1] for k in self.sub}):
            print(f"{oc:<28}{self.sub[('info', oc)]:>8}{self.sub[('ingest', oc)]:>8}")
        print("\nby damage (info + ingest):")
        for kind in sorted(self.by_kind):
            counts = sorted(self.by_kind[kind].items())
            print(f"  {kind:<24} " + ", ".join(f"{k} {v}" for k, v in counts))
        print(f"\nslowest command: {self.worst_t[0]:.2f} s ({self.worst_t[1]})")
        print(f"largest peak-RSS growth: {self.worst_mem[0] / 2**20:.1f} MiB ({self.worst_mem[1]})")
        structural = [a for a in self.altered if "-sem_" not in a[0]]
        names = sorted({a[0].split('-', 2)[1] + '-' + a[0].split('-', 2)[2].split('-')[0]
                        for a in structural})
        print(f"ok-altered: {len(self.altered)} ({len(structural)} from structural damage: "
              + (", ".join(names) or "none") + ")")
        for b in self.bad:
            print(f"BAD {b[0]} {b[1]}: {b[2]}\n    {b[3][-800:]}")


def main() -> int:
    args = _args()
    work = args.workdir or Path(tempfile.mkdtemp(prefix="rirl-fuzz-"))
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    seeds = damage.make_seeds(work / "seeds")
    refs = _references(seeds, work)
    print(f"{len(seeds)} seeds: {', '.join(s.name for s in seeds)}", flush=True)
    tally = Tally()
    files = work / "files"
    files.mkdir(exist_ok=True)
    for i, (name, kind, seed, data) in enumerate(damage.generate(seeds, args.files, args.seed)):
        p = files / f"{name}.mcap"
        p.write_bytes(data)
        outs = damage.judge(damage.run_in_process(p, seed.config, work / "cache"), refs[seed.name])
        if args.sample_every and i % args.sample_every == 0:
            tally.add_subprocess(name, damage.run_subprocess(p, seed.config, work / "cache-sub"))
        tally.add(name, kind, len(data), outs)
        if not args.keep:
            p.unlink()
        shutil.rmtree(work / "cache", ignore_errors=True)
        if (i + 1) % 200 == 0:
            print(f"  {i + 1} files, {time.perf_counter() - t0:.0f} s", flush=True)
    tally.print(args, time.perf_counter() - t0)
    if not args.workdir and not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if tally.bad else 0


if __name__ == "__main__":
    sys.exit(main())
