"""Robust-IRL on room-acoustics logs (benchmarks/roomsim): does the learned model find the
patroller, and does it learn its loop?

For every ``{scene}-s{seed}.truth.json`` in ``--logs`` and each sound variant (``intensity``:
a sound-level node's Float32 mean square per chunk; ``audio``: raw S16LE audio, reduced to
the same mean squares by ingest), it runs ``rirl learn LOG -c LOG.yaml -m robust`` with the
sound model ``ideal`` (k / r^2 with additive noise, calibrated with the reward: the previous
release's best), ``room`` (``sound.model: room``, its outlier share learned) or
``room-no-outliers`` (``sound.outliers: 0``, the previous release's room), each in its own
cache, then scores the
learn entry with ``benchmarks.roomsim.score``: the share of epochs whose most probable cell
(the learned model's smoothed posterior) is the true one, over all and over the sighted
epochs, whether the learned greedy loop is the true one from every state the patroller
visited, and the ILE against the true reward.

    python benchmarks/bench_roomsim.py --jobs 2                   # every log found
    python benchmarks/bench_roomsim.py --logs tests/data/roomsim --variants intensity
    python benchmarks/bench_roomsim.py --variants intensity --models room --diagnose

Render the logs first (``python -m benchmarks.roomsim --scene hallway --seed 1 2 3 --minutes
12 --out benchmarks/roomsim/logs``, and ``--scene office``; needs ``pip install
'.[roomsim]'``). Prints one row per run, the means per model, and the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
MODELS = {"ideal": [], "room": ["--set", "sound.model=room"],
          # without the outlier component (sensors/sound_outliers.py): the previous release's
          "room-no-outliers": ["--set", "sound.model=room", "--set", "sound.outliers=0"]}


def _run(job: tuple[Path, str, str, Path, bool]) -> dict:
    truth_path, variant, model, cache, diagnose = job
    stem = truth_path.name.replace(".truth.json", "")
    log = truth_path.parent / f"{stem}-{variant}.mcap"
    cfg = truth_path.parent / f"{stem}-{variant}.yaml"
    env = {**os.environ, "RIRL_CACHE_DIR": str(cache / f"{stem}-{variant}-{model}")}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "robust_irl_cli", "learn", str(log), "-c",
                           str(cfg), "-m", "robust", "--set", "learn.bootstrap=0", "-q",
                           "--json", *MODELS[model]], capture_output=True, text=True, env=env)
    seconds = time.perf_counter() - t0
    row = {"log": stem, "variant": variant, "model": model, "seconds": round(seconds, 1)}
    if proc.returncode != 0:
        return {**row, "error": proc.stderr.strip().splitlines()[-1:]}
    from benchmarks.roomsim.score import score

    s = score(truth_path, Path(env["RIRL_CACHE_DIR"]) / "learn")
    return {**row, "hit": s["cell"]["hit"], "hit_sighted": s["cell"]["hit_sighted"],
            "chance": s["cell"]["chance"], "true_loop": s["route"]["true_loop"],
            "loop_from": f"{s['route']['true_loop_from']}/{s['route']['states']}",
            "ile": s["ile"], "theta": s["theta"],
            **({"diagnosis": _diagnosis(truth_path, Path(env["RIRL_CACHE_DIR"]) / "learn")}
               if diagnose and model != "ideal" else {})}


def _diagnosis(truth_path: Path, learn: Path) -> dict:
    """``benchmarks.roomsim.diagnose``'s figures the table prints."""
    from benchmarks.roomsim.diagnose import diagnose

    d = diagnose(truth_path, learn)
    o = d["objective"]
    return {"veto_learned": d["veto"]["learned"],
            "veto_at_truth": d["veto"]["room_alone_at_true_motions"],
            **{f"{room}_{sensor}": d["ceiling"][room][sensor]["hit"]
               for room in ("room_alone", "room_outliers") for sensor in ("fused", "sound",
                                                                           "range")},
            "dj_alone": o["room_alone"] - o["learned"],
            "dj_outliers": o["room_outliers"] - o["learned"]}


