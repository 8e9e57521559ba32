"""The ``run`` config section: what ``rirl run`` learns from and where it reports."""

from __future__ import annotations

from dataclasses import dataclass

from .schema import spec


@dataclass(frozen=True)
class RunConfig:
    """``run``: what ``rirl run`` learns from and where it reports."""

    logs: tuple[str, ...] = spec((), help="MCAP logs to learn from (relative to the config file)")
    out: str = spec(
        "", help="report directory (relative to the config file; default runs/<domain>)"
    )
