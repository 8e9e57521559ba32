"""Benchmark: `rirl ingest` against bare iteration with the `mcap` library, and its peak memory.

A patrol log of N minutes (default 30 and 120) with sound intensity (std_msgs/Float32) at
100 Hz, raw audio (int16 PCM, 16 kHz, 512-sample chunks) and LaserScan (360 beams) at 30 Hz
is simulated once into --workdir (reused when present). Then, each in a fresh process
(so that the peak RSS is the measurement's own):

* ``bare-stream``: the mcap package's non-seeking StreamReader in file order, CRCs on,
  counting message records (what our reader builds on);
* ``bare-seeking``: ``make_reader(...).iter_messages()`` (the indexed reader, log-time
  order, the library's default way to iterate);
* ``ingest-intensity``: the whole ingest (decode, epochs, per-epoch fits, LaserScan
  background subtraction and clustering, artifacts) from the Float32 topic;
* ``ingest-audio``: the same from the raw audio chunks.

Printed: wall time (after the imports, which are timed apart: pandas and scipy take most of a
second), messages/s, peak RSS, and the ratios ingest / bare, plus the machine. Timings on a
shared machine vary; ``--repeat`` keeps the best of several runs.

    python benchmarks/bench_ingest.py [--minutes 30 120] [--jobs 1] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OVERRIDES = [
    "sound.sample_rate_hz=100", "sound.coverage=1.0", "sound.raw_audio=true",
    "range.laser_scan=true", "range.rate_hz=30", "simulate.epoch_seconds=2.0",
]
ROOT = Path(__file__).resolve().parent.parent


def _peak_rss_mib() -> float:
    """This process's peak RSS: VmHWM belongs to the address space, which exec starts afresh
    (``ru_maxrss`` would carry over the parent's peak across fork and exec on Linux)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _child(kind: str, log: str, cache: str, jobs: int) -> dict:
    t_import = time.perf_counter()
    if kind.startswith("ingest"):  # imports (pandas, scipy, ...) are timed apart
        import robust_irl_cli.stages.ingest  # noqa: F401
    else:
        import mcap.reader  # noqa: F401
    import_s = time.perf_counter() - t_import
    after_imports = _peak_rss_mib()
    t0 = time.perf_counter()
    extra = {}
    if kind == "bare-stream":
        n = _count_stream(log)
    elif kind == "bare-seeking":
        n = _count_seeking(log)
    else:
        n, extra = _ingest_once(kind, log, cache, jobs)
    wall = time.perf_counter() - t0
    return {"kind": kind, "seconds": wall, "import_seconds": import_s, "messages": n,
            "peak_rss_mb": _peak_rss_mib(), "rss_after_imports_mb": after_imports, **extra}


def _count_stream(log: str) -> int:
    """Message records, read with the mcap package's StreamReader in file order, CRCs on."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    with open(log, "rb") as fh:
        return sum(1 for r in StreamReader(fh, validate_crcs=True).records
                   if isinstance(r, Message))


def _count_seeking(log: str) -> int:
    """Messages, read with the indexed reader (log-time order)."""
    from mcap.reader import make_reader

    with open(log, "rb") as fh:
        return sum(1 for _ in make_reader(fh, validate_crcs=True).iter_messages())


def _ingest_once(kind: str, log: str, cache: str, jobs: int) -> tuple[int, dict]:
    """The whole ingest of ``log``: the messages it read, and the artifacts' sizes and the
    seconds spent in sound fits and LaserScan extraction (NaN with a process pool)."""
    import robust_irl_cli.logs.epochs as epochs_mod
    import robust_irl_cli.logs.scans as scans_mod
    from robust_irl_cli.settings import load_config
    from robust_irl_cli.stages.cache import Cache
    from robust_irl_cli.stages.ingest import ingest_logs, load_ingest

    parts = {"fits": 0.0, "scan_extraction": 0.0}

    def timed(mod, name, key):
        fn = getattr(mod, name)

        def wrapper(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                parts[key] += time.perf_counter() - t

        setattr(mod, name, wrapper)

    if jobs == 1:  # in-process only: a pool cannot pickle the timing wrappers
        timed(epochs_mod, "fit_range", "fits")  # sound_fit_batch.fit_sound_curves over the epochs
        timed(scans_mod, "extract_batch", "scan_extraction")  # rangefinder.extract_sightings
    else:
        parts = {"fits": float("nan"), "scan_extraction": float("nan")}
    source = "audio" if kind == "ingest-audio" else "intensity"
    cfg = load_config(ROOT / "configs" / "patrol.yaml",
                      OVERRIDES + [f"ingest.sound_source={source}"])
    entry = ingest_logs([log], cfg, Cache(cache), force=True, jobs=jobs)
    n = load_ingest(entry).meta["sources"][0]["health"]["messages_read"]
    return n, {"table_bytes": (Path(entry) / "epochs.csv").stat().st_size,
               "samples_bytes": (Path(entry) / "samples.npz").stat().st_size, **parts}


def _measure(kind: str, log: Path, cache: Path, jobs: int) -> dict:
    res = subprocess.run(
        [sys.executable, __file__, "--child", kind, str(log), str(cache), str(jobs)],
        capture_output=True, text=True, check=True, cwd=ROOT,
    )
    return json.loads(res.stdout.strip().splitlines()[-1])


def _machine() -> str:
    import mcap
    import numpy

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError):
        mem = float("nan")
    return (f"{cpu}, {os.cpu_count()} CPUs, {mem:.1f} GiB RAM, "
            f"{platform.system()} {platform.release()}, Python {platform.python_version()}, "
            f"numpy {numpy.__version__}, mcap {mcap.__version__}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=int, nargs="+", default=[30, 120])
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--workdir", type=Path,
                    default=Path(tempfile.gettempdir()) / "rirl-bench-ingest")
    ap.add_argument("--repeat", type=int, default=1, help="runs per measurement (the best is kept)")
    args = ap.parse_args(argv)
    args.workdir.mkdir(parents=True, exist_ok=True)
    print(f"machine: {_machine()}")
    print("log: patrol, Float32 intensity 100 Hz + int16 audio 16 kHz/512 + LaserScan 360 beams "
          f"30 Hz; ingest --jobs {args.jobs}")
    rows = []
    for minutes in args.minutes:
        epochs = int(minutes * 60 / 2.0)
        log = _simulated_log(args.workdir, minutes, epochs)
        results = {}
        for kind in ("bare-stream", "bare-seeking", "ingest-intensity", "ingest-audio"):
            runs = (_measure(kind, log, args.workdir / "cache", args.jobs)
                    for _ in range(args.repeat))
            results[kind] = min(runs, key=lambda r: r["seconds"])
        rows.append((minutes, log.stat().st_size, results))
        _print_measurements(minutes, epochs, log, results)
    if len(rows) >= 2:
        _print_growth(rows[0], rows[-1])


def _simulated_log(workdir: Path, minutes: int, epochs: int) -> Path:
    """The benchmark's log of ``minutes``, simulated unless ``workdir`` has it for this config."""
    import hashlib

    from robust_irl_cli.logs.simulate import SIMULATION_SECTIONS, write_log
    from robust_irl_cli.settings import load_config
    from robust_irl_cli.settings.schema import to_mapping

    full = to_mapping(load_config(ROOT / "configs" / "patrol.yaml", OVERRIDES))
    tag = hashlib.sha256(json.dumps({k: full[k] for k in SIMULATION_SECTIONS}, sort_keys=True)
                         .encode()).hexdigest()[:8]
    log = workdir / f"patrol_{minutes}min_{tag}.mcap"  # reused while the config is the same
    if not log.exists():
        t = time.perf_counter()
        write_log(load_config(ROOT / "configs" / "patrol.yaml", OVERRIDES), 0, log, epochs=epochs)
        print(f"simulated {log} ({log.stat().st_size / 2**20:.0f} MiB) in "
              f"{time.perf_counter() - t:.1f} s")
    return log


def _print_measurements(minutes: int, epochs: int, log: Path, results: dict) -> None:
    print(f"\n{minutes} min ({epochs} epochs, {log.stat().st_size / 2**20:.0f} MiB, "
          f"{results['bare-stream']['messages']} messages)")
    print(f"  {'measurement':<18}{'seconds':>9}{'msg/s':>11}{'peak RSS MiB':>14}"
          f"{'imports s':>11}")
    for kind, r in results.items():
        print(f"  {kind:<18}{r['seconds']:>9.2f}{r['messages'] / r['seconds']:>11.0f}"
              f"{r['peak_rss_mb']:>14.0f}{r['import_seconds']:>11.2f}")
    for kind in ("ingest-intensity", "ingest-audio"):
        r = results[kind]
        rest = r["seconds"] - r["fits"] - r["scan_extraction"]
        above = r["peak_rss_mb"] - r["rss_after_imports_mb"]
        print(f"  {kind}: {r['seconds'] / results['bare-stream']['seconds']:.2f}x bare-stream, "
              f"{r['seconds'] / results['bare-seeking']['seconds']:.2f}x bare-seeking "
              f"(of which sound fits {r['fits']:.2f} s, LaserScan extraction "
              f"{r['scan_extraction']:.2f} s, the rest {rest:.2f} s); "
              f"peak RSS {above:.0f} MiB above its imports' {r['rss_after_imports_mb']:.0f} MiB; "
              f"epochs.csv {r['table_bytes'] / 2**20:.2f} MiB, "
              f"samples.npz {r['samples_bytes'] / 2**20:.1f} MiB")


def _print_growth(first: tuple, last: tuple) -> None:
    """How peak memory and the artifacts grow from the shortest log to the longest."""
    (m0, _, r0), (m1, _, r1) = first, last
    for kind in ("ingest-intensity", "ingest-audio"):
        grow = r1[kind]["peak_rss_mb"] - r0[kind]["peak_rss_mb"]
        art = (r1[kind]["table_bytes"] + r1[kind]["samples_bytes"]
               - r0[kind]["table_bytes"] - r0[kind]["samples_bytes"]) / 2**20
        print(f"\npeak RSS growth {m0} -> {m1} min, {kind}: {grow:+.0f} MiB "
              f"(the artifacts themselves grow by {art:.0f} MiB)")


if __name__ == "__main__":
    if len(sys.argv) == 6 and sys.argv[1] == "--child":
        print(json.dumps(_child(sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]))))
    else:
        main()
