"""The ingest's clock check: does the sound fit the configured epoch grid (start, length)?

One call from the ingest per log (:func:`check_clock`). On the loudest blocks of the run
(:func:`..sensors.epoch_grid.loud_blocks`) it compares the configured grid's residual
variance with a grid-free noise floor (second differences of neighbouring samples); only when
the grid fits worse than the floor does it scan nearby grids
(:func:`..sensors.epoch_grid.scan_grids`), and it warns, with the ``--set`` to use, when one
of them fits clearly better. Its record goes into ``meta["sources"][i]["clock_check"]``;
docs/clock.md says how it decides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..logs.epochs import Stream
from ..sensors.epoch_grid import (
    DEFAULT_THRESHOLDS,
    GridScan,
    loud_blocks,
    noise_floor,
    scan_grids,
)
from ..settings import Config

NS = 1_000_000_000
BLOCKS = 8  # blocks of the run compared
BLOCK_EPOCHS = 5  # configured epochs per block
MAX_SAMPLES_PER_EPOCH = 100  # denser sound is thinned (evenly) for the check
MIN_DOF = 100  # fewer residual degrees of freedom in the blocks: too little sound to judge

OFF = "off"  # ingest.check_clock is false
TOO_LITTLE = "too little sound"
FITS = "fits the noise"  # the configured grid fits to the noise floor: nothing was scanned
NO_BETTER = "no better grid"  # scanned, none fits clearly better
BETTER = "another grid fits better"  # the warning, with the grid to use
BETTER_NOT_NOISE = "another grid fits better, none to the noise"  # the warning, hedged


@dataclass(frozen=True)
class ClockCheck:
    """What the check found for one log: ``record`` (JSON-ready, for the ingest meta) and
    ``note`` (the warning: another grid fits clearly better, or the configured one fits far
    worse than the noise; else ``None``)."""

    record: dict
    note: str | None


def check_clock(cfg: Config, t0_ns: int, d: float, n_epochs: int, sound: Stream,
                fits: list) -> ClockCheck:
    """Check the grid ``t0_ns + [i d, (i+1) d)`` (``n_epochs`` epochs) that cut the cleaned
    ``sound`` stream, whose per-epoch fits are ``fits``."""
    th = DEFAULT_THRESHOLDS
    record = {"verdict": OFF, "thresholds": th._asdict(), "candidates": [], "suggestion": None}
    if not cfg.ingest.check_clock:
        return ClockCheck(record, None)
    values = sound.values[:, 0]
    spans = loud_blocks(sound.epoch, values, n_epochs, d, BLOCKS, BLOCK_EPOCHS)
    times, y = _block_samples(sound, spans, d)
    floor = noise_floor(times, y)
    rss, dof = _configured_residual(fits, spans, d)
    record.update({"block_epochs": np.rint(spans / d).astype(int).tolist(),
                   "noise_floor_std": _num(floor), "configured_std": _num(math.sqrt(rss / dof))
                   if dof > 0 else None})
    if dof < MIN_DOF or not floor > 0:
        record["verdict"] = TOO_LITTLE
        return ClockCheck(record, None)
    excess = rss / dof / floor ** 2
    record["excess"] = _num(excess)
    if excess < th.gate:
        record["verdict"] = FITS
        return ClockCheck(record, None)
    scan = scan_grids(times, y, spans, d, cfg.sound.k_move, floor,
                      min_samples=cfg.ingest.min_samples, th=th)
    t_first = float((sound.epoch[0] + sound.tau[0]) * d) if sound.epoch.size else 0.0
    record["candidates"] = _candidates(scan, t0_ns, t_first)
    if not scan.verdict.better:
        record["verdict"] = NO_BETTER
        return ClockCheck(record, _misfit_note(record) if excess >= th.misfit else None)
    best = record["candidates"][scan.verdict.best]
    record["verdict"] = BETTER if scan.verdict.fits_noise(th) else BETTER_NOT_NOISE
    record["suggestion"] = _suggestion(best, d)
    return ClockCheck(record, _note(record, best))


def _note(record: dict, best: dict) -> str:
    """The warning: which grid fits better, by how much, and the ``--set`` to use it."""
    first = record["candidates"][0]
    grid = (f"start {best['start_time']} s, epochs of {best['epoch_seconds']!r} s: residual "
            f"std {best['residual_std']:.3g} against {first['residual_std']:.3g} on the "
            f"configured grid, noise floor {record['noise_floor_std']:.3g}; better in "
            f"{best['blocks_better']} of {best['blocks_better'] + best['blocks_worse']} "
            "decisive blocks")
    if record["verdict"] == BETTER:
        return (f"the sound fits another epoch grid clearly better than the configured one "
                f"({grid}): is the log's clock as configured? If not, ingest with "
                f"{record['suggestion']} (docs/clock.md; --set ingest.check_clock=false turns "
                "the check off)")
    return (f"the sound does not fit the configured epoch grid: another fits clearly better "
            f"({grid}) but none tried fits down to the noise, so the log's epochs are likely "
            f"of another length or start than those tried: find them (docs/clock.md); the "
            f"nearest tried is {record['suggestion']} (--set ingest.check_clock=false turns "
            "the check off)")


def _misfit_note(record: dict) -> str:
    """The warning when the configured grid fits far worse than the noise and no grid tried
    fits clearly better."""
    return (f"the sound fits the configured epoch grid worse than its noise floor (residual std "
            f"{record['configured_std']:.3g} against {record['noise_floor_std']:.3g}) and no "
            "nearby grid tried fits clearly better: the log's epochs may be of another length "
            "than those tried, or the motion within an epoch not at constant velocity "
            "(docs/clock.md; --set ingest.check_clock=false turns the check off)")


def _block_samples(sound: Stream, spans: np.ndarray, d: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The samples inside the blocks ``spans`` ``(B, 2)`` (seconds from epoch 0's start):
    times ``(m,)`` seconds and intensities ``(m,)``, evenly thinned to at most about
    :data:`MAX_SAMPLES_PER_EPOCH` per epoch."""
    off = np.searchsorted(sound.epoch, np.rint(spans / d).astype(np.int64).ravel())
    rows = np.concatenate([np.arange(a, b) for a, b in off.reshape(-1, 2)]
                          or [np.zeros(0, np.int64)])
    epochs = max(1, int(np.rint(np.sum(spans[:, 1] - spans[:, 0]) / d)))
    step = max(1, -(-rows.size // (epochs * MAX_SAMPLES_PER_EPOCH)))
    rows = rows[::step]
    return (sound.epoch[rows] + sound.tau[rows]) * d, sound.values[rows, 0]


def _configured_residual(fits: list, spans: np.ndarray, d: float) -> tuple[float, int]:
    """``(rss, dof)`` of the ingest's own fits of the epochs inside the blocks."""
    rss, dof = 0.0, 0
    for a, b in np.rint(spans / d).astype(np.int64):
        for f in fits[a:b]:
            if f.ok and f.n > 3 and math.isfinite(f.rmse):
                rss += f.rss
                dof += f.n - 3
    return rss, dof


def _candidates(scan: GridScan, t0_ns: int, t_first: float) -> list[dict]:
    """One JSON-ready row per grid tried. A grid's start is given as the one of its epoch
    starts that opens the epoch of the first sample (the same cuts: the least change)."""
    g, v = scan.grids, scan.verdict
    rows = []
    for i, label in enumerate(g.labels):
        length = float(g.lengths[i])
        start = float(g.starts[i]) + length * math.floor((t_first - g.starts[i]) / length)
        start = 0.0 if i == 0 else start
        rows.append({"grid": label, "start_time": _seconds(t0_ns + int(round(start * NS))),
                     "start_offset_s": round(start, 9), "epoch_seconds": round(length, 9),
                     "residual_std": _num(math.sqrt(v.variance[i])),
                     "variance_ratio": _num(v.ratio[i]), "excess": _num(v.excess[i]),
                     "blocks_better": int(v.wins[i]), "blocks_worse": int(v.losses[i])})
    return rows


def _suggestion(best: dict, d: float) -> str:
    """The ``--set`` options that ingest with the ``best`` grid."""
    parts = []
    if best["start_offset_s"] != 0.0:
        parts.append(f"--set ingest.start_time={best['start_time']}")
    if abs(best["epoch_seconds"] - d) > 1e-9:
        parts.append(f"--set ingest.epoch_seconds={best['epoch_seconds']!r}")
    return " ".join(parts)


def _seconds(ns: int) -> str:
    """Nanoseconds as decimal seconds to the microsecond (``1700000000.5``,
    ``1700000001.0``): a start time read from a config is only that exact."""
    us = int(round(ns / 1000))
    sign, us = ("-", -us) if us < 0 else ("", us)
    frac = f"{us % 1_000_000:06d}".rstrip("0") or "0"
    return f"{sign}{us // 1_000_000}.{frac}"


def _num(x: float):
    return float(x) if x is not None and math.isfinite(x) else None
