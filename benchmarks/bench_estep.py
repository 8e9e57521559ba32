"""Benchmark the exact E-step (and, for scale, the Gibbs E-step) on a large random MDP.

Default case: S = 10,000 states, A = 4 actions, 3 successors per (s, a)
(nnz = 120,000), W = 8 windows of L = 50 epochs, random support-form log-emissions.
Prints wall time (best of 3), peak traced memory (tracemalloc, numpy allocations included) and
the machine. ``--scaling`` also times L and the successor count doubled, to show
the cost is linear in epochs and in nnz(T). ``--patrol`` compares, on the patrol
domain (configs/patrol.yaml) with 1,800 epochs (45 windows of 40), the exact E-step
against two samplers, each run with ever tighter thresholds until its feature
expectation is within 1e-2 (relative, max-norm) of the exact one: the paper's
single-site Gibbs sampler (which mixes too slowly here to get there) and FFBS
(``robust_irl_cli.inference.ffbs``, exact draws of whole windows); and times a whole
``robust_irl`` fit. Its emissions are synthetic: the true motion of each epoch has
log-emission 0, every other motion -1, plus N(0, 0.5^2) noise (a low signal-to-noise
stand-in for the sound model, which needs a log).

    python benchmarks/bench_estep.py [--states 10000] [--epochs 50] [--windows 8] [--scaling]
    python benchmarks/bench_estep.py --patrol
    python benchmarks/bench_estep.py --epochs 1250 --repeat 1 --no-gibbs   # 1e4 epochs in all
    python benchmarks/bench_estep.py --epochs 1250 --repeat 1 --no-gibbs --summary-only

Each case also times ``smooth_summary`` (the E-step a fit calls: windows in blocks, the
posterior summed over windows) on float64 and on float32 log-emissions, with its peak
traced memory beyond the inputs, and prints the machine's memory bandwidth (a numpy copy
and a sum over a 1 GiB array) to put the ns per entry against. ``--summary-only`` skips
the full ``smooth`` (its (W, L, S, A) marginals alone are 3.2 GB at 1e4 x 1e4).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import tracemalloc
import warnings

import numpy as np
import scipy.sparse as sp

from robust_irl_cli.core.mdp import TabularMDP
from robust_irl_cli.inference.ffbs import ffbs_feature_expectations
from robust_irl_cli.inference.gibbs import gibbs_feature_expectations
from robust_irl_cli.inference.smoothing import expected_feature_counts, smooth
from robust_irl_cli.inference.summary import smooth_summary, summary_feature_counts


def random_sparse_mdp(states: int, actions: int, successors: int, features: int, seed: int):
    rng = np.random.default_rng(seed)
    rows = states * actions
    cols = np.stack([rng.choice(states, successors, replace=False) for _ in range(rows)])
    probs = rng.dirichlet(np.ones(successors), size=rows)
    t = sp.csr_array((probs.ravel(), (np.repeat(np.arange(rows), successors), cols.ravel())),
                     shape=(rows, states))
    phi = (rng.random((states, actions, features)) < 0.3).astype(float)
    return TabularMDP(t, phi, np.full(states, 1.0 / states))


THREADS = 2  # smooth_summary's second timing; --threads
CPU = {"last": np.nan}  # process CPU seconds of the best timed run (less sensitive to load)


def timed(fn, *args, repeat: int = 3, **kwargs):
    """``(result, best wall seconds of repeat runs, peak traced bytes)``; the peak is taken
    in a separate run, as tracemalloc slows allocations down. The best run's CPU seconds
    go to ``CPU["last"]``."""
    best = np.inf
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn(*args, **kwargs)
        if time.perf_counter() - t0 < best:
            best, CPU["last"] = time.perf_counter() - t0, time.process_time() - c0
    cpu = CPU["last"]
    tracemalloc.start()
    fn(*args, **kwargs)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    CPU["last"] = cpu
    return out, best, peak


def bandwidth(gib: float = 1.0) -> tuple[float, float]:
    """``(copy GB/s counting read + write, sum GB/s read)`` over a ``gib`` GiB float64 array,
    best of 3 after a warm-up (first touches fault pages in)."""
    a = np.ones(int(gib * 2**27))
    b = np.empty_like(a)
    np.copyto(b, a)
    copy = min(_seconds(np.copyto, b, a) for _ in range(3))
    read = min(_seconds(np.sum, a) for _ in range(3))
    return 2 * a.nbytes / copy / 1e9, a.nbytes / read / 1e9


def _seconds(fn, *args) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def summary_case(mdp, policy, le, repeat: int, full=None) -> None:
    """Time ``smooth_summary`` on ``le`` as float64 and as float32 (peak beyond inputs)."""
    entries = le.shape[0] * le.shape[1] * mdp.nnz
    runs = (("float64", le, 1), ("float64", le, THREADS), ("float32", None, 1),
            ("float32", None, THREADS))
    emissions = None
    for label, given, threads in runs:
        if given is not None:
            emissions = given
        elif emissions.dtype != np.float32:
            emissions = le.astype(np.float32)
        summ, sec, peak = timed(smooth_summary, mdp, policy, emissions, repeat=repeat,
                                threads=threads)
        err = ""
        if full is not None:
            got = summary_feature_counts(mdp, summ)
            err = f", feature error vs smooth {np.abs(got - full).max() / np.abs(full).max():.1e}"
        print(f"    smooth_summary ({label} input, {emissions.nbytes / 2**30:.2f} GiB, "
              f"threads={threads}): "
              f"{sec:7.3f} s (cpu {CPU['last']:7.3f} s), peak beyond inputs "
              f"{peak / 2**20:8.1f} MiB, {sec / entries * 1e9:5.1f} ns per (window, epoch, "
              f"nnz){err}", flush=True)


def case(states, actions, successors, epochs, windows, seed=0, gibbs_threshold=None, repeat=3,
         summary_only=False):
    mdp = random_sparse_mdp(states, actions, successors, 4, seed)
    rng = np.random.default_rng(seed + 1)
    policy = rng.dirichlet(np.ones(actions), size=(epochs, states))
    le = rng.standard_normal(size=(windows, epochs, mdp.nnz))
    print(f"S={states:>6} A={actions} nnz={mdp.nnz:>7} W={windows} L={epochs:>4}: input "
          f"log-emissions {le.nbytes / 2**30:.2f} GiB (float64), policy "
          f"{policy.nbytes / 2**20:.0f} MiB", flush=True)
    if summary_only:
        summary_case(mdp, policy, le, repeat)
        return
    post, seconds, peak = timed(smooth, mdp, policy, le, repeat=repeat)
    exact = expected_feature_counts(mdp, post)
    line = (f"S={states:>6} A={actions} nnz={mdp.nnz:>7} W={windows} L={epochs:>4}: smooth "
            f"{seconds:7.3f} s (cpu {CPU['last']:7.3f} s), peak {peak / 2**20:8.1f} MiB, "
            f"{seconds / (windows * epochs * mdp.nnz) * 1e9:5.1f} ns per (window, epoch, nnz)")
    print(line, flush=True)
    _, lean, _ = timed(smooth, mdp, policy, le, repeat=repeat, transition_counts=False)
    print(f"    without transition counts: {lean:7.3f} s (cpu "
          f"{CPU['last']:7.3f} s), {lean / (windows * epochs * mdp.nnz) * 1e9:5.1f} ns per "
          f"(window, epoch, nnz)", flush=True)
    summary_case(mdp, policy, le, repeat, exact)
    if gibbs_threshold is not None:
        res, gsec, gpeak = timed(gibbs_feature_expectations, mdp, policy, le, repeat=1,
                                 threshold=gibbs_threshold, seed=0)
        err = np.abs(res.feature_expectation - exact).max() / np.abs(exact).max()
        print(f"    gibbs (threshold {gibbs_threshold:g}): {gsec:7.3f} s, {res.sweeps} sweeps, "
              f"peak {gpeak / 2**20:.1f} MiB, relative max error vs exact {err:.2e}", flush=True)


def patrol(windows: int = 45, epochs: int = 40, seed: int = 0) -> None:
    from pathlib import Path

    from robust_irl_cli.core.metrics import ile
    from robust_irl_cli.core.planning import soft_backup, value_iteration
    from robust_irl_cli.core.rollout import sample_trajectories
    from robust_irl_cli.domains import build_domain
    from robust_irl_cli.irl.fit import robust_irl
    from robust_irl_cli.irl.options import FitOptions
    from robust_irl_cli.settings import load_config

    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "patrol.yaml")
    dom = build_domain(cfg.domain)
    mdp = dom.mdp
    greedy = np.eye(mdp.num_actions)[value_iteration(mdp, dom.theta_true, dom.discount).policy]
    traj = sample_trajectories(mdp, greedy, windows, np.random.default_rng(seed), horizon=epochs)
    s, a, n = mdp.support()
    key = (s * mdp.num_actions + a) * mdp.num_states + n
    true = ((traj.states[:, :-1] * mdp.num_actions + traj.actions) * mdp.num_states
            + traj.states[:, 1:])
    rng = np.random.default_rng(seed + 1)
    le = (np.where(true[..., None] == key, 0.0, -1.0)
          + rng.normal(scale=0.5, size=true.shape + (mdp.nnz,)))
    policy = soft_backup(mdp, dom.theta_true, epochs).policy
    print(f"patrol: S={mdp.num_states} A={mdp.num_actions} nnz={mdp.nnz}, W={windows} x L={epochs}")
    post, exact_s, peak = timed(smooth, mdp, policy, le, transition_counts=False)
    exact = expected_feature_counts(mdp, post)
    print(f"  exact smooth: {exact_s:.4f} s (cpu {CPU['last']:.4f} s), peak {peak / 2**20:.1f} MiB")
    thresholds = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5)
    for name, sampler in (("gibbs (single-site, the paper's)", gibbs_feature_expectations),
                          ("ffbs (blocked, exact draws)", ffbs_feature_expectations)):
        spent = 0.0
        for threshold in thresholds:
            res, gsec, _ = timed(sampler, mdp, policy, le, repeat=1, threshold=threshold,
                                 seed=seed)
            spent += gsec
            err = np.abs(res.feature_expectation - exact).max() / np.abs(exact).max()
            steps = res.sweeps if sampler is gibbs_feature_expectations else res.draws
            print(f"  {name}, threshold {threshold:g}: {gsec:.3f} s, {steps} sweeps, "
                  f"relative error {err:.2e}, exact is {gsec / exact_s:.0f}x faster", flush=True)
            if err <= 1e-2:
                print(f"  -> {name} reached 1e-2 in {gsec:.3f} s: exact is "
                      f"{gsec / exact_s:.1f}x faster", flush=True)
                break
        else:
            print(f"  -> {name} never reached 1e-2 ({spent:.1f} s over all thresholds; final "
                  f"error {err:.2e}): exact is faster by more than {gsec / exact_s:.0f}x")
    for optimizer, mstep, restarts, patience in (("em", "maxent", 0, 0), ("em", "exact", 0, 0),
                                                 ("lbfgs", "exact", 0, 0), ("lbfgs", "exact", 4, 0),
                                                 ("lbfgs", "exact", 4, 2)):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # mstep="maxent" is not monotone here; reported below
            fit = robust_irl(mdp, le, FitOptions(optimizer=optimizer, mstep=mstep, max_iter=200,
                                                 restarts=restarts, restart_patience=patience))
        drops = int(np.sum(np.diff(fit.objective) < -1e-9 * np.abs(fit.objective[:-1])))
        total = time.perf_counter() - t0
        print(f"  robust_irl ({optimizer}, mstep={mstep}, restarts={restarts}, patience "
              f"{patience}, "
              f"{len(fit.restart_objectives)} starts run): {total:.2f} s = "
              f"{total / exact_s:.1f} E-step equivalents, {fit.evaluations} E-steps, "
              f"{fit.iterations} iterations, converged {fit.converged}, phases "
              f"{ {k: round(v, 2) for k, v in fit.seconds.items()} }, "
              f"ILE {ile(mdp, dom.theta_true, fit.theta, dom.discount):.3g}, "
              f"J {fit.objective[0]:.3f} -> max {fit.objective.max():.3f} -> "
              f"final {fit.objective[-1]:.3f}, {drops} decreasing steps")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=10_000)
    ap.add_argument("--actions", type=int, default=4)
    ap.add_argument("--successors", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=50)
    ap.add_argument("--windows", type=int, default=8)
    ap.add_argument("--gibbs-threshold", type=float, default=1e-2)
    ap.add_argument("--scaling", action="store_true", help="also double L, then nnz")
    ap.add_argument("--patrol", action="store_true", help="exact vs Gibbs on the patrol domain")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per measurement (best kept)")
    ap.add_argument("--no-gibbs", action="store_true", help="skip the Gibbs E-step")
    ap.add_argument("--summary-only", action="store_true",
                    help="time smooth_summary only (not the full smooth)")
    ap.add_argument("--threads", type=int, default=2, help="smooth_summary's threads")
    args = ap.parse_args()
    global THREADS
    THREADS = args.threads
    print(f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, python {platform.python_version()}, numpy {np.__version__}, "
          f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    copy, read = bandwidth()
    print(f"memory bandwidth: copy {copy:.1f} GB/s (read + write), sum {read:.1f} GB/s (read)",
          flush=True)
    if args.patrol:
        patrol()
        return
    case(args.states, args.actions, args.successors, args.epochs, args.windows,
         gibbs_threshold=None if args.no_gibbs else args.gibbs_threshold, repeat=args.repeat,
         summary_only=args.summary_only)
    if args.scaling:
        case(args.states, args.actions, args.successors, 2 * args.epochs, args.windows,
             repeat=args.repeat)
        case(args.states, args.actions, 2 * args.successors, args.epochs, args.windows,
             repeat=args.repeat)


if __name__ == "__main__":
    main()
