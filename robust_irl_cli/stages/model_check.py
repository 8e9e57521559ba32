"""The learn stage's model check (issue 26, item 4): does the learned sound model explain
each log? ``sensors.model_check`` on the learned model's motion posterior (one smoothing
pass at the fitted reward and start distribution), summed up per log for ``result.json``'s
``model_check``, the learn command's lines and warnings, and the report's table.

The record::

    {"computed": true, "model": "room" | "ideal", "law": "power" | "additive",
     "band": 0.95, "min_mass": 1e-4, "explained": bool,
     "logs": [{"log": i, "path": ..., "readings": n, "inside_band": share,
               "below_band": share, "above_band": share,
               "residual_by_distance": {"edges": (11,) m, "mean": (10,), "count": (10,)},
               "trend": Spearman's rho of residual and distance,
               "epochs": epochs checked, "epoch_inside_band": share of their mean readings
               inside the band (an epoch's readings straying together: the model's error
               across epochs too small),
               "left_out": readings not checked (flagged, non-positive under the power
               law, or of an epoch without sound), "clipped_share", "non_positive_share"
               (ingest's ``sound_health``; None where not counted), "explained": bool,
               "warnings": [...]}]}

or ``{"computed": false, "why": ...}``.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import scipy.sparse as sp

from ..core.planning import soft_backup
from ..domains import Domain
from ..irl.calibrate import fit_motion_posterior
from ..sensors import model_check as mc
from ..sensors.observation import support_motions
from ..sensors.sound import motion_curve
from ..sensors.sound_outliers import background_model
from ..sensors.sound_room import pad_samples, room_paths
from ..settings import Config
from .calibration import Calibration, configured_gains, room_emission_model
from .ingest_result import IngestResult


def _motion_sum(index: np.ndarray, m_count: int):
    """``xi (W', L, nnz) -> (W' * L, M)``: the pairwise posterior summed per motion."""
    nnz = len(index)
    to_motion = sp.csr_array((np.ones(nnz), (np.arange(nnz), index)), shape=(nnz, m_count))
    return lambda xi: np.asarray(to_motion.T @ xi.reshape(-1, nnz).T).T


def _sound_model(domain: Domain, ing: IngestResult, cfg: Config, rows: np.ndarray,
                 windows: int, calibration: Calibration | None):
    """``(samples, paths, room, name, background)``: the learned sound model with its
    readings (and the outlier component's background model, or None), or None when there
    is no noise to score with."""
    result = calibration.result if calibration is not None else None
    if result is not None and result.room is not None:
        model = room_emission_model(domain, ing, cfg, "sound", rows, windows, lambda m: None)
        bg = background_model(model.samples) if result.room.outlier > 0 else None
        return model.samples, model.paths, result.room, "room", bg
    if result is not None:
        gains, sigma = result.gains, float(result.sigma)
    else:
        gains, sigma = configured_gains(cfg), float(ing.meta.get("pooled_noise_std", math.nan))
    if not (math.isfinite(sigma) and sigma > 0):
        return None
    motions = support_motions(domain)
    listener = np.asarray(ing.meta.get("listener", domain.geometry.listener), dtype=float)
    sound = [ing.sound(int(r)) for r in rows]
    flags = [~ing.sound_usable(int(r)) for r in rows]  # clipped, silent (<= 0 is additive's)
    samples = pad_samples([s[0] for s in sound], [s[1] for s in sound], "additive", flags)
    paths = room_paths(motion_curve(motions.start, motions.end, listener), motions.kind)
    return samples, paths, mc.ideal_room(gains, sigma), "ideal", None


def check_record(domain: Domain, ing: IngestResult, cfg: Config, rows: np.ndarray,
                 log_emissions, theta: np.ndarray, initial: np.ndarray | None,
                 calibration: Calibration | None) -> dict:
    """``result.json``'s ``model_check`` (module docstring) of the epochs table's ``rows``
    (the full windows laid end to end), learned from ``log_emissions (W, L, nnz)`` with the
    reward ``theta (K,)`` and start ``initial (S,)`` (the calibration's fit when there is
    one)."""
    if cfg.learn.observation not in ("sound", "fused"):
        return {"computed": False, "why": f"learn.observation is {cfg.learn.observation}: "
                "no sound readings are modelled"}
    windows, length = log_emissions.shape[:2]
    model = _sound_model(domain, ing, cfg, rows, windows, calibration)
    if model is None:
        return {"computed": False, "why": "no sound noise estimate"}
    samples, paths, room, name, background = model
    if calibration is not None:
        fit = calibration.result.fit
    else:
        fit = SimpleNamespace(policy=soft_backup(domain.mdp, theta, length).policy,
                              initial=initial)
    to_motion = _motion_sum(support_motions(domain).index, len(paths.kind))
    posterior = fit_motion_posterior(domain.mdp, to_motion, fit, log_emissions)
    check = mc.predictive_check(samples, paths, room, posterior, background=background)
    log_of_row = ing.epochs["log"].to_numpy()[rows]
    readings = np.diff(ing.sound_offsets)[rows]
    sources = ing.meta.get("sources") or []
    logs = [_log_record(check, log_of_row == k, int(readings[log_of_row == k].sum()), int(k),
                        sources) for k in np.unique(log_of_row)]
    return {"computed": True, "model": name, "law": room.law, "band": mc.BAND,
            "min_mass": mc.MIN_MASS, "explained": all(x["explained"] for x in logs),
            "logs": logs}


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _log_record(check: mc.ReadingCheck, epochs: np.ndarray, readings: int, log: int,
                sources: list) -> dict:
    """One log's entry of the record: ``epochs (L,)`` bool, its rows, holding ``readings``
    readings in all."""
    s = mc.summarise(check, epochs[:, None])
    src = sources[log] if log < len(sources) else {}
    health = src.get("sound_health") or {}
    return {
        "log": log, "path": src.get("path"), "readings": s.readings,
        "inside_band": _num(s.inside), "below_band": _num(s.below),
        "above_band": _num(s.above),
        "residual_by_distance": {"edges": [_num(x) for x in s.edges],
                                 "mean": [_num(x) for x in s.bin_residual],
                                 "count": [int(x) for x in s.bin_count]},
        "trend": _num(s.trend), "epochs": s.epochs, "epoch_inside_band": _num(s.epoch_inside),
        "left_out": readings - s.readings,
        "clipped_share": health.get("clipped_share"),
        "non_positive_share": health.get("non_positive_share"),
        "explained": bool(s.explained), "warnings": list(s.reasons),
    }


def summary_line(result: dict) -> list[str]:
    """One line per log of a result's ``model_check`` for ``rirl learn``'s output (none
    when it was not computed)."""
    check = result.get("model_check") or {}
    if not check.get("computed"):
        return []
    out = []
    for log in check["logs"]:
        name = log.get("path") or f"log {log['log']}"
        if log["readings"] == 0:
            out.append(f"model check ({result['method']}, {check['model']} model): {name}: "
                       "no sound reading to check")
            continue
        worst = _worst_bin(log)
        health = ", ".join(f"{what} {log[key]:.1%}" for what, key in
                           (("clipped", "clipped_share"), ("non-positive", "non_positive_share"))
                           if log.get(key) is not None)
        out.append(
            f"model check ({result['method']}, {check['model']} model): {name}: "
            f"{log['inside_band']:.1%} of {log['readings']} sound readings inside their "
            f"{check['band']:.0%} predictive band, {_pct(log.get('epoch_inside_band'))} of "
            f"{log.get('epochs', 0)} epochs' means; residual by distance at most "
            f"{worst:+.2f} sd (rank correlation {_fmt(log['trend'])})"
            + (f"; {health}" if health else "")
            + ("" if log["explained"] else "; NOT EXPLAINED"))
    return out


def _pct(x) -> str:
    return "-" if x is None else f"{x:.1%}"


def _fmt(x) -> str:
    return "-" if x is None else f"{x:+.2f}"


def _worst_bin(log: dict) -> float:
    means = [m for m in log["residual_by_distance"]["mean"] if m is not None]
    return max(means, key=abs) if means else math.nan


def warnings_of(result: dict) -> list[str]:
    """The warnings of a result's ``model_check``: one per log the model does not explain."""
    check = result.get("model_check") or {}
    out = []
    for log in check.get("logs", []) if check.get("computed") else []:
        if not log["explained"]:
            name = log.get("path") or f"log {log['log']}"
            out.append(f"{result['method']}: {name} is not explained by the {check['model']} "
                       f"sound model: {'; '.join(log['warnings'])}. Its posterior and reward "
                       "rest on a model that does not fit, and its bootstrap intervals are "
                       "too narrow (they assume the model)")
    return out


def check_table(results: list[dict]):
    """The report's model check table: one row per result and log with a computed
    ``model_check`` (a DataFrame, empty without any)."""
    import pandas as pd

    rows = []
    for r in results:
        check = r.get("model_check") or {}
        for log in check.get("logs", []) if check.get("computed") else []:
            rows.append({
                "domain": r.get("domain", ""), "method": r["method"],
                "input": str(log.get("path") or r.get("input")), "model": check["model"],
                "readings": log["readings"],
                "inside_95": _nan(log["inside_band"]),
                "epochs_inside_95": _nan(log.get("epoch_inside_band")),
                "max_bin_residual": _worst_bin(log),
                "trend": _nan(log["trend"]),
                "clipped": _nan(log.get("clipped_share")),
                "non_positive": _nan(log.get("non_positive_share")),
                "explained": "yes" if log["explained"] else "NO",
            })
    return pd.DataFrame(rows)


def _nan(x) -> float:
    return math.nan if x is None else float(x)
