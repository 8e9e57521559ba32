"""``rirl info LOG...``: what is in an MCAP log, whether it is healthy, and what rirl would use."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..errors import UserError
from .common import JsonOption, SetOption, load, print_json, warn_ignored


def info(
    logs: Annotated[list[Path], typer.Argument(help="MCAP log files.", metavar="LOG...",
                                               show_default=False)],
    config: Annotated[
        Path | None,
        typer.Option("--config", "-c", metavar="PATH", show_default="the simulator's topics",
                     help="Config whose topic names to check."),
    ] = None,
    set_: SetOption = None,
    json_: JsonOption = False,
) -> None:
    """Describe logs: library, time span, topics (type, encoding, count, decodable), metadata,
    attachments, health (CRCs, summary, truncation), the topics rirl would use, the true reward."""
    from ..logs.info import describe_log, format_text
    from .overrides import SECTION_USE

    def say(msg: str) -> None:
        typer.echo(f"info: {msg}", err=True)

    if set_ and config is None:
        say("warning: --set is ignored without --config (info reads only the config's topics)")
    topics = load(config, set_).topics if config is not None else None
    if config is not None:
        warn_ignored(set_, set(SECTION_USE["info"]), "info", say,
                     {"*": "rirl info reads only the config's topics"})
    results, failed = [], 0
    for path in logs:
        try:
            results.append(describe_log(path, topics))
        except UserError as exc:
            hint = (" (--json and the other on/off options take no value)"
                    if path.name.lower() in ("true", "false") and not path.exists() else "")
            typer.echo(f"rirl: error: {exc}{hint}", err=True)
            failed += 1
    if json_:
        print_json(results if len(logs) != 1 else (results[0] if results else None))
    else:
        typer.echo("\n\n".join(format_text(r) for r in results))
    if failed:
        raise typer.Exit(2)
