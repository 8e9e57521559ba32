"""The ``attack`` stage: the paper's penetration experiment, in simulation.

Run ``r`` of ``rirl attack --seed S`` (its patrol seeded by ``SeedSequence([S, r])``, so runs
are independent and each is reproducible on its own):

1. simulate the patroller with its true policy for the whole budget
   (``attack.budget_seconds``), with every sensor of the config, into an MCAP log, and
   ingest it (through the cache, like any log);
2. per method, the learner's model of the patroller: ``robust``, ``mlt`` and ``viterbi``
   learn from the log's first ``attack.observe_seconds`` (the ``learn`` stage, cached).
   With ``attack.model: optimal`` (the default) the learner takes the patroller to act as
   the simulator's patroller does, but for the learned reward: ``expert_policy`` with the
   learned theta in place of the true one (greedy in its Q*, or Boltzmann for a
   ``simulate.policy: soft`` patroller), so a method with ILE 0 has the oracle's policy;
   with ``soft`` it takes the learned MaxEnt model itself, the soft finite-horizon policy
   at the start of a window (``pi_0`` of ``soft_backup(theta, H)``). ``posterior`` learns
   robust-IRL's posterior (``learn.estimate: posterior_mean``) and keeps ``PLANS`` evenly
   thinned draws, one model each. ``oracle`` uses the true policy;
3. from the end of observation on, the learner filters the live sensor stream of the same
   log under its model (``attack.forward_filter``), computes the exact probability of
   reaching the goal unseen if it left now (``attack.unseen_probability``; with several
   models the mean over them, the probability under the posterior, whose spread over the
   draws is reported), and leaves at the first epoch where that reaches
   ``attack.threshold`` (else as ``at_deadline`` says);
   ``random`` leaves at a uniformly random epoch instead;
4. the outcome is decided on the true patrol: ``success``, ``seen`` or ``out_of_time``.

Every method faces the same patrols (a paired comparison). Each (run, method) outcome is a
cache entry (``run.json``), so an interrupted experiment resumes where it stopped.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..core.planning import policy_matrix, soft_backup
from ..domains import Domain, build_domain
from ..domains import penetration as attack
from ..errors import UserError
from ..settings import Config
from ..settings.schema import to_mapping
from .cache import Cache, CacheEntry, stage_key
from .source import code_version

STAGE = "attack"
RUN_KIND = "attack_run"  # run.json's "kind"
OUTCOMES = ("success", "seen", "out_of_time")
LEARNED = ("robust", "posterior", "mlt", "viterbi")
PLANS = 20  # posterior draws the posterior planner averages over


def run_seed(seed: int, run: int) -> int:
    """The simulator seed of run ``run``: independent streams per (seed, run)."""
    return int(np.random.SeedSequence([int(seed), int(run)]).generate_state(1, dtype=np.uint32)[0])


def timing(cfg: Config, domain: Domain) -> dict:
    """Epoch counts of the experiment: budget, observation, route, last departure."""
    d = cfg.simulate.epoch_seconds
    route = attack.plan_route(domain, cfg.attack.speed, d)
    budget = int(math.floor(cfg.attack.budget_seconds / d + 1e-9))
    observe = int(math.floor(cfg.attack.observe_seconds / d + 1e-9))
    last = budget - route.epochs
    if last < observe:
        raise UserError(
            f"attack: the route takes {route.epochs} epochs ({route.epochs * d:g} s), which does "
            f"not fit between observe_seconds ({cfg.attack.observe_seconds:g}) and budget_seconds "
            f"({cfg.attack.budget_seconds:g})")
    if observe < cfg.ingest.window:
        raise UserError(f"attack.observe_seconds: {observe} epochs is less than one learning "
                        f"window (ingest.window = {cfg.ingest.window})")
    return {"epoch_seconds": d, "budget": budget, "observe": observe, "route": route.epochs,
            "last_departure": last, "route_cells": len(route.cells)}


def config_part(cfg: Config, method: str) -> dict:
    """What one (run, method) outcome depends on: everything that shapes the patrol, the
    sensors, the learning and the attack (not the method list or the number of runs; of
    ``learn`` only the observation model for the oracle, nothing for random)."""
    full = to_mapping(cfg)
    att = dict(full["attack"])
    att.pop("methods")
    att.pop("runs")
    part = {"method": method, "attack": att}
    for k in ("domain", "sound", "range", "simulate", "topics", "ingest"):
        part[k] = full[k]
    part["simulate"].pop("seed", None)
    part["simulate"].pop("epochs", None)
    if method in LEARNED:
        part["learn"] = {k: v for k, v in full["learn"].items() if k not in NOT_READ}
        if method == "posterior":
            part["learn"]["estimate"] = "posterior_mean"
    elif method != "random":  # the oracle filters the live stream with this observation model
        part["learn"] = {"observation": full["learn"]["observation"]}
    return part


# the attack learns the patrol's policy, not how sure it is: no bootstrap in its learn step
NOT_READ = ("methods", "bootstrap", "bootstrap_level", "bootstrap_interval")


def _model_policies(method: str, cfg: Config, domain: Domain, entry: Path, cache: Cache,
                    observe: int) -> tuple[list[np.ndarray], dict]:
    """The learner's models of the patroller ``[(S, A)]`` (one, or ``PLANS`` posterior
    draws' for ``posterior``) and what the run records of the learning."""
    from ..logs.simulate import expert_policy

    if method == "oracle":
        return [expert_policy(domain, cfg)], {}
    from .learn import learn

    learn_cfg = dataclasses.replace(cfg.learn, bootstrap=0)
    if method == "posterior":
        learn_cfg = dataclasses.replace(learn_cfg, estimate="posterior_mean")
    [(result, where, _)] = learn(entry, dataclasses.replace(cfg, learn=learn_cfg),
                                 ["robust" if method == "posterior" else method], cache,
                                 epochs=observe)
    with np.load(where / "policy.npz", allow_pickle=False) as z:
        soft, theta = z["soft"], z["theta"]
        draws = z["posterior_theta"] if method == "posterior" else theta[None]
    info = {"theta": result["theta"], "ile": result.get("ile"),
            "learn_seconds": result.get("seconds")}
    if method == "posterior":
        draws = draws[np.unique(np.linspace(0, len(draws) - 1, PLANS).astype(int))]
        info["models"] = len(draws)
    if cfg.attack.model == "soft":
        if method == "posterior":
            return [soft_backup(domain.mdp, t, soft.shape[0]).policy[0] for t in draws], info
        return [soft[0]], info
    return [expert_policy(dataclasses.replace(domain, theta_true=np.asarray(t, np.float64)),
                          cfg) for t in draws], info


