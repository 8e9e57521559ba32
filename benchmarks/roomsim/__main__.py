"""``python -m benchmarks.roomsim --scene hallway --seed 1 --minutes 12 --out DIR``

Renders the scene's patrol for each seed and writes, under DIR, for ``<scene>-s<seed>``:
``-audio.mcap`` (raw audio) and/or ``-intensity.mcap`` (the sound level) with a rirl config
``.yaml`` beside each, and ``.truth.json`` / ``.truth.npz``. The room's reverberation tails
are shared by the seeds of one call (the same room). Prints one JSON line per seed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from . import render, write


def parse(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.roomsim", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="hallway", help="scenes/<scene>.yaml (hallway, office)")
    ap.add_argument("--seed", type=int, nargs="+", default=[1])
    ap.add_argument("--minutes", type=float, default=12.0)
    ap.add_argument("--epoch-seconds", type=float, default=2.0)
    ap.add_argument("--variant", choices=["audio", "intensity", "both"], default="both")
    ap.add_argument("--rays", type=int, default=None, help="ray tracing rays (scene's default)")
    ap.add_argument("--out", type=Path, required=True)
    return ap.parse_args(argv)


def rt60_points(domain, run: render.Drive, count: int = 8) -> np.ndarray:
    """``count`` cell centres the patrol visits, spread along the run."""
    cells = list(dict.fromkeys(run.states[:-1].tolist()))
    idx = np.linspace(0, len(cells) - 1, min(count, len(cells))).round().astype(int)
    pts = domain.geometry.positions[[cells[i] for i in idx]]
    return np.unique(pts, axis=0)


def render_seed(scene, domain, room, seed: int, args) -> dict:
    """Drive, render and write one seed's logs; returns its summary."""
    t_start = time.process_time()
    epochs = int(round(args.minutes * 60 / args.epoch_seconds))
    run = render.drive(scene, domain, epochs, args.epoch_seconds, seed)
    audio = render.render(scene, room, run, seed)
    rt = render.measure_rt60(room, rt60_points(domain, run))
    base = args.out / f"{scene.name}-s{seed}"
    variants = ["audio", "intensity"] if args.variant == "both" else [args.variant]
    logs = {}
    for variant in variants:
        log = Path(f"{base}-{variant}.mcap")
        rng_lidar = render.streams(seed)[4]  # the same scans in both variants
        counts = write.write_mcap(log, scene, domain, run, audio, variant, rng_lidar)
        cfg = write.user_config(scene, domain, log.name, variant, args.epoch_seconds)
        write.write_config(log.with_suffix(".yaml"), cfg,
                           f"rirl config for {log.name} (benchmarks/roomsim, scene {scene.name}, "
                           f"seed {seed}).\nThe map comes from the log's /map; the reward is the "
                           "true one, for scoring only.")
        logs[variant] = {"path": log.name, "bytes": log.stat().st_size, "messages": counts}
    extra = {"rt60_s": {"points": rt60_points(domain, run).tolist(), "values": rt,
                        "median": float(np.median(rt))}, "logs": logs}
    write.write_truth(base, scene, domain, run, audio, seed, extra)
    law = json.loads(Path(f"{base}.truth.json").read_text())["distance_law"]
    return {"scene": scene.name, "seed": seed, "epochs": epochs,
            "rt60_median_s": round(float(np.median(rt)), 3),
            "rt60_range_s": [round(min(rt), 3), round(max(rt), 3)],
            "distance_exponent_los": round(law["los"]["exponent"], 3),
            "distance_exponent_all": round(law["all"]["exponent"], 3),
            "floor_dbfs": round(law["floor_dbfs"], 1), "clipped": audio.clipped,
            "logs": {k: v["bytes"] for k, v in logs.items()},
            "cpu_s": round(time.process_time() - t_start, 1)}


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    over = {"room": {"rays": args.rays}} if args.rays else None
    scene = render.load_scene(args.scene, over)
    domain = render.build(scene)
    room = render.RoomModel(domain, scene.acoustics)
    args.out.mkdir(parents=True, exist_ok=True)
    for seed in args.seed:
        print(json.dumps(render_seed(scene, domain, room, seed, args)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
