"""The ingest's clock check: does the sound fit the configured epoch grid (start, length)?

One call from the ingest per log (:func:`check_clock`). It first searches the sound for the
period its motion boundaries keep (:func:`..sensors.epoch_search.clock_search`, grid-free).
On the loudest blocks of the run (:func:`..sensors.epoch_grid.loud_blocks`) it compares the
configured grid's residual variance with a grid-free noise floor (second differences of
neighbouring samples). When the grid fits to the floor it only asks whether the configured
length divides the log's clock; else it scans nearby grids, the search's and the best one's
multiples (:func:`..sensors.epoch_grid.scan_grids`), tests the best for a clock (it fits
markedly better than lengths 6% off: :func:`..sensors.epoch_search.dip_ratio`), and warns,
with the ``--set`` to use, when one fits clearly better, or says, on a line that is no
warning, that the motion looks continuous. Its record goes into
``meta["sources"][i]["clock_check"]``; docs/clock.md says how it decides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..logs.epochs import Stream
from ..sensors.epoch_grid import (
    DEFAULT_THRESHOLDS,
    Grids,
    GridScan,
    extend_scan,
    grid_residuals,
    grid_verdict,
    loud_blocks,
    multiples_of,
    noise_floor,
    scan_grids,
)
from ..sensors.epoch_search import (
    LENGTHS,
    NEIGHBOUR,
    Z_MIN,
    ClockSearch,
    clock_search,
    dip_ratio,
    distinct_periods,
    patroller_speed,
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
NOT_FOUND = "another grid fits better, no clock found"  # the warning, with no suggestion
DIVISOR = "the configured length divides the log's"  # the warning: the clock is a multiple
CONTINUOUS = "continuous motion"  # no length fits markedly better than its neighbours: no
# decision clock in the sound, said on one line that is no warning
CLOCK_R = 0.5  # continuous motion is said only when a clock with this share of the sound's
# motion boundaries on it would have been found
LENGTH_DRIFT = 0.25  # a length is rounded when that moves the run's last boundary by at most
# this many sampling intervals
SEARCH_GRIDS = 4  # the search's periods (longest first) tried with the nearby grids
BLOCK_LONGEST = 4  # a block holds at least this many epochs of the longest length compared


@dataclass(frozen=True)
class ClockCheck:
    """What the check found for one log: ``record`` (JSON-ready, for the ingest meta),
    ``note`` (the warning: another grid fits clearly better, or the configured one fits far
    worse than the noise; else ``None``) and ``info`` (a line that is no warning: the motion
    looks continuous, and the epoch length the cell size implies; else ``None``)."""

    record: dict
    note: str | None
    info: str | None = None


def check_clock(cfg: Config, t0_ns: int, d: float, n_epochs: int, sound: Stream,
                fits: list, sightings: Stream | None = None) -> ClockCheck:
    """Check the grid ``t0_ns + [i d, (i+1) d)`` (``n_epochs`` epochs) that cut the cleaned
    ``sound`` stream, whose per-epoch fits are ``fits``; ``sightings`` (the cleaned range
    stream, metres) give the patroller's speed when there are enough."""
    th = DEFAULT_THRESHOLDS
    record = {"verdict": OFF, "thresholds": th._asdict(), "candidates": [], "suggestion": None}
    if not cfg.ingest.check_clock:
        return ClockCheck(record, None)
    values = sound.values[:, 0]
    implied = _implied(cfg, sightings, d, record)
    t_all = (sound.epoch + sound.tau) * d
    step = float(np.median(np.diff(t_all))) if t_all.size > 1 else 0.0
    shortest = max(LENGTHS[0], cfg.ingest.min_samples * step)  # fewer samples: no fit
    search = clock_search(t_all, values, implied, (shortest, LENGTHS[1]))
    record["search"] = _search_record(search)
    extra = _search_grids(search)
    longest = max([d, *extra.lengths.tolist()])
    block_epochs = max(BLOCK_EPOCHS, math.ceil(BLOCK_LONGEST * longest / d - 1e-9))
    spans = loud_blocks(sound.epoch, values, n_epochs, d, BLOCKS, block_epochs)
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
    blocks = _Blocks(times, y, spans, floor, cfg.sound.k_move, cfg.ingest.min_samples,
                     LENGTH_DRIFT * step / max(n_epochs * d, 1e-9))
    t_first = float((sound.epoch[0] + sound.tau[0]) * d) if sound.epoch.size else 0.0
    if excess < th.gate:
        return _divisor_check(record, blocks, search, d, (t0_ns, t_first))
    scan = _scan(blocks, d, extra, implied)
    record["candidates"] = _candidates(scan, t0_ns, t_first, blocks.tol)
    v = scan.verdict
    grid = (scan.grids.starts[v.best], scan.grids.lengths[v.best])
    if not v.better and excess < th.misfit:
        record["verdict"] = NO_BETTER
        return ClockCheck(record, None)
    record["dip_ratio"] = _num(dip_ratio(times, y, spans, *grid, blocks.k,
                                         min_samples=blocks.min_samples))
    clock = bool(record["dip_ratio"] and record["dip_ratio"] <= 1.0 - th.margin)
    if not clock and _continuous(record, search):
        record["verdict"] = CONTINUOUS
        record["info"] = _continuous_info(record, cfg, d)
        return ClockCheck(record, None, record["info"])
    if not v.better:
        record["verdict"] = NO_BETTER
        return ClockCheck(record, _misfit_note(record))
    best = record["candidates"][v.best]
    if not clock:  # fits better, but no better than its neighbours: no clock, not suggested
        record["verdict"] = NOT_FOUND
        return ClockCheck(record, _not_found_note(record, best))
    record["verdict"] = BETTER if v.fits_noise(th) else BETTER_NOT_NOISE
    record["suggestion"] = _suggestion(best, d)
    return ClockCheck(record, _note(record, best))


