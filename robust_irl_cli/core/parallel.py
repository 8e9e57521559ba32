"""Independent calls across worker processes, their results in call order.

``ordered_map(func, items, jobs)`` is ``[func(x) for x in items]`` computed by up to
``jobs`` forked processes. ``func`` may be a closure over large arrays: the workers are
forked after it is set aside, so they inherit it (and the arrays) instead of receiving a
pickled copy; only the items and the results cross between processes. Each result is that
of its own item, whatever worker computed it and in whatever order they finished, so a
caller whose calls depend only on their item (a refit seeded from its index, not from the
worker) gets the same list for any number of workers.

Where forking is not available (no ``fork`` start method), or from inside a daemonic
process (a multiprocessing or Dask worker, which may not have children), or for one job
or one item, the calls run in this process, one after the other.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

_TASK: Callable[[Any], Any] | None = None  # the forked workers' function (inherited)


def available_cores() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def resolve_jobs(jobs: int) -> int:
    """``jobs`` worker processes (or threads), 0 meaning one per available core
    (``available_cores``), or one inside a daemonic process: a Dask or multiprocessing
    worker is one of a pool that already has the cores (a sweep's), and its children or
    threads would only contend with its peers. A ``jobs`` given is taken as given."""
    if jobs < 0:
        raise ValueError(f"jobs: must be >= 0 (0: one per core), got {jobs}")
    if jobs == 0:
        return 1 if mp.current_process().daemon else available_cores()
    return jobs


def can_fork() -> bool:
    """Whether this process may start forked workers."""
    return "fork" in mp.get_all_start_methods() and not mp.current_process().daemon


def _call(item: Any) -> Any:
    assert _TASK is not None, "ordered_map's worker has no task"
    return _TASK(item)


def ordered_map(func: Callable[[Any], Any], items: Sequence[Any], jobs: int = 1) -> list:
    """``[func(x) for x in items]`` in up to ``jobs`` forked processes (module docstring).

    Items are handed out in chunks of about a quarter of each worker's share, so that a
    worker that finishes early takes more. An exception raised by a call is raised here.
    A ``func`` that itself calls ``ordered_map`` runs those calls in its own process
    (workers inherit ``_TASK`` and do not fork again)."""
    global _TASK
    items = list(items)
    workers = min(max(1, jobs), len(items))
    if workers <= 1 or not can_fork() or _TASK is not None:
        return [func(x) for x in items]
    chunk = max(1, len(items) // (4 * workers))
    _TASK = func
    try:
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("fork")) as pool:
            return list(pool.map(_call, items, chunksize=chunk))
    finally:
        _TASK = None
