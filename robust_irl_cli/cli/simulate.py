"""``rirl simulate CONFIG --seed N --epochs M --out LOG.mcap``: write a robot-like MCAP log with ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..errors import UserError
from .common import ConfigArg, JsonOption, SetOption, load, print_json, user_errors


def simulate(
    config: ConfigArg,
    out: Annotated[Path, typer.Option("--out", "-o", help="Where to write the log (.mcap).")],
    seed: Annotated[int | None, typer.Option("--seed", help="Random seed (default: simulate.seed).", min=0)] = None,
    epochs: Annotated[
        int | None, typer.Option("--epochs", help="Decision epochs (default: simulate.epochs).", min=1)
    ] = None,
    set_: SetOption = None,
    json_: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No summary on stderr.")] = False,
) -> None:
    """Simulate the expert patrolling under its true reward and record its sensors as an MCAP log.

    Sound intensity (std_msgs/Float32, optionally raw audio), range sightings
    (geometry_msgs/PointStamped, or sensor_msgs/LaserScan) and a JSON ground-truth channel;
    the same seed writes the same bytes. Prints the log's path on stdout.
    """
    cfg = load(config, set_)
    with user_errors():
        from ..logs.simulate import write_log

        if out.exists() and out.is_dir():
            raise UserError(f"{out}: is a directory; --out needs a file name")
        try:
            summary = write_log(cfg, cfg.simulate.seed if seed is None else seed, out, epochs)
        except OSError as exc:
            raise UserError(f"{out}: cannot write the log ({exc.strerror or exc})") from None
    if not quiet:
        msgs = ", ".join(f"{t} {n}" for t, n in summary["messages"].items())
        typer.echo(f"simulate: {summary['domain']}, {summary['epochs']} epochs "
                   f"({summary['duration_s']:g} s), seed {summary['seed']}: {msgs}", err=True)
    if json_:
        print_json(summary)
    else:
        typer.echo(str(out))