class _Blocks(NamedTuple):
    """The compared blocks' samples and what their fits take."""

    times: np.ndarray
    y: np.ndarray
    spans: np.ndarray
    floor: float
    k: float
    min_samples: int
    tol: float  # a length within this (relative) moves no boundary of the run by much


def _implied(cfg: Config, sightings: Stream | None, d: float, record: dict) -> float | None:
    """``domain.cell_size / speed`` seconds, the speed from the sightings (``None``: too few);
    both go into ``record``."""
    speed = None
    if sightings is not None and sightings.epoch.size:
        speed = patroller_speed((sightings.epoch + sightings.tau) * d, sightings.values[:, :2])
    implied = cfg.domain.cell_size / speed if speed else None
    record.update({"speed_m_s": _num(speed) if speed else None,
                   "implied_epoch_s": _num(implied) if implied else None})
    return implied


def _scan(b: _Blocks, d: float, extra: Grids, implied: float | None) -> GridScan:
    """The scan of the nearby and the search's grids, then of the multiples of the best (a
    divisor of the log's length fits as well as the log's, and is not named when one of its
    multiples does)."""
    kw = {"min_samples": b.min_samples, "th": DEFAULT_THRESHOLDS, "prefer": implied}
    scan = scan_grids(b.times, b.y, b.spans, d, b.k, b.floor, extra=extra, **kw)
    if not scan.verdict.better:
        return scan
    i = scan.verdict.best
    more = multiples_of(scan.grids.starts[i], scan.grids.lengths[i], LENGTHS[1])
    return extend_scan(scan, more, b.times, b.y, b.spans, b.k, b.floor, **kw)


def _search_record(search: ClockSearch) -> dict:
    """The search's findings, JSON-ready."""
    return {"boundaries": search.boundaries, "span_s": round(search.span, 3),
            "z_min": _num(search.z_min),
            "lengths_that_fit": [{"epoch_seconds": round(p.length, 6),
                                  "start_offset_s": round(p.start, 6), "r": round(p.r, 4),
                                  "z": round(p.z, 2)} for p in search.periods],
            "clock_s": round(search.clock.length, 6) if search.clock else None}


def _search_grids(search: ClockSearch) -> Grids:
    """The search's periods and its strongest other peaks as grids (starts relative to the
    configured epoch 0's): the residual scan decides which fit."""
    ps = distinct_periods(search.periods[:SEARCH_GRIDS] + search.proposals)
    return Grids(np.array([p.start for p in ps], float), np.array([p.length for p in ps], float),
                 tuple(f"search: epochs of {p.length:.6g} s" for p in ps))


