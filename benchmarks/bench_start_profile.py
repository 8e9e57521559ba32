"""The best start distribution (``start_profile.best_start``): the SQP solver against the
SQUAREM fixed point it replaced, per call and in whole fits, in one run.

For each case a log is simulated (``configs/<name>.yaml``, its ``simulate.epochs``, seed 0,
overrides as listed) and ingested; one default fit (``robust_irl`` with the config's fit
options, restarts included) is run with ``best_start`` recording its inputs (``log_b (W, S)``,
the allowed states, the warm start). Printed:

* per call, on those recorded inputs: ms per call of the new solver (``best_start``) and the
  old one (``start_profile._best_start_squarem``), each the best of ``--repeat`` runs, as
  mean, median and maximum over the calls; and the largest ``f(old) - f(new)`` of
  ``f(p) = sum_w log sum_s p(s) b_w(s)`` (>= 0 would mean the old one did better);
* whole fits: the default fit's wall time with each solver (the old one swapped in for the
  run: ``best_start`` is looked up at call time), its E-steps, and the final objectives'
  difference (the fit reaches the same maximum: within 1e-6 nats);
* one ``marginal_objective`` evaluation (the fit's E-step with the profile) at the fit's
  start, best of ``--repeat``, with each solver.

    python benchmarks/bench_start_profile.py [--cases corridor corridor-flat patrol ...]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
import warnings
from pathlib import Path
from unittest import mock

import numpy as np

import robust_irl_cli.inference.start_profile as start_profile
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
CASES = {  # name: (config, overrides)
    "corridor": ("corridor", []),
    "corridor-flat": ("corridor", ["sound.noise_std=1.24"]),  # 4x the loudest reading
    "patrol": ("patrol", []),
    "patrol-noisy": ("patrol_noisy", []),
    "patrol-long": ("patrol", ["simulate.epochs=4000"]),
}
SOLVERS = {"new": start_profile.best_start, "old": start_profile._best_start_squarem}


def machine() -> str:
    return (f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
            f"{os.cpu_count()} CPUs, python {platform.python_version()}, numpy {np.__version__}, "
            f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


def _value(log_b: np.ndarray, p: np.ndarray) -> float:
    m = log_b.max(axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        return float(np.sum(np.log(np.exp(log_b - m) @ p)))


def _fit(mdp, le, options, solver):
    """The default fit with ``solver`` as ``best_start``: ``(fit, seconds, calls)``, the
    calls' inputs ``(log_b, allowed, guess)``."""
    calls = []

    def recorded(log_b, allowed, guess=None, *args, **kwargs):
        calls.append((log_b.copy(), np.array(allowed), None if guess is None else
                      np.array(guess)))
        return solver(log_b, allowed, guess, *args, **kwargs)

    with mock.patch.object(start_profile, "best_start", recorded), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        fit = robust_irl(mdp, le, options)
        seconds = time.perf_counter() - t0
    return fit, seconds, calls


def _per_call(calls, repeat: int) -> None:
    """ms per call of each solver on the recorded inputs, and the objectives' difference."""
    ms = {name: [] for name in SOLVERS}
    worst = -np.inf
    for log_b, allowed, guess in calls:
        got = {}
        for name, solver in SOLVERS.items():
            best = np.inf
            for _ in range(repeat):
                t0 = time.perf_counter()
                got[name] = solver(log_b, allowed, guess)
                best = min(best, time.perf_counter() - t0)
            ms[name].append(best * 1e3)
        worst = max(worst, _value(log_b, got["old"]) - _value(log_b, got["new"]))
    for name, t in ms.items():
        print(f"  best_start {name}: {np.mean(t):8.3f} ms per call (median {np.median(t):.3f}, "
              f"max {np.max(t):.3f}) over {len(t)} calls")
    print(f"  speed-up {np.mean(ms['old']) / np.mean(ms['new']):.1f}x (mean); largest "
          f"f(old) - f(new) {worst:.2e} nats")


def _evaluation(mdp, le, options, repeat: int) -> None:
    """One ``marginal_objective`` at theta = 0 from the uniform start, each solver."""
    em = prepare_emissions(mdp, le)
    theta, p0 = np.zeros(mdp.num_features), mdp.initial
    for name, solver in SOLVERS.items():
        best = np.inf
        with mock.patch.object(start_profile, "best_start", solver):
            for _ in range(repeat):
                t0 = time.perf_counter()
                marginal_objective(mdp, em, theta, p0, options.l2, mdp.initial > 0)
                best = min(best, time.perf_counter() - t0)
        print(f"  marginal_objective at theta = 0, {name}: {best * 1e3:.2f} ms")


def case(name: str, cache: Cache, repeat: int) -> None:
    config, overrides = CASES[name]
    cfg = load_config(ROOT / f"configs/{config}.yaml", overrides)
    log = Path(cache.root) / f"{name}.mcap"
    write_log(cfg, 0, log)
    domain = build_domain(cfg.domain)
    le = learning_data(domain, load_ingest(ingest_logs([log], cfg, cache)), cfg,
                       cfg.learn.observation).log_emissions
    mdp, options = domain.mdp, fit_options(cfg)
    w, length, _ = le.shape
    print(f"{name} ({config}.yaml {' '.join(overrides)}): S={mdp.num_states}, allowed "
          f"{int((mdp.initial > 0).sum())}, W={w} x L={length}")
    fits = {s: _fit(mdp, le, options, solver) for s, solver in SOLVERS.items()}
    _per_call(fits["new"][2], repeat)
    _evaluation(mdp, le, options, repeat)
    for s, (fit, seconds, calls) in fits.items():
        print(f"  default fit, {s}: {seconds:.2f} s, {fit.evaluations} E-steps, "
              f"{len(calls)} best_start calls, J {fit.objective[-1]:.6f}")
    diff = fits["new"][0].objective[-1] - fits["old"][0].objective[-1]
    print(f"  J(new) - J(old) = {diff:.2e} nats")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", choices=sorted(CASES),
                    default=["corridor", "corridor-flat", "patrol", "patrol-noisy"])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(machine())
    with tempfile.TemporaryDirectory() as tmp:
        cache = Cache(tmp)
        for name in args.cases:
            case(name, cache, args.repeat)


if __name__ == "__main__":
    main()