def _diagnosis_table(rows: list[dict]) -> str:
    lines = ["diagnosis (benchmarks/roomsim/diagnose.py): veto = epochs whose true motion lies "
             ">12 nats below the best, under the calibrated room and the room alone at the "
             "true motions; cell under a sharp true policy with the room fitted at the true "
             "motions, alone and with outliers (fused/sound/range); dJ = J there less J at "
             "the calibrated room",
             f"{'log':<11} {'sound':<9} {'model':<16} {'veto':>11} {'alone f/s/r':>17} "
             f"{'outliers f/s/r':>17} {'dJ alone':>9} {'dJ outl.':>9}"]
    for r in rows:
        d = r.get("diagnosis")
        if not d:
            continue
        alone = "/".join(f"{d[f'room_alone_{k}']:.0%}" for k in ("fused", "sound", "range"))
        outl = "/".join(f"{d[f'room_outliers_{k}']:.0%}" for k in ("fused", "sound", "range"))
        lines.append(f"{r['log']:<11} {r['variant']:<9} {r['model']:<16} "
                     f"{d['veto_learned']:>5.1%}/{d['veto_at_truth']:<5.1%} {alone:>17} "
                     f"{outl:>17} {d['dj_alone']:>9.1f} {d['dj_outliers']:>9.1f}")
    return "\n".join(lines)


def _table(rows: list[dict]) -> str:
    lines = [f"{'log':<11} {'sound':<9} {'model':<5} {'cell':>6} {'sighted':>8} {'loop':>7} "
             f"{'ILE':>7} {'s':>6}"]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['log']:<11} {r['variant']:<9} {r['model']:<5} error: {r['error']}")
            continue
        lines.append(f"{r['log']:<11} {r['variant']:<9} {r['model']:<5} {r['hit']:>6.1%} "
                     f"{r['hit_sighted']:>8.1%} {r['loop_from']:>7} {r['ile']:>7.1f} "
                     f"{r['seconds']:>6.1f}")
    return "\n".join(lines)


def _means(rows: list[dict]) -> str:
    out = []
    for model in MODELS:
        ok = [r for r in rows if r["model"] == model and "error" not in r]
        if not ok:
            continue
        n = len(ok)
        out.append(f"{model}: {n} runs, cell {sum(r['hit'] for r in ok) / n:.1%} (min "
                   f"{min(r['hit'] for r in ok):.1%}), sighted "
                   f"{sum(r['hit_sighted'] for r in ok) / n:.1%} (min "
                   f"{min(r['hit_sighted'] for r in ok):.1%}), true loop in "
                   f"{sum(r['true_loop'] for r in ok)}/{n}, ILE 0 in "
                   f"{sum(r['ile'] == 0 for r in ok)}/{n}")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", type=Path, default=ROOT / "benchmarks" / "roomsim" / "logs")
    ap.add_argument("--variants", nargs="+", default=["intensity", "audio"])
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json", type=Path, help="also write the rows to this file")
    ap.add_argument("--diagnose", action="store_true",
                    help="also run benchmarks/roomsim/diagnose.py on every room-model run")
    args = ap.parse_args(argv)
    truths = sorted(args.logs.glob("*.truth.json"))
    if not truths:
        raise SystemExit(f"{args.logs}: no *.truth.json (render the logs first: see --help)")
    with tempfile.TemporaryDirectory(prefix="bench-roomsim-") as tmp:
        jobs = [(t, v, m, Path(tmp), args.diagnose)
                for t in truths for v in args.variants for m in args.models
                if (t.parent / t.name.replace(".truth.json", f"-{v}.mcap")).is_file()]
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            rows = list(pool.map(_run, jobs))
        wall = time.perf_counter() - t0
    print(_table(rows))
    print(_means(rows))
    if args.diagnose:
        print(_diagnosis_table(rows))
    print(f"{len(rows)} runs in {wall:.0f} s with {args.jobs} jobs on {platform.node()} "
          f"({platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}, "
          f"Python {platform.python_version()})")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
