"""``rirl run CONFIG``: the main job in one command: ingest the config's logs, learn with
each of ``learn.methods``, report.

Paths in the ``run`` section are relative to the config file's directory. With ``jobs > 1``
the ingest fits its epochs in that many processes and the methods are learned side by side
(``learn_methods``, also behind ``rirl learn --jobs``); the results do not depend on it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import UserError

if TYPE_CHECKING:  # config imports this module for RunConfig
    from ..settings import Config
    from .cache import Cache


def resolve(config_path: Path, value: str) -> Path:
    """``value`` as a path, relative ones taken from the config file's directory."""
    import os

    p = Path(value).expanduser()
    return p if p.is_absolute() else Path(os.path.normpath(config_path.parent / p))


def run(config_path: Path, cfg: Config, cache: Cache, *, out: Path | None = None,
        force: bool = False, fmt: str = "png", say: Callable[[str], None] = lambda m: None,
        progress=None, jobs: int = 1, method_done=None) -> dict:
    """Ingest, learn and report; returns the report summary plus the learn results.
    ``progress(method, FitProgress)`` hears robust-IRL's iterations (with ``jobs == 1``),
    ``method_done(done, total)`` each method's end."""
    from .report import write_report

    if not cfg.run.logs:
        raise UserError(f"{config_path}: run.logs: no logs to learn from (list MCAP files there, "
                        "or use rirl learn LOG)")
    logs = [resolve(config_path, p) for p in cfg.run.logs]
    for p in logs:
        if not p.exists():
            raise UserError(f"{p}: log not found (listed in run.logs of {config_path})")
    if out is None:
        out = (resolve(config_path, cfg.run.out) if cfg.run.out
               else Path("runs") / _slug(cfg.domain.label))
    results = learn_methods(logs, cfg, list(cfg.learn.methods), cache, jobs=jobs, force=force,
                            say=say, progress=progress, method_done=method_done)
    entries = [entry for _, entry, _ in results]
    summary = write_report(entries, out, fmt)
    summary["learn"] = results
    return summary


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name)


def learn_methods(input_path, cfg: Config, methods: list[str], cache: Cache, *, jobs: int = 1,
                  force: bool = False, say: Callable[[str], None] = lambda m: None,
                  progress=None, method_done=None) -> list[tuple[dict, Path, bool]]:
    """``stages.learn.learn`` over ``methods`` (same results, same order), with ``jobs > 1``
    in that many processes, one method each: a log is ingested first (its fits in ``jobs``
    processes too) so that every method finds it in the cache. Warnings raised while
    learning are raised again here. ``progress`` (EM iterations) is only heard with
    ``jobs == 1``; ``method_done(done, total)`` after each method."""
    from .learn import learn

    if jobs <= 1 or len(methods) <= 1:  # one call: the methods share the emissions
        out = learn(input_path, cfg, methods, cache, force=force, say=say, progress=progress)
        if method_done:
            method_done(len(out), len(methods))
        return out
    if isinstance(input_path, (list, tuple)) or not Path(input_path).is_dir():
        from .ingest import ingest_logs

        paths = list(input_path) if isinstance(input_path, (list, tuple)) else [input_path]
        if all(Path(p).suffix.lower() not in (".json", ".csv") for p in paths):
            ingest_logs([Path(p) for p in paths], cfg, cache, progress=say, jobs=jobs)
    return _learn_in_processes(input_path, cfg, methods, cache, jobs, force, method_done)


def _learn_in_processes(input_path, cfg, methods, cache, jobs, force, method_done):
    import warnings
    from concurrent.futures import ProcessPoolExecutor, as_completed

    done: dict[str, tuple] = {}
    with ProcessPoolExecutor(max_workers=min(jobs, len(methods))) as pool:
        futures = {pool.submit(_learn_one, input_path, cfg, m, cache.root, force): m
                   for m in methods}
        try:
            for future in as_completed(futures):
                done[futures[future]] = future.result()
                if method_done:
                    method_done(len(done), len(methods))
        except BaseException:
            pool.shutdown(cancel_futures=True)
            raise
    for m in methods:
        for category, message in done[m][1]:
            warnings.warn(message, category, stacklevel=2)
    return [done[m][0] for m in methods]


def _learn_one(input_path, cfg, method, root, force):
    """One method in a worker: its result and the warnings it raised (category, text). The
    cores are the methods' now: its bootstrap and calibration run in this process
    (``learn.jobs`` 1, which the result does not depend on)."""
    import dataclasses
    import warnings

    from .cache import Cache
    from .learn import learn

    cfg = dataclasses.replace(cfg, learn=dataclasses.replace(cfg.learn, jobs=1))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        [result] = learn(input_path, cfg, [method], Cache(root), force=force)
    return result, [(w.category, str(w.message)) for w in caught]
