"""The learn stage's sound calibration (``sound.calibrate``): from an ingest entry to the
gains and noise learned with the reward (``irl.calibrate``), and their record in
``result.json``."""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from ..core.parallel import resolve_jobs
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


def calibrated_outcome(calibration: Calibration):
    """Robust-IRL's outcome from a calibration: its last reward fit (the method's reward),
    with ``iterations`` the reward steps' iterations in all. The last fit alone, warm-started
    at the reward before it, often took 0 or 1: not what learning the reward took."""
    from ..irl.methods import robust_outcome

    c = calibration.result
    outcome = robust_outcome(c.fit, calibration.seconds)
    return outcome._replace(iterations=int(sum(c.fit_iterations)) or outcome.iterations)


def configured_gains(cfg: Config) -> np.ndarray:
    """``(3,)`` the config's loudness per ``Motion`` (move, turn, stop)."""
    return np.array([getattr(cfg.sound, m.gain_key) for m in Motion], dtype=np.float64)


def emission_model(domain: Domain, ing: IngestResult, cfg: Config, observation: str,
                   rows: np.ndarray, windows: int, range_part) -> SoundEmissionModel:
    """The sound's sufficient statistics and the other sensors' per-motion log-emissions
    ``range_part(motions) -> (len(rows), M)`` (or None) for the epochs ``rows``."""
    from ..sensors.sound_gains import sound_statistics

    motions, listener, samples, other = _model_inputs(domain, ing, observation, rows,
                                                      range_part)
    stats = sound_statistics(motion_curve(motions.start, motions.end, listener),
                             [s[0] for s in samples], [s[1] for s in samples])
    return SoundEmissionModel(stats, other, motions.kind, motions.index, windows)


def _model_inputs(domain: Domain, ing: IngestResult, observation: str, rows: np.ndarray,
                  range_part):
    """What both sound models are made of: the support's motions, the listener, the rows'
    ``(tau, y)`` samples and the other sensors' per-motion log-emissions ``(len(rows), M)``."""
    motions: Motions = support_motions(domain)
    listener = np.asarray(ing.meta.get("listener", domain.geometry.listener), dtype=float)
    samples = [ing.sound(int(r)) for r in rows]
    other = (range_part(motions) if observation == "fused"
             else np.zeros((len(rows), len(motions.kind))))
    return motions, listener, samples, other


def calibrates(cfg: Config, observation: str | None = None) -> bool:
    """Whether learning calibrates the sound: ``sound.calibrate``, or the room model (whose
    floor, reverberation and noise exist only as learned), with a sound observation."""
    observation = observation or cfg.learn.observation
    return (cfg.sound.calibrate or cfg.sound.model == "room") and observation in ("sound",
                                                                                 "fused")


def sound_model(domain: Domain, ing: IngestResult, cfg: Config, observation: str,
                rows: np.ndarray, windows: int, range_part):
    """The calibration's emission model: the room's (``sound.model: room``) or the ideal
    model's sufficient statistics (``emission_model``)."""
    if cfg.sound.model == "room":
        return room_emission_model(domain, ing, cfg, observation, rows, windows, range_part)
    return emission_model(domain, ing, cfg, observation, rows, windows, range_part)


def noise_law(cfg: Config, values: list[np.ndarray]) -> str:
    """``sound.noise_law``, with ``auto`` resolved: power unless a finite sample is <= 0."""
    if cfg.sound.noise_law != "auto":
        return cfg.sound.noise_law
    y = np.concatenate(values) if values else np.zeros(0)
    y = y[np.isfinite(y)]
    return "additive" if np.any(y <= 0) else "power"


def motion_walls(domain: Domain, motions: Motions, listener: np.ndarray,
                 points: int = 8) -> np.ndarray:
    """``(M, points)`` walls between the listener and each motion's path at
    ``tau = (k + 0.5) / points`` (zeros without a map)."""
    from ..sensors.sound_room import walls_crossed

    if domain.grid is None:
        return np.zeros((len(motions.kind), points), dtype=np.int64)
    tau = (np.arange(points) + 0.5) / points
    path = motions.start[:, None] + tau[None, :, None] * (motions.end - motions.start)[:, None]
    return walls_crossed(domain.grid.opaque(), domain.cell_at, path, listener,
                         domain.cell_size)


def room_emission_model(domain: Domain, ing: IngestResult, cfg: Config, observation: str,
                        rows: np.ndarray, windows: int, range_part):
    """The room model's padded samples, the motions' paths with their walls, and the other
    sensors' per-motion log-emissions for the epochs ``rows``."""
    from ..irl.calibrate_room import RoomEmissionModel
    from ..sensors.sound_outliers import background_log_density, background_model
    from ..sensors.sound_room import pad_samples, room_paths
    from .ingest_result import CLIPPED, SILENT

    motions, listener, samples, other = _model_inputs(domain, ing, observation, rows,
                                                      range_part)
    # clipped chunks are lower bounds and digital silence is below the quantisation floor:
    # neither is a power reading (non-positive ones are the noise law's to judge)
    flags = [~ing.sound_usable(int(r), drop=CLIPPED | SILENT) for r in rows]
    law = noise_law(cfg, [s[1] for s in samples])
    padded = pad_samples([s[0] for s in samples], [s[1] for s in samples], law, flags)
    paths = room_paths(motion_curve(motions.start, motions.end, listener), motions.kind,
                       motion_walls(domain, motions, listener))
    bg = background_model(padded) if cfg.sound.outliers != 0 else None
    background = background_log_density(padded, bg) if bg is not None else None
    return RoomEmissionModel(padded, paths, other, motions.index, windows,
                             background=background)


