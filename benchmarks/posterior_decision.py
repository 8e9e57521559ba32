"""The decision in the numbers (issue 27): the posterior mean's policy against the
likelihood's maximum and the most likely trajectory baseline.

Settings (each log simulated with its own seed, so the logs are independent):

* corridor: sound noise 0.5, 0.8, 1.0; the true reward on 8 directions of
  (moved_forward, turned_around) on the unit circle; ``--logs`` logs per direction (400 epochs,
  windows of 40, sound only, as ``corridor_analysis.py``);
* patrol: sound noise 0.3, 0.5, 0.8, 1.0 at the configured reward (1, -0.5), fused;
* zones: the patrol with a third weight ``in_zone:north`` (-0.3), noise 0.5.

Per log: robust-IRL's maximum and the baseline through ``rirl learn``'s stage
(``learn.estimate=map``, no bootstrap), then posterior draws at each ``--prior-scales``
from the same emissions. Prints the mean ILE of each with a 95% interval over logs
(mean -+ 1.96 sd / sqrt(n)), the posterior mean's better / worse / tied logs against the
maximum, the sampler's cost against the fit's, its R-hat and ESS, and the policy stability.

    python benchmarks/posterior_decision.py [--logs 5] [--jobs 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from robust_irl_cli.core.metrics import score
from robust_irl_cli.core.planning import value_iteration
from robust_irl_cli.domains import build_domain
from robust_irl_cli.inference.smoothing import prepare_emissions
from robust_irl_cli.irl.decision import posterior_decision
from robust_irl_cli.irl.posterior import PosteriorOptions, sample_posterior
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
from robust_irl_cli.stages.learn import learn, learning_data

ROOT = Path(__file__).resolve().parents[1]
COMMON = ["learn.bootstrap=0", "learn.estimate=map"]


def settings(logs: int) -> list[tuple[str, str, list[str], int]]:
    """``(setting, config file, --set list, seed)`` of every log."""
    out = []
    for noise in (0.5, 0.8, 1.0):
        for d in range(8):
            a = d * math.pi / 4
            sets = [f"sound.noise_std={noise}", "simulate.epochs=400", "ingest.window=40",
                    f"domain.reward.moved_forward={math.cos(a):.12g}",
                    f"domain.reward.turned_around={math.sin(a):.12g}"]
            out += [(f"corridor noise {noise}", "corridor.yaml", sets, 1000 * d + s)
                    for s in range(logs)]
    for noise in (0.3, 0.5, 0.8, 1.0):
        out += [(f"patrol noise {noise}", "patrol.yaml", [f"sound.noise_std={noise}"], s)
                for s in range(logs)]
    zones = ["sound.noise_std=0.5", "domain.patrol.zones={north: [0, 5, 15, 6]}",
             "domain.reward.in_zone:north=-0.3"]
    out += [("patrol zones noise 0.5", "patrol.yaml", zones, s) for s in range(logs)]
    return out


def one_log(args) -> dict:
    setting, config, sets, seed, root, scales = args
    cfg = load_config(ROOT / "configs" / config, sets + COMMON)
    cache = Cache(Path(root) / "cache")
    log = Path(root) / f"{setting.replace(' ', '-')}-{seed}.mcap"
    write_log(cfg, seed, log)
    res = {r["method"]: r for r, _, _ in learn(log, cfg, ["robust", "mlt"], cache)}
    domain = build_domain(cfg.domain)
    data = learning_data(domain, load_ingest(ingest_logs([log], cfg, cache)), cfg,
                         cfg.learn.observation)
    mdp, names = domain.mdp, domain.mdp.feature_names
    truth = np.array([res["robust"]["theta_true"][n] for n in names])
    theta_map = np.array([res["robust"]["theta"][n] for n in names])
    em = prepare_emissions(mdp, data.log_emissions)
    row = {"setting": setting, "seed": seed, "ile_map": res["robust"]["ile"],
           "ile_mlt": res["mlt"]["ile"], "fit_seconds": res["robust"]["seconds"]}
    for s in scales:
        sample = sample_posterior(mdp, em, theta_map, PosteriorOptions(prior_scale=s,
                                                                       seed=seed))
        decision = posterior_decision(
            sample.draws, lambda t: value_iteration(mdp, t, domain.discount).policy)
        row[f"s{s}"] = {"ile": score(mdp, truth, decision.theta, domain.discount).ile,
                        "seconds": sample.seconds, "evaluations": sample.evaluations,
                        "rhat": float(np.max(sample.rhat)), "ess": float(np.min(sample.ess)),
                        "converged": sample.converged, "stability": decision.stability}
    return row


def summarise(rows: list[dict], scales: list[float]) -> None:
    def ci(x):
        x = np.asarray(x, dtype=float)
        half = 1.96 * x.std(ddof=1) / math.sqrt(len(x)) if len(x) > 1 else float("nan")
        return f"{x.mean():7.1f} [{x.mean() - half:6.1f}, {x.mean() + half:6.1f}]"

    for setting in dict.fromkeys(r["setting"] for r in rows):
        sel = [r for r in rows if r["setting"] == setting]
        print(f"{setting} ({len(sel)} logs)")
        print(f"  map      {ci([r['ile_map'] for r in sel])}")
        print(f"  mlt      {ci([r['ile_mlt'] for r in sel])}")
        for s in scales:
            pm = [r[f"s{s}"] for r in sel]
            d = np.array([p["ile"] for p in pm]) - np.array([r["ile_map"] for r in sel])
            cost = np.mean([p["seconds"] for p in pm]) / np.mean([r["fit_seconds"] for r in sel])
            print(f"  mean s={s:<5g}{ci([p['ile'] for p in pm])}  better/worse/tie "
                  f"{int((d < -1e-9).sum())}/{int((d > 1e-9).sum())}/"
                  f"{int((abs(d) <= 1e-9).sum())}  cost {cost:4.1f} fits "
                  f"({np.mean([p['seconds'] for p in pm]):.1f} s)  R-hat <= "
                  f"{max(p['rhat'] for p in pm):.3f}  ESS >= {min(p['ess'] for p in pm):.0f}  "
                  f"unconverged {sum(not p['converged'] for p in pm)}  stability "
                  f"{np.mean([p['stability'] for p in pm]):.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=5, help="logs per direction or noise level")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--prior-scales", type=float, nargs="+", default=[3.0, 10.0, 30.0])
    ap.add_argument("--only", help="run only settings whose name starts with this")
    ap.add_argument("--json", type=Path, help="also write every log's row here")
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}, load {os.getloadavg()[0]:.1f}")
    todo = [t for t in settings(args.logs) if not args.only or t[0].startswith(args.only)]
    with tempfile.TemporaryDirectory() as root, ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one_log, [(*t, root, args.prior_scales) for t in todo]))
    summarise(rows, args.prior_scales)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
