"""How long to listen: robust-IRL learned from the first 10%, 20%, ..., 100% of a log
(``rirl learn --curve DIR``).

Each point is a learn stage run with ``epochs`` = that share of the log's epochs (the
windows lying wholly inside them; cached like any other), so a point costs one learn.
Per point: the observation time, the answer's policy stability (the posterior draws' with
``learn.estimate: posterior_mean``, else the bootstrap refits'; none when neither ran), and
with ground truth its ILE. A share too short for one complete window is listed as skipped
with the reason. Writes ``curve.csv``, ``curve.json`` and ``curve.png`` (stability, and ILE
where there is ground truth, against the observation time).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path

from ..errors import UserError
from ..settings import Config
from .cache import Cache
from .learn import learn, resolve_input

FRACTIONS = tuple(round(0.1 * k, 1) for k in range(1, 11))
COLUMNS = ("fraction", "epochs", "observed_seconds", "windows", "stability",
           "stability_of", "ile", "identified", "skipped")


def learning_curve(input_path, cfg: Config, cache: Cache,
                   say: Callable[[str], None] = lambda m: None,
                   fractions: tuple[float, ...] = FRACTIONS) -> list[dict]:
    """One row per share of the log (``COLUMNS``)."""
    ing, _ = resolve_input(input_path, cfg, cache, say=say)
    total = int(ing.meta["epochs"])
    seconds = float(ing.meta["epoch_seconds"])
    rows = []
    for f in fractions:
        epochs = max(1, round(f * total))
        row = dict.fromkeys(COLUMNS)
        row.update(fraction=f, epochs=epochs, observed_seconds=round(epochs * seconds, 3))
        try:
            whole = epochs >= total  # the plain learn's own entry
            (result, _, _), = learn(input_path, cfg, ["robust"], cache,
                                    epochs=None if whole else epochs, say=say)
        except UserError as e:  # too short for one window: said, not dropped
            row["skipped"] = str(e)
            rows.append(row)
            continue
        row["windows"] = result["windows"]
        source = result.get("identification") or {}
        row["stability"], row["stability_of"] = source.get("stability"), source.get("source")
        row["identified"] = source.get("identified")
        row["ile"] = result.get("ile")
        rows.append(row)
        say(f"curve: {f:.0%} of the log ({epochs} epochs): stability "
            f"{_pct(row['stability'])}" + ("" if row["ile"] is None
                                          else f", ILE {row['ile']:.4g}"))
    return rows


def write_curve(rows: list[dict], out: Path, title: str) -> list[Path]:
    """``curve.csv``, ``curve.json`` and ``curve.png`` in ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "curve.csv", out / "curve.json", out / "curve.png"]
    with paths[0].open("w", newline="") as fh:
        writer = csv.DictWriter(fh, COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    paths[1].write_text(json.dumps(rows, indent=2) + "\n")
    _plot(rows, paths[2], title)
    return paths


def _plot(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in rows if r["skipped"] is None]
    minutes = [r["observed_seconds"] / 60 for r in done]
    with_ile = any(r["ile"] is not None for r in done)
    fig, axes = plt.subplots(2 if with_ile else 1, 1, figsize=(6, 5 if with_ile else 3),
                             sharex=True, squeeze=False)
    ax = axes[0, 0]
    stab = [(m, r["stability"]) for m, r in zip(minutes, done) if r["stability"] is not None]
    if stab:
        ax.plot(*zip(*stab), "o-")
        of = {r["stability_of"] for r in done if r["stability_of"]}
        ax.set_ylabel(f"policy stability\n({' / '.join(sorted(of))})")
    else:
        ax.text(0.5, 0.5, "no stability: learn.bootstrap is 0 and learn.estimate is map",
                ha="center", va="center", transform=ax.transAxes)
    ax.set_ylim(-0.05, 1.05)
    ax.axhline(0.5, color="grey", lw=0.8, ls="--")
    if with_ile:
        ile = [(m, r["ile"]) for m, r in zip(minutes, done) if r["ile"] is not None]
        axes[1, 0].plot(*zip(*ile), "o-", color="C1")
        axes[1, 0].set_ylabel("ILE (ground truth)")
    axes[-1, 0].set_xlabel("observation time (minutes from the log's start)")
    axes[0, 0].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _pct(x) -> str:
    return "-" if x is None else f"{x:.0%}"