def _calibrate_room(domain: Domain, cfg: Config, model, fit_options: FitOptions):
    from ..irl.calibrate_room import RoomCalibrationOptions, calibrate_room, room_start
    from ..sensors.sound_outliers import OUTLIER_START
    from ..sensors.sound_room_fit import FREE

    s = cfg.sound
    walls = bool(model.paths.walls.any())
    if model.background is None and s.outliers:
        raise UserError(f"sound.outliers: {s.outliers} needs a background model of the sound, "
                        "and this log has fewer than 3 epochs with 3 sound readings; set "
                        "sound.outliers: 0")
    learned_outliers = s.outliers is None and model.background is not None
    free = tuple(n for n in FREE if not (n == "exponent" and s.exponent is not None)
                 and not (n == "wall" and (s.wall_transmission is not None or not walls))
                 and not (n == "reverb_wall" and not walls)
                 and not (n == "outlier" and not learned_outliers))
    outlier = (OUTLIER_START if learned_outliers
               else (s.outliers or 0.0) if model.background is not None else 0.0)
    start = room_start(model.samples, configured_gains(cfg), s.exponent,
                       s.wall_transmission if model.paths.walls.any() else 1.0, outlier)
    options = RoomCalibrationOptions(max_rounds=s.calibrate_max_rounds, tol=s.calibrate_tol,
                                     free=free, jobs=resolve_jobs(cfg.learn.jobs))
    return calibrate_room(domain.mdp, model, start, fit_options, options)


def calibrated_emissions(model, result: CalibrationResult):
    """The emissions at the calibration's end: the room's, or the gains' and noise's."""
    if result.room is not None:
        return model.log_emissions(result.room)
    return model.log_emissions(result.gains, result.sigma)


def recorded_emissions(domain: Domain, ing: IngestResult, cfg: Config, observation: str,
                       rows: np.ndarray, windows: int, range_part, result: dict):
    """The log-emissions ``(W, L, nnz)`` a learn result learned from, at its calibrated
    sound (``result.json``'s ``sound_calibration``: the room, or the gains and noise), or
    None when it did not calibrate (the config's emissions are then the right ones)."""
    from ..sensors.sound_room import RoomSound

    cal = result.get("sound_calibration") or {}
    if not cal.get("calibrated") or observation not in ("sound", "fused"):
        return None
    if cal.get("room"):
        room = dict(cal["room"])
        room["gains"] = tuple(room["gains"])
        model = room_emission_model(domain, ing, cfg, observation, rows, windows, range_part)
        return model.log_emissions(RoomSound(**room))
    model = emission_model(domain, ing, cfg, observation, rows, windows, range_part)
    gains = np.array([result["sound_gains"][m.gain_key] for m in Motion])
    return model.log_emissions(gains, float(cal["noise_std"]))


def calibrate(domain: Domain, ing: IngestResult, cfg: Config, model,
              fit_options: FitOptions) -> Calibration:
    """``irl.calibrate_room.calibrate_room`` for the room model, else
    ``irl.calibrate.calibrate_gains`` from the config's gains and the ingest's pooled noise
    estimate."""
    if not isinstance(model, SoundEmissionModel):
        t0 = time.perf_counter()
        result = _calibrate_room(domain, cfg, model, fit_options)
        return Calibration(result, time.perf_counter() - t0)
    sigma = float(ing.meta.get("pooled_noise_std", math.nan))
    if not math.isfinite(sigma) or sigma <= 0:
        raise UserError(f"{ing.path}: no sound noise estimate (no epoch could be fitted); "
                        "cannot calibrate the sound")
    options = CalibrationOptions(max_rounds=cfg.sound.calibrate_max_rounds,
                                 tol=cfg.sound.calibrate_tol, jobs=resolve_jobs(cfg.learn.jobs))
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
            "fit_iterations": [int(n) for n in c.fit_iterations],
            "converged": bool(c.converged), "seconds": round(calibration.seconds, 3),
            "configured": dict(zip(names, map(float, configured_gains(cfg)))),
            "estimated": {n: bool(u) for n, u in zip(names, c.updated)},
            "posterior_epochs": {n: float(m) for n, m in zip(names, c.mass)},
            "objective": [float(x) for x in c.objective],
            "start_scale": float(c.start_scale),
            "scale_on_edge": bool(c.scale_on_edge),
            "scales_searched": ([float(np.min(c.screen_factors)), float(np.max(c.screen_factors))]
                                if c.screen_factors is not None else None),
            "model": "room" if c.room is not None else "ideal",
            **({"room": c.room.as_dict()} if c.room is not None else {}),
        },
    }
