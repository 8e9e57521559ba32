"""Benchmark the exact E-step (and, for scale, the Gibbs E-step) on a large random MDP.

Default case: S = 10,000 states, A = 4 actions, 3 successors per (s, a)
(nnz = 120,000), W = 8 windows of L = 50 epochs, random support-form log-emissions.
Prints wall time (best of 3), peak traced memory (tracemalloc, numpy allocations included) and
the machine. ``--scaling`` also times L and the successor count doubled, to show
the cost is linear in epochs and in nnz(T).

    python benchmarks/bench_estep.py [--states 10000] [--epochs 50] [--windows 8] [--scaling]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import tracemalloc

import numpy as np
import scipy.sparse as sp

from robust_irl_cli.estep import expected_feature_counts, smooth
from robust_irl_cli.gibbs import gibbs_feature_expectations
from robust_irl_cli.mdp import TabularMDP


def random_sparse_mdp(states: int, actions: int, successors: int, features: int, seed: int):
    rng = np.random.default_rng(seed)
    rows = states * actions
    cols = np.stack([rng.choice(states, successors, replace=False) for _ in range(rows)])
    probs = rng.dirichlet(np.ones(successors), size=rows)
    t = sp.csr_array((probs.ravel(), (np.repeat(np.arange(rows), successors), cols.ravel())),
                     shape=(rows, states))
    phi = (rng.random((states, actions, features)) < 0.3).astype(float)
    return TabularMDP(t, phi, np.full(states, 1.0 / states))


def timed(fn, *args, repeat: int = 3, **kwargs):
    """``(result, best wall seconds of repeat runs, peak traced bytes)``; the peak is taken
    in a separate run, as tracemalloc slows allocations down."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        best = min(best, time.perf_counter() - t0)
    tracemalloc.start()
    fn(*args, **kwargs)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return out, best, peak


def case(states, actions, successors, epochs, windows, seed=0, gibbs_threshold=None):
    mdp = random_sparse_mdp(states, actions, successors, 4, seed)
    rng = np.random.default_rng(seed + 1)
    policy = rng.dirichlet(np.ones(actions), size=(epochs, states))
    le = rng.normal(scale=1.0, size=(windows, epochs, mdp.nnz))
    post, seconds, peak = timed(smooth, mdp, policy, le)
    exact = expected_feature_counts(mdp, post)
    line = (f"S={states:>6} A={actions} nnz={mdp.nnz:>7} W={windows} L={epochs:>4}: smooth "
            f"{seconds:7.3f} s, peak {peak / 2**20:8.1f} MiB, "
            f"{seconds / (windows * epochs * mdp.nnz) * 1e9:5.1f} ns per (window, epoch, nnz)")
    print(line, flush=True)
    if gibbs_threshold is not None:
        res, gsec, gpeak = timed(gibbs_feature_expectations, mdp, policy, le, repeat=1,
                                 threshold=gibbs_threshold, seed=0)
        err = np.abs(res.feature_expectation - exact).max() / np.abs(exact).max()
        print(f"    gibbs (threshold {gibbs_threshold:g}): {gsec:7.3f} s, {res.sweeps} sweeps, "
              f"peak {gpeak / 2**20:.1f} MiB, relative max error vs exact {err:.2e}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=10_000)
    ap.add_argument("--actions", type=int, default=4)
    ap.add_argument("--successors", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=50)
    ap.add_argument("--windows", type=int, default=8)
    ap.add_argument("--gibbs-threshold", type=float, default=1e-2)
    ap.add_argument("--scaling", action="store_true", help="also double L, then nnz")
    args = ap.parse_args()
    print(f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, python {platform.python_version()}, numpy {np.__version__}")
    case(args.states, args.actions, args.successors, args.epochs, args.windows,
         gibbs_threshold=args.gibbs_threshold)
    if args.scaling:
        case(args.states, args.actions, args.successors, 2 * args.epochs, args.windows)
        case(args.states, args.actions, 2 * args.successors, args.epochs, args.windows)


if __name__ == "__main__":
    main()
