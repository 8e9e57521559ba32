"""``rirl attack CONFIG --runs N --method M``: penetration runs against a simulated patroller."""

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


def table(summary: list[dict]) -> str:
    """One row per method: outcome counts, success rate and its 95% Wilson interval."""
    head = (f"{'method':<8} {'runs':>5} {'success':>7} {'seen':>5} {'timeout':>7} "
            f"{'rate':>6} {'95% CI':>13} {'P(unseen)':>9}")
    lines = [head]
    for s in summary:
        pred = "-" if s["mean_predicted_unseen"] is None else f"{s['mean_predicted_unseen']:.3f}"
        lines.append(
            f"{s['method']:<8} {s['runs']:>5} {s['success']:>7} {s['seen']:>5} "
            f"{s['out_of_time']:>7} {s['success_rate']:>6.3f} "
            f"{'[' + format(s['ci_low'], '.3f') + ', ' + format(s['ci_high'], '.3f') + ']':>13} "
            f"{pred:>9}")
    return "\n".join(lines)


def attack(
    config: ConfigArg,
    runs: Annotated[int | None, typer.Option("--runs", "-n", min=1,
                    help="Runs per method (default: attack.runs).")] = None,
    method: Annotated[
        list[str] | None,
        typer.Option("--method", "-m", help="robust, mlt, viterbi, oracle or random (repeatable; "
                     "default: attack.methods)."),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the experiment: run r "
                                      "simulates its patrol from (seed, r).")] = 0,
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1,
                                      help="Worker processes (results do not depend on it).")] = 1,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Write attack.json and runs.csv "
                   "here (for rirl report).")] = None,
    set_: SetOption = None,
    cache_dir: CacheDirOption = None,
    force: ForceOption = False,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Each run simulates a fresh patrol, lets the learner observe it for attack.observe_seconds,
    learns with each method, then waits for the moment its model says it can reach the goal
    unseen; prints successes, failures (seen, out of time) and the success rate with a 95%
    Wilson interval per method."""
    import warnings

    overrides = list(set_ or [])
    if method:
        overrides.append("attack.methods=[" + ",".join(method) + "]")
    if runs is not None:
        overrides.append(f"attack.runs={runs}")
    cfg = load(config, overrides)
    from ..stages.attack import run_attack, summarise, write_outputs
    from ..stages.cache import Cache

    def say(msg: str) -> None:
        if not quiet:
            typer.echo(f"attack: {msg}", err=True)

    methods = list(cfg.attack.methods)
    with user_errors(), _progress(quiet, cfg.attack.runs) as progress, \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        records = run_attack(cfg, cfg.attack.runs, seed, methods, Cache(cache_dir), jobs=jobs,
                             force=force, progress=progress)
        summary = summarise(records, methods)
        path = write_outputs(out, cfg, records, summary, seed) if out is not None else None
    report_warnings(caught, say)
    hits = sum(r["cache_hit"] for r in records)
    if hits:
        say(f"{hits} of {len(records)} run outcomes from the cache")
    if json_:
        print_json({"summary": summary, "out": str(path) if path else None,
                    "runs": [{k: v for k, v in r.items() if k != "cache_hit"} for r in records]})
        return
    typer.echo(table(summary))
    if path is not None:
        typer.echo(f"attack: {path}")


class _progress:
    """A rich progress bar on stderr over the runs (nothing when quiet or not a terminal)."""

    def __init__(self, quiet: bool, total: int):
        self.quiet, self.total, self.bar = quiet, total, None

    def __enter__(self):
        import sys

        if self.quiet or not sys.stderr.isatty():
            return None
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

        self.bar = Progress("runs", BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                            console=Console(stderr=True), transient=True)
        self.bar.start()
        task = self.bar.add_task("runs", total=self.total)
        return lambda done, total: self.bar.update(task, completed=done)

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.stop()
        return False
