"""The report's theta table: every learned weight with its credible or bootstrap interval.

One row per (learn result, feature): the estimate, the interval of the weight and of the
direction ``theta_k / |theta|`` at the result's level, the policy stability, and the true
weight where the log carries one. The interval is the posterior's credible interval where
the result has posterior draws (``learn.estimate: posterior_mean``: the answer is their
mean, stability the share of draws acting as it does), else the bootstrap's (``rirl learn``
with ``learn.bootstrap`` > 0: stability the share of refits); ``interval`` says which.
Where neither was computed the interval cells say why ("not computed: learn.bootstrap is 0").
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ..plots.labels import NoiseLabel, result_noise
from .words import NO_TRUTH

COLUMNS = ["domain", "method", "noise", "noise_estimated", "seed", "result", "feature",
           "estimate", "ci_low", "ci_high", "direction", "direction_low", "direction_high",
           "stability", "resamples", "unconverged", "interval", "true", "note"]


def theta_table(results: list[dict]) -> pd.DataFrame:
    """The table (``COLUMNS``) for learn results (``result.json`` records), sorted by domain,
    method, noise, seed, the result's position in ``results`` (``result``) and the domain's
    feature order."""
    rows = []
    for index, r in enumerate(results):
        theta = {k: _num(v) for k, v in (r.get("theta") or {}).items()}
        unit = _unit(theta)
        cred = r.get("credible") or {}
        iv = cred if cred.get("computed") else r.get("intervals") or {}
        kind = ("credible" if iv is cred else "bootstrap") if iv.get("computed") else ""
        truth = r.get("theta_true") or {}
        note = "" if iv.get("computed") else f"not computed: {iv.get('why', 'no bootstrap')}"
        for order, (name, est) in enumerate(theta.items()):
            lo, hi = (iv.get("theta") or {}).get(name, [None, None])
            dlo, dhi = (iv.get("direction") or {}).get(name, [None, None])
            rows.append({
                "domain": r.get("domain", ""), "method": r["method"],
                "noise": result_noise(r).value, "noise_estimated": result_noise(r).estimated,
                "seed": _seed(r), "result": index,
                "feature": name, "estimate": est, "ci_low": _num(lo), "ci_high": _num(hi),
                "direction": unit.get(name, math.nan), "direction_low": _num(dlo),
                "direction_high": _num(dhi), "stability": _num(iv.get("stability")),
                "resamples": int(iv.get("draws", iv.get("resamples", 0))),
                "unconverged": int(iv.get("unconverged", 0)),
                "interval": kind, "true": _num(truth.get(name)), "note": note,
                "_order": order,
            })
    frame = pd.DataFrame(rows, columns=COLUMNS + ["_order"])
    frame = frame.sort_values(["domain", "method", "noise", "seed", "result", "_order"],
                              kind="stable")
    return frame.drop(columns="_order").reset_index(drop=True)


def to_markdown(table: pd.DataFrame) -> str:
    """The table in Markdown: intervals as ``[low, high]``, "not computed" where absent,
    the true weight or "no ground truth"."""
    head = ("| domain | method | noise | seed | feature | estimate | 95% interval | direction | "
            "direction interval | policy stability | refits or draws | true |")
    rule = "|" + "---|" * 12
    body = []
    for row in table.itertuples(index=False):
        missing = not math.isfinite(row.ci_low)
        interval = (row.note or "not computed") if missing else _pair(row.ci_low, row.ci_high)
        direction = "" if missing else _pair(row.direction_low, row.direction_high)
        stability = "" if missing else f"{row.stability:.2f}"
        what = "posterior draws" if row.interval == "credible" else "refits"
        refits = "" if missing else (f"{row.resamples} {what}" + (
            f" ({row.unconverged} unconverged)" if row.unconverged else ""))
        true = f"{row.true:.4g}" if math.isfinite(row.true) else NO_TRUTH
        noise = NoiseLabel(row.noise, bool(row.noise_estimated)).text()
        body.append(f"| {row.domain} | {row.method} | {noise} | {row.seed} | "
                    f"{row.feature} | {row.estimate:.4g} | {interval} | {_cell(row.direction)} "
                    f"| {direction} | {stability} | {refits} | {true} |")
    return "\n".join([head, rule, *body]) + "\n"


def _pair(lo: float, hi: float) -> str:
    return f"[{lo:.4g}, {hi:.4g}]"


def _cell(v: float) -> str:
    return f"{v:.4g}" if math.isfinite(v) else "-"


def _unit(theta: dict) -> dict:
    norm = float(np.linalg.norm(list(theta.values()))) if theta else 0.0
    return {k: (v / norm if norm > 0 else math.nan) for k, v in theta.items()}


def _num(x) -> float:
    return math.nan if x is None else float(x)


def _seed(r: dict) -> str:
    return ",".join(str(s) for s in r.get("log_seeds") or [] if s is not None) or "-"
