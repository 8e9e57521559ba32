"""``rirl cache ls | show KEY | clear``: what the cache holds, one entry in full, removal by
stage or age."""

from __future__ import annotations

from typing import Annotated

import typer

from .common import (
    CONTEXT,
    CacheDirOption,
    Command,
    Group,
    JsonOption,
    QuietOption,
    print_json,
    user_errors,
)

app = typer.Typer(help="List, inspect and remove cache entries (ingest, learn and attack "
                  "results).", no_args_is_help=True, cls=Group, context_settings=CONTEXT,
                  rich_markup_mode="markdown")

StageOption = Annotated[
    str | None,
    typer.Option("--stage", "-s", metavar="ingest|learn|attack", show_default="every stage",
                 help="Only this stage's entries."),
]


def _what(row: dict) -> str:
    """One entry's inputs in a few words, on one line (they come from the entry's files: a
    newline or another control character in them is escaped, ``\\n``, ``\\x1b``)."""
    from ..stages.cache_index import printable

    return printable(_inputs_text(row))


def _inputs_text(row: dict) -> str:
    i = row["inputs"]
    if row["stage"] == "ingest":
        return ", ".join(str(p) for p in i.get("logs") or []) or "?"
    if row["stage"] == "learn":
        src, key = i.get("input"), i.get("ingest_entry") or "?"
        src = ", ".join(src) if isinstance(src, list) else src
        if not src or (isinstance(src, str) and key in src):  # an ingest entry: its key
            src = f"ingest {key[:12]}"
        return f"{i.get('method')} on {src}"
    if row["stage"] == "attack":
        return f"{i.get('method')}, run {i.get('run')} of seed {i.get('seed')}"
    return str(i)


def _table(rows: list[dict]) -> str:
    from ..stages.cache_index import human_size
    from ..stages.progress import duration

    lines = [f"{'stage':<7} {'key':<12} {'age':>7} {'size':>10}  inputs"]
    for r in rows:
        lines.append(f"{r['stage']:<7} {r['key'][:12]:<12} {duration(r['age_seconds']):>7} "
                     f"{human_size(r['size']):>10}  {_what(r)}")
    return "\n".join(lines)


@app.command("ls", cls=Command)
def ls(stage: StageOption = None, cache_dir: CacheDirOption = None,
       json_: JsonOption = False) -> None:
    """List the cache's entries by stage, newest first: key, age, size and inputs (with
    --json also each entry's settings)."""
    from ..stages.cache import Cache
    from ..stages.cache_index import survey

    with user_errors():
        cache = Cache(cache_dir)
        rows, leftovers, foreign = survey(cache, stage)
    if json_:
        print_json({"root": str(cache.root), "entries": rows,
                    "leftovers": [str(p) for p in leftovers],
                    "not_the_cache_s": [str(p) for p in foreign]})
        return
    if not rows:
        typer.echo(f"cache: no entries in {cache.root}", err=True)
    else:
        typer.echo(_table(rows))
    if leftovers:
        typer.echo(f"cache: {len(leftovers)} leftovers (temporaries, damaged entries moved "
                   "aside); rirl cache clear removes those no running process owns", err=True)
    if foreign:
        typer.echo(f"cache: {len(foreign)} paths in it are not the cache's (other files, "
                   "symlinks): not listed, and rirl cache clear leaves them alone", err=True)


@app.command("show", cls=Command)
def show(key: Annotated[str, typer.Argument(metavar="KEY", show_default=False,
                                            help="A key (at least its first 4 hex digits, as "
                                            "rirl cache ls prints it) or an entry's directory.")],
         cache_dir: CacheDirOption = None, json_: JsonOption = False) -> None:
    """One entry in full: its inputs, settings, files with sizes, whether they are intact,
    packages and git commit."""
    import json

    from ..stages.cache import Cache
    from ..stages.cache_index import human_size, printable
    from ..stages.cache_index import show as show_entry
    from ..stages.progress import duration

    with user_errors():
        info = show_entry(Cache(cache_dir), key)
    if json_:
        print_json(info)
        return
    intact = "yes" if not info["damaged_files"] else "no: " + ", ".join(info["damaged_files"])
    lines = [f"stage     {info['stage']}", f"key       {info['key']}",
             f"path      {printable(info['path'])}",
             f"created   {info['created']} ({duration(info['age_seconds'])} ago)",
             f"size      {human_size(info['size'])}", f"inputs    {_what(info)}",
             f"intact    {printable(intact)}", f"seed      {printable(info['seed'])}",
             f"git       {printable(info['git_commit'])}", "files"]
    lines += [f"  {printable(n):<20} {human_size(s):>10}" for n, s in info["files"].items()]
    lines += ["settings", json.dumps(info["settings"], indent=2, sort_keys=True)]
    typer.echo("\n".join(lines))


@app.command("clear", cls=Command)
def clear(
    stage: StageOption = None,
    older_than: Annotated[str | None, typer.Option(
        "--older-than", metavar="AGE", show_default="any age",
        help="Only entries at least this old: a number and s, m, h, d or w, e.g. 7d.")] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", "-n",
                                          help="Say what would go; remove nothing.")] = False,
    cache_dir: CacheDirOption = None,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Remove entries (by stage and age; everything when neither is given) and, without
    --older-than, the leftovers of killed runs. The next run recomputes what it needs. Only
    the cache's own entries and temporaries go: the folder must be a cache (its CACHEDIR.TAG),
    anything else in it is left alone and said so, and no symlink is followed."""
    from ..stages.cache import Cache
    from ..stages.cache_index import clear as clear_entries
    from ..stages.cache_index import parse_age

    with user_errors():
        age = parse_age(older_than) if older_than is not None else None
        cache = Cache(cache_dir)
        done = clear_entries(cache, stage, age, dry_run)
    if json_:
        print_json({**done, "removed": [r["path"] for r in done["removed"]]})
        return
    _say_cleared(cache, done, quiet)


def _say_cleared(cache, done: dict, quiet: bool) -> None:
    """What ``clear`` removed (would remove: ``--dry-run``) on stdout, path by path; what it
    left alone and the totals on stderr."""
    import os

    from ..stages.cache_index import human_size, printable

    verb = "would remove" if done["dry_run"] else "removed"
    for r in done["removed"]:
        typer.echo(f"{verb} {r['stage']}/{r['key'][:12]}  {printable(r['path'])}  {_what(r)}")
    for p in done["leftovers_removed"]:
        typer.echo(f"{verb} {printable(p)}")
    if quiet:
        return
    if done["adopted"]:
        tag = "would tag" if done["dry_run"] else "tagged"
        typer.echo(f"cache: {printable(cache.root)} holds only the cache's files (an older "
                   f"rirl's cache): {tag} it with CACHEDIR.TAG", err=True)
    for p in done["left_alone"]:
        why = " (a symlink, not followed)" if os.path.islink(p) else ""
        typer.echo(f"cache: not the cache's, left alone: {printable(p)}{why}", err=True)
    extra = (f" and {len(done['leftovers_removed'])} leftovers"
             if done["leftovers_removed"] else "")
    alone = f"; {len(done['left_alone'])} paths not the cache's left alone" \
        if done["left_alone"] else ""
    typer.echo(f"cache: {verb} {len(done['removed'])} entries{extra} "
               f"({human_size(done['bytes'])}); {done['kept']} kept{alone}", err=True)
