"""``rirl sweep GRID.yaml``: a grid of points (simulate, ingest, learn) on a Dask cluster,
then one report."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Annotated

import typer

from ..errors import one_line
from .common import (
    CacheDirOption,
    FormatOption,
    JsonOption,
    QuietOption,
    at_least,
    check_format,
    print_json,
    user_errors,
)

PathOption = Annotated[Path | None, typer.Option(metavar="PATH", show_default=False)]


def sweep(
    grid: Annotated[Path, typer.Argument(help="The grid file (YAML), e.g. "
                                         "pipelines/noise_sweep.yaml.", metavar="GRID",
                                         show_default=False)],
    scheduler: Annotated[str | None, typer.Option(
        "--scheduler", metavar="local|ADDRESS", show_default="$DASK_SCHEDULER_ADDRESS, else local",
        help="local: a cluster of --jobs worker processes on this machine (127.0.0.1 only, "
        "TLS with credentials made for this run); or a running scheduler's address, e.g. "
        "tcp://10.0.0.5:8786 or tls://...")] = None,
    scheduler_file: Annotated[Path | None, typer.Option(
        "--scheduler-file", metavar="PATH", show_default=False,
        help="Connect to the scheduler a Dask scheduler file names (dask-jobqueue, dask "
        "scheduler --scheduler-file).")] = None,
    jobs: Annotated[int | None, typer.Option(
        "--jobs", "-j", metavar="N", show_default="1 (local)", callback=at_least(1, "--jobs"),
        help="Local: worker processes. Remote: wait until N workers joined. The results do "
        "not depend on it.")] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="DIR", show_default="runs/<grid>[-fast]",
        help="The sweep's folder: logs/, results/, report/, sweep.json.")] = None,
    cache_dir: CacheDirOption = None,
    fast: Annotated[bool, typer.Option("--fast", help="Run the grid's fast subset (its fast: "
                                       "section).")] = False,
    fmt: FormatOption = "png",
    retries: Annotated[int, typer.Option(
        "--retries", metavar="N", callback=at_least(0, "--retries"),
        help="Run a failing point again up to N times before listing it as failed.")] = 2,
    tls_ca_file: Annotated[Path | None, typer.Option(
        "--tls-ca-file", metavar="PATH", show_default=False,
        help="TLS: the CA certificate of a tls:// scheduler (with --tls-cert, --tls-key).")
    ] = None,
    tls_cert: Annotated[Path | None, typer.Option(
        "--tls-cert", metavar="PATH", show_default=False,
        help="TLS: this client's certificate (PEM).")] = None,
    tls_key: Annotated[Path | None, typer.Option(
        "--tls-key", metavar="PATH", show_default=False,
        help="TLS: this client's private key (PEM).")] = None,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Run every point of a grid (configs x --set axes x seeds, each learned with the grid's
    methods) as tasks on a Dask cluster, through the cache, then write the report. A failing
    point is retried, then listed with its error (exit 1); the others go on. Rerunning a
    finished sweep computes nothing. Workers need the cache and --out on a shared file
    system."""
    from ..stages.progress import Progress
    from ..sweep import engine
    from ..sweep.gridfile import read_grid
    from ..sweep.run import SweepOptions, run_sweep

    def say(msg: str) -> None:
        if not quiet:
            typer.echo(one_line(f"sweep: {msg}"), err=True)

    with user_errors():
        check_format(fmt)
        spec, texts = read_grid(grid)
        points = spec.points(fast)
        tls = engine.Tls.from_options(tls_ca_file, tls_cert, tls_key)
        if scheduler_file is not None:  # checked before anything is planned or written
            engine.scheduler_file_address(str(scheduler_file))
        where = scheduler or engine.default_scheduler()
        folder = out or Path("runs") / (spec.name + ("-fast" if fast else ""))
        options = SweepOptions(
            out=str(folder), cache=str(_cache_root(cache_dir)), fast=fast, fmt=fmt,
            scheduler=where, scheduler_file=None if scheduler_file is None else str(scheduler_file),
            jobs=jobs, retries=retries, tls=tls,
            command=_command(grid, where, scheduler_file, jobs, folder, cache_dir, fast, fmt,
                             retries, (tls_ca_file, tls_cert, tls_key)))
        with Progress("sweep", "points", len(points), quiet=quiet) as progress:
            record = run_sweep(spec, points, texts, options, say, progress)
    _print(record, json_, quiet)
    if record["failed"]:
        raise typer.Exit(1)


def _cache_root(cache_dir: Path | None) -> Path:
    """The cache the workers share, as an absolute path (the same on every worker)."""
    from ..stages.cache import default_root

    return (cache_dir or default_root()).absolute()


def _command(grid, scheduler, scheduler_file, jobs, out, cache_dir, fast, fmt, retries,
             tls) -> str:
    """The command line that makes this sweep again (options at their values)."""
    args = ["rirl", "sweep", str(grid), "--out", str(out)]
    if scheduler_file is not None:
        args += ["--scheduler-file", str(scheduler_file)]
    else:
        args += ["--scheduler", scheduler]
    if jobs is not None:
        args += ["--jobs", str(jobs)]
    if cache_dir is not None:
        args += ["--cache-dir", str(cache_dir)]
    args += ["--fast"] if fast else []
    args += ["--format", fmt] if fmt != "png" else []
    args += ["--retries", str(retries)] if retries != 2 else []
    for flag, path in zip(("--tls-ca-file", "--tls-cert", "--tls-key"), tls):
        args += [flag, str(path)] if path is not None else []
    return shlex.join(args)


def _print(record: dict, json_: bool, quiet: bool) -> None:
    """The summary on stderr (failed points even with -q), the ILE table or JSON on stdout."""
    failed = [r for r in record["records"] if r["status"] == "failed"]
    say = lambda line: typer.echo(one_line(line), err=True)  # escaped and cut
    if not quiet:
        say(f"sweep: {record['points']} points: {record['computed']} computed, "
            f"{record['cache_hits']} all cache hits, {record['failed']} failed, in "
            f"{record['seconds']:.1f} s on {record['cluster']}")
        warned = [r for r in record["records"] if r.get("warnings") or r.get("notes")]
        if warned:
            say(f"sweep: warnings in {len(warned)} points (first: {warned[0]['name']}: "
                f"{(warned[0]['warnings'] + warned[0]['notes'])[0]}); sweep.json lists them")
    for r in failed:
        say(f"sweep: failed {r['name']} ({r['stage']}): {r['error']}")
    summary = record.pop("summary")
    if json_:
        print_json(record)
        return
    if summary is None:
        typer.echo("sweep: no point succeeded: no report", err=True)
        return
    from ..stages.report import to_markdown

    tables = summary["tables"]
    for k in ("ile", "success"):
        if k in tables:
            typer.echo(to_markdown(tables[k]).rstrip("\n"))
    typer.echo(f"report: {summary['out']}")
