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
    """One row per method: metrics, iterations (``_iterations``; ``*``: stopped unconverged),
    seconds, the learned weights with their bootstrap intervals and the policy stability;
    footnotes say what is missing (a log without the true reward: ``words.NO_TRUTH``)."""
    from ..stages.words import NO_TRUTH

    with_iv = any((r.get("intervals") or {}).get("computed") for r in results)
    with_cred = any((r.get("credible") or {}).get("computed") for r in results)
    kinds = [k for k, on in (("credible", with_cred), ("bootstrap", with_iv)) if on]
    levels = sorted({f"{rec['level']:.0%}" for r in results
                     for rec in (r.get("credible") or {}, r.get("intervals") or {})
                     if rec.get("computed")})
    head = (f"{'method':<9} {'ILE':>9} {'nILE':>7} {'EVD':>8} {'agree':>6} {'iters':>5} "
            f"{'sec':>7}  theta" + (f" [{'/'.join(levels)} {' or '.join(kinds)} interval]"
                                    if kinds else ""))
    lines, notes = [head], []
    for r in results:
        iters = f"{_iterations(r)}" + ("" if r.get("converged", True) else "*")
        lines.append(
            f"{r['method']:<9} {_fmt(r.get('ile')):>9} {_fmt(r.get('normalized_ile'), '.3f'):>7} "
            f"{_fmt(r.get('evd')):>8} {_fmt(r.get('policy_agreement'), '.3f'):>6} "
            f"{iters:>5} {r['seconds']:>7.2f}  {_weights(r)}"
        )
    if any(not r.get("converged", True) for r in results):
        notes.append("* stopped at learn.max_iter before its convergence test passed")
    if any(r.get("theta_true") is None for r in results):
        notes.append(f"ILE, EVD, agree: {NO_TRUTH} in this log (the true reward is needed)")
    if any(r["method"] in ONE_SHOT for r in results):
        names = ", ".join(m for m in ONE_SHOT if any(r["method"] == m for r in results))
        notes.append(f"iters of {names}: the iterations of the one MaxEnt fit (on the decoded "
                     "or the true trajectories)")
    notes += _calibration_notes(results)
    notes += _posterior_notes(results)
    if with_iv or with_cred:
        notes.append("intervals assume the sensor model: where it does not fit the "
                     "log (model check) they come out too narrow")
    notes += _model_check_lines(results)
    return "\n".join(lines + notes)


ONE_SHOT = ("mlt", "oracle")  # one decode (or the truth), then one MaxEnt fit


def _iterations(r: dict) -> int:
    """The iterations that learning the reward took: robust-IRL's (summed over the reward
    steps of a calibration, ``stages.calibration.calibrated_outcome``), Viterbi's hard-EM
    rounds, and for a one-shot method (``ONE_SHOT``: always 1 round) its MaxEnt fit's."""
    if r["method"] in ONE_SHOT:
        return int((r.get("details") or {}).get("mstep_iterations", r["iterations"]))
    return int(r["iterations"])


def _model_check_lines(results: list[dict]) -> list[str]:
    """The model check's line per log (``stages.model_check.summary_line``)."""
    from ..stages.model_check import summary_line

    return [line for r in results for line in summary_line(r)]


def _calibration_notes(results: list[dict]) -> list[str]:
    """One line per distinct calibration (the methods share one): the gains and noise
    learned with the reward, against the configured gains."""
    seen, out = set(), []
    for r in results:
        cal = r.get("sound_calibration") or {}
        if not cal.get("calibrated"):
            continue
        gains = r["sound_gains"]
        line = ("sound gains calibrated with the reward: "
                + ", ".join(f"{k}={gains[k]:.3g}" for k in ("k_move", "k_turn", "k_stop"))
                + (_room_note(cal["room"]) if cal.get("room") else
                   f", noise std {cal['noise_std']:.3g}")
                + " (configured "
                + "/".join(f"{cal['configured'][k]:g}" for k in ("k_move", "k_turn", "k_stop"))
                + ")")
        steps = cal.get("fit_iterations")
        if steps:
            line += (f"; {cal['rounds']} rounds of a reward step and a sound step, "
                     f"{sum(steps)} reward-fit iterations in all")
        kept = [k for k, est in cal.get("estimated", {}).items() if not est]
        if kept:
            line += f"; kept as configured (too little posterior mass): {', '.join(kept)}"
        if line not in seen:
            seen.add(line)
            out.append(line)
    return out


def _room_note(room: dict) -> str:
    """The room model's learned shape and noise, for the calibration line."""
    units = "log units" if room["law"] == "power" else "intensity units"
    return (f"; room: floor {room['floor']:.3g}, reverberant share {room['reverb']:.3g}, "
            f"exponent {room['exponent']:.3g}, walls pass {room['wall']:.3g} (direct) and "
            f"{room['reverb_wall']:.3g} (reverberant), noise {room['noise']:.3g} within an "
            f"epoch, {room['epoch_noise']:.3g} per epoch, trend {room['trend_noise']:.3g} "
            f"({room['law']} law, {units}), {room.get('outlier', 0.0):.1%} of epochs left to "
            "the background (no motion explains them)")


