"""Shared CLI plumbing: option types, error handling, output helpers."""

from __future__ import annotations

import json
import math
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
from typer.core import TyperCommand, TyperGroup

from ..errors import UserError, one_line, os_error_message
from ..settings import Config, load_config

ConfigArg = Annotated[  # a required positional CONFIG (rirl domain, until it takes --config)
    Path,
    typer.Argument(help="The experiment config (YAML), e.g. configs/patrol.yaml.",
                   metavar="CONFIG", show_default=False),
]
ConfigAliasArg = Annotated[  # the positional CONFIG beside --config: pick_config(arg, option)
    Path | None,
    typer.Argument(help="The experiment config (YAML): the same as --config PATH (an alias).",
                   metavar="CONFIG", show_default=False),
]
ConfigOption = Annotated[
    Path | None,
    typer.Option("--config", "-c", help="The experiment config (YAML), e.g. configs/patrol.yaml.",
                 metavar="PATH", show_default=False),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", metavar="KEY=VALUE", show_default=False,
                 help="Override a config key, e.g. --set domain.slip=0.2 (repeatable). A string "
                 "key takes the text verbatim; other values are read as YAML."),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print the result as JSON on stdout "
                                          "(NaN and infinity as null).")]


def at_least(low: int, flag: str):
    """A typer callback: an option's value below ``low`` is one line and exit 2, as other bad
    input is (``min=`` would print click's boxed usage error instead)."""
    def check(value: int | None) -> int | None:
        if value is not None and value < low:
            fail(f"{flag}: expected a whole number >= {low}, got {value}")
        return value
    return check


JobsOption = Annotated[
    int, typer.Option("--jobs", "-j", metavar="N", callback=at_least(1, "--jobs"),
                      help="Worker processes (the results do not depend on it).")
]
CONTEXT = {"help_option_names": ["-h", "--help"]}


class _FlagsShownAsFlags:
    """In ``--help``, an on/off option shows no value type (``--json``, not ``--json
    <bool>``); typer 0.29 shows ``<bool>`` otherwise, though the option takes no value."""

    def get_params(self, ctx):
        params = super().get_params(ctx)
        for p in params:
            if getattr(p, "is_flag", False) and not getattr(p, "count", False) \
                    and p.metavar is None:
                p.metavar = ""
        return params


class Command(_FlagsShownAsFlags, TyperCommand):
    """Every rirl command's class (see ``_FlagsShownAsFlags``)."""


class Group(_FlagsShownAsFlags, TyperGroup):
    """The class of rirl and its command groups."""


def pick_config(positional: Path | None, option: Path | None, required: bool = True
                ) -> Path | None:
    """The config given either as ``--config/-c PATH`` or as the positional CONFIG (the older
    form, kept as an alias); both given must name the same file."""
    if positional is not None and option is not None and positional != option:
        fail(f"two configs given ({positional} and --config {option}); give one")
    config = option if option is not None else positional
    if config is None and required:
        fail("missing config: give --config PATH (or -c PATH)")
    return config


def fail(message: str) -> None:
    """Print one line on stderr and exit 2: the message's control characters escaped and
    very long values cut (``errors.one_line``), so no input can forge or bury a line."""
    typer.echo(f"rirl: error: {one_line(message)}", err=True)
    raise typer.Exit(2)


@contextmanager
def user_errors():
    """Inside a command: a ``UserError`` becomes one line on stderr and exit code 2, and so
    does an ``OSError`` (a path that cannot be made, written or read: the path and the
    system's reason, e.g. ``/dev/null/x: Not a directory``)."""
    try:
        yield
    except UserError as exc:
        fail(str(exc))
    except OSError as exc:
        fail(os_error_message(exc))


def load(config: Path, overrides: list[str] | None) -> Config:
    """Read and validate a config, the domain's map included (built once to check it)."""
    from ..domains import build_domain
    from ..errors import ConfigError
    from ..logs.mapfile import names_no_map, resolve_map_file

    with user_errors():
        cfg = load_config(config, overrides or ())
        try:
            cfg = resolve_map_file(cfg, Path(config).parent)  # a map_server map, read once
            if not names_no_map(cfg):  # else the map comes from the log's /map (ingest)
                build_domain(cfg.domain)
        except ConfigError as exc:
            raise ConfigError(f"{config}: {exc}") from None
        return cfg


def json_ready(obj: Any) -> Any:
    """``obj`` with every NaN or infinity (Python or numpy) replaced by None, numpy scalars
    and arrays by plain numbers and lists: what strict JSON (``JSON.parse``) accepts."""
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):
        return json_ready(obj.tolist())  # numpy scalars and arrays
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def print_json(obj: Any) -> None:
    """``obj`` as JSON on stdout: NaN and infinity are written as null (never bare ``NaN``)."""
    typer.echo(json.dumps(json_ready(obj), indent=2, sort_keys=True, allow_nan=False,
                          default=str))


def run_cli(app: typer.Typer) -> None:
    """Run the app, turning any ``UserError`` (or ``OSError`` of a path) that escapes a
    command into one line and exit code 2."""
    try:
        app()
    except UserError as exc:
        typer.echo(f"rirl: error: {one_line(exc)}", err=True)
        sys.exit(2)
    except OSError as exc:  # of a path, outside a command's user_errors: the same one line
        if exc.filename is None:
            raise
        typer.echo(f"rirl: error: {one_line(os_error_message(exc))}", err=True)
        sys.exit(2)


CacheDirOption = Annotated[
    Path | None,
    typer.Option("--cache-dir", metavar="DIR", help="Cache root.",
                 show_default="$RIRL_CACHE_DIR, else ./.rirl-cache"),
]
ForceOption = Annotated[
    bool, typer.Option("--force", help="Recompute even if the cache has the result.")
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="Only errors on stderr.")]


def report_warnings(caught, say) -> None:
    """Print caught warnings one line each; EM's per-iteration decrease warnings as one
    summary."""
    from ..irl.em import LogLikelihoodDecreaseWarning

    drops = [w for w in caught if issubclass(w.category, LogLikelihoodDecreaseWarning)]
    for w in caught:
        if w not in drops:
            say(f"warning: {w.message}")
    if drops:
        say(f"warning: the EM objective decreased at {len(drops)} iterations "
            f"(first: {drops[0].message}); the maxent M-step is approximate with stochastic "
            "transitions, learn.mstep=exact is not")


def warn_ignored(overrides, used: set[str], command: str, say,
                 reasons: dict[str, str] | None = None) -> None:
    """Say (one line each) which ``--set`` keys ``command`` does not read, and why."""
    from .overrides import ignored

    for line in ignored(overrides or (), used, command, reasons):
        say(line)


FormatOption = Annotated[
    str, typer.Option("--format", metavar="png|svg|pdf", help="Plot format.")
]


def check_format(fmt: str) -> None:
    if fmt not in ("png", "svg", "pdf"):
        raise UserError(f"--format: expected png, svg or pdf, got {fmt!r}")
