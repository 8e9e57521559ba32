"""The report's sound calibration and clock table: what the sound model of each log was.

One row per log (ingest entry) and sound model the results learned from, the methods that
share it named in one cell: the gains the emissions used (calibrated with the reward
when ``sound.calibrate`` or the room model was on, else the config's) against the
configured ones, the noise, the room's floor where the room was calibrated, the floor the
ingest measured (``sound_health``: its 5th percentile of the sound), the calibration's
rounds (a reward step and a sound step each) and its reward steps' iterations in all, and
the ingest's clock check verdict per source log (``meta.json``'s
``sources[i].clock_check``, with the ``--set`` it suggests).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

from ..domains import Motion
from ..errors import UserError

GAINS = tuple(m.gain_key for m in Motion)
NOT_FOUND = "ingest entry not found"  # the result's cache entry or its ingest is not there


def calibration_table(results: list[dict]) -> pd.DataFrame:
    """The table (columns in ``_row``), empty when no result read sound."""
    rows: dict[str, dict] = {}
    for r in results:
        if r.get("observation") not in ("sound", "fused") or not r.get("sound_gains"):
            continue
        row = _row(r)
        key = json.dumps({k: v for k, v in row.items() if k != "methods"}, sort_keys=True,
                         default=str)
        if key in rows:
            rows[key]["methods"] += f", {r['method']}"
        else:
            rows[key] = row
    return pd.DataFrame(list(rows.values()))


def _row(r: dict) -> dict:
    """One result's row: its sound model, gains, noise, floors, rounds and clock."""
    cal = r.get("sound_calibration") or {}
    gains = r["sound_gains"]
    configured = cal.get("configured") or (gains if not cal.get("calibrated") else {})
    room = cal.get("room") or {}
    meta = ingest_meta(r.get("entry"))
    steps = cal.get("fit_iterations") or []
    return {
        "domain": r.get("domain", ""), "methods": r["method"], "input": _input(r),
        "sound_model": (f"{cal.get('model', 'ideal')}, calibrated" if cal.get("calibrated")
                        else "ideal, as configured"),
        **{k: float(gains[k]) for k in GAINS},
        "configured_gains": "/".join(f"{configured[k]:g}" for k in GAINS if k in configured),
        "noise_std": _num(cal["noise_std"] if cal.get("calibrated")
                          else r.get("noise_std_config")),
        "room_floor": _num(room.get("floor")),
        "outlier_share": _num(room.get("outlier")),
        "ingest_floor": _ingest_floor(meta),
        "calibration_rounds": int(cal["rounds"]) if cal.get("calibrated") else 0,
        "calibration_fit_iterations": int(sum(steps)),
        "clock": clock_verdicts(meta),
    }


def _input(r: dict) -> str:
    value = r.get("input")
    return ", ".join(map(str, value)) if isinstance(value, list) else str(value or "")


def _num(x) -> float:
    return math.nan if x is None else float(x)


def ingest_meta(entry: str | None) -> dict | None:
    """The ``meta.json`` of the ingest entry a learn cache entry ``entry`` read (its
    manifest's first input), or None when either is not found."""
    from .cache import Cache

    if not entry or not (Path(entry) / "manifest.json").is_file():
        return None
    try:
        cache, manifest = Cache.of_entry(Path(entry))
        found = cache.lookup("ingest", manifest["inputs"][0])
    except (UserError, OSError, KeyError, IndexError, ValueError):
        return None
    if found is None:
        return None
    try:
        return json.loads((Path(found) / "meta.json").read_text())
    except (OSError, ValueError):
        return None


def _ingest_floor(meta: dict | None) -> str:
    """The sound floor the ingest measured per log (``sound_health.floor_n0_by_log``)."""
    if meta is None:
        return NOT_FOUND
    floors = (meta.get("sound_health") or {}).get("floor_n0_by_log") or []
    return ", ".join("-" if f is None else f"{f:.3g}" for f in floors) or "-"


def clock_verdicts(meta: dict | None) -> str:
    """Per source log of the ingest: ``NAME: verdict`` and the ``--set`` it suggests."""
    if meta is None:
        return NOT_FOUND
    parts = []
    for src in meta.get("sources", []):
        check = src.get("clock_check") or {}
        text = f"{Path(str(src.get('path', '?'))).name}: {check.get('verdict', 'not checked')}"
        if check.get("suggestion"):
            text += f" ({check['suggestion']})"
        parts.append(text)
    return "; ".join(parts) or "-"
