"""Whole robust-IRL fits: time in E-step equivalents, and how close each ends to the maximum.

Two parts, each printing the machine it ran on:

* ``--patrol`` (default): the bundled 30-minute patrol log (``data/patrol.mcap``, ingested
  into a temporary cache). One exact E-step (``smooth`` at the fit's start) is timed (best
  of 5); each whole fit is timed once, in the same run, and reported in seconds and in
  E-step equivalents (fit time / E-step time), with its E-steps, iterations and final
  penalised objective ``J = log P(o) - W l2/2 |theta|^2``: L-BFGS from one start, the
  default (L-BFGS from theta = 0 and four restarts), EM from one start.
* ``--flat``: corridor logs at sound noise 4x the loudest reading (the flat likelihoods
  where EM stopped 0.17-0.56 nats short), 320 epochs, several seeds, the CLI's settings.
  The fit from one start at theta = 0, and the default fit (that start and its restarts),
  against the best of four single starts (0, the truth, (2, -2), (-2, 2)), each at its own
  learned start distribution.

    python benchmarks/bench_fit.py [--patrol] [--flat --seeds 6]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from robust_irl_cli.core.planning import soft_backup
from robust_irl_cli.domains import build_domain
from robust_irl_cli.inference.smoothing import prepare_emissions, smooth
from robust_irl_cli.irl.fit import robust_irl
from robust_irl_cli.irl.options import FitOptions
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
from robust_irl_cli.stages.learn import fit_options, learning_data

ROOT = Path(__file__).resolve().parents[1]


def machine() -> str:
    return (f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
            f"{os.cpu_count()} CPUs, python {platform.python_version()}, numpy {np.__version__}, "
            f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


def log_emissions(cfg, log: Path, cache: Cache):
    domain = build_domain(cfg.domain)
    data = learning_data(domain, load_ingest(ingest_logs([log], cfg, cache)), cfg,
                         cfg.learn.observation)
    return domain, data


def patrol(cache: Cache) -> None:
    cfg = load_config(ROOT / "configs/patrol.yaml")
    domain, data = log_emissions(cfg, ROOT / "data/patrol.mcap", cache)
    mdp, le = domain.mdp, data.log_emissions
    w, length, _ = le.shape
    print(f"patrol log: S={mdp.num_states} A={mdp.num_actions} nnz={mdp.nnz}, W={w} x L={length}")
    policy = soft_backup(mdp, np.zeros(mdp.num_features), length).policy
    prepared = prepare_emissions(mdp, le)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        smooth(mdp, policy, prepared, transition_counts=False)
        times.append(time.perf_counter() - t0)
    estep = min(times)
    print(f"  one exact E-step (smooth, factors prepared): {estep:.4f} s (best of 5)")
    base = fit_options(cfg)
    one = FitOptions.from_mapping({**base.__dict__, "restarts": 0})
    for name, options in (("lbfgs, one start", one),
                          (f"lbfgs, the default (up to {base.restarts} restarts, patience "
                           f"{base.restart_patience})", base),
                          ("em, exact M-step, one start", FitOptions.from_mapping(
                              {**one.__dict__, "optimizer": "em"}))):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fit = robust_irl(mdp, le, options)
        total = time.perf_counter() - t0
        print(f"  {name}: {total:.2f} s = {total / estep:.1f} E-step equivalents, "
              f"{fit.evaluations} E-steps, {fit.iterations} iterations, converged "
              f"{fit.converged}, {len(fit.restart_objectives)} starts run, J "
              f"{fit.objective[-1]:.4f}, theta "
              f"{np.array2string(fit.theta, precision=3)}")


def flat(cache: Cache, seeds: int, noise: float, epochs: int) -> None:
    cfg = load_config(ROOT / "configs/corridor.yaml", [f"sound.noise_std={noise}"])
    default = fit_options(cfg)
    options = FitOptions.from_mapping({**default.__dict__, "restarts": 0})
    print(f"corridor at sound noise {noise} (4x the loudest reading), {epochs} epochs, "
          f"l2 {options.l2}, optimizer {options.resolved_optimizer}")
    gaps = []
    for seed in range(seeds):
        from robust_irl_cli.logs.simulate import write_log

        log = Path(cache.root) / f"corridor-{seed}.mcap"
        write_log(cfg, seed, log, epochs=epochs)
        domain, data = log_emissions(cfg, log, cache)
        starts = {"0": np.zeros(2), "truth": domain.theta_true, "(2,-2)": np.array([2.0, -2.0]),
                  "(-2,2)": np.array([-2.0, 2.0])}
        finals = {}
        for name, theta0 in starts.items():
            t0 = time.perf_counter()
            fit = robust_irl(domain.mdp, data.log_emissions, options, theta0=theta0)
            finals[name] = (fit.objective[-1], fit.evaluations, time.perf_counter() - t0,
                            fit.theta)
        best = max(v[0] for v in finals.values())
        t0 = time.perf_counter()
        fit = robust_irl(domain.mdp, data.log_emissions, default)
        seconds = time.perf_counter() - t0
        gaps.append((best - finals["0"][0], best - fit.objective[-1]))
        print(f"  seed {seed}: from 0 J {finals['0'][0]:.4f} ({finals['0'][1]} E-steps, "
              f"{finals['0'][2]:.2f} s, theta {np.array2string(finals['0'][3], precision=2)}); "
              f"best of 4 starts {best:.4f}; gap {gaps[-1][0]:.2e} nats; the default "
              f"({len(fit.restart_objectives)} starts) J {fit.objective[-1]:.4f} "
              f"({seconds:.2f} s), "
              f"gap {gaps[-1][1]:.2e}")
    one, dflt = np.array(gaps).max(axis=0)
    print(f"  largest gap below the best start over {seeds} seeds: one start {one:.2e} nats, "
          f"the default {dflt:.2e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--patrol", action="store_true")
    ap.add_argument("--flat", action="store_true")
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--noise", type=float, default=1.24)
    ap.add_argument("--epochs", type=int, default=320)
    args = ap.parse_args()
    print(machine())
    with tempfile.TemporaryDirectory() as tmp:
        cache = Cache(tmp)
        if args.patrol or not args.flat:
            patrol(cache)
        if args.flat:
            flat(cache, args.seeds, args.noise, args.epochs)


if __name__ == "__main__":
    main()
