"""``rirl init DIR``: a starter config (and map) for your own robot, from the package; with
``--from LOG``, a config filled from the robot's log."""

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
    from_log: Annotated[Path | None, typer.Option(
        "--from", metavar="LOG", help="Fill the config from this MCAP log (patrol only): its "
        "topics, frames, the listener's pose from /tf_static, the scanner's range_max, the "
        "map from /map, a cell size and an epoch length suggested; checked by ingesting the "
        "log with it.")] = None,
    map_file: Annotated[Path | None, typer.Option(
        "--map", metavar="MAP.yaml", help="With --from: the floor's map_server map (its YAML), "
        "for a log without /map (named in domain.patrol.map_file).")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace files that exist.")] = False,
) -> None:
    """Write a starter config for your own robot's logs into DIR: config.yaml (topics,
    epoch length, loudness calibration, the map) and, for the patrol, map.yaml + map.pgm (a
    map_server map of the bundled hallway, to replace with your floor's). With --from LOG,
    config.yaml only, filled from the log (its map is the log's /map). Prints the files
    written on stdout and what to do next on stderr."""
    if from_log is not None:
        _init_from(folder, domain, from_log, map_file, force)
        return
    if map_file is not None:
        with user_errors():
            from ..errors import UserError

            raise UserError("rirl init: --map goes with --from LOG (a starter's map is "
                            "map.yaml + map.pgm, written beside config.yaml)")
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


def _init_from(folder: Path, domain: str, log: Path, map_file: Path | None,
               force: bool) -> None:
    from ..errors import UserError
    from ..stages.from_log import config_from_log
    from ..stages.starter import check_destinations, write_files

    with user_errors():
        if domain != "patrol":
            raise UserError(f"rirl init --from: writes a patrol config (the map is the log's "
                            f"/map), not --domain {domain}; for a corridor use rirl init DIR "
                            "--domain corridor")
        check_destinations(folder, ["config.yaml"], force)  # before reading the log
        made = config_from_log(log, folder, map_file)
        written = write_files(folder, [("config.yaml", made.text.encode("utf-8"))], force)
    for path in written:
        typer.echo(str(path))
    for line in made.lines:
        typer.echo(f"init: {line}", err=True)
    if made.checks:
        typer.echo("check before learning:", err=True)
        for item in made.checks:
            typer.echo(f"  - {item}", err=True)
    config = written[0]
    typer.echo(f"next: check {config} (the items above), then\n"
               f"  rirl ingest -c {config} {log}   # the epochs table, its warnings\n"
               f"  rirl run {config}   # learn from run.logs, report", err=True)
