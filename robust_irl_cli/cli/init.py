"""``rirl init DIR``: a starter config (and map) for your own robot, from the package."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import user_errors


def init(
    folder: Annotated[Path, typer.Argument(metavar="DIR", help="Where to write the files "
                                           "(created if missing).")],
    domain: Annotated[str, typer.Option("--domain", "-d", metavar="patrol|corridor",
                                        help="Which domain's starter.")] = "patrol",
    force: Annotated[bool, typer.Option("--force", help="Replace files that exist.")] = False,
) -> None:
    """Write a starter config for your own robot's logs into DIR: config.yaml (topics,
    epoch length, loudness calibration, the map) and, for the patrol, map.yaml + map.pgm (a
    map_server map of the bundled hallway, to replace with your floor's). Prints the files
    written on stdout and what to do next on stderr."""
    from ..stages.starter import write_starter

    with user_errors():
        written = write_starter(folder, domain, force)
    for path in written:
        typer.echo(str(path))
    config = folder / "config.yaml"
    typer.echo(f"next: edit {config} (topics, ingest.epoch_seconds, the map), then\n"
               f"  rirl domain {config} --plot {folder / 'domain.png'}   # check the map\n"
               f"  rirl run {config}                          # learn from run.logs, report",
               err=True)
