"""The ``report`` stage: gather learn results, aggregate over seeds, write tables and plots.

A result is a ``result.json`` of the learn stage (a cache entry, the file itself, a directory
holding them at any depth, or the JSON list ``rirl learn --json`` prints). Results are grouped
by ``domain, observation, estep, method, noise``; each group gives the number of seeds, the
mean and a 95% percentile bootstrap interval over seeds of ILE, EVD and policy agreement
(inside the metric's range; none for one seed). Labels:
``observation`` names the sound likelihood when it is the paper's (``sound-params``,
``fused-params``); ``estep`` carries the sampler's threshold (``gibbs eps=0.001``,
``ffbs eps=0.01``); the oracle
learns from the truth (``observation = truth``, ``estep = -``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import UserError, escape_controls
from ..plots.labels import NoiseLabel, result_noise
from .attack import RUN_KIND
from .learn import RESULT_KIND
from .model_check import check_table
from .report_calibration import calibration_table
from .theta_table import theta_table
from .theta_table import to_markdown as theta_markdown
from .words import missing_cells

GROUP = ["domain", "observation", "estep", "method", "noise", "settings"]
METRICS = {"ile": "ile", "evd": "evd", "agreement": "policy_agreement"}


def _is_result(obj) -> bool:
    """A learn result: a record of kind ``learn_result`` (``stages.learn.RESULT_KIND``)."""
    return isinstance(obj, dict) and obj.get("kind") == RESULT_KIND


def _load_json(path: Path):
    """The parsed file, or ``None`` if it is not readable JSON (the caller says so)."""
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def collect_results(paths: Iterable[str | Path]) -> tuple[list[dict], list[str]]:
    """All results under ``paths``; returns ``(results, skipped)`` where ``skipped`` lists the
    JSON files that hold no result, and why (said, not silently dropped). The per-run cache
    entries of ``rirl attack`` (``run.json``) are summarised in one line: the report reads
    attack outcomes from the ``attack.json`` of ``rirl attack --out``."""
    results, skipped, seen, attack_runs = [], [], set(), 0
    for raw in paths:
        for f in _json_files(Path(raw)):
            found, why_skipped, is_attack_run = _results_in(f)
            if why_skipped:
                skipped.append(f"{f} ({why_skipped})")
            attack_runs += is_attack_run
            for r in found:
                key = _identity(r)
                if key not in seen:
                    seen.add(key)
                    where = r.get("entry") or (str(f.parent) if f.name == "result.json" else None)
                    results.append({**r, "entry": where})
    if attack_runs:
        skipped.append(f"{attack_runs} attack run records (rirl attack's cache entries; the "
                       "report counts the attack.json files of rirl attack --out)")
    return results, skipped


def _json_files(p: Path) -> list[Path]:
    """``p`` itself, or the JSON files under directory ``p`` (by name) but the cache's own
    ``manifest.json`` and ``meta.json``."""
    if not p.exists():
        raise UserError(f"{p}: no such file or directory")
    files = sorted(p.rglob("*.json")) if p.is_dir() else [p]
    return [f for f in files if f.name not in ("manifest.json", "meta.json")]


def _results_in(f: Path) -> tuple[list[dict], str, bool]:
    """``(learn results in f, why f is skipped or "", whether f is an attack run record)``.
    A learn cache entry whose files fail their checksums is skipped."""
    if f.name == "result.json" and (f.parent / "manifest.json").is_file():
        bad = _damaged(f.parent)
        if bad:
            return [], f"its cache entry fails its checksums: {', '.join(bad)}", False
    obj = _load_json(f)
    if _is_result(obj):
        found = [obj]
    else:
        found = [o for o in obj if _is_result(o)] if isinstance(obj, list) else []
    if obj is None:
        return found, "not readable JSON", False
    if isinstance(obj, dict) and obj.get("kind") == RUN_KIND:
        return found, "", True
    if (not found and isinstance(obj, dict) and {"method", "theta"} <= obj.keys()
            and obj.get("kind") not in (RESULT_KIND, RUN_KIND)):
        return found, "a result of an earlier rirl, which its cache no longer serves: " \
            "rerun rirl learn", False
    if not found and not _is_attack(obj):
        return found, "no learn result in it", False
    return found, "", False


def _damaged(entry: Path) -> list[str]:
    """Files of a cache entry that no longer match its manifest (an edited or truncated entry
    is not reported from)."""
    from .cache import Cache

    return Cache(entry.parent.parent).verify(entry)


def _is_attack(obj) -> bool:
    from .attack_report import is_attack_document

    return is_attack_document(obj)


def _identity(r: dict) -> str:
    """Results are the same if they agree on everything but timing and where they were found."""
    drop = {"seconds", "entry", "cache_hit", "details", "input"}
    return json.dumps({k: v for k, v in r.items() if k not in drop}, sort_keys=True)


def result_frame(results: list[dict]) -> pd.DataFrame:
    """One row per experimental point (grouping labels, log seed) with the metrics.

    Two results for the same point (the same simulated log reached through two sweeps,
    say) count once: the first one found is kept (paths in the order given, files sorted
    by name), never chosen by its metrics, and ``duplicates`` in ``frame.attrs`` says how
    many were dropped.
    """
    rows = []
    for r in results:
        obs = r.get("observation", "")
        if r.get("sound_likelihood") == "params" and obs in ("sound", "fused"):
            obs = f"{obs}-params"
        estep = r.get("estep") or "-"
        if estep in ("gibbs", "ffbs") and r.get("gibbs_threshold") is not None:
            estep = f"{estep} eps={r['gibbs_threshold']:g}"
        rows.append({
            "domain": r.get("domain", ""),
            "observation": obs,
            "estep": estep,
            "method": r["method"],
            "noise": result_noise(r).value,
            "noise_estimated": result_noise(r).estimated,
            "settings": settings_label(r),
            "gibbs_threshold": r.get("gibbs_threshold") if r.get("estep") == "gibbs" else math.nan,
            "seed": ",".join(str(s) for s in r.get("log_seeds") or []) or str(r.get("seed")),
            "ile": _num(r.get("ile")),
            "evd": _num(r.get("evd")),
            "policy_agreement": _num(r.get("policy_agreement")),
            "iterations": r.get("iterations"),
            "seconds": r.get("seconds"),
            "ground_truth": r.get("theta_true") is not None,
        })
    frame = pd.DataFrame(rows)
    if frame.empty:
        frame.attrs["duplicates"] = 0
        return frame
    unit = GROUP + ["seed"]
    dup = frame.duplicated(subset=unit, keep="first")
    frame = frame[~dup].reset_index(drop=True)
    frame.attrs["duplicates"] = int(dup.sum())
    return frame


def settings_label(r: dict) -> str:
    """What else a result's point depends on, beside the grouping labels, the noise and the
    seed: how much it learned from and the ridge. Results with different labels are never
    averaged together nor joined into one curve."""
    windows, length = r.get("windows"), r.get("window_length")
    data = f"{windows}x{length} epochs" if windows and length else "epochs ?"
    l2 = r.get("l2")
    return f"{data}, l2 {l2:g}" if l2 is not None else data


def mixed_settings(frame: pd.DataFrame) -> list[str]:
    """One warning per curve label (domain, observation, E-step, method) whose results have
    more than one ``settings`` label: they are drawn and tabled apart, said here."""
    out = []
    keys = ["domain", "observation", "estep", "method"]
    for key, g in frame.groupby(keys, sort=True, dropna=False):
        labels = sorted(g["settings"].unique())
        if len(labels) > 1:
            what = ", ".join(f"{k}={v}" for k, v in zip(keys, key))
            out.append(f"{what}: results with different settings ({'; '.join(labels)}) are "
                       "kept apart in the tables and drawn as separate curves")
    return out


def _num(x) -> float:
    return math.nan if x is None else float(x)


BOOTSTRAP_RESAMPLES = 10_000


def confidence_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean over seeds and a percentile bootstrap interval for it
    (``BOOTSTRAP_RESAMPLES`` resamples of the seeds from a fixed seed, so the same values
    give the same interval). It lies within the values' range, hence within the metric's
    (ILE and EVD >= 0, agreement in [0, 1]); it is [0, 0] when every seed scored 0. NaN
    bounds for fewer than 2 values: one seed gives no interval."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(v.mean())
    if v.size < 2:
        return mean, math.nan, math.nan
    rows = np.random.default_rng(0).integers(0, v.size, size=(BOOTSTRAP_RESAMPLES, v.size))
    tail = (1.0 - level) / 2
    low, high = np.quantile(v[rows].mean(axis=1), [tail, 1.0 - tail])
    return mean, float(low), float(high)


def aggregate(frame: pd.DataFrame, metric: str) -> pd.DataFrame:
    """The table for one metric: ``GROUP + n_seeds, <name>_mean, <name>_ci_low, <name>_ci_high``."""
    name = next(k for k, v in METRICS.items() if v == metric)
    rows = []
    for key, g in frame.groupby(GROUP, sort=True, dropna=False):
        mean, low, high = confidence_interval(g[metric].to_numpy())
        rows.append(dict(zip(GROUP, key), n_seeds=len(g), **{
            f"{name}_mean": mean, f"{name}_ci_low": low, f"{name}_ci_high": high}))
    cols = GROUP + ["n_seeds", f"{name}_mean", f"{name}_ci_low", f"{name}_ci_high"]
    return pd.DataFrame(rows, columns=cols)


def to_markdown(table: pd.DataFrame, no_truth: pd.Series | None = None,
                estimated_noise: list[bool] | None = None) -> str:
    """A GitHub-flavoured Markdown table (numbers to 4 significant digits, NaN as '-'). Rows
    where ``no_truth`` (bool, by position) is True say ``words.NO_TRUTH`` in their empty
    cells; a row of one seed says ``words.ONE_SEED`` where its interval would be
    (``words.missing_cells``); a row whose ``estimated_noise`` is True shows its noise as
    an estimate (``NoiseLabel.text``). Both default to the table's ``attrs`` of the same
    names (``write_tables``'), so stdout says what the files say."""
    def cell(v, missing: str) -> str:
        if isinstance(v, float):
            return missing if not math.isfinite(v) else f"{v:.4g}"
        return md_cell(v)

    n = len(table)
    no_truth = table.attrs.get("no_truth") if no_truth is None else no_truth
    estimated_noise = table.attrs.get("estimated_noise") if estimated_noise is None \
        else estimated_noise
    flags = [False] * n if no_truth is None else list(no_truth)
    seeds = table["n_seeds"].tolist() if "n_seeds" in table else None
    approx = [False] * n if estimated_noise is None else list(estimated_noise)
    noise_at = list(table.columns).index("noise") if "noise" in table else -1
    head = "| " + " | ".join(md_cell(c) for c in table.columns) + " |"
    rule = "|" + "|".join("---" for _ in table.columns) + "|"
    body = []
    for row, missing, est in zip(table.itertuples(index=False), missing_cells(seeds, flags),
                                 approx):
        cells = [cell(v, missing) for v in row]
        if est and noise_at >= 0:
            cells[noise_at] = NoiseLabel(float(row[noise_at]), True).text()
        body.append("| " + " | ".join(cells) + " |")
    return "\n".join([head, rule, *body]) + "\n"


def md_cell(value) -> str:
    """``value`` as the text of one Markdown table cell: newlines and other control
    characters escaped (``errors.escape_controls``), ``|`` as ``\\|``, so that no label
    can end its row or add a column."""
    return escape_controls(value).replace("|", "\\|")


def md_safe(table: pd.DataFrame) -> pd.DataFrame:
    """A copy of ``table`` whose string cells are ``md_cell``'s (for the theta table's own
    Markdown writer)."""
    safe = table.copy()
    for col in safe.columns:
        if not pd.api.types.is_numeric_dtype(safe[col]):
            safe[col] = [md_cell(v) if isinstance(v, str) else v for v in safe[col]]
    return safe


def write_tables(frame: pd.DataFrame, out: Path) -> dict[str, pd.DataFrame]:
    """``ile_table``, ``evd_table``, ``agreement_table`` as CSV and Markdown in ``out``
    (in Markdown, a group of results from logs without ground truth says so). Each table's
    ``attrs`` flag its rows without ground truth (``no_truth``) and with an estimated noise
    (``estimated_noise``), for the page and stdout to say what the Markdown says."""
    tables = {}
    # aggregate's rows are these groups, in this order
    groups = [g for _, g in frame.groupby(GROUP, sort=True, dropna=False)]
    no_truth = [not g["ground_truth"].any() for g in groups]
    estimated = [bool(g["noise_estimated"].any()) for g in groups]
    for name, metric in METRICS.items():
        t = aggregate(frame, metric)
        t.attrs["no_truth"], t.attrs["estimated_noise"] = no_truth, estimated
        t.to_csv(out / f"{name}_table.csv", index=False, float_format="%.6g", lineterminator="\n")
        (out / f"{name}_table.md").write_text(to_markdown(t, no_truth, estimated))
        tables[name] = t
    return tables


def write_report(paths: Iterable[str | Path], out: str | Path, fmt: str = "png",
                 context: dict | None = None) -> dict:
    """Tables and plots for the results under ``paths`` into directory ``out``, and
    ``index.html``, one page of them all (``report_html``; ``context``: a sweep's grid,
    command and points, shown there too).

    Learn results give the ILE / EVD / agreement tables and their plots; ``attack.json``
    files (``rirl attack --out``) give ``success_table`` and the success-rate plot.
    Returns a summary: the number of results and attack runs counted, skipped files,
    warnings (results of one method with different settings), tables and plot paths.
    """
    from ..plots import save_figure
    from .attack_report import collect_attacks, run_frame, success_table, success_vs_noise

    paths = list(paths)
    results, skipped = collect_results(paths)
    attacks = collect_attacks(paths)
    if not results and not attacks:
        raise UserError("no learn or attack results found in " + ", ".join(str(p) for p in paths))
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    plots, tables, counted, duplicates, warnings = [], {}, 0, 0, []
    if results:
        frame = result_frame(results)
        tables, plots = _learn_outputs(results, frame, out, fmt)
        counted, duplicates = len(frame), frame.attrs["duplicates"]
        warnings = mixed_settings(frame)
    attack_runs = 0
    if attacks:
        runs = run_frame(attacks)
        attack_runs, duplicates = len(runs), duplicates + runs.attrs["duplicates"]
        success = success_table(runs)
        success.to_csv(out / "success_table.csv", index=False, float_format="%.6g",
                       lineterminator="\n")
        (out / "success_table.md").write_text(to_markdown(success))
        tables["success"] = success
        for (domain, obs), _ in success.groupby(["domain", "observation"], sort=True):
            fig = success_vs_noise(success, domain, obs)
            if fig is not None:
                name = f"success_vs_noise_{_slug(domain)}_{_slug(obs)}.{fmt}"
                plots.append(str(save_figure(fig, out / name)))
    summary = {"results": counted, "attack_runs": attack_runs, "duplicates": duplicates,
               "skipped": skipped, "warnings": warnings, "tables": tables, "plots": plots,
               "out": str(out)}
    from .report_html import write_index

    summary["page"] = str(write_index(out, summary, results, context))
    return summary


def _learn_outputs(results: list[dict], frame: pd.DataFrame, out: Path,
                   fmt: str) -> tuple[dict, list[str]]:
    """The learn results' tables (ILE, EVD, agreement, theta, model check, calibration) and
    figures into ``out``."""
    from ..plots import report_plots as rp
    from ..plots import save_figure
    from .report_figures import learned_figures

    tables = write_tables(frame, out)
    thetas = theta_table(results)
    thetas.to_csv(out / "theta_table.csv", index=False, float_format="%.6g", lineterminator="\n")
    (out / "theta_table.md").write_text(theta_markdown(md_safe(thetas)))
    tables["theta"] = thetas
    checks = check_table(results)  # does the sound model explain each log? (model_check)
    if len(checks):
        checks.to_csv(out / "model_check_table.csv", index=False, float_format="%.6g",
                      lineterminator="\n")
        (out / "model_check_table.md").write_text(to_markdown(checks))
        tables["model_check"] = checks
    calibration = calibration_table(results)  # the sound model and clock check of each log
    if len(calibration):
        calibration.to_csv(out / "calibration_table.csv", index=False, float_format="%.6g",
                           lineterminator="\n")
        (out / "calibration_table.md").write_text(to_markdown(calibration))
        tables["calibration"] = calibration
    ile, plots = tables["ile"], []
    for domain in sorted(frame["domain"].unique()):
        slug = _slug(domain)
        figures = [("ile_vs_noise", rp.ile_vs_noise(ile, domain)),
                   ("ile_vs_threshold", rp.ile_vs_threshold(ile, domain)),
                   ("observation_models", rp.observation_models(ile, domain)),
                   ("em_log_likelihood", rp.em_traces(results, domain)),
                   ("weights", rp.weights(results, domain)),
                   ("theta", rp.theta_intervals(thetas, domain)),
                   *learned_figures(results, domain)]
        plots += [str(save_figure(fig, out / f"{name}_{slug}.{fmt}"))
                  for name, fig in figures if fig is not None]
    return tables, plots


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name)
