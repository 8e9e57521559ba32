"""One MaxEnt dual evaluation (soft backup + forward occupancy) on random sparse MDPs.

Sizes S in {1e2, 1e3, 1e4, 1e5}, A = 4, 3 successors per (s, a), H = 50. For each size:
seconds (best of a few runs) and peak traced memory of `planning.dual_and_gradient`, and the
same for a straightforward dense-numpy implementation where its (S*A, S) matrix fits in the
memory budget, with the sparse/dense speed ratio measured in the same run.

    python benchmarks/bench_planning.py [--sizes 100 1000 10000 100000] [--dense-budget-gib 2]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import tracemalloc

import numpy as np
import scipy.sparse as sp

from robust_irl_cli.core.mdp import TabularMDP
from robust_irl_cli.core.planning import dual_and_gradient

A, SUCC, H, K = 4, 3, 50, 4


def random_sparse_mdp(s: int, rng: np.random.Generator) -> TabularMDP:
    rows = np.repeat(np.arange(s * A), SUCC)
    cols = rng.integers(0, s, size=s * A * SUCC)
    data = rng.random(s * A * SUCC) + 0.1
    t = sp.csr_array((data, (rows, cols)), shape=(s * A, s))
    t.sum_duplicates()
    sums = np.asarray(t.sum(axis=1)).ravel()
    t = sp.csr_array(sp.diags(1.0 / sums) @ t)
    phi = (rng.random((s, A, K)) < 0.3).astype(float)
    return TabularMDP(t, phi, np.full(s, 1.0 / s))


def dense_dual(t_dense: np.ndarray, phi: np.ndarray, p0: np.ndarray, theta: np.ndarray):
    """The textbook dense version: Q = r + T V, V = logsumexp Q, then the forward pass."""
    s = phi.shape[0]
    r = phi @ theta
    v = np.zeros(s)
    policies = []
    for _ in range(H):
        q = r + (t_dense @ v).reshape(s, A)
        m = q.max(axis=1)
        v = m + np.log(np.exp(q - m[:, None]).sum(axis=1))
        policies.append(np.exp(q - v[:, None]))
    policies.reverse()
    d, feats = p0, np.zeros(phi.shape[2])
    for pi in policies:
        sa = d[:, None] * pi
        feats += np.einsum("sa,sak->k", sa, phi)
        d = t_dense.T @ sa.ravel()
    return float(p0 @ v), feats


def measure(fn, repeats: int):
    fn()  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return best, peak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10_000, 100_000])
    ap.add_argument("--dense-budget-gib", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cpus, python {platform.python_version()}, numpy {np.__version__}")
    print(f"A={A}, successors={SUCC}, H={H}, K={K}; best of {args.repeats} runs; "
          "peak = tracemalloc peak")
    print(f"{'S':>8} {'nnz':>9} {'sparse s':>10} {'sparse MiB':>11} {'dense s':>10} "
          f"{'dense MiB':>10} {'dense/sparse':>13}")
    rng = np.random.default_rng(0)
    prev = None
    for s in args.sizes:
        mdp = random_sparse_mdp(s, rng)
        theta = rng.normal(size=K)
        target = np.zeros(K)
        sec, peak = measure(lambda m=mdp, th=theta, tg=target: dual_and_gradient(m, th, tg, H),
                            args.repeats)
        dense_bytes = s * A * s * 8
        if dense_bytes <= args.dense_budget_gib * 2**30:
            t_dense = mdp.transitions.toarray()
            ref = dual_and_gradient(mdp, theta, target, H)
            got = dense_dual(t_dense, mdp.features, mdp.initial, theta)
            assert abs(ref[0] - got[0]) < 1e-8 and np.allclose(ref[2], got[1], atol=1e-8)
            dsec, dpeak = measure(
                lambda td=t_dense, m=mdp, th=theta: dense_dual(td, m.features, m.initial, th),
                args.repeats)
            dense = f"{dsec:10.4f} {(dpeak + dense_bytes) / 2**20:10.1f} {dsec / sec:13.1f}"
            del t_dense
        else:
            alone = f"(T alone {dense_bytes / 2**30:.0f} GiB)"
            dense = f"{'-':>10} {'-':>10} {alone:>13}"
        growth = f"   x{sec / prev[1]:.1f} time for x{s / prev[0]:.0f} states" if prev else ""
        print(f"{s:>8} {mdp.nnz:>9} {sec:10.4f} {peak / 2**20:11.1f} {dense}{growth}")
        prev = (s, sec)


if __name__ == "__main__":
    main()