def _divisor_check(record: dict, b: _Blocks, search: ClockSearch, d: float,
                   when: tuple[int, float]) -> ClockCheck:
    """The configured grid fits to the noise: is it a divisor of the log's clock? When the
    search's clock is ``m d`` (``m >= 2``), the grids of ``m d`` through the configured
    boundaries (and the search's own) are compared with the configured one: one that fits as
    well (within ``tie``), loses no block and fits markedly better than its neighbours'
    lengths is the log's length, and the configured ``d`` only divides it."""
    th = DEFAULT_THRESHOLDS
    record["verdict"] = FITS
    c = _multiple(search, d)
    if c is None:
        return ClockCheck(record, None)
    m = int(round(c.length / d))
    grids = Grids(np.array([0.0, *(j * d for j in range(m)), c.start]),
                  np.array([d, *([m * d] * m), c.length]),
                  ("configured", *(f"epochs x {m}, start +{j} epoch" for j in range(m)),
                   f"search: epochs of {c.length:.6g} s"))
    res = grid_residuals(b.times, b.y, b.spans, grids.starts, grids.lengths, b.k,
                         min_samples=b.min_samples)
    v = grid_verdict(res, grids, b.floor ** 2, th)
    scan = GridScan(grids, res, v)
    record["candidates"] = _candidates(scan, *when, b.tol)
    i = 1 + int(np.nanargmin(v.variance[1:]))
    if not (v.ratio[i] <= 1.0 + th.tie and v.losses[i] == 0):
        return ClockCheck(record, None)
    record["dip_ratio"] = _num(dip_ratio(b.times, b.y, b.spans, grids.starts[i],
                                         grids.lengths[i], b.k, min_samples=b.min_samples))
    if not record["dip_ratio"] or record["dip_ratio"] > 1.0 - th.margin:
        return ClockCheck(record, None)
    best = record["candidates"][i]
    record["verdict"] = DIVISOR
    record["suggestion"] = _suggestion(best, d)
    return ClockCheck(record, (
        f"the sound's motion boundaries keep a clock of {best['epoch_seconds']!r} s, {m} times "
        f"the configured {d!r} s: its epochs fit one curve each as well (residual std "
        f"{best['residual_std']:.3g} against {record['candidates'][0]['residual_std']:.3g} on "
        f"the configured grid, noise floor {record['noise_floor_std']:.3g}), so the configured "
        f"epochs divide the log's and the model, one cell per epoch, would see {m} moves in each "
        f"of the patroller's decisions: "
        f"ingest with {record['suggestion']} (docs/clock.md; --set ingest.check_clock=false "
        "turns the check off)"))


def _multiple(search: ClockSearch, d: float):
    """The search's clock when it is ``m d`` (``m >= 2``), else the longest ``m d`` (up to the
    search's range) at which the boundaries keep a period, tested at that length alone
    (``z >= Z_MIN``, ``r >= 1/2``): None when neither."""
    c = search.clock
    m = int(round(c.length / d)) if c else 0
    if m >= 2 and abs(c.length / (m * d) - 1.0) <= 0.015:
        return c
    tried = [search.at(m * d) for m in range(2, 5) if m * d <= LENGTHS[1]]
    kept = [p for p in tried if search.boundaries >= 8 and p.z >= Z_MIN and p.r >= CLOCK_R]
    return max(kept, key=lambda p: p.length, default=None)


def _continuous(record: dict, search: ClockSearch) -> bool:
    """No decision clock: the grid the scan found best (or the configured one) fits no
    better than the lengths beside it, and the search, with enough motion boundaries to
    have found a clock (:data:`CLOCK_R` of them on one would be significant), found none."""
    dip = record.get("dip_ratio")
    enough = search.boundaries * CLOCK_R ** 2 >= (search.z_min or math.inf)
    return bool(search.clock is None and enough
                and (dip is None or dip > 1.0 - DEFAULT_THRESHOLDS.margin))


