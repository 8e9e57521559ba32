"""The ``rirl`` command line: a thin Typer app; each command lives in its own module.

Results go to stdout, progress and diagnostics to stderr. A ``UserError`` (bad input)
becomes one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

from typing import Annotated, Optional  # noqa: F401  (typer evaluates the annotations)

import typer

from .. import __version__
from . import _threads  # noqa: F401  (first: before numpy loads)
from . import attack as attack_cmd
from . import cache as cache_cmd
from . import domain as domain_cmd
from . import info as info_cmd
from . import ingest as ingest_cmd
from . import init as init_cmd
from . import learn as learn_cmd
from . import report as report_cmd
from . import run as run_cmd
from . import simulate as simulate_cmd
from . import sweep as sweep_cmd
from .common import CONTEXT, Command, Group, run_cli

app = typer.Typer(
    name="rirl",
    help="Robust inverse reinforcement learning from noisy robot sensor logs.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=Group,
    context_settings=CONTEXT,
    rich_markup_mode="markdown",  # a docstring's lines are joined, then wrapped at words
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"rirl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool | None,
        typer.Option("--version", callback=_version, is_eager=True,
                     help="Print the version and exit."),
    ] = None,
) -> None:
    """Robust-IRL: learn a patroller's reward when its states and actions are hidden."""


for _name, _fn in (("init", init_cmd.init), ("domain", domain_cmd.domain),
                   ("simulate", simulate_cmd.simulate), ("info", info_cmd.info),
                   ("ingest", ingest_cmd.ingest), ("learn", learn_cmd.learn),
                   ("report", report_cmd.report), ("run", run_cmd.run),
                   ("attack", attack_cmd.attack), ("sweep", sweep_cmd.sweep)):
    app.command(_name, cls=Command)(_fn)
app.add_typer(cache_cmd.app, name="cache")


def main() -> None:
    run_cli(app)
