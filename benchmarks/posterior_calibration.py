"""Calibration of the posterior's credible intervals where the model is right (issue 27,
item 2), and simulation-based calibration of the sampler (Talts et al. 2018).

Each dataset is drawn from the posterior's own prior and model: theta ~ N(0, s^2 I), the start
distribution ~ Dirichlet(1) on the patrol domain's starts, W windows of L epochs from the soft
policy, a noisy position sensor (``bootstrap_calibration.dataset``: each epoch reports the true
next state with probability q). ``irl.posterior.sample_posterior`` at the same prior scale
draws theta; per weight the script counts how many 95% credible intervals cover the true
theta (a calibrated interval: 90-99 of 100), the ranks of the truth among 99 thinned draws
(uniform on 0..99 when the sampler is right: a chi-square test over 10 bins), the
sampler's diagnostics, and its cost against one fit of the maximum.

    python benchmarks/posterior_calibration.py [--datasets 100] [--jobs 2] [--prior-scale 1]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bootstrap_calibration import dataset  # noqa: E402


def one(args) -> dict:
    seed, windows, epochs, q, scale = args
    from robust_irl_cli.irl.fit import robust_irl
    from robust_irl_cli.irl.posterior import PosteriorOptions, sample_posterior

    dom, le = dataset(seed, windows, epochs, q, draw_prior=scale)
    t0 = time.perf_counter()
    fit = robust_irl(dom.mdp, le)
    fit_s = time.perf_counter() - t0
    sample = sample_posterior(dom.mdp, le, fit.theta, PosteriorOptions(prior_scale=scale,
                                                                       seed=seed))
    draws = sample.draws
    lo, hi = np.quantile(draws, [0.025, 0.975], axis=0)
    pick = draws[np.linspace(0, len(draws) - 1, 99).astype(int)]
    return {"covers": (lo <= dom.theta_true) & (dom.theta_true <= hi),
            "rank": (pick < dom.theta_true).sum(axis=0), "width": hi - lo,
            "fit_seconds": fit_s, "seconds": sample.seconds, "rhat": sample.rhat.max(),
            "ess": sample.ess.min(), "converged": sample.converged,
            "evaluations": sample.evaluations}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", type=int, default=100)
    ap.add_argument("--windows", type=int, default=10)
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--q", type=float, default=0.5, help="the sensor's chance of the truth")
    ap.add_argument("--prior-scale", type=float, default=1.0)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    from scipy.stats import chisquare

    print(f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, python {platform.python_version()}, numpy {np.__version__}, "
          f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}", flush=True)
    print(f"patrol; {args.datasets} datasets, theta ~ N(0, {args.prior_scale:g}^2 I), p0 ~ "
          f"Dirichlet(1), {args.windows} windows x {args.epochs} epochs, position sensor q = "
          f"{args.q}", flush=True)
    jobs = [(seed, args.windows, args.epochs, args.q, args.prior_scale)
            for seed in range(args.datasets)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, jobs))
    cov = np.stack([r["covers"] for r in rows]).sum(axis=0)
    width = np.stack([r["width"] for r in rows]).mean(axis=0)
    ranks = np.stack([r["rank"] for r in rows])
    for k, name in enumerate(("moved_forward", "turned")):
        counts = np.bincount(ranks[:, k] // 10, minlength=10)
        print(f"  {name}: the 95% credible interval covers the truth in {cov[k]} of "
              f"{len(rows)} (mean width {width[k]:.3f}); ranks by tenths {counts.tolist()}, "
              f"chi-square p = {chisquare(counts).pvalue:.3f}")
    print(f"  sampler: {np.mean([r['seconds'] for r in rows]):.2f} s per dataset "
          f"({np.mean([r['evaluations'] for r in rows]):.0f} evaluations) against one fit's "
          f"{np.mean([r['fit_seconds'] for r in rows]):.2f} s; R-hat <= "
          f"{max(r['rhat'] for r in rows):.3f}, ESS >= {min(r['ess'] for r in rows):.0f}, "
          f"{sum(not r['converged'] for r in rows)} unconverged; wall "
          f"{time.perf_counter() - t0:.0f} s with {args.jobs} jobs")


if __name__ == "__main__":
    main()
