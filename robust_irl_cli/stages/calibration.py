"""The learn stage's sound calibration (``sound.calibrate``): from an ingest entry to the
gains and noise learned with the reward (``irl.calibrate``), and their record in
``result.json``."""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from ..domains import Domain, Motion
from ..errors import UserError
from ..irl.calibrate import (
    CalibrationOptions,
    CalibrationResult,
    SoundEmissionModel,
    calibrate_gains,
)
from ..irl.options import FitOptions
from ..sensors.observation import Motions, support_motions
from ..sensors.sound import motion_curve
from ..settings import Config
from .ingest_result import IngestResult


class Calibration(NamedTuple):
    """A calibration run: its result and wall time (seconds)."""

    result: CalibrationResult
    seconds: float


def configured_gains(cfg: Config) -> np.ndarray:
    """``(3,)`` the config's loudness per ``Motion`` (move, turn, stop)."""
    return np.array([getattr(cfg.sound, m.gain_key) for m in Motion], dtype=np.float64)


def emission_model(domain: Domain, ing: IngestResult, cfg: Config, observation: str,
                   rows: np.ndarray, windows: int, range_part) -> SoundEmissionModel:
    """The sound's sufficient statistics and the other sensors' per-motion log-emissions
    ``range_part(motions) -> (len(rows), M)`` (or None) for the epochs ``rows``."""
    from ..sensors.sound_gains import sound_statistics

    motions: Motions = support_motions(domain)
    listener = np.asarray(ing.meta.get("listener", domain.geometry.listener), dtype=float)
    samples = [ing.sound(int(r)) for r in rows]
    stats = sound_statistics(motion_curve(motions.start, motions.end, listener),
                             [s[0] for s in samples], [s[1] for s in samples])
    other = (range_part(motions) if observation == "fused"
             else np.zeros((len(rows), len(motions.kind))))
    return SoundEmissionModel(stats, other, motions.kind, motions.index, windows)


def calibrate(domain: Domain, ing: IngestResult, cfg: Config, model: SoundEmissionModel,
              fit_options: FitOptions) -> Calibration:
    """``irl.calibrate.calibrate_gains`` from the config's gains and the ingest's pooled
    noise estimate."""
    sigma = float(ing.meta.get("pooled_noise_std", math.nan))
    if not math.isfinite(sigma) or sigma <= 0:
        raise UserError(f"{ing.path}: no sound noise estimate (no epoch could be fitted); "
                        "cannot calibrate the sound")
    options = CalibrationOptions(max_rounds=cfg.sound.calibrate_max_rounds,
                                 tol=cfg.sound.calibrate_tol)
    t0 = time.perf_counter()
    result = calibrate_gains(domain.mdp, model, configured_gains(cfg), sigma, fit_options,
                             options)
    return Calibration(result, time.perf_counter() - t0)


def gains_record(cfg: Config, calibration: Calibration | None) -> dict:
    """``result.json``'s ``sound_gains`` (the gains the emissions used) and
    ``sound_calibration`` (how they were found, or that they are the config's)."""
    names = [m.gain_key for m in Motion]
    if calibration is None:
        gains = configured_gains(cfg)
        return {"sound_gains": dict(zip(names, map(float, gains))),
                "sound_calibration": {"calibrated": False}}
    c = calibration.result
    return {
        "sound_gains": dict(zip(names, map(float, c.gains))),
        "sound_calibration": {
            "calibrated": True, "noise_std": float(c.sigma), "rounds": int(c.rounds),
            "converged": bool(c.converged), "seconds": round(calibration.seconds, 3),
            "configured": dict(zip(names, map(float, configured_gains(cfg)))),
            "estimated": {n: bool(u) for n, u in zip(names, c.updated)},
            "posterior_epochs": {n: float(m) for n, m in zip(names, c.mass)},
            "objective": [float(x) for x in c.objective],
            "start_scale": float(c.start_scale),
            "scale_on_edge": bool(c.scale_on_edge),
            "scales_searched": ([float(np.min(c.screen_factors)), float(np.max(c.screen_factors))]
                                if c.screen_factors is not None else None),
        },
    }
