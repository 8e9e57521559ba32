"""Shared CLI plumbing: option types, error handling, output helpers."""

from __future__ import annotations

import json
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer

from ..errors import UserError
from ..settings import Config, load_config

ConfigArg = Annotated[
    Path,
    typer.Argument(help="The experiment config (YAML), e.g. configs/patrol.yaml.",
                   show_default=False),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a config key, e.g. --set domain.slip=0.2 (repeatable)."),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print the result as JSON on stdout.")]


def fail(message: str) -> None:
    """Print one line on stderr and exit 2."""
    typer.echo(f"rirl: error: {message}", err=True)
    raise typer.Exit(2)


@contextmanager
def user_errors():
    """Inside a command: a ``UserError`` becomes one line on stderr and exit code 2."""
    try:
        yield
    except UserError as exc:
        fail(str(exc))


def load(config: Path, overrides: list[str] | None) -> Config:
    """Read and validate a config, the domain's map included (built once to check it)."""
    from ..domains import build_domain
    from ..errors import ConfigError

    with user_errors():
        cfg = load_config(config, overrides or ())
        try:
            build_domain(cfg.domain)
        except ConfigError as exc:
            raise ConfigError(f"{config}: {exc}") from None
        return cfg


def print_json(obj: Any) -> None:
    typer.echo(json.dumps(obj, indent=2, sort_keys=True))


def run_cli(app: typer.Typer) -> None:
    """Run the app, turning any ``UserError`` that escapes a command into exit code 2."""
    try:
        app()
    except UserError as exc:
        typer.echo(f"rirl: error: {exc}", err=True)
        sys.exit(2)


CacheDirOption = Annotated[
    Path | None,
    typer.Option("--cache-dir", help="Cache root (default: $RIRL_CACHE_DIR or ./.rirl-cache)."),
]
ForceOption = Annotated[
    bool, typer.Option("--force", help="Recompute even if the cache has the result.")
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="Only errors on stderr.")]
ConfigOption = Annotated[
    Path, typer.Option("--config", help="The experiment config (YAML).", show_default=False)
]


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