def _continuous_info(record: dict, cfg: Config, d: float) -> str:
    """The line for a robot without a decision clock: what the cell size implies."""
    cell, speed, implied = cfg.domain.cell_size, record["speed_m_s"], record["implied_epoch_s"]
    head = ("clock check: no epoch length fits the sound markedly better than lengths "
            f"{NEIGHBOUR:.0%} shorter and longer (residual variance ratio "
            f"{record['dip_ratio'] or math.nan:.2f}): the patroller seems to move continuously, "
            "without a decision clock, so the epoch length is the model's to choose")
    if implied is None:
        return (f"{head}: one cell per epoch means ingest.epoch_seconds = domain.cell_size "
                f"({cell:g} m) / the patroller's speed (too few sightings to measure it); "
                f"configured {d!r} s")
    said = (f"{head}: one cell per epoch at the speed its sightings show ({speed:.3g} m/s) "
            f"implies domain.cell_size / speed = {cell:g} / {speed:.3g} = {implied:.3g} s")
    if abs(math.log(implied / d)) <= math.log(1.15):
        return f"{said}, about the configured {d!r} s"
    return (f"{said}, not the configured {d!r} s: ingest with --set "
            f"ingest.epoch_seconds={implied:.3g}, or set domain.cell_size to {speed * d:.3g} m")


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


def _not_found_note(record: dict, best: dict) -> str:
    """The warning when another grid fits clearly better but is no decision clock either."""
    return (f"the sound fits the configured epoch grid worse than another (start "
            f"{best['start_time']} s, epochs of {best['epoch_seconds']!r} s: residual std "
            f"{best['residual_std']:.3g} against {record['candidates'][0]['residual_std']:.3g}), "
            f"but that one fits no better than lengths {NEIGHBOUR:.0%} shorter and longer "
            f"(variance ratio {record['dip_ratio'] or math.nan:.2f}), so it is no decision "
            "clock either, and the search over epoch lengths of "
            f"{LENGTHS[0]:g}-{LENGTHS[1]:g} s found none in the sound's "
            f"{record['search']['boundaries']} motion boundaries: the log's epochs are likely of "
            "another length or start; find them from the robot's configuration (docs/clock.md; "
            "--set ingest.check_clock=false turns the check off)")


def _misfit_note(record: dict) -> str:
    """The warning when the configured grid fits far worse than the noise and no grid tried
    fits clearly better."""
    found = record["search"]["boundaries"]
    return (f"the sound fits the configured epoch grid worse than its noise floor (residual std "
            f"{record['configured_std']:.3g} against {record['noise_floor_std']:.3g}) and no "
            "grid tried fits clearly better; the search over epoch lengths of "
            f"{LENGTHS[0]:g}-{LENGTHS[1]:g} s found no clock in the sound's {found} motion "
            "boundaries (too few, or the motion within an epoch is not at constant velocity): "
            "find the length from the robot's configuration (docs/clock.md; --set "
            "ingest.check_clock=false turns the check off)")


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


def _candidates(scan: GridScan, t0_ns: int, t_first: float, tol: float = 0.0) -> list[dict]:
    """One JSON-ready row per grid tried. A grid's start is given as the one of its epoch
    starts that opens the epoch of the first sample (the same cuts: the least change); its
    length as the roundest decimal within ``tol`` (relative) of it (:func:`_round_length`)."""
    g, v = scan.grids, scan.verdict
    rows = []
    for i, label in enumerate(g.labels):
        length = float(g.lengths[i])
        start = float(g.starts[i]) + length * math.floor((t_first - g.starts[i]) / length)
        start = 0.0 if i == 0 else start
        rows.append({"grid": label, "start_time": _seconds(t0_ns + int(round(start * NS))),
                     "start_offset_s": round(start, 9),
                     "epoch_seconds": _round_length(length, tol),
                     "residual_std": _num(math.sqrt(v.variance[i])),
                     "variance_ratio": _num(v.ratio[i]), "excess": _num(v.excess[i]),
                     "blocks_better": int(v.wins[i]), "blocks_worse": int(v.losses[i])})
    return rows


def _round_length(length: float, tol: float) -> float:
    """The decimal with the fewest digits (up to 9) within ``tol`` (relative) of ``length``:
    the search's 3.000008 s is 3.0 s when the data cannot tell them apart."""
    for digits in range(1, 10):
        r = round(length, digits)
        if abs(r - length) <= tol * length:
            return r
    return round(length, 9)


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
