"""A sweep from start to end: plan the points, run them on the cluster, write each point's
results as it comes, then the report (``stages.report``, from the results alone: any
schedule gives the same tables) and ``sweep.json``."""

from __future__ import annotations

import os
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from . import engine, records
from .grid import Grid, Point
from .plan import make_plan


@dataclass(frozen=True)
class SweepOptions:
    """How to run a sweep.

    Attributes:
        out: the sweep's output folder.
        cache: the cache's root (shared by the workers: the same path on each).
        fast: run each grid's fast subset.
        fmt: the report's plot format (png, svg, pdf).
        scheduler: ``local`` or a scheduler's address.
        scheduler_file: a Dask scheduler file (overrides ``scheduler``).
        jobs: local: the number of worker processes; remote: workers to wait for (None:
            do not wait).
        retries: how many times a failing task is run again before it counts as failed.
        tls: certificate paths for a TLS scheduler, or None (Dask's configuration).
        command: the command line, for the records and the report page.
    """

    out: str
    cache: str
    fast: bool = False
    fmt: str = "png"
    scheduler: str = engine.LOCAL
    scheduler_file: str | None = None
    jobs: int | None = None
    retries: int = 2
    tls: engine.Tls | None = None
    command: str = "rirl sweep"

    def __post_init__(self):
        if self.retries < 0 or (self.jobs is not None and self.jobs < 1):
            raise ValueError("retries must be >= 0 and jobs >= 1")


def run_sweep(grid: Grid, points: list[Point], texts: dict[str, str], options: SweepOptions,
              say: Callable[[str], None] = lambda m: None, progress=None) -> dict:
    """Run ``points`` (``grid.points(options.fast)``) and report them.

    ``progress.update(done, detail)`` hears each point's end. Returns ``sweep.json``'s
    record plus ``summary`` (the report stage's, or None when no point succeeded)."""
    start = time.monotonic()
    out = Path(os.path.abspath(options.out))
    sources = {part.folder: part.source for part in grid.parts}
    plan = make_plan(points, sources, out / "logs", options.cache, uuid.uuid4().hex[:8],
                     out=out)
    records.prepare(out, grid)  # after the plan: a bad point's config leaves nothing behind
    order = {t.key: i for i, t in enumerate(plan.tasks)}
    done: dict[str, dict] = {}
    failed = 0

    def on_done(task, value, failure):
        nonlocal failed
        if value is not None:
            records.write_json(records.results_path(out, task.point), value["records"])
        else:
            failed += 1
            say(f"failed {task.point.name} ({failure['stage']}): {failure['error']}")
        done[task.key] = records.point_record(task, value, failure, out)
        if progress is not None:
            progress.update(len(done), f"{failed} failed" if failed else "")

    with engine.connect(options.scheduler, options.jobs, options.scheduler_file, options.tls,
                        say, scratch=out) as (client, cluster):
        say(f"{len(points)} points ({len(plan.preps)} logs) on {cluster}")
        engine.run_tasks(client, plan, options.retries, on_done)
    rows = [done[k] for k in sorted(done, key=order.__getitem__)]
    summary = _report(out, rows, options, grid, texts, cluster)
    record = records.sweep_record(grid, texts, options.command, cluster, options.fast, rows,
                                  time.monotonic() - start,
                                  str(out / "report") if summary else None)
    records.write_json(out / records.SWEEP_FILE, record)
    return {**record, "summary": summary, "out": str(out)}


def _report(out: Path, rows: list[dict], options: SweepOptions, grid: Grid,
            texts: dict[str, str], cluster: str) -> dict | None:
    """The report over this sweep's results (the files of its points that succeeded, in
    the grid's order, whatever else the results folders hold)."""
    from ..stages.report import write_report

    ok = [r for r in rows if r["status"] == "done"]
    if not ok:
        return None
    report = out / "report"
    context = {
        "title": f"rirl sweep: {grid.name}" + (" (fast)" if options.fast else ""),
        "command": options.command, "cluster": cluster, "grid_files": texts,
        # a point's results file, which the page links in its copy at the same relative path
        # under report/ (never outside it)
        "points": [{**r, "result_file": str(out / r["result"])} if r["status"] == "done"
                   else r for r in rows],
    }
    return write_report([out / r["result"] for r in ok], report, options.fmt, context=context)