def _entry_key(cfg: Config, method: str, seed: int, run: int) -> tuple[str, dict]:
    part = config_part(cfg, method)
    return stage_key(STAGE, code_version(__name__), part, run_seed(seed, run), []), part


def attack_run(cfg: Config, run: int, seed: int, methods: list[str], cache: Cache,
               force: bool = False) -> list[dict]:
    """Outcomes of one run for each method (cached per run and method)."""
    domain = build_domain(cfg.domain)
    keys = {m: _entry_key(cfg, m, seed, run) for m in methods}
    found = {m: None if force else cache.lookup(STAGE, key) for m, (key, _) in keys.items()}
    todo = [m for m in methods if found[m] is None]
    computed = _compute(cfg, domain, run, seed, todo, cache) if todo else {}
    out = {}
    for m in methods:
        key, part = keys[m]
        if found[m] is not None:
            entry = CacheEntry(found[m], True)
        else:  # simulate-ingest-learn is shared by a run's methods: computed once above
            entry = cache.get_or_build(STAGE, key, lambda tmp, r=computed[m]: _write(tmp, r),
                                       version=code_version(__name__), config=part,
                                       seed=run_seed(seed, run), inputs=[], force=force)
        out[m] = {**json.loads((entry.path / "run.json").read_text()), "cache_hit": entry.hit}
    return [out[m] for m in methods]


def _write(tmp: Path, record: dict) -> None:
    (tmp / "run.json").write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")


def _compute(cfg: Config, domain: Domain, run: int, seed: int, methods: list[str],
             cache: Cache) -> dict[str, dict]:
    from ..logs.simulate import write_log
    from .ingest import ingest_logs, load_ingest
    from .learn import epoch_log_emissions

    tm = timing(cfg, domain)
    sim_seed = run_seed(seed, run)
    tmpdir = Path(tempfile.mkdtemp(prefix="rirl-attack-"))
    try:
        log = tmpdir / f"run-{run}.mcap"
        write_log(cfg, sim_seed, log, epochs=tm["budget"])
        entry = ingest_logs([log], cfg, cache)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    ing = load_ingest(entry)
    df = ing.epochs
    if len(df) != tm["budget"] or not ing.has_ground_truth:
        raise UserError(f"attack: the simulated log of run {run} gave {len(df)} epochs, "
                        f"expected {tm['budget']} with ground truth")
    states = np.append(df["true_state"].to_numpy(),
                       df["true_next_state"].to_numpy()[-1]).astype(np.int64)
    route = attack.plan_route(domain, cfg.attack.speed, tm["epoch_seconds"])
    exposed = attack.exposure(domain, route, cfg.attack.sight_range)
    first, last = tm["observe"], tm["last_departure"]
    log_e = None
    records = {}
    for method in methods:
        extra: dict = {}
        if method == "random":
            rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(run), 1]))
            plan = attack.AttackPlan(int(rng.integers(first, last + 1)), math.nan, False)
        else:
            if log_e is None:
                log_e = epoch_log_emissions(domain, ing, cfg, cfg.learn.observation,
                                            np.arange(last))
            policies, extra = _model_policies(method, cfg, domain, entry, cache, first)
            each = np.array([attack.unseen_probability(
                policy_matrix(domain.mdp, pi),
                attack.forward_filter(domain.mdp, pi, log_e)[first:last + 1], exposed)
                for pi in policies])  # (models, departures)
            p = each.mean(axis=0)
            plan = attack.choose_departure(p, first, cfg.attack.threshold, cfg.attack.at_deadline)
            if len(policies) > 1 and plan.departure >= 0:
                at = each[:, plan.departure - first]
                extra["predicted_unseen_sd"] = float(at.std(ddof=1))
                extra["predicted_unseen_range"] = [float(at.min()), float(at.max())]
        if plan.departure < 0:
            outcome, seen_at = "out_of_time", -1
        else:
            seen_at = attack.first_seen(states[plan.departure:plan.departure + route.epochs + 1],
                                        exposed)
            outcome = "seen" if seen_at >= 0 else "success"
        records[method] = {
            "kind": RUN_KIND, "run": int(run), "seed": int(seed), "log_seed": sim_seed,
            "method": method,
            "outcome": outcome, "departure_epoch": int(plan.departure),
            "departure_seconds": None if plan.departure < 0
            else round(plan.departure * tm["epoch_seconds"], 6),
            "predicted_unseen": None if not math.isfinite(plan.probability) else plan.probability,
            "threshold_met": bool(plan.threshold_met),
            "seen_epoch": int(seen_at), "noise_std": cfg.sound.noise_std,
            "domain": domain.name, **extra,
        }
    return records


