"""``rirl simulate --config CONFIG --seed N --epochs M --out LOG.mcap``: write a robot-like MCAP log
with ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..errors import UserError
from ..settings import SimulateConfig
from .common import (
    ConfigAliasArg,
    ConfigOption,
    JsonOption,
    SetOption,
    load,
    pick_config,
    print_json,
    user_errors,
    warn_ignored,
)


def simulate(
    config: ConfigAliasArg = None,
    *,
    out: Annotated[Path, typer.Option("--out", "-o", metavar="LOG.mcap", show_default=False,
                                      help="Where to write the log.")],
    config_opt: ConfigOption = None,
    seed: Annotated[
        int | None, typer.Option("--seed", help="Random seed.", min=0, metavar="S",
                                 show_default=f"simulate.seed: {SimulateConfig().seed}")
    ] = None,
    epochs: Annotated[
        int | None,
        typer.Option("--epochs", help="Decision epochs.", min=1, metavar="N",
                     show_default=f"simulate.epochs: {SimulateConfig().epochs}"),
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
    config = pick_config(config, config_opt)
    cfg = load(config, set_)
    from .overrides import SECTION_USE

    warn_ignored(set_, set(SECTION_USE["simulate"]), "simulate",
                 lambda m: quiet or typer.echo(f"simulate: {m}", err=True),
                 {"*": "the simulation reads only domain, sound, range, simulate and topics"})
    with user_errors():
        from ..logs.simulate import write_log

        if out.exists() and out.is_dir():
            raise UserError(f"{out}: is a directory; --out needs a file name")
        refuse_overwrite(out, config, cfg)
        try:
            summary = write_log(cfg, cfg.simulate.seed if seed is None else seed, out, epochs)
        except OSError as exc:
            raise UserError(f"{out}: cannot write the log ({exc.strerror or exc})") from None
        from ..stages.cache import publish_modes

        publish_modes(out)  # a new log gets a normal file's mode (0644), not mkstemp's 0600
    if not quiet:
        msgs = ", ".join(f"{t} {n}" for t, n in summary["messages"].items())
        typer.echo(f"simulate: {summary['domain']}, {summary['epochs']} epochs "
                   f"({summary['duration_s']:g} s), seed {summary['seed']}: {msgs}", err=True)
    if json_:
        print_json(summary)
    else:
        typer.echo(str(out))


def refuse_overwrite(out: Path, config: Path, cfg) -> None:
    """``--out`` must not be the config, and must not replace a log rirl did not write (a
    recorded field log): simulating over it would destroy an input. Re-simulating a log rirl
    wrote (e.g. data/README.md's commands) is allowed: the same command gives the same bytes."""
    if not out.exists():
        return
    if out.resolve() == config.resolve():
        raise UserError(f"{out}: is the config file; --out would overwrite it")
    from ..logs.mcap_read import MAGIC

    try:
        with out.open("rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise UserError(f"{out}: cannot read the existing file ({exc.strerror or exc})") from None
    library = ""
    if head.startswith(MAGIC) and len(head) > 8 + 9 + 4 and head[8] == 0x01:
        import struct

        n = struct.unpack_from("<I", head, 17)[0]  # the header's profile, then its library
        at = 21 + n
        if at + 4 <= len(head):
            m = struct.unpack_from("<I", head, at)[0]
            library = head[at + 4: at + 4 + m].decode("utf-8", "replace")
    if not library.startswith("rirl "):
        what = f"an MCAP log written by {library!r}" if library else "not a log rirl simulate wrote"
        raise UserError(f"{out}: exists and is {what}; refusing to overwrite a possible input "
                        "(delete it or choose another --out)")