"""Score a rirl learn result on a roomsim log against the log's truth.

``python -m benchmarks.roomsim.score TRUTH.json LEARN [--method robust]``, where ``LEARN``
is a learn cache entry (a folder with ``manifest.json`` and ``policy.npz``, as
``rirl learn`` prints) or a folder holding such entries (the newest of ``--method`` is
used). Prints JSON:

* ``cell``: the share of epochs where the smoothed posterior's most probable cell
  (``robust_irl_cli.stages.posterior.position_posterior`` under the learned policy) is the
  true cell, over all epochs and over the sighted ones (``n_range > 0`` in the ingest);
  each ingest epoch is matched to the truth epoch holding its middle. Chance is one over
  the number of cells;
* ``route``: from each state the patroller visited, whether the learned greedy policy's loop
  (``greedy_route``'s cycle) is the true policy's; ``true_loop`` when it is from all;
* ``ile``: the inverse learning error of the learned reward against the true one (and the
  normalised ILE); ``motions``: the posterior's most probable motion counts against the
  truth's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from robust_irl_cli.core import metrics
from robust_irl_cli.core.planning import value_iteration
from robust_irl_cli.domains import greedy_route
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.posterior import learned_model, position_posterior


def find_entry(path: Path, method: str) -> Path:
    """``path`` if it is a learn entry, else the newest entry of ``method`` under it."""
    if (path / "policy.npz").is_file():
        return path
    found = []
    for p in path.rglob("policy.npz"):
        res = p.parent / "result.json"
        if res.is_file() and json.loads(res.read_text()).get("method") == method:
            found.append(p.parent)
    if not found:
        raise SystemExit(f"{path}: no learn entry of method {method!r}")
    return max(found, key=lambda p: (p / "policy.npz").stat().st_mtime)


def posterior(entry: Path) -> tuple[np.ndarray, np.ndarray, pd.DataFrame, object]:
    """The smoothed state posterior ``(T, S)`` of a learn entry's log under its learned soft
    policy, at the emissions it learned from: the calibrated gains and noise when it
    calibrated (``result.json``'s ``sound_gains``, ``sound_calibration.noise_std``), else the
    configured ones, or the calibrated room (``calibration.recorded_emissions``); with the
    epochs-table rows ``(T,)`` it covers, the table, the domain."""
    from robust_irl_cli.stages.calibration import recorded_emissions
    from robust_irl_cli.stages.learn import _full_windows, _range_motion_part, learning_data

    ing, cfg = entry_inputs(entry)
    model = learned_model(entry)
    dom, obs = model.domain, cfg.learn.observation
    result = json.loads((entry / "result.json").read_text())
    full, _, _ = _full_windows(ing, cfg, None)
    rows = np.concatenate(full)
    log_e = recorded_emissions(dom, ing, cfg, obs, rows, len(full),
                               lambda m: _range_motion_part(dom, ing, cfg, rows, m), result)
    data = learning_data(dom, ing, cfg, obs, log_emissions=log_e)
    return state_probs(dom, model.soft, data.log_emissions, model.initial), rows, ing.epochs, dom


def entry_inputs(entry: Path) -> tuple[object, object]:
    """A learn entry's ingest result and the config it learned with (its manifest's
    domain, sound, range and learn sections)."""
    from robust_irl_cli.settings import config_from_mapping
    from robust_irl_cli.stages.ingest import load_ingest

    cache, manifest = Cache.of_entry(entry)
    ing = load_ingest(cache.lookup("ingest", manifest["inputs"][0]))
    part = manifest["config"]
    return ing, config_from_mapping({k: part[k] for k in ("domain", "sound", "range",
                                                          "learn")})


def state_probs(dom, policy: np.ndarray, log_emissions, initial=None) -> np.ndarray:
    """The smoothed state posterior ``(W * L, S)`` of ``log_emissions (W, L, nnz)`` under
    ``policy``."""
    from robust_irl_cli.inference.smoothing import smooth

    post = smooth(dom.mdp, policy, log_emissions, initial, transition_counts=False)
    return post.marginals.sum(axis=-1).reshape(-1, dom.mdp.num_states)


def truth_epochs(table: pd.DataFrame, rows: np.ndarray, truth: dict) -> np.ndarray:
    """The truth epoch holding the middle of each ingest epoch ``rows`` (-1: none)."""
    d, t0 = truth["epoch_seconds"], truth["t0_ns"] / 1e9
    j = np.floor((table["t_start"].to_numpy()[rows] + d / 2 - t0) / d).astype(int)
    return np.where((j >= 0) & (j < truth["epochs"]), j, -1)


def cell_scores(entry: Path, truth: dict) -> dict:
    """(a): the most probable cell against the true one, all and sighted epochs; the
    most probable motion's counts against the truth's; and, for comparison, the hit rate of
    ``stages.posterior.position_posterior``, the report's (at the emissions the entry
    learned from too, so the two agree; it used the configured gains once)."""
    probs, rows, table, dom = posterior(entry)
    out = hit_rates(probs, rows, table, dom, truth)
    j = truth_epochs(table, rows, truth)
    ok = j >= 0
    cells = np.asarray(truth["cells"])
    pkg = position_posterior(entry, max_epochs=10 ** 9)
    labels = np.asarray(pkg.place_labels)[pkg.probs.argmax(axis=1)]
    pkg_hit = labels == np.array([f"r{r}c{c}" for r, c in cells[j]])
    return {**out, "hit_package_posterior": float(pkg_hit[ok].mean())}


def hit_rates(probs: np.ndarray, rows: np.ndarray, table: pd.DataFrame, dom,
              truth: dict) -> dict:
    """The share of epochs whose most probable cell under the state posterior ``probs
    (T, S)`` (of the epochs-table ``rows (T,)``) is the true one, all and sighted."""
    cell_id = dom.cells[:, 0] * 10_000 + dom.cells[:, 1]
    ids, inv = np.unique(cell_id, return_inverse=True)
    cell_probs = np.zeros((probs.shape[0], len(ids)))
    np.add.at(cell_probs.T, inv, probs.T)
    j = truth_epochs(table, rows, truth)
    ok = j >= 0
    cells = np.asarray(truth["cells"])
    true_id = cells[j, 0] * 10_000 + cells[j, 1]
    hit = (ids[cell_probs.argmax(axis=1)] == true_id) & ok
    seen = (table["n_range"].to_numpy()[rows] > 0) & ok
    return {"epochs": int(ok.sum()), "hit": float(hit[ok].mean()),
            "sighted_epochs": int(seen.sum()),
            "hit_sighted": float(hit[seen].mean()) if seen.any() else None,
            "chance": 1.0 / len(ids)}


def _cycle_key(cycle: list[tuple[int, int]]) -> frozenset:
    return frozenset(cycle)


def route_scores(entry: Path, truth: dict) -> dict:
    """(b): the learned greedy loop against the true one, from the patroller's own states;
    (c): the ILE."""
    model = learned_model(entry)
    dom = model.domain
    names = list(dom.mdp.state_names)
    theta_true = np.array([truth["reward"][f] for f in dom.mdp.feature_names])
    true_pi = value_iteration(dom.mdp, theta_true, dom.discount).policy
    starts = sorted({names.index(n) for n in truth["state_names"]})
    same = [_cycle_key(greedy_route(dom, model.greedy, s)[1])
            == _cycle_key(greedy_route(dom, true_pi, s)[1]) for s in starts]
    with np.load(entry / "policy.npz") as z:
        theta = z["theta"]
    return {"route": {"states": len(starts), "true_loop_from": int(sum(same)),
                      "true_loop": bool(all(same))},
            "ile": float(metrics.ile(dom.mdp, theta_true, theta, dom.discount)),
            "nile": float(metrics.normalized_ile(dom.mdp, theta_true, theta, dom.discount)),
            "theta": {f: float(v) for f, v in zip(dom.mdp.feature_names, theta)}}


def score(truth_path: Path, learn: Path, method: str = "robust") -> dict:
    """All three scores of one learn result (see the module)."""
    truth = json.loads(Path(truth_path).read_text())
    entry = find_entry(Path(learn), method)
    result = json.loads((entry / "result.json").read_text())
    out = {"truth": str(truth_path), "entry": str(entry), "method": result.get("method"),
           "cell": cell_scores(entry, truth), **route_scores(entry, truth)}
    if result.get("sound_gains"):
        out["sound_gains"] = result["sound_gains"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.roomsim.score", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("truth", type=Path)
    ap.add_argument("learn", type=Path)
    ap.add_argument("--method", default="robust")
    args = ap.parse_args(argv)
    print(json.dumps(score(args.truth, args.learn, args.method), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