def _one(args) -> tuple[int, list[dict]]:
    cfg, run, seed, methods, root, force = args
    return run, attack_run(cfg, run, seed, methods, Cache(root), force)


def run_attack(cfg: Config, runs: int, seed: int, methods: list[str], cache: Cache, *,
               jobs: int = 1, force: bool = False,
               progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """All runs' outcomes, ordered by run then method (whatever ``jobs`` is)."""
    domain = build_domain(cfg.domain)
    if domain.grid is None:
        raise UserError("attack: needs the patrol domain (a map with a hiding spot and a goal)")
    timing(cfg, domain)  # configuration errors before any work
    tasks = [(cfg, r, seed, list(methods), cache.root, force) for r in range(runs)]
    done: dict[int, list[dict]] = {}
    if jobs <= 1:
        for t in tasks:
            r, rec = _one(t)
            done[r] = rec
            if progress:
                progress(len(done), runs)
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(_one, t) for t in tasks]
            try:
                for future in as_completed(futures):
                    r, rec = future.result()  # in the order they finish: progress as it happens
                    done[r] = rec
                    if progress:
                        progress(len(done), runs)
            except BaseException:
                pool.shutdown(cancel_futures=True)  # the first failure stops the experiment
                raise
    return [rec for r in range(runs) for rec in done[r]]


def summarise(records: list[dict], methods: list[str]) -> list[dict]:
    """Per method: counts of each outcome, the success rate and its 95% Wilson interval,
    the mean predicted ``P(unseen)`` where the learner planned, the mean departure time."""
    rows = []
    for m in methods:
        rs = [r for r in records if r["method"] == m]
        n = len(rs)
        counts = {o: sum(r["outcome"] == o for r in rs) for o in OUTCOMES}
        lo, hi = attack.wilson_interval(counts["success"], n)
        pred = [r["predicted_unseen"] for r in rs if r["predicted_unseen"] is not None]
        dep = [r["departure_seconds"] for r in rs if r["departure_seconds"] is not None]
        rows.append({
            "method": m, "runs": n, **counts,
            "success_rate": counts["success"] / n if n else None,
            "ci_low": lo if n else None, "ci_high": hi if n else None,
            "mean_predicted_unseen": float(np.mean(pred)) if pred else None,
            "mean_predicted_unseen_sd": _mean_of(rs, "predicted_unseen_sd"),
            "threshold_met": sum(r["threshold_met"] for r in rs),
            "mean_departure_seconds": float(np.mean(dep)) if dep else None,
        })
    return rows


def _mean_of(records: list[dict], key: str) -> float | None:
    values = [r[key] for r in records if r.get(key) is not None]
    return float(np.mean(values)) if values else None


def write_outputs(out: Path, cfg: Config, records: list[dict], summary: list[dict],
                  seed: int) -> Path:
    """``attack.json`` (settings, summary, every run) and ``runs.csv`` in ``out``."""
    import pandas as pd

    out.mkdir(parents=True, exist_ok=True)
    domain = build_domain(cfg.domain)
    doc = {
        "attack": to_mapping(cfg.attack), "seed": int(seed), "domain": domain.name,
        "noise_std": cfg.sound.noise_std, "observation": cfg.learn.observation,
        "timing": timing(cfg, domain), "summary": summary,
        "runs": [{k: v for k, v in r.items() if k != "cache_hit"} for r in records],
    }
    path = out / "attack.json"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)
    cols = ["run", "method", "outcome", "departure_seconds", "predicted_unseen",
            "predicted_unseen_sd", "threshold_met", "seen_epoch", "log_seed", "noise_std"]
    frame = pd.DataFrame([{c: r.get(c) for c in cols} for r in doc["runs"]], columns=cols)
    tmp = out / "runs.csv.tmp"
    frame.to_csv(tmp, index=False)
    tmp.replace(out / "runs.csv")
    return path