def warn_unconverged(results: list[dict], max_iter: int, say) -> None:
    """One warning per fit that stopped at its iteration limit, and per bootstrap whose
    refits did (their intervals come out too narrow)."""
    for r in results:
        if not r.get("converged", True):
            say(f"warning: {r['method']} stopped after {r['iterations']} iterations without "
                f"converging (learn.max_iter={max_iter}); its weights are not the maximum: "
                "raise learn.max_iter")
        cal = r.get("sound_calibration") or {}
        if cal.get("scale_on_edge") and r.get("method") == "robust":
            lo, hi = cal["scales_searched"]
            say(f"warning: the sound gains' best scale lies on the edge of the search "
                f"({lo:g}x to {hi:g}x the configured gains): the configured gains are far "
                "from the log's; set sound.k_move, k_turn, k_stop nearer the truth")
        iv = r.get("intervals") or {}
        if iv.get("unconverged"):
            say(f"warning: {r['method']}: {iv['unconverged']} of {iv['resamples']} bootstrap "
                "refits stopped unconverged; the intervals may be too narrow")


def _warn_model_check(results: list[dict], say) -> None:
    """One warning per log that the learned sound model does not explain."""
    from ..stages import uncertainty
    from ..stages.model_check import warnings_of

    for r in results:
        for w in warnings_of(r) + uncertainty.warnings_of(r):
            say(f"warning: {w}")


def _posterior_notes(results: list[dict]) -> list[str]:
    """What the posterior mean is and how its draws went, per result that has them."""
    out = []
    for r in results:
        cred = r.get("credible") or {}
        if not cred.get("computed"):
            continue
        worst = max((v for v in cred["rhat"].values() if v is not None), default=float("nan"))
        least = min((v for v in cred["ess"].values() if v is not None), default=float("nan"))
        mle = ", ".join(f"{k}={v:.3g}" for k, v in zip(r["theta"], r["details"]["map_theta"]))
        out.append(f"{r['method']}: theta is the posterior mean of {cred['draws']} draws "
                   f"(prior sd {cred['prior_scale']:g}; R-hat <= {worst:.3f}, ESS >= "
                   f"{least:.0f}; {cred['level']:.0%} credible intervals); the likelihood's "
                   f"maximum was {mle}")
    return out


def _weights(r: dict) -> str:
    cred = r.get("credible") or {}
    iv = cred if cred.get("computed") else r.get("intervals") or {}
    if not iv.get("computed"):
        return ", ".join(f"{k}={v:.3g}" for k, v in r["theta"].items())
    parts = []
    for k, v in r["theta"].items():
        lo, hi = iv["theta"].get(k, (None, None))
        band = f" [{lo:.3g}, {hi:.3g}]" if lo is not None and hi is not None else ""
        parts.append(f"{k}={v:.3g}{band}")
    misfit = (r.get("model_check") or {}).get("explained") is False
    of = (f"{iv['stability_draws']} posterior draws" if iv is cred
          else f"{iv['resamples']} refits")
    return (", ".join(parts) + f"; policy stable in {iv['stability']:.0%} of {of}"
            + ("; the model does not fit this log: intervals too narrow" if misfit else ""))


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
    curve: Annotated[Path | None, typer.Option(
        "--curve", metavar="DIR", help="Also learn robust-IRL from the first 10%, 20%, ... of "
        "the log and write curve.png, curve.csv and curve.json to DIR: the answer's policy "
        "stability (and ILE, with ground truth) against the observation time.")] = None,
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
    warn_unconverged([r for r, _, _ in results], cfg.learn.max_iter, say)
    _warn_model_check([r for r, _, _ in results], say)
    if json_:
        print_json([{**r, "entry": str(e), "cache_hit": h} for r, e, h in results])
    else:
        typer.echo(table([r for r, _, _ in results]))
        for r, e, _ in results:
            typer.echo(f"{r['method']:<9} {e}")
    if curve is not None:
        _curve(input_path, cfg, cache_dir, curve, say)


def _curve(input_path: Path, cfg, cache_dir, out: Path, say) -> None:
    """``--curve``: the learning curve's points, table and files."""
    from ..stages.cache import Cache
    from ..stages.learning_curve import learning_curve, write_curve

    with user_errors():
        rows = learning_curve(input_path, cfg, Cache(cache_dir), say=say)
        paths = write_curve(rows, out, f"{input_path.name}: robust-IRL, "
                            f"estimate {cfg.learn.estimate}")
    typer.echo(f"{'share':>5} {'epochs':>6} {'minutes':>7} {'stability':>9} {'ILE':>9}")
    for r in rows:
        if r["skipped"]:
            typer.echo(f"{r['fraction']:>5.0%} {r['epochs']:>6} skipped: {r['skipped']}")
            continue
        stab = "-" if r["stability"] is None else f"{r['stability']:.0%}"
        typer.echo(f"{r['fraction']:>5.0%} {r['epochs']:>6} {r['observed_seconds'] / 60:>7.1f} "
                   f"{stab:>9} {_fmt(r['ile']):>9}")
    typer.echo("curve: " + ", ".join(str(p) for p in paths))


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
