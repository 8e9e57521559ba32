"""The sweep's own output folder (never the cache's entries, which stay shared).

    OUT/logs/                  simulated logs, shared by every point (and grid) that uses one
    OUT/results/NAME.json      per point: its learn records, as ``rirl learn --json`` prints
                               them (OUT/GRID/results/ for each grid of an ``include:``)
    OUT/report/                the report (``stages.report``), its ``index.html`` included
    OUT/sweep.json             the sweep: grid files and their text, the command, the
                               cluster, per point its worker, cache hits, time or error

Files are written to a temporary beside their place and renamed into it, so a killed sweep
leaves none half written; ``prepare`` removes the temporaries of an earlier killed one.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from .grid import Grid
from .plan import PointTask, results_path  # noqa: F401 (records' API)

SWEEP_FILE = "sweep.json"
RECORD_KIND = "rirl_sweep"


def prepare(out: Path, grid: Grid) -> None:
    """Make the output folders and remove what a killed sweep was still writing there."""
    folders = [out / "logs"] + [out / p.folder / "results" for p in grid.parts]
    for folder in folders:
        folder.mkdir(parents=True, exist_ok=True)
    for leftover in [*(out / "logs").glob(".*.part"),
                     *(f for d in folders[1:] for f in d.glob(".*.tmp"))]:
        leftover.unlink(missing_ok=True)


def json_ready(obj: Any) -> Any:
    """``obj`` with NaN and infinity as None and numpy values as plain ones (strict JSON)."""
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):
        return json_ready(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json(path: Path, obj: Any) -> Path:
    """``obj`` as strict JSON at ``path``, written whole or not at all."""
    text = json.dumps(json_ready(obj), indent=2, sort_keys=True, allow_nan=False,
                      default=str) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(name, 0o666 & ~_umask())
        os.replace(name, path)
    except BaseException:
        Path(name).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    from ..stages.cache import umask

    return umask()


def point_record(task: PointTask, value: dict | None, failure: dict | None,
                 out: Path) -> dict:
    """One point's line in ``sweep.json`` and ``--json``: what it is, where its results are,
    which worker computed it, whether everything was a cache hit, its time or its error."""
    p = task.point
    record = {
        "name": p.name, "grid": p.folder or None, "block": p.block, "config": p.config,
        "seed": p.seed, "methods": list(p.methods), "axes": dict(p.coords),
        "overrides": dict(p.overrides), "log": os.path.relpath(task.log, out),
    }
    if value is None:
        return {**record, "status": "failed", **(failure or {})}
    prep = value["prep"]
    hits = [r["cache_hit"] for r in value["records"]]
    return {**record, "status": "done", "worker": value["worker"],
            "prep_worker": prep["worker"], "simulated": prep["simulated"],
            "ingest_hit": prep["ingest_hit"], "learn_hits": hits,
            "cache_hit": all(hits) and prep["ingest_hit"] and not prep["simulated"],
            "seconds": value["seconds"], "prep_seconds": prep["seconds"],
            "result": str(results_path(Path("."), p)),
            "warnings": value["warnings"], "notes": prep["notes"] + value["notes"]}


def sweep_record(grid: Grid, texts: dict[str, str], command: str, cluster: str,
                 fast: bool, records: list[dict], seconds: float, report: str | None) -> dict:
    """``sweep.json``: the grid files (path, SHA-256, text), the command, the cluster, the
    counts and every point's record, in the grid's order."""
    failed = [r for r in records if r["status"] == "failed"]
    done = [r for r in records if r["status"] == "done"]
    return {
        "kind": RECORD_KIND, "grid": grid.name, "command": command, "cluster": cluster,
        "fast": fast,
        "grid_files": [{"path": path, "sha256": hashlib.sha256(text.encode()).hexdigest(),
                        "text": text} for path, text in texts.items()],
        "points": len(records), "done": len(done), "failed": len(failed),
        "computed": sum(not r["cache_hit"] for r in done),
        "cache_hits": sum(r["cache_hit"] for r in done),
        "workers": sorted({r["worker"] for r in done}),
        "seconds": round(seconds, 3), "report": report, "records": records,
    }
