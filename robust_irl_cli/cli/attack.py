"""``rirl attack --config CONFIG --runs N --method M``: penetration runs against a simulated
patroller."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..settings import AttackConfig
from .common import (
    CacheDirOption,
    ConfigAliasArg,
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
    config: ConfigAliasArg = None,
    config_opt: ConfigOption = None,
    runs: Annotated[int | None, typer.Option("--runs", "-n", min=1, metavar="N",
                    show_default=f"attack.runs: {AttackConfig().runs}",
                    help="Runs per method.")] = None,
    method: Annotated[
        list[str] | None,
        typer.Option("--method", "-m", metavar="METHOD", help="robust, mlt, viterbi, oracle or "
                     "random (repeatable).",
                     show_default=f"attack.methods: {', '.join(AttackConfig().methods)}"),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, metavar="S", help="Seed of the "
                                      "experiment: run r simulates its patrol from (seed, r).")
                    ] = 0,
    jobs: JobsOption = 1,
    out: Annotated[Path | None, typer.Option("--out", "-o", metavar="DIR", show_default=False,
                   help="Write attack.json and runs.csv here (for rirl report).")] = None,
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
    cfg = load(pick_config(config, config_opt), overrides)
    from ..stages.attack import run_attack, summarise, write_outputs
    from ..stages.cache import Cache
    from ..stages.progress import Progress
    from .overrides import ATTACK_REASONS, attack_keys

    def say(msg: str) -> None:
        if not quiet:
            typer.echo(f"attack: {msg}", err=True)

    methods = list(cfg.attack.methods)
    warn_ignored(set_, attack_keys(cfg, methods), "attack", say, ATTACK_REASONS)
    with user_errors(), Progress("attack", "runs", cfg.attack.runs, quiet=quiet) as progress, \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        records = run_attack(cfg, cfg.attack.runs, seed, methods, Cache(cache_dir), jobs=jobs,
                             force=force, progress=lambda done, total: progress.update(done))
        summary = summarise(records, methods)
        path = write_outputs(out, cfg, records, summary, seed) if out is not None else None
    report_warnings(caught, say)
    _print(records, summary, path, json_, say)


def _print(records: list[dict], summary: list[dict], path, json_: bool, say) -> None:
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
