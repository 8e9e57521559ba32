"""Calibration of the bootstrap intervals where the model is right (issue: "How sure is the
learned reward?").

Each dataset is sampled through the API from the MaxEnt model itself: W windows of L epochs
drawn from the soft policy of the true reward on the patrol domain (configs/patrol.yaml,
theta_true = (1, -0.5)), starts from the domain's start distribution, observed through a
noisy position sensor (each epoch reports the true next state with probability q, else a
uniformly random state: ``e(s, a, s') = q [s' = o] + (1 - q) / S``, the exact likelihood).
Robust-IRL (the default fit, ridge ``--l2`` per window) learns theta; the bootstrap over
windows (``--resamples`` refits) gives the 95% intervals (the default t interval); the
script counts, per weight, how many of the datasets' intervals cover the truth (a
calibrated interval: 90-99 of 100), with the intervals' mean width and the bootstrap's
cost; and how many the refits' percentiles and the basic interval ``2 theta_hat - (high,
low)`` from the same refits cover.

    python benchmarks/bootstrap_calibration.py [--datasets 100] [--resamples 100] [--jobs 2]
        [--first-seed 0]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def dataset(seed: int, windows: int, epochs: int, q: float, draw_prior: float | None = None):
    """``(domain, log_emissions (W, L, nnz))`` of one dataset drawn from the soft policy. With
    ``draw_prior = s``, theta is first drawn from ``N(0, s^2 I)`` and the start distribution
    from ``Dirichlet(1)`` on the domain's starts (the posterior's prior): the domain returned
    carries them (``theta_true``, ``mdp.initial``)."""
    from robust_irl_cli.core.planning import soft_backup
    from robust_irl_cli.core.rollout import sample_trajectories
    from robust_irl_cli.domains import build_domain
    from robust_irl_cli.settings import load_config

    dom = build_domain(load_config(ROOT / "configs" / "patrol.yaml").domain)
    rng = np.random.default_rng(seed)
    if draw_prior is not None:
        theta = rng.normal(scale=draw_prior, size=dom.mdp.num_features)
        p0 = np.zeros(dom.mdp.num_states)
        allowed = dom.mdp.initial > 0
        p0[allowed] = rng.dirichlet(np.ones(int(allowed.sum())))
        dom = dataclasses.replace(dom, mdp=dom.mdp.with_initial(p0), theta_true=theta)
    mdp = dom.mdp
    policy = soft_backup(mdp, dom.theta_true, epochs).policy
    traj = sample_trajectories(mdp, policy, windows, rng)
    s_count = mdp.num_states
    noisy = rng.random(traj.states[:, 1:].shape) >= q
    reported = np.where(noisy, rng.integers(0, s_count, size=noisy.shape), traj.states[:, 1:])
    s_next = mdp.support()[2]
    like = (1 - q) / s_count + q * (s_next[None, None, :] == reported[..., None])
    return dom, np.log(like)


def one(args) -> dict:
    """Fit and bootstrap one dataset; coverage and width per weight, seconds."""
    seed, windows, epochs, q, l2, resamples = args
    from robust_irl_cli.irl.bootstrap import BootstrapOptions, covers, percentile_interval
    from robust_irl_cli.irl.methods import bootstrap_method, run_method
    from robust_irl_cli.irl.options import FitOptions

    dom, le = dataset(seed, windows, epochs, q)
    opts = FitOptions(l2=l2)
    t0 = time.perf_counter()
    out = run_method(dom.mdp, le, "robust", opts)
    fit_s = time.perf_counter() - t0
    boot = bootstrap_method(dom.mdp, le, "robust", opts, out, dom.discount,
                            BootstrapOptions(resamples=resamples, seed=seed))  # t intervals
    truth = dom.theta_true
    # from the same refits: their percentiles (the previous release's interval) and the
    # basic interval 2 theta_hat - (high, low), which reflects the refits' bias about the
    # estimate (the ridge's pull toward 0) back onto the estimate
    p_lo, p_hi = percentile_interval(boot.theta_draws, 0.95)
    basic = (2 * out.theta - p_hi <= truth) & (truth <= 2 * out.theta - p_lo)
    return {"t": covers(boot, truth), "t_width": boot.theta_high - boot.theta_low,
            "covers": (p_lo <= truth) & (truth <= p_hi), "width": p_hi - p_lo,
            "basic": basic,
            "fit_seconds": fit_s, "boot_seconds": boot.seconds, "unconverged": boot.unconverged,
            "stability": boot.stability, "converged": out.converged}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", type=int, default=100)
    ap.add_argument("--resamples", type=int, default=100)
    ap.add_argument("--windows", type=int, default=20)
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--q", type=float, default=0.5, help="the sensor's chance of the truth")
    ap.add_argument("--l2", type=float, default=0.01, help="ridge per window (the default)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--first-seed", type=int, default=0,
                    help="datasets are seeds first-seed, first-seed + 1, ...")
    args = ap.parse_args()
    print(f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, python {platform.python_version()}, numpy {np.__version__}, "
          f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}", flush=True)
    print(f"patrol, theta_true (moved_forward, turned) = (1, -0.5); {args.datasets} datasets of "
          f"{args.windows} windows x {args.epochs} epochs from the soft policy, position sensor "
          f"q = {args.q}; ridge {args.l2} per window; {args.resamples} refits per dataset; "
          f"95% intervals: t (the default), percentile and basic", flush=True)
    jobs = [(seed, args.windows, args.epochs, args.q, args.l2, args.resamples)
            for seed in range(args.first_seed, args.first_seed + args.datasets)]
    t0 = time.perf_counter()
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(one, jobs))
    else:
        rows = [one(j) for j in jobs]
    wall = time.perf_counter() - t0
    cov = np.stack([r["covers"] for r in rows]).sum(axis=0)
    basic = np.stack([r["basic"] for r in rows]).sum(axis=0)
    width = np.stack([r["width"] for r in rows]).mean(axis=0)
    t_cov = np.stack([r["t"] for r in rows]).sum(axis=0)
    t_width = np.stack([r["t_width"] for r in rows]).mean(axis=0)
    for k, name in enumerate(("moved_forward", "turned")):
        print(f"  {name}: the 95% t interval covers the truth in {t_cov[k]} of {len(rows)} "
              f"datasets (mean width {t_width[k]:.3f}); the refits' percentiles in {cov[k]} "
              f"(width {width[k]:.3f}); the basic interval in {basic[k]}")
    boot = np.array([r["boot_seconds"] for r in rows])
    fit = np.array([r["fit_seconds"] for r in rows])
    print(f"  cost: fit {fit.mean():.3f} s, bootstrap {boot.mean():.2f} s per dataset "
          f"({args.resamples} refits, {boot.mean() / args.resamples * 1e3:.0f} ms each); "
          f"{sum(r['unconverged'] for r in rows)} refits unconverged, "
          f"{sum(not r['converged'] for r in rows)} fits unconverged; mean policy stability "
          f"{np.mean([r['stability'] for r in rows]):.2f}; wall {wall:.0f} s with "
          f"{args.jobs} job(s)")


if __name__ == "__main__":
    main()
