"""``rirl run --config CONFIG``: ingest the config's logs, learn with robust-IRL and the
baseline, report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import (
    CacheDirOption,
    ConfigAliasArg,
    ConfigOption,
    ForceOption,
    FormatOption,
    JobsOption,
    JsonOption,
    QuietOption,
    SetOption,
    check_format,
    load,
    pick_config,
    print_json,
    report_warnings,
    user_errors,
    warn_ignored,
)


def run(
    config: ConfigAliasArg = None,
    config_opt: ConfigOption = None,
    set_: SetOption = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", metavar="DIR", help="Report "
                   "directory.", show_default="run.out from the config, else runs/<domain>")
                   ] = None,
    fmt: FormatOption = "png",
    jobs: JobsOption = 1,
    cache_dir: CacheDirOption = None,
    force: ForceOption = False,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """The main job: ingest run.logs, learn with each of learn.methods (robust-IRL and the most
    likely trajectory baseline by default), write the report; print the ILE table and where
    the plots are."""
    import warnings

    config = pick_config(config, config_opt)
    cfg = load(config, set_)
    from ..stages.cache import Cache
    from ..stages.progress import Progress, em_reporter
    from ..stages.run import run as run_stage
    from ..stages.words import ILE_MEANING, has_truth
    from .learn import table, warn_unconverged
    from .overrides import ingest_keys, learn_keys

    def say(msg: str) -> None:
        if not quiet:
            typer.echo(f"run: {msg}", err=True)

    methods = list(cfg.learn.methods)
    warn_ignored(set_, ingest_keys(cfg) | learn_keys(cfg, methods) | {"run"}, "run", say)
    with user_errors(), warnings.catch_warnings(record=True) as caught, \
            Progress("run", "methods", len(methods), quiet=quiet) as progress:
        warnings.simplefilter("always")
        check_format(fmt)
        summary = run_stage(config, cfg, Cache(cache_dir), out=out, force=force, fmt=fmt, say=say,
                            jobs=jobs, progress=em_reporter(progress),
                            method_done=lambda done, total: progress.update(done, ""))
    report_warnings(caught, say)
    for r, entry, hit in summary["learn"]:
        if hit:
            say(f"cache hit: {r['method']}: {entry}")
    results = [r for r, _, _ in summary["learn"]]
    warn_unconverged(results, cfg.learn.max_iter, say)
    if json_:
        print_json({"results": results, "plots": summary["plots"], "out": summary["out"]})
        return
    typer.echo(table(results))
    if has_truth(results):  # without ground truth the table says so and there is no ILE
        typer.echo(ILE_MEANING)
    typer.echo(f"report: {summary['out']}")
    for p in summary["plots"]:
        typer.echo(f"plot: {p}")
