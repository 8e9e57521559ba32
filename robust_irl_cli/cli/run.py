"""``rirl run CONFIG``: ingest the config's logs, learn with robust-IRL and the baseline, report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import (
    CacheDirOption,
    ConfigArg,
    ForceOption,
    JsonOption,
    QuietOption,
    SetOption,
    load,
    print_json,
    report_warnings,
    user_errors,
)


def run(
    config: ConfigArg,
    set_: SetOption = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Report directory "
                   "(default: run.out from the config, else runs/<domain>).")] = None,
    fmt: Annotated[str, typer.Option("--format", help="Plot format: png, svg or pdf.")] = "png",
    cache_dir: CacheDirOption = None,
    force: ForceOption = False,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """The main job: ingest run.logs, learn with each of learn.methods (robust-IRL and the most
    likely trajectory baseline by default), write the report; print the ILE table and where
    the plots are."""
    import warnings

    cfg = load(config, set_)
    from ..stages.cache import Cache
    from ..stages.run import run as run_stage
    from .learn import table

    def say(msg: str) -> None:
        if not quiet:
            typer.echo(f"run: {msg}", err=True)

    with user_errors(), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if fmt not in ("png", "svg", "pdf"):
            from ..errors import UserError

            raise UserError(f"--format: expected png, svg or pdf, got {fmt!r}")
        summary = run_stage(config, cfg, Cache(cache_dir), out=out, force=force, fmt=fmt, say=say)
    report_warnings(caught, say)
    for r, entry, hit in summary["learn"]:
        if hit:
            say(f"cache hit: {r['method']}: {entry}")
    results = [r for r, _, _ in summary["learn"]]
    if json_:
        print_json({"results": results, "plots": summary["plots"], "out": summary["out"]})
        return
    typer.echo(table(results))
    typer.echo(f"report: {summary['out']}")
    for p in summary["plots"]:
        typer.echo(f"plot: {p}")
