"""``rirl ingest LOG... --config CONFIG``: logs -> the per-epoch observation table (cached)."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from ..errors import UserError
from .common import (
    CacheDirOption,
    ConfigOption,
    ForceOption,
    JobsOption,
    JsonOption,
    QuietOption,
    SetOption,
    load,
    pick_config,
    print_json,
    user_errors,
    warn_ignored,
)


@contextmanager
def _os_errors(cache_dir, out):
    """A cache or output directory that cannot be written: one line, exit 2."""
    try:
        yield
    except OSError as exc:
        where = exc.filename or out or cache_dir or "the cache"
        raise UserError(f"{where}: cannot write ({exc.strerror or exc}); "
                        "check --cache-dir / --out") from None


ARTIFACTS = ("epochs.csv", "samples.npz", "meta.json", "manifest.json")


def _check_out(out: Path | None, logs: list[Path]) -> None:
    """``--out`` is a directory the artifacts are copied into; none of them may land on an
    input."""
    if out is None:
        return
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: cannot write the artifacts there: it is a file"
                        f"{' (an input log)' if out in logs else ''}; --out needs a directory")
    targets = {(out / n).resolve() for n in ARTIFACTS}
    for log in logs:
        if log.exists() and log.resolve() in targets:
            raise UserError(f"--out {out}: would overwrite the input log {log}")


def ingest(
    logs: Annotated[list[Path], typer.Argument(help="MCAP log files (each one run of the expert).",
                                               metavar="LOG...", show_default=False)],
    config: ConfigOption = None,
    set_: SetOption = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", metavar="DIR", show_default=False,
                     help="Also copy the artifacts into this directory."),
    ] = None,
    cache_dir: CacheDirOption = None,
    force: ForceOption = False,
    jobs: JobsOption = 1,
    json_: JsonOption = False,
    quiet: QuietOption = False,
    verbose: Annotated[
        bool, typer.Option("--verbose", "-v", help="Per-log details on stderr.")
    ] = False,
) -> None:
    """Decode the configured topics, cut the run into epochs and windows, fit the sound curve per
    epoch, summarise sightings, join ground truth. Writes epochs.csv, samples.npz, meta.json and
    manifest.json into the cache; prints the result's directory on stdout."""
    cfg = load(pick_config(None, config), set_)
    from ..stages.cache import Cache
    from ..stages.ingest import ingest_entry, load_ingest
    from .overrides import ingest_keys

    def say(msg: str) -> None:
        if not quiet:
            typer.echo(f"ingest: {msg}", err=True)

    warn_ignored(set_, ingest_keys(cfg), "ingest", say)
    with user_errors():
        _check_out(out, logs)
    with user_errors(), _os_errors(cache_dir, out):
        found = ingest_entry(logs, cfg, Cache(cache_dir), force=force,
                             progress=say if verbose and not quiet else None, jobs=jobs)
        entry = found.path
        meta = load_ingest(entry).meta
        if out is not None:
            Cache(cache_dir).copy_out(entry, out)
    if not quiet:
        if found.hit:
            typer.echo(f"ingest: cache hit: {entry}", err=True)
        _print_summary(meta)
    where = out if out is not None else entry
    if json_:
        print_json({"path": str(where), "entry": str(entry), "cache_hit": found.hit,
                    "epochs": meta["epochs"], "windows": meta["windows"],
                    "pooled_noise_std": meta["pooled_noise_std"]})
    else:
        typer.echo(str(where))


def _print_summary(meta: dict) -> None:
    """On stderr: epochs, windows and noise; then what each log's ingest noted, left out,
    skipped or salvaged."""
    sources = meta["sources"]
    noise = meta["pooled_noise_std"]
    if noise is not None:
        typer.echo(f"ingest: {meta['epochs']} epochs in {meta['windows']} windows from "
                   f"{len(sources)} log(s); pooled noise std {noise:.4g}", err=True)
    else:
        typer.echo(f"ingest: {meta['epochs']} epochs in {meta['windows']} windows; no sound fit",
                   err=True)
    for line in _note_lines(sources):
        typer.echo(line, err=True)
    for src in sources:
        for line in _dropped(src):
            typer.echo(f"ingest: warning: {src['path']}: {line}", err=True)
    for src in sources:
        for s in src["skipped_channels"]:
            typer.echo(f"ingest: warning: skipped channel {s['topic']} ({s['reason']})", err=True)
    for src in sources:
        if not src["health"]["healthy"]:
            h = src["health"]
            typer.echo(f"ingest: warning: salvaged {h['messages_read']} messages from "
                       f"{src['path']}: " + "; ".join(h["problems"]), err=True)


def _note_lines(sources: list[dict]) -> list[str]:
    """Each log's notes (warnings), then the clock check's lines that are no warning (a robot
    that moves continuously: docs/clock.md)."""
    lines = [f"ingest: warning: {src['path']}: {note}" for src in sources
             for note in src.get("notes", [])]
    return lines + [f"ingest: {src['path']}: {(src.get('clock_check') or {})['info']}"
                    for src in sources if (src.get("clock_check") or {}).get("info")]


def _dropped(src: dict) -> list[str]:
    """What the ingest of one log left out or repaired, one line each (nothing silently)."""
    out = [f"{n} messages on {topic} could not be decoded (left out)"
           for topic, n in sorted(src.get("undecodable_messages", {}).items()) if n]
    for what, counts in (("sound samples", src.get("sound_samples") or {}),
                         ("range sightings", src.get("range_sightings") or {})):
        parts = [f"{counts[k]} {label}" for k, label in
                 (("non_finite", "non-finite"), ("duplicates", "exact duplicates"),
                  ("outside_run", "outside the run's epochs")) if counts.get(k)]
        if parts:
            out.append(f"{what} left out: {', '.join(parts)} (of {counts.get('received', 0)})")
    ooo = {t: n for t, n in (src.get("out_of_order_messages") or {}).items() if n}
    if ooo:
        out.append("messages out of time order (sorted): "
                   + ", ".join(f"{n} on {t}" for t, n in sorted(ooo.items())))
    return out
