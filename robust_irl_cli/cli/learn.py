"""``rirl learn INPUT --config CONFIG --method M``: rewards from an ingested log, one cached
result per method."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..settings import LearnConfig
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
    report_warnings,
    user_errors,
    warn_ignored,
)

_DEFAULTS = LearnConfig()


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
                             metavar="INPUT", show_default=False)
    ],
    config: ConfigOption = None,
    method: Annotated[
        list[str] | None,
        typer.Option("--method", "-m", metavar="METHOD", help="robust, mlt, viterbi or oracle "
                     "(repeatable).",
                     show_default=f"learn.methods: {', '.join(_DEFAULTS.methods)}"),
    ] = None,
    estep: Annotated[
        str | None, typer.Option("--estep", metavar="exact|gibbs|ffbs",
                                 show_default=f"learn.estep: {_DEFAULTS.estep}",
                                 help="Robust-IRL's E-step: exact, gibbs (the paper's "
                                 "single-site sampler) or ffbs (blocked, exact draws).")
    ] = None,
    observation: Annotated[
        str | None, typer.Option("--observation", metavar="sound|range|fused",
                                 show_default=f"learn.observation: {_DEFAULTS.observation}",
                                 help="Which sensors the learner hears.")
    ] = None,
    seed: Annotated[int | None, typer.Option(
        "--seed", metavar="S", show_default=f"learn.seed: {_DEFAULTS.seed}",
        help="Seed for restarts and the samplers.")] = None,
    jobs: JobsOption = 1,
    set_: SetOption = None,
    cache_dir: CacheDirOption = None,
    force: ForceOption = False,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Learn the expert's reward with each method; print one row per method (ILE, normalised ILE,
    EVD, policy agreement where the true reward is known) and cache result.json + policy.npz.
    With --jobs the methods run side by side."""
    cfg = load(pick_config(None, config), _overrides(set_, estep, observation, seed, method))

    def say(msg: str) -> None:
        if not quiet:
            typer.echo(f"learn: {msg}", err=True)

    from .overrides import ingest_keys, learn_keys, learn_reasons

    from_dir = input_path.is_dir()
    used = learn_keys(cfg, cfg.learn.methods) | (set() if from_dir else ingest_keys(cfg))
    warn_ignored(set_, used, "learn", say, learn_reasons(from_dir))
    results, caught = _learn(input_path, cfg, cache_dir, force, jobs, quiet, say)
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


def _learn(input_path, cfg, cache_dir, force, jobs, quiet, say):
    """The learn results, with a progress line on stderr, and the warnings raised."""
    import warnings

    from ..stages.cache import Cache
    from ..stages.progress import Progress, em_reporter
    from ..stages.run import learn_methods

    methods = list(cfg.learn.methods)
    with user_errors(), Progress("learn", "methods", len(methods), quiet=quiet) as progress, \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        results = learn_methods(input_path, cfg, methods, Cache(cache_dir), jobs=jobs,
                                force=force, say=say, progress=em_reporter(progress),
                                method_done=lambda done, total: progress.update(done, ""))
    return results, caught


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
