"""What the microphone's gains calibration identifies, with sound alone and fused with the
range finder (issue 13 item 3; docs/design.md, "Sensor gains learned with the reward").

Patrol logs of a robot twice as loud as configs/patrol.yaml says (k_move, k_turn, k_stop =
2, 1.2, 0.6 against 1, 0.6, 0.3) at several sound noise levels, learned by robust-IRL with
``sound.calibrate: true`` from sound alone and fused; per run the calibrated gains'
relative errors, the noise estimate, the ILE, the rounds and the seconds.

    python benchmarks/bench_calibration.py [--domain patrol|corridor] [--seeds 3]
        [--noises 0.02 0.1 0.3] [--epochs 400]

The corridor's learner only hears (no range finder: "fused" is not run there).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RIRL = [sys.executable, "-m", "robust_irl_cli"]
TRUE = {"k_move": 2.0, "k_turn": 1.2, "k_stop": 0.6}


def run(tmp: Path, config: str, seed: int, noise: float, epochs: int, observation: str
        ) -> dict:
    env = {**os.environ, "RIRL_CACHE_DIR": str(tmp / "cache")}
    log = tmp / f"loud-{seed}-{noise}.mcap"
    if not log.exists():
        subprocess.run([*RIRL, "simulate", "-c", config, "-o", str(log), "--seed", str(seed),
                        "--epochs", str(epochs), "-q", "--set", f"sound.noise_std={noise}",
                        *[a for k, v in TRUE.items() for a in ("--set", f"sound.{k}={v}")]],
                       check=True, env=env, capture_output=True)
    proc = subprocess.run([*RIRL, "learn", str(log), "-c", config, "-m", "robust", "--json",
                           "-q", "--observation", observation, "--set", "learn.bootstrap=0",
                           "--set", "sound.calibrate=true"],
                          check=True, env=env, capture_output=True, text=True)
    return json.loads(proc.stdout)[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domain", choices=["patrol", "corridor"], default="patrol")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--noises", type=float, nargs="+", default=[0.02, 0.1, 0.3])
    ap.add_argument("--epochs", type=int, default=400)
    args = ap.parse_args()
    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, python "
          f"{platform.python_version()}, load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    config = str(ROOT / "configs" / f"{args.domain}.yaml")
    observations = ("sound", "fused") if args.domain == "patrol" else ("sound",)
    print(f"{args.domain}, {args.epochs} epochs, true gains {TRUE}, configured 1/0.6/0.3; "
          f"{args.seeds} seeds per noise level")
    print("noise  observation  max |gain error| (per seed)        noise est.   ILE     "
          "rounds  s")
    with tempfile.TemporaryDirectory() as d:
        for noise in args.noises:
            for observation in observations:
                rows = [run(Path(d), config, seed, noise, args.epochs, observation)
                        for seed in range(1, args.seeds + 1)]
                err = [max(abs(r["sound_gains"][k] / v - 1) for k, v in TRUE.items())
                       for r in rows]
                cal = [r["sound_calibration"] for r in rows]
                print(f"{noise:<6} {observation:<12} "
                      f"{' '.join(f'{e:6.1%}' for e in err):<34} "
                      f"{np.mean([c['noise_std'] for c in cal]):<12.4f} "
                      f"{' '.join(format(r['ile'], '.3g') for r in rows):<8} "
                      f"{np.mean([c['rounds'] for c in cal]):<7.1f} "
                      f"{np.mean([c['seconds'] for c in cal]):.1f}", flush=True)
                worst = max(range(len(rows)), key=lambda i: err[i])
                print(f"       worst gains: {rows[worst]['sound_gains']}")


if __name__ == "__main__":
    main()
