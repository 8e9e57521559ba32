"""The corridor at sound noise 1.0: do the data favour the wrong reward, or does a fit stop
short? And does the baseline's edge there come from its bias matching the configured reward?

Part 1 (per seed, the noise sweep's setting: 400 epochs, sound only, the CLI's settings):
the profile log-likelihood ``max_p0 log P(o | theta, p0)`` and the penalised objective at
the true reward and at robust-IRL's fit, and both fits' ILE.

Part 2: the true reward swept over 8 directions of (moved_forward, turned_around) on the
unit circle, ``--seeds`` simulated logs each; the mean ILE of robust-IRL and of the most
likely trajectory baseline per direction.

    python benchmarks/corridor_analysis.py [--seeds 10] [--jobs 2]
"""

from __future__ import annotations

import argparse
import math
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from robust_irl_cli.domains import build_domain
from robust_irl_cli.inference.smoothing import prepare_emissions
from robust_irl_cli.irl.marginal import marginal_objective
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
from robust_irl_cli.stages.learn import learn, learning_data

ROOT = Path(__file__).resolve().parents[1]
NOISE = 1.0


def _config(direction: float | None = None):
    sets = [f"sound.noise_std={NOISE}", "simulate.epochs=400", "ingest.window=40"]
    if direction is not None:
        sets += [f"domain.reward.moved_forward={math.cos(direction):.12g}",
                 f"domain.reward.turned_around={math.sin(direction):.12g}"]
    return load_config(ROOT / "configs/corridor.yaml", sets)


def _point(args) -> dict:
    """Simulate, ingest and learn one (direction, seed); returns ILEs and likelihoods."""
    direction, seed, root = args
    cfg = _config(direction)
    cache = Cache(root)
    log = Path(root) / f"corridor-{direction}-{seed}.mcap"
    if not log.exists():
        write_log(cfg, seed, log)
    results = {r["method"]: r for r, _, _ in learn(log, cfg, ["robust", "mlt"], cache)}
    domain = build_domain(cfg.domain)
    data = learning_data(domain, load_ingest(ingest_logs([log], cfg, cache)), cfg,
                         cfg.learn.observation)
    emissions = prepare_emissions(domain.mdp, data.log_emissions)
    p0 = domain.mdp.initial

    def at(theta):
        return marginal_objective(domain.mdp, emissions, np.asarray(theta, float), p0,
                                  cfg.learn.l2, p0 > 0)

    fit = [results["robust"]["theta"][n] for n in domain.mdp.feature_names]
    true, learned = at(domain.theta_true), at(fit)
    return {"direction": direction, "seed": seed, "ile_robust": results["robust"]["ile"],
            "ile_mlt": results["mlt"]["ile"], "ll_true": true.log_likelihood,
            "ll_fit": learned.log_likelihood, "j_true": true.objective,
            "j_fit": learned.objective, "theta_fit": fit}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--plot", type=Path, help="write mean ILE against direction (PNG)")
    args = ap.parse_args()
    directions = [None] + [k * math.pi / 4 for k in range(8)]
    with tempfile.TemporaryDirectory() as root, ProcessPoolExecutor(args.jobs) as pool:
        tasks = [(d, s, root) for d in directions for s in range(args.seeds)]
        rows = list(pool.map(_point, tasks))
    print("part 1: the configured reward (1, -0.5), per seed")
    for r in (r for r in rows if r["direction"] is None):
        print(f"  seed {r['seed']}: log P(o) true {r['ll_true']:.3f}, fit {r['ll_fit']:.3f} "
              f"(fit - true {r['ll_fit'] - r['ll_true']:+.3f}; "
              f"penalised {r['j_fit'] - r['j_true']:+.3f}); "
              f"ILE robust {r['ile_robust']:.0f}, mlt {r['ile_mlt']:.0f}; theta_fit "
              f"({r['theta_fit'][0]:.2f}, {r['theta_fit'][1]:.2f})")
    print("part 2: true reward on the unit circle, mean ILE over seeds")
    for d in directions[1:]:
        sel = [r for r in rows if r["direction"] == d]
        print(f"  direction {math.degrees(d):5.0f} deg ({math.cos(d):+.2f}, {math.sin(d):+.2f}): "
              f"robust {np.mean([r['ile_robust'] for r in sel]):7.1f}, "
              f"mlt {np.mean([r['ile_mlt'] for r in sel]):7.1f}, "
              f"fit above truth in {sum(r['j_fit'] >= r['j_true'] - 1e-6 for r in sel)} of "
              f"{len(sel)}")
    if args.plot:
        _plot(rows, directions[1:], args.plot)


def _plot(rows, directions, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    degrees = [math.degrees(d) for d in directions]
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for key, label, style in (("ile_robust", "robust-IRL", "o-"),
                              ("ile_mlt", "most likely trajectory", "s--")):
        means = [np.mean([r[key] for r in rows if r["direction"] == d]) for d in directions]
        ax.plot(degrees, means, style, label=label)
    ax.set_xticks(degrees)
    ax.set_xticklabels([f"{g:.0f}\n({math.cos(d):+.1f}, {math.sin(d):+.1f})"
                        for g, d in zip(degrees, directions)], fontsize=7)
    ax.set_xlabel("true reward direction, degrees (moved_forward, turned_around)")
    ax.set_ylabel(f"mean ILE over {sum(r['direction'] == directions[0] for r in rows)} logs")
    ax.set_title(f"Corridor, sound only, noise {NOISE}: ILE against the true reward")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)


if __name__ == "__main__":
    main()
