"""What a worker runs: a point's simulate, ingest and learn, in-process, through the
content-addressed cache (the stages ``rirl simulate``, ``rirl ingest`` and ``rirl learn``
run, not the commands).

Both functions return plain records (JSON-ready) naming the worker that ran them
(``distributed.get_worker().address``; ``"local"`` outside a Dask worker). Nothing of the
sweep is written into the cache: a cache entry is the same whichever sweep, worker or
scheduler computed it. A worker needs the package, the configs' maps, and the cache and
log folders at the same paths as the client (a shared file system).
"""

from __future__ import annotations

import functools
import time
import warnings
from pathlib import Path

from .plan import PointTask, PrepTask


class TaskError(Exception):
    """A task's failure as the client sees it: ``args = (worker, stage, "Type: message")``
    (plain strings, so that it pickles whatever the original exception held)."""


def _failing(stage: str):
    """Run the wrapped task; an exception becomes a ``TaskError`` naming worker and stage."""
    def wrap(fn):
        @functools.wraps(fn)
        def run(*args):
            try:
                return fn(*args)
            except Exception as exc:  # any failure of the point: reported, never fatal
                raise TaskError(worker_address(), stage, f"{type(exc).__name__}: {exc}") \
                    from None
        return run
    return wrap


def worker_address() -> str:
    """The Dask worker running this call (``tcp://host:port``), else ``"local"``."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return "local"


@_failing("simulate/ingest")
def run_prep(task: PrepTask) -> dict:
    """Simulate the task's log unless it is already there (``write_log`` renames a complete
    log into place, so one that exists is whole), then ingest it into the cache.

    Returns ``{log, simulated, ingest_hit, worker, seconds, notes}``."""
    from ..logs.simulate import write_log
    from ..stages.cache import Cache, publish_modes
    from ..stages.ingest import ingest_entry

    start = time.perf_counter()
    notes: list[str] = []
    log = Path(task.log)
    simulated = not log.is_file()
    if simulated:
        write_log(task.cfg, task.seed, log)
        publish_modes(log)
    entry = ingest_entry([log], task.cfg, Cache(task.cache, warn=notes.append))
    return {"log": str(log), "simulated": simulated, "ingest_hit": entry.hit,
            "worker": worker_address(), "seconds": round(time.perf_counter() - start, 3),
            "notes": notes}


@_failing("learn")
def run_point(task: PointTask, prep: dict) -> dict:
    """Learn the point's methods on its log (ingested by ``prep``, found in the cache).

    Returns ``{records, worker, seconds, warnings, notes, prep}``: ``records`` as ``rirl
    learn --json`` prints them (each result with its cache ``entry`` and ``cache_hit``)."""
    from ..stages.cache import Cache
    from ..stages.learn import learn

    start = time.perf_counter()
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        results = learn(task.log, task.cfg, list(task.point.methods),
                        Cache(task.cache, warn=notes.append))
    records = [{**r, "entry": str(e), "cache_hit": hit} for r, e, hit in results]
    return {"records": records, "worker": worker_address(),
            "seconds": round(time.perf_counter() - start, 3), "warnings": warning_lines(caught),
            "notes": notes, "prep": prep}


def warning_lines(caught) -> list[str]:
    """The caught warnings, one line each, EM's per-iteration decreases as one count."""
    from ..irl.em import LogLikelihoodDecreaseWarning

    drops = [w for w in caught if issubclass(w.category, LogLikelihoodDecreaseWarning)]
    lines = list(dict.fromkeys(str(w.message) for w in caught if w not in drops))
    if drops:
        lines.append(f"the EM objective decreased at {len(drops)} iterations (first: "
                     f"{drops[0].message})")
    return lines
