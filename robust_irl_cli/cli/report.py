"""``rirl report RESULT... --out DIR``: ILE / EVD / agreement tables over seeds, and the plots."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..errors import one_line
from .common import FormatOption, JsonOption, QuietOption, check_format, print_json, user_errors


def report(
    results: Annotated[
        list[Path],
        typer.Argument(help="Learn results (cache entries, result.json files, `rirl learn "
                       "--json` outputs), attack.json files of `rirl attack --out`, "
                       "or directories holding any of them.",
                       metavar="RESULT...", show_default=False),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Directory for the tables and plots.",
                                      metavar="DIR", show_default=False)],
    fmt: FormatOption = "png",
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Aggregate results over seeds into ile_table.csv/.md, evd_table.csv/.md and
    agreement_table.csv/.md (mean and 95% CI), attack runs (attack.json) into
    success_table.csv/.md (95% Wilson intervals), and draw the report's plots; prints the
    ILE and success tables."""
    from ..stages.report import to_markdown, write_report

    with user_errors():
        check_format(fmt)
        summary = write_report(results, out, fmt)
    if not quiet:
        for f in summary["skipped"]:  # file names and messages: escaped (errors.one_line)
            typer.echo(one_line(f"report: skipped {f}"), err=True)
        for w in summary["warnings"]:
            typer.echo(one_line(f"report: warning: {w}"), err=True)
        if summary["duplicates"]:
            typer.echo(f"report: {summary['duplicates']} results repeat a point already counted "
                       "(same domain, observation, E-step, method, noise and log seed); "
                       "counted once", err=True)
        runs = f", {summary['attack_runs']} attack runs" if summary["attack_runs"] else ""
        typer.echo(one_line(f"report: {summary['results']} results{runs}, "
                            f"{len(summary['plots'])} plots in {out}"), err=True)
    tables = summary["tables"]
    if json_:
        print_json({"results": summary["results"], "attack_runs": summary["attack_runs"],
                    "skipped": summary["skipped"], "plots": summary["plots"], "out": summary["out"],
                    **{f"{k}_table": tables[k].to_dict(orient="records")
                       for k in ("ile", "success") if k in tables}})
    else:
        typer.echo("\n".join(to_markdown(tables[k]).rstrip("\n")
                             for k in ("ile", "success") if k in tables))
