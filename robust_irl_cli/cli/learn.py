"""``rirl learn INPUT --config CONFIG --method M``: rewards from an ingested log, one cached
result per method."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import (
    CacheDirOption,
    ConfigOption,
    ForceOption,
    JsonOption,
    QuietOption,
    SetOption,
    load,
    print_json,
    report_warnings,
    user_errors,
)


def _fmt(x, spec=".4g") -> str:
    return "-" if x is None else format(x, spec)


def table(results: list[dict]) -> str:
    """One row per method: metrics, EM iterations, seconds, learned weights."""
    head = (f"{'method':<9} {'ILE':>9} {'nILE':>7} {'EVD':>8} {'agree':>6} {'iters':>5} "
            f"{'sec':>7}  theta")
    lines = [head]
    for r in results:
        theta = ", ".join(f"{k}={v:.3g}" for k, v in r["theta"].items())
        lines.append(
            f"{r['method']:<9} {_fmt(r.get('ile')):>9} {_fmt(r.get('normalized_ile'), '.3f'):>7} "
            f"{_fmt(r.get('evd')):>8} {_fmt(r.get('policy_agreement'), '.3f'):>6} "
            f"{r['iterations']:>5} {r['seconds']:>7.2f}  {theta}"
        )
    return "\n".join(lines)


def learn(
    input_path: Annotated[
        Path, typer.Argument(help="An MCAP log (ingested on the way) or an ingest directory.",
                             show_default=False)
    ],
    config: ConfigOption,
    method: Annotated[
        list[str] | None,
        typer.Option("--method", "-m", help="robust, mlt, viterbi or oracle (repeatable; "
                     "default: learn.methods from the config)."),
    ] = None,
    estep: Annotated[
        str | None, typer.Option("--estep", help="Robust-IRL's E-step: exact, gibbs (the "
                                   "paper's single-site sampler) or ffbs (blocked, exact draws).")
    ] = None,
    observation: Annotated[
        str | None, typer.Option("--observation", help="sound, range or fused.")
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Seed for restarts and Gibbs.")] = None,
    set_: SetOption = None,
    cache_dir: CacheDirOption = None,
    force: ForceOption = False,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Learn the expert's reward with each method; print one row per method (ILE, normalised ILE,
    EVD, policy agreement where the true reward is known) and cache result.json + policy.npz."""
    cfg = load(config, _overrides(set_, estep, observation, seed, method))
    from ..stages.cache import Cache
    from ..stages.learn import learn as learn_stage

    def say(msg: str) -> None:
        if not quiet:
            typer.echo(f"learn: {msg}", err=True)

    import warnings

    with user_errors(), _progress(quiet) as progress, \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        results = learn_stage(input_path, cfg, list(cfg.learn.methods), Cache(cache_dir),
                              force=force, say=say, progress=progress)
    report_warnings(caught, say)
    for result, entry, hit in results:
        if hit:
            say(f"cache hit: {result['method']}: {entry}")
        if result["non_finite"]:
            say(f"warning: {result['method']}: non-finite {', '.join(result['non_finite'])}")
    if json_:
        print_json([{**r, "entry": str(e), "cache_hit": h} for r, e, h in results])
    else:
        typer.echo(table([r for r, _, _ in results]))
        for r, e, _ in results:
            typer.echo(f"{r['method']:<9} {e}")


def _overrides(set_: list[str] | None, estep: str | None, observation: str | None,
               seed: int | None, method: list[str] | None) -> list[str]:
    """The ``--set`` overrides, then those the learn options stand for."""
    overrides = list(set_ or [])
    if estep is not None:
        overrides.append(f"learn.estep={estep}")
    if observation is not None:
        overrides.append(f"learn.observation={observation}")
    if seed is not None:
        overrides.append(f"learn.seed={seed}")
    if method:
        overrides.append("learn.methods=[" + ",".join(method) + "]")
    return overrides


class _progress:
    """A rich progress line on stderr while EM runs (nothing when quiet or not a terminal)."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = None

    def __enter__(self):
        import sys

        if self.quiet or not sys.stderr.isatty():
            return None
        from rich.console import Console
        from rich.progress import Progress, SpinnerColumn, TextColumn

        self.bar = Progress(SpinnerColumn(), TextColumn("{task.description}"),
                            console=Console(stderr=True), transient=True)
        self.bar.start()
        self.task = self.bar.add_task("EM", total=None)

        def update(method, p):
            self.bar.update(self.task, description=(
                f"{method}: restart {p.restart} iteration {p.iteration} "
                f"log-likelihood {p.log_likelihood:.6g}"))

        return update

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.stop()
        return False
