"""Sound curve fits per second for 100 and 1000 samples per epoch.

Each epoch is a random one-cell move (or hover) 1-15 m from the listener,
observed over a random 30% window with additive noise at 5% of the peak.
Run: python benchmarks/bench_sound_fit.py [--epochs N]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from robust_irl_cli.sensors.sound import curve_intensity, motion_curve
from robust_irl_cli.sensors.sound_fit import fit_sound_curve

MOVES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [0.0, 0.0]])


def make_epochs(rng: np.random.Generator, n_epochs: int, n_samples: int):
    listener = np.array([0.5, -0.5])
    out = []
    while len(out) < n_epochs:
        p0 = rng.integers(-10, 11, size=2) + 0.5
        p1 = p0 + MOVES[rng.integers(len(MOVES))]
        if not (1.0 <= min(np.linalg.norm(p0 - listener), np.linalg.norm(p1 - listener)) <= 15.0):
            continue
        truth = motion_curve(p0, p1, listener)
        tau = rng.uniform(0.0, 0.7) + 0.3 * np.arange(n_samples) / n_samples
        peak = float(np.max(curve_intensity(np.linspace(0, 1, 101), truth, 1.0)))
        intensity = curve_intensity(tau, truth, 1.0) + 0.05 * peak * rng.normal(size=n_samples)
        out.append((tau, intensity))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=2000, help="epochs per sample count")
    args = ap.parse_args()
    print(f"platform: {platform.platform()}")
    print(f"python: {platform.python_version()}  numpy: {np.__version__}")
    print(f"cpu count: {os.cpu_count()}  processor: {platform.processor() or platform.machine()}")
    rng = np.random.default_rng(0)
    for n_samples in (100, 1000):
        epochs = make_epochs(rng, args.epochs, n_samples)
        fit_sound_curve(*epochs[0], 1.0)  # warm up
        t0 = time.perf_counter()
        ok = sum(fit_sound_curve(tau, i, 1.0).ok for tau, i in epochs)
        dt = time.perf_counter() - t0
        print(
            f"{n_samples:5d} samples/epoch: {len(epochs) / dt:8.0f} fits/s "
            f"({1e3 * dt / len(epochs):.3f} ms/fit, {ok}/{len(epochs)} ok)"
        )


if __name__ == "__main__":
    main()
