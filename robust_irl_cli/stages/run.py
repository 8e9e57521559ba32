"""``rirl run CONFIG``: the main job in one command: ingest the config's logs, learn with
each of ``learn.methods``, report.

Paths in the ``run`` section are relative to the config file's directory.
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
        progress=None) -> dict:
    """Ingest, learn and report; returns the report summary plus the learn results."""
    from .learn import learn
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
    results = learn(logs, cfg, list(cfg.learn.methods), cache, force=force, say=say,
                    progress=progress)
    entries = [entry for _, entry, _ in results]
    summary = write_report(entries, out, fmt)
    summary["learn"] = results
    return summary


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name)
