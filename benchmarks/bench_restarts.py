"""Does the fit reach the highest maximum on flat likelihoods, and what do restarts buy?

The corridor at sound noise 1.0 (``corridor_analysis.py``'s setting: 400 epochs, sound
only, the CLI's settings), the true reward swept over 8 directions of (moved_forward,
turned_around) on the unit circle, ``--seeds`` logs each; and the patrol (fused) at noise
0.1 and 0.5, ``--seeds`` logs each. Every log is fitted each of the ``--ways``: ``R`` is
``R`` restarts, all run (``learn.restarts``: extra starts ``theta ~ N(0, I)``, the best
objective wins; 0 is one start), ``R/P`` the same with ``learn.restart_patience = P`` (the
restarts stop once ``P`` starts in a row gain no more than 0.01 nats; the default is 4).
Each fit's penalised objective ``J = max_p0 log P(o | theta, p0) - W l2/2 |theta|^2``
is compared with the true reward's and with the best found by any count. Prints, per
way: the fits below the truth (a fit there stopped at a lower maximum than one the data
have), the fits more than 0.01 nats below the best, the ILE, the starts run and the seconds
per fit.

    python benchmarks/bench_restarts.py [--seeds 10] [--ways 0 2 4 4/2] [--jobs 1]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from robust_irl_cli.core.metrics import ile
from robust_irl_cli.domains import build_domain
from robust_irl_cli.inference.smoothing import prepare_emissions
from robust_irl_cli.irl.fit import robust_irl
from robust_irl_cli.irl.marginal import marginal_objective
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
from robust_irl_cli.stages.learn import fit_options, learning_data

ROOT = Path(__file__).resolve().parents[1]
NOISE = 1.0
BELOW = 1e-6  # nats: a fit this far under the truth's J counts as below it


def _config(direction: float | None, patrol_noise: float | None = None):
    """The corridor at ``direction`` (radians), or the patrol at ``patrol_noise``."""
    if patrol_noise is not None:
        return load_config(ROOT / "configs/patrol.yaml", [
            f"sound.noise_std={patrol_noise}", "simulate.epochs=400", "ingest.window=40"])
    return load_config(ROOT / "configs/corridor.yaml", [
        f"sound.noise_std={NOISE}", "simulate.epochs=400", "ingest.window=40",
        f"domain.reward.moved_forward={math.cos(direction):.12g}",
        f"domain.reward.turned_around={math.sin(direction):.12g}"])



def _point(args) -> dict:
    """Simulate and ingest one log; fit it each of the ways."""
    direction, patrol_noise, seed, ways, root = args
    cfg = _config(direction, patrol_noise)
    log = Path(root) / f"{direction}-{patrol_noise}-{seed}.mcap"
    write_log(cfg, seed, log)
    domain = build_domain(cfg.domain)
    mdp = domain.mdp
    data = learning_data(domain, load_ingest(ingest_logs([log], cfg, Cache(root))), cfg,
                         cfg.learn.observation)
    emissions = prepare_emissions(mdp, data.log_emissions)
    p0 = mdp.initial
    truth = marginal_objective(mdp, emissions, domain.theta_true, p0, cfg.learn.l2, p0 > 0)
    out = {"direction": direction, "patrol_noise": patrol_noise, "seed": seed,
           "j_true": truth.objective, "fits": {}}
    for way in ways:
        count, _, patience = way.partition("/")
        t0 = time.perf_counter()
        fit = robust_irl(mdp, emissions, replace(fit_options(cfg), restarts=int(count),
                                                 restart_patience=int(patience or 0)))
        out["fits"][way] = {"j": float(fit.objective[-1]),
                            "seconds": time.perf_counter() - t0,
                            "starts": len(fit.restart_objectives),
                            "ile": ile(mdp, domain.theta_true, fit.theta, domain.discount)}
    return out


def _summary(rows: list[dict], label: str) -> None:
    print(f"{label}: {len(rows)} logs")
    best = [max(f["j"] for f in r["fits"].values()) for r in rows]
    for way in rows[0]["fits"]:
        gaps = np.array([r["fits"][way]["j"] - r["j_true"] for r in rows])
        short = np.array([b - r["fits"][way]["j"] for r, b in zip(rows, best)])
        below = gaps < -BELOW
        print(f"  restarts {way}: below the truth's J in {below.sum()}"
              + (f" (by {', '.join(f'{-g:.3f}' for g in gaps[below])} nats)" if below.any()
                 else "")
              + f"; over 0.01 nats below the best in {(short > 0.01).sum()}"
              + (f" (by up to {short.max():.3f})" if (short > 0.01).any() else "")
              + "; mean ILE "
              f"{np.mean([r['fits'][way]['ile'] for r in rows]):.1f}; "
              f"{np.mean([r['fits'][way]['starts'] for r in rows]):.2f} starts, "
              f"{np.mean([r['fits'][way]['seconds'] for r in rows]):.2f} s per fit")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--ways", nargs="+", default=["0", "2", "4", "4/2"],
                    help="R (R restarts, all run) or R/P (patience P)")
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args()
    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, python "
          f"{platform.python_version()}, numpy {np.__version__}, load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    directions = [k * math.pi / 4 for k in range(8)]
    logs = ([(d, None) for d in directions] + [(None, 0.1), (None, 0.5)])
    with tempfile.TemporaryDirectory() as root, ProcessPoolExecutor(args.jobs) as pool:
        tasks = [(d, n, s, args.ways, root) for d, n in logs for s in range(args.seeds)]
        rows = list(pool.map(_point, tasks))
    corridor = [r for r in rows if r["patrol_noise"] is None]
    _summary(corridor, f"corridor, noise {NOISE}, 8 directions x {args.seeds} seeds")
    _summary([r for r in rows if r["patrol_noise"] is not None],
             f"patrol, noise 0.1 and 0.5, {args.seeds} seeds each")
    print(f"per log: J - J_true for restarts {', '.join(args.ways)}")
    for r in rows:
        where = (f"corridor {math.degrees(r['direction']):5.0f} deg" if r["patrol_noise"] is None
                 else f"patrol noise {r['patrol_noise']}")
        js = ", ".join(f"{f['j'] - r['j_true']:+.4f}" for f in r["fits"].values())
        print(f"  {where} seed {r['seed']}: {js}")


if __name__ == "__main__":
    main()
