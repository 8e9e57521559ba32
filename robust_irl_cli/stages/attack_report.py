"""Success rates of penetration runs for ``rirl report``: from ``attack.json`` files (written
by ``rirl attack --out``), pooled per (domain, observation, attack setting, noise, method).

A run counts once: the same (experiment seed, run index) found in two files of the same
point is the same patrol, so it is pooled once (the first found; files in the order given,
then sorted by name). Intervals are 95% Wilson score intervals over the pooled runs.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

import pandas as pd

from ..domains.penetration import wilson_interval

GROUP = ["domain", "observation", "setting", "noise", "method"]
ORDER = {"oracle": 0, "robust": 1, "posterior": 2, "mlt": 3, "viterbi": 4, "random": 5}


def is_attack_document(obj) -> bool:
    return isinstance(obj, dict) and isinstance(obj.get("runs"), list) and "attack" in obj \
        and "summary" in obj


def setting_label(attack: dict) -> str:
    """The attack settings that define an experiment (not the methods or the run count)."""
    return (f"observe {attack['observe_seconds']:g}s of {attack['budget_seconds']:g}s, "
            f"speed {attack['speed']:g} m/s, sight {attack['sight_range']:g} m, "
            f"threshold {attack['threshold']:g}, {attack['at_deadline']}, "
            f"{attack.get('model', 'soft')} model")


def collect_attacks(paths: Iterable[str | Path]) -> list[tuple[Path, dict]]:
    """Every ``attack.json`` document under ``paths`` (files or directories, any depth)."""
    docs = []
    for raw in paths:
        p = Path(raw)
        files = sorted(p.rglob("attack.json")) if p.is_dir() else [p]
        for f in files:
            try:
                obj = json.loads(f.read_text())
            except (OSError, UnicodeDecodeError, json.JSONDecodeError):
                continue
            if is_attack_document(obj):
                docs.append((f, obj))
    return docs


def run_frame(docs: list[tuple[Path, dict]]) -> pd.DataFrame:
    """One row per (point, seed, run): the outcome. ``attrs["duplicates"]`` counts runs
    found twice (pooled once)."""
    rows = []
    for _, doc in docs:
        setting = setting_label(doc["attack"])
        for r in doc["runs"]:
            rows.append({"domain": doc["domain"], "observation": doc.get("observation", ""),
                         "setting": setting, "noise": float(doc["noise_std"]),
                         "method": r["method"], "seed": int(r["seed"]), "run": int(r["run"]),
                         "outcome": r["outcome"]})
    frame = pd.DataFrame(rows, columns=GROUP + ["seed", "run", "outcome"])
    dup = frame.duplicated(subset=GROUP + ["seed", "run"], keep="first")
    frame = frame[~dup].reset_index(drop=True)
    frame.attrs["duplicates"] = int(dup.sum())
    return frame


def success_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Per point: runs, successes, seen, out of time, success rate, 95% Wilson interval."""
    rows = []
    for key, g in frame.groupby(GROUP, sort=True):
        n, k = len(g), int((g["outcome"] == "success").sum())
        lo, hi = wilson_interval(k, n)
        rows.append(dict(zip(GROUP, key), runs=n, success=k,
                         seen=int((g["outcome"] == "seen").sum()),
                         out_of_time=int((g["outcome"] == "out_of_time").sum()),
                         success_rate=k / n, ci_low=lo, ci_high=hi))
    cols = GROUP + ["runs", "success", "seen", "out_of_time", "success_rate", "ci_low", "ci_high"]
    table = pd.DataFrame(rows, columns=cols)
    if not table.empty:
        table["_order"] = table["method"].map(lambda m: ORDER.get(m, 9))
        table = table.sort_values(GROUP[:-1] + ["_order"]).drop(columns="_order")
    return table.reset_index(drop=True)


def success_vs_noise(table: pd.DataFrame, domain: str, observation: str):
    """Success rate (95% Wilson interval) against sound noise, one line per method, for one
    observation model (of several attack settings, the one with the most points)."""
    import matplotlib.pyplot as plt
    import numpy as np

    from ..plots.report_plots import NOISE_LABEL, STYLE, _log_x

    t = table[(table["domain"] == domain) & (table["observation"] == observation)]
    if t.empty:
        return None
    setting = t["setting"].value_counts().sort_index().idxmax()
    t = t[t["setting"] == setting]
    names = {"oracle": "oracle (true policy)", "robust": "robust-IRL",
             "posterior": "robust-IRL, posterior draws",
             "mlt": "most likely trajectory", "viterbi": "Viterbi hard-EM",
             "random": "random attack"}
    colors = {**STYLE, "random": "tab:gray"}
    fig, ax = plt.subplots(figsize=(7, 4.2))
    methods = sorted(t["method"].unique(), key=lambda m: ORDER.get(m, 9))
    many = t["noise"].nunique() > 1
    for i, m in enumerate(methods):
        g = t[t["method"] == m].sort_values("noise")
        x = g["noise"].to_numpy() if many else np.full(len(g), float(i))
        y = g["success_rate"].to_numpy()
        err = np.clip(np.vstack([y - g["ci_low"].to_numpy(), g["ci_high"].to_numpy() - y]), 0, None)
        # the oracle is drawn open and dashed: a learner that acts as it does lies on top of it
        style = ({"marker": "s", "markersize": 10, "fillstyle": "none", "linestyle": "--"}
                 if m == "oracle" else {"marker": "o"})
        ax.errorbar(x, y, yerr=err, capsize=4, label=names.get(m, m), color=colors.get(m), **style)
    if many:
        _log_x(ax, t["noise"])
        ax.set_xlabel(NOISE_LABEL)
    else:
        ax.set_xticks(range(len(methods)), [names.get(m, m) for m in methods], fontsize=8)
        ax.set_xlabel(f"method (sound noise {t['noise'].iloc[0]:g})")
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("success rate (reached the goal unseen)")
    n = int(t["runs"].min())
    ax.set_title(f"{domain}: penetrating the patrol, success rate (95% Wilson interval, "
                 f">= {n} runs)\n{setting}; observation: {observation}", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig
