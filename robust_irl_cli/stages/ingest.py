"""``rirl ingest``: MCAP logs -> the per-epoch observation table learning reads.

Python API:

* :func:`ingest_logs(paths, config, cache=None, force=False, progress=None)` -> the cache
  entry's directory (a hit when the logs' contents, the config part it uses and the code
  it runs are unchanged; :func:`ingest_entry` returns a ``CacheEntry`` that says which).
* :func:`load_ingest(path)` -> :class:`IngestResult` (the epochs table, each epoch's sound
  samples and sightings, the meta dict).

Artifacts (in the entry):

* ``epochs.csv``: one row per decision epoch of each log: ``log`` (index into
  ``meta["sources"]``), ``window`` (``epoch // H``), ``epoch``, ``t_start`` (seconds),
  ``n_sound``, the fit ``a, b, c`` (m^2, for the reference loudness ``sound.k_move``),
  its covariance ``cov_aa .. cov_cc`` and ``rmse`` (NaN: no fit), ``n_range`` and
  ``range_x, range_y`` (the mean of the epoch's sightings, metres) with ``range_tau``
  (their mean normalised time: under the constant-velocity motion ``p0 -> p1`` the mean
  sighting estimates ``p0 + range_tau (p1 - p0)``), and ``true_state, true_action,
  true_next_state`` (state and action indices) when the log has ground truth.
* ``samples.npz`` (no pickle): ``sound_offsets (N+1,)``, ``sound_tau``, ``sound_intensity``
  and ``sound_flags`` (uint8 bits per reading, :mod:`logs.sound_health`: 1 clipped audio
  chunk, 2 digital silence, 4 non-positive; entries older than the flags have none, and
  :func:`load_ingest` reads them as all 0) (rows ``sound_offsets[i]:sound_offsets[i+1]``
  belong to table row i), and likewise ``range_offsets``, ``range_tau``, ``range_xy (m, 2)``.
* ``meta.json``: sources (path, sha256, size, health), topics used and their counts, what
  was skipped and why, cleaning counts, fits by outcome, the pooled noise estimate, the
  true reward if the log carries one, the domain config, listener, epoch duration, window;
  per log, ``clock_check``: whether the sound fits the epoch grid (docs/clock.md), and
  ``sound_health`` (per log and overall): readings, non-positive, clipped and silent chunks,
  the ambient floor ``n0`` and the noise law they suggest (:mod:`logs.sound_health`);
  ``view_range`` (patrol): the learner's view range in metres and its ``source``
  (``config``: ``domain.patrol.view_range``; ``scan range_max``: the LaserScans', when the
  config leaves it unset; ``default``: 5 m, no scans), with the scans' ``range_max`` values
  seen; ``domain`` holds it too, so that learning builds the domain the sightings were
  filtered with (:func:`logs.occupancy.domain_from_ingest`).
* ``manifest.json``: see :mod:`robust_irl_cli.stages.cache`.
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__
from ..domains import build_domain
from ..domains.patrol import DEFAULT_VIEW_RANGE, view_range_of
from ..errors import UserError
from ..hashing import sha256_file
from ..logs import epochs as ep
from ..logs import sound_health
from ..logs.collect import LogCollector
from ..logs.frames import place_source
from ..logs.mapfile import replace_patrol
from ..logs.mcap_read import scan_log
from ..sensors.sound import pooled_noise_std
from ..settings import Config
from ..settings.schema import to_mapping
from .artifacts import json_default, save_npz
from .cache import Cache, CacheEntry, stage_key
from .clock_check import check_clock
from .ingest_result import IngestResult, load_ingest  # noqa: F401 (this stage's API)
from .source import code_version

STAGE = "ingest"
NS = 1_000_000_000
MAX_EPOCHS_PER_MESSAGE = 4  # more epochs than this per message read: the times are damaged
def epoch_seconds(cfg: Config) -> float | None:
    """The configured epoch duration (None: the log's own, else ``simulate.epoch_seconds``)."""
    return cfg.ingest.epoch_seconds


def config_part(cfg: Config) -> dict:
    """The part of the config the ingest uses (the cache key's config)."""
    r = to_mapping(cfg.range)
    return {
        "domain": to_mapping(cfg.domain),
        "topics": to_mapping(cfg.topics),
        "ingest": to_mapping(cfg.ingest),
        "frames": to_mapping(cfg.frames),
        "simulate_epoch_seconds": cfg.simulate.epoch_seconds,
        "sound": {k: getattr(cfg.sound, k) for k in ("k_move", "audio_reference", "audio_rate_hz")},
        "range": {k: v for k, v in r.items()
                  if k.startswith("scan_") or k in ("body_radius", "background_scans")},
    }


def ingest_logs(paths: Sequence[str | Path], config: Config, cache: Cache | None = None, *,
                force: bool = False, progress: Callable[[str], None] | None = None,
                jobs: int = 1) -> Path:
    """Ingest ``paths`` under ``config`` into the cache; returns the entry's directory
    (``ingest_entry`` also says whether it was a cache hit)."""
    return ingest_entry(paths, config, cache, force=force, progress=progress, jobs=jobs).path


def ingest_entry(paths: Sequence[str | Path], config: Config, cache: Cache | None = None, *,
                 force: bool = False, progress: Callable[[str], None] | None = None,
                 jobs: int = 1) -> CacheEntry:
    """Ingest ``paths`` under ``config`` into the cache; returns the entry and whether it was
    found there.

    ``jobs > 1`` fits epochs and extracts LaserScan sightings in that many worker processes;
    the artifacts are byte-identical whatever ``jobs`` is (it is not part of the key)."""
    say = progress or (lambda msg: None)
    if not paths:
        raise UserError("no logs given")
    cache = cache or Cache()
    sources = []
    for p in paths:
        from ..logs.mcap_read import check_file

        path = check_file(p)
        sources.append({"path": str(path), "sha256": sha256_file(path),
                        "size": path.stat().st_size})
    part = config_part(config)
    inputs = [s["sha256"] for s in sources]
    version = code_version(__name__)
    key = stage_key(STAGE, version, part, None, inputs)

    def build(tmp: Path) -> None:
        if jobs > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
                _run(sources, config, tmp, say, pool, jobs)
        else:
            _run(sources, config, tmp, say)

    return cache.get_or_build(STAGE, key, build, version=version, config=part, seed=None,
                              inputs=inputs, force=force)


def _damage_note(report) -> str:
    """For an error about what a log lacks: that it is damaged, if it is."""
    if not report.problems():
        return ""
    return (f"; the log is damaged ({'; '.join(report.problems())}) and only {report.messages} "
            "messages could be read")


def _missing_sound(path: str, cfg: Config, report, col: LogCollector) -> UserError:
    from ..logs.info import _decoder_for

    have = set()
    for c in report.channels.values():
        sc = report.schemas.get(c.schema_id)
        dec, why_not = _decoder_for(c, sc)
        note = f", undecodable: {why_not}" if dec is None else ""
        have.add((c.topic, f"{sc.name if sc else 'no schema'}{note}"))
    listing = ", ".join(f"{t} ({ty})" for t, ty in sorted(have)) or "no topics at all"
    t = cfg.topics
    why = "".join(f"; {s['topic']} skipped: {s['reason']}" for s in col.skipped
                  if s["topic"] in (t.sound, t.audio))
    damage = _damage_note(report)
    wanted = cfg.ingest.sound_source
    if wanted in ("intensity", "audio"):  # the one topic asked for is the one absent
        topic = (f"the sound topic {t.sound} (std_msgs/msg/Float32)" if wanted == "intensity"
                 else f"the raw audio topic {t.audio}")
        return UserError(f"{path}: ingest.sound_source is {wanted} but {topic} is absent or "
                         f"unusable{why}; the log has: {listing}{damage}")
    return UserError(
        f"{path}: the sound topic {t.sound} (std_msgs/msg/Float32) is absent, and so is raw audio "
        f"on {t.audio}{why}; the log has: {listing}{damage}"
    )


def _read_one(index: int, src: dict, cfg: Config, views: _ViewRange, say, pool=None,
              jobs=1) -> tuple[pd.DataFrame, dict, dict]:
    """One log -> its rows of the epochs table, its ``meta["sources"]`` entry, and its
    fits and cleaned streams (``{"fits", "sound": (stream, offsets), "range": (...)}``)."""
    path = src["path"]
    col = LogCollector(cfg, views.base, pool, jobs)
    report = scan_log(path, col.on_channel)
    col.finish()
    if report.problems():
        say(f"{path}: damaged log, salvaged {report.messages} messages; "
            + "; ".join(report.problems()))
    rirl_meta = next((m["data"] for m in report.metadata if m["name"] == "rirl"), {})
    logged_d = _logged_epoch_seconds(rirl_meta)
    d = _epoch_seconds(cfg, logged_d)

    source, st, sv = _sound_stream(path, cfg, report, col)
    rsrc, rt, rxy = _range_stream(path, cfg, col)
    domain, view_notes = views.domain_for(path, col, rsrc)  # the scans' range_max, unless set
    rt, rxy, frame_notes, frames_rec = _place(path, cfg, (domain, views.metres()), col, rsrc,
                                              (rt, rxy), d)
    frame_notes = view_notes + frame_notes
    grid = _epoch_grid(path, cfg, report, col.gt, d, (st, rt))
    n_epochs = grid.n

    # st is ours (a view of the collector's buffer): clean it in place, then let it go; audio
    # chunks' samples at full scale ride along as a second column
    full = col.audio_full_scale() if source == "audio" else None
    sound = ep.clean_stream(st, sv if full is None else _with_column(sv, full), grid.t0,
                            grid.d_ns, n_epochs, inplace=True)
    sound, full = _split_full_scale(sound, full is not None)
    del st, sv
    col.sound_t = col.sound_v = col.audio_t = col.audio_v = None  # free the raw streams early
    rng = ep.clean_stream(rt, rxy, grid.t0, grid.d_ns, n_epochs)
    fits, reasons = ep.fit_epochs(sound, n_epochs, cfg.sound.k_move, cfg.ingest.min_samples,
                                  pool, jobs)
    off = ep.offsets_of(sound.epoch, n_epochs)
    table = _epoch_columns(index, cfg, grid, off, fits, rng)
    notes = _notes(path, cfg, report, rsrc, logged_d, d, bool(col.gt), say)
    clock = check_clock(cfg, grid.t0, grid.d, n_epochs, sound, fits, rng)
    if clock.note:
        notes.append(clock.note)
        say(f"{path}: warning: {clock.note}")
    if clock.info:
        say(f"{path}: {clock.info}")
    for note in frame_notes:  # frames, stamps and sightings left out (logs.frames)
        notes.append(note)
        say(f"{path}: warning: {note}")
    flags, health = _sound_health(sound, full, n_epochs, source)
    health_note = sound_health.notable(health)
    if health_note:  # clipped, non-positive or a floor: said (and in meta.json), never silently
        say(f"{path}: sound health: {health_note}")
    if col.gt:
        _check_ground_truth(path, cfg, domain, col.gt, rirl_meta)
        table.update(_ground_truth_columns(col.gt, n_epochs))
    df = pd.DataFrame(table)
    samples = {"sound": (sound, off), "sound_flags": flags,
               "range": (rng, ep.offsets_of(rng.epoch, n_epochs))}
    meta = _log_meta(src, report, col, grid, (source, rsrc), sound, rng, fits, reasons, off,
                     notes)
    meta["clock_check"] = clock.record
    meta["sound_health"] = health
    meta["frames"] = frames_rec
    say(f"{path}: {n_epochs} epochs, {meta['fits']['ok']} fitted, {sound.counts['kept']} sound "
        f"samples ({source}), {rng.counts['kept']} sightings ({rsrc})"
        + (f", ground truth for {len(col.gt)}" if col.gt else ""))
    return df, meta, {"fits": fits, **samples}


# ------------------------------------------------------------------------------ view range

def _f32(x: float) -> float:
    """A float32 message field as the number it was written as (5.6, not 5.599999904...)."""
    return float(f"{x:.7g}")


class _ViewRange:
    """The learner's view range for one ingest and the domain built with it: the config's
    ``domain.patrol.view_range`` when set (one warning if a log's scanner disagrees), else
    the ``range_max`` of each log's LaserScans, else ``DEFAULT_VIEW_RANGE``. Every log whose
    sightings are filtered must come to the same value (else ``UserError``)."""

    def __init__(self, cfg: Config, base):
        self.cfg, self.base = cfg, base
        p = cfg.domain.patrol if cfg.domain.kind == "patrol" else None
        self.patrol = p
        self.chosen: tuple[float, str, str] | None = None  # metres, source, the log it came from
        if p is not None and p.view_range is not None:
            self.chosen = (float(p.view_range), "config", "")
        self.seen: set[float] = set()  # the scans' range_max over all logs
        self.warned = False
        self.domains = {}  # view range -> domain

    def domain_for(self, path: str, col: LogCollector, rsrc: str) -> tuple[object, list[str]]:
        """The domain to filter ``path``'s sightings with, and notes on its view range."""
        if self.patrol is None:
            return self.base, []
        rmax = col.scans.range_max_used() if rsrc == "scan" else None
        notes = [col.scans.range_max_note()] if rsrc == "scan" else []
        if rmax is not None:
            self.seen.add(_f32(rmax))
        if self.chosen is not None and self.chosen[1] == "config":
            view = self.chosen[0]
            if rmax is not None and abs(_f32(rmax) - view) > 1e-6 * view and not self.warned:
                self.warned = True
                notes.append(f"domain.patrol.view_range is {view:g} m but the scanner's range_max "
                             f"is {_f32(rmax):g} m (LaserScans on {self.cfg.topics.scan}); using "
                             f"{view:g} m (leave view_range unset to follow the scanner)")
        elif rsrc != "none":  # no sightings: nothing to filter, no say in the view range
            view, source = (_f32(rmax), "scan range_max") if rmax is not None else (
                DEFAULT_VIEW_RANGE, "default")
            self._agree(path, view, source)
        return self._domain(self.chosen[0] if self.chosen else None), [n for n in notes if n]

    def _agree(self, path: str, view: float, source: str) -> None:
        if self.chosen is None:
            self.chosen = (view, source, path)
            return
        first, how, where = self.chosen
        if first != view:
            def what(v, src):
                return (f"its LaserScans' range_max is {v:g} m" if src == "scan range_max" else
                        f"it gives no LaserScans' range_max, so the view range is the default "
                        f"{v:g} m")
            raise UserError(f"{path}: {what(view, source)}, but for {where} {what(first, how)}; "
                            "one ingest has one view range: set domain.patrol.view_range or "
                            "ingest the logs separately")

    def _domain(self, view: float | None):
        if view is None or view == view_range_of(self.cfg.domain):
            return self.base
        if view not in self.domains:
            self.domains[view] = build_domain(self.resolved(view).domain)
        return self.domains[view]

    def resolved(self, view: float | None = None) -> Config:
        """The config with the view range used (unset: the one chosen, if any)."""
        view = view if view is not None else (self.chosen[0] if self.chosen else None)
        if self.patrol is None or view is None:
            return self.cfg
        return replace_patrol(self.cfg, view_range=float(view))

    def metres(self) -> float | None:
        """The view range the sightings are filtered with (None: not a patrol domain)."""
        if self.patrol is None:
            return None
        return self.chosen[0] if self.chosen else view_range_of(self.cfg.domain)

    def record(self) -> dict | None:
        """``meta["view_range"]``: metres, source, the scans' range_max values (patrol)."""
        if self.patrol is None:
            return None
        view, source, _ = self.chosen or (DEFAULT_VIEW_RANGE, "default", "")
        return {"metres": view, "source": source, "scan_range_max": sorted(self.seen)}


def _place(path: str, cfg: Config, viewing, col: LogCollector, rsrc: str, sightings, d: float):
    """:func:`place_source` with ``viewing``, the domain and its view range (None: not a
    patrol); its note on sightings out of view says which lie beyond the view range
    (farther from the listener)."""
    domain, view = viewing
    rt, rxy = sightings
    kept_t, kept_xy, notes, rec = place_source(path, cfg, domain, col, rsrc, rt, rxy, d)
    if rec is None or not rec["left_out"].get("out_of_view") or view is None:
        return kept_t, kept_xy, notes, rec
    dist = _out_of_view_distances(path, cfg, domain, col, rsrc, (rt, rxy), d)
    reach = col.scans.range_max_used() if rsrc == "scan" else None
    notes = [_beyond_view_note(n, view, rec["left_out"], dist, reach)
             if n.startswith("sightings left out") else n for n in notes]
    return kept_t, kept_xy, notes, rec


def _out_of_view_distances(path, cfg, domain, col, rsrc, sightings, d) -> np.ndarray:
    """The distances ``(k,)`` from the listener of the sightings left out as out of view
    (placed again, with every hallway cell in view, then classified with ``domain``)."""
    from ..sensors.frames import OUT_OF_VIEW, sighting_places

    g = domain.geometry
    wide = dataclasses.replace(domain, geometry=dataclasses.replace(
        g, in_view=np.ones_like(g.in_view)))
    _, xy, _, _ = place_source(path, cfg, wide, col, rsrc, *sightings, d)
    out = xy[sighting_places(domain, xy, cfg.frames.view_margin) == OUT_OF_VIEW]
    return np.hypot(*(out - np.asarray(g.listener, dtype=np.float64)).T)


def _beyond_view_note(note: str, view: float, counts: dict, dist: np.ndarray,
                      reach: float | None = None) -> str:
    """``note`` (the sightings left out) saying how many out of view lie beyond the view
    range ``view`` (``dist``: their distances from the listener); when they all do, and none
    fell off the map or on walls, it no longer suggests a wrong frame or map but a view
    range shorter than the sensor's reach (``reach``: the scans' range_max, named when
    known)."""
    beyond = dist[dist > view]
    if not beyond.size:
        return note
    head, sep, _ = note.rpartition("; a wrong frame or map?")
    head = head if sep else note
    all_beyond = (beyond.size == dist.size == counts["out_of_view"]
                  and not counts.get("off_map") and not counts.get("on_wall"))
    clause = (f"; {beyond.size} of the {counts['out_of_view']} out of view lie beyond the view "
              f"range of {view:g} m, {beyond.min():.2f}-{beyond.max():.2f} m from the listener")
    advice = ("; does the range finder reach farther? set domain.patrol.view_range to its reach"
              if all_beyond else sep)
    if all_beyond and reach is not None and reach > view:
        advice = (f"; the scanner reaches {_f32(reach):g} m (its LaserScans' range_max): set "
                  "domain.patrol.view_range to it, or leave view_range unset to follow it")
    return head + clause + advice


@dataclass(frozen=True)
class _EpochGrid:
    """How one log's run is cut: epoch ``i`` spans ``[t0 + i d_ns, t0 + (i+1) d_ns)``."""

    t0: int  # nanoseconds
    d: float  # epoch duration, seconds
    d_ns: int
    n: int  # epochs
    rule: str  # where t0 came from: start_time, ground_truth or first_message


def _logged_epoch_seconds(rirl_meta: dict) -> float | None:
    """The epoch duration a simulated log records in its ``rirl`` metadata, if readable."""
    try:
        return float(rirl_meta["epoch_seconds"]) if "epoch_seconds" in rirl_meta else None
    except ValueError:
        return None


def _epoch_seconds(cfg: Config, logged_d: float | None) -> float:
    """``ingest.epoch_seconds``, else the log's own epoch duration, else the simulator's."""
    if cfg.ingest.epoch_seconds is not None:
        return cfg.ingest.epoch_seconds
    return logged_d if logged_d is not None and logged_d > 0 else cfg.simulate.epoch_seconds


def _sound_stream(path: str, cfg: Config, report, col: LogCollector
                  ) -> tuple[str, np.ndarray, np.ndarray]:
    """The sound source used (``intensity`` or ``audio``) and its samples: times ``(n,)``
    int64 ns and intensities ``(n,)``. Raises ``UserError`` when there is none."""
    source = cfg.ingest.sound_source
    if source == "auto":
        source = "intensity" if "sound" in col.used else ("audio" if "audio" in col.used else "")
    wanted_role = {"intensity": "sound", "audio": "audio"}.get(source)
    if wanted_role not in col.used:
        raise _missing_sound(path, cfg, report, col)
    if source == "intensity":
        return source, np.frombuffer(col.sound_t, np.int64), np.frombuffer(col.sound_v, np.float64)
    if col.audio_kind == "raw":
        try:
            return (source, *col.raw_audio_streams())
        except ValueError as exc:
            raise UserError(f"{path}: {exc}") from None
    return source, np.frombuffer(col.audio_t, np.int64), np.frombuffer(col.audio_v, np.float64)


def _range_stream(path: str, cfg: Config, col: LogCollector
                  ) -> tuple[str, np.ndarray, np.ndarray]:
    """The range source used (``sightings``, ``scan`` or ``none``) and its sightings: times
    ``(m,)`` int64 ns and points ``(m, 2)`` metres. Raises ``UserError`` when the configured
    source is absent."""
    want = cfg.ingest.range_source
    if want in ("auto", "sightings") and "range" in col.used:
        rt, rxy = np.frombuffer(col.range_t, np.int64), np.frombuffer(col.range_xy, np.float64)
        return "sightings", rt, rxy.reshape(-1, 2)
    if want in ("auto", "scan") and "scan" in col.used:
        rt, rxy = np.frombuffer(col.scan_t, np.int64), np.frombuffer(col.scan_xy, np.float64)
        return "scan", rt, rxy.reshape(-1, 2)
    if want in ("sightings", "scan"):
        t = cfg.topics.range if want == "sightings" else cfg.topics.scan
        raise UserError(f"{path}: ingest.range_source is {want} but topic {t} "
                        "is absent or unusable")
    return "none", np.zeros(0, np.int64), np.zeros(0).reshape(-1, 2)


def _epoch_grid(path: str, cfg: Config, report, gt: dict, d: float,
                streams: tuple[np.ndarray, ...]) -> _EpochGrid:
    """Where the run starts and how many epochs of ``d`` seconds it has; ``streams`` are the
    sensor streams' times ``(n,)`` int64 ns."""
    d_ns = int(round(d * NS))
    t0, rule = _run_start(path, cfg, report, gt, d_ns, streams)
    n_epochs = _epoch_count(path, gt, report.messages, t0, d, d_ns, streams)
    return _EpochGrid(t0, d, d_ns, n_epochs, rule)


def _run_start(path: str, cfg: Config, report, gt: dict, d_ns: int,
               streams: tuple[np.ndarray, ...]) -> tuple[int, str]:
    """Epoch 0's start ``t0`` in ns and the rule that chose it (see ``IngestConfig``)."""
    if cfg.ingest.start_time is not None:
        return int(round(cfg.ingest.start_time * NS)), "start_time"
    if cfg.ingest.start in ("auto", "ground_truth") and gt:
        starts = [(g["t_start"] * NS if g["t_start"] is not None else g["log_time"]) - e * d_ns
                  for e, g in gt.items()]
        return int(round(min(starts))), "ground_truth"
    if cfg.ingest.start == "ground_truth":
        raise UserError(f"{path}: ingest.start is ground_truth but the log has no ground truth on "
                        f"{cfg.topics.ground_truth}")
    firsts = [int(a.min()) for a in streams if a.size]
    if not firsts:
        raise UserError(f"{path}: no sensor messages to cut into epochs{_damage_note(report)}")
    return min(firsts), "first_message"


def _epoch_count(path: str, gt: dict, held: int, t0: int, d: float, d_ns: int,
                 streams: tuple[np.ndarray, ...]) -> int:
    """How many epochs the run has: through the ground truth's last epoch, else through the
    last sensor message. Raises ``UserError`` for none, or for far more than the ``held``
    messages read could fill (a damaged timestamp or epoch number: refused rather than
    allocated for)."""
    if gt:
        n_epochs = max(gt) + 1
    else:
        lasts = [int(a.max()) for a in streams if a.size]
        n_epochs = max(0, (max(lasts) - t0) // d_ns + 1) if lasts else 0
    if n_epochs <= 0:
        raise UserError(f"{path}: every sensor message lies before the run's start")
    if n_epochs > MAX_EPOCHS_PER_MESSAGE * held + 1000:
        what = (f"its ground truth names epoch {max(gt)}" if gt else
                f"its messages span {(max(lasts) - t0) / NS:.6g} s")
        raise UserError(f"{path}: {what}, i.e. {n_epochs} epochs of {d:g} s, but the log holds "
                        f"only {held} messages: a damaged timestamp? (set ingest.start_time or "
                        "repair the log)")
    return n_epochs


def _epoch_columns(index: int, cfg: Config, grid: _EpochGrid, off: np.ndarray, fits: list,
                   rng: ep.Stream) -> dict[str, np.ndarray]:
    """The table's columns for one log, each ``(n_epochs,)``: where each epoch is, its sound
    fit and its sightings (ground truth is added by the caller)."""
    n = grid.n
    table = {
        "log": np.full(n, index), "window": np.arange(n) // cfg.ingest.window,
        "epoch": np.arange(n), "t_start": (grid.t0 + np.arange(n) * grid.d_ns) / NS,
        "n_sound": np.diff(off),
    }
    table.update(ep.fit_columns(fits))
    table.update(ep.sighting_columns(rng, n))
    return table


def _notes(path: str, cfg: Config, report, rsrc: str, logged_d: float | None, d: float,
           has_gt: bool, say) -> list[str]:
    """What a user should know about how the log was read. Raises ``UserError`` when the log
    has ground truth per epoch of another duration than the one it is cut into."""
    notes = []
    if report.chunks and report.chunks_without_crc == report.chunks:
        notes.append("the log stores no chunk CRCs: damage inside its chunks cannot be detected")
    if rsrc == "none" and cfg.ingest.range_source == "auto":
        notes.append(f"no usable range topic ({cfg.topics.range} or {cfg.topics.scan}): "
                     "no epoch has sightings")
    if logged_d is not None and abs(logged_d - d) > 1e-9:
        if has_gt:
            raise UserError(f"{path}: its ground truth is per {logged_d:g} s epoch but "
                            f"ingest.epoch_seconds is {d:g}; leave ingest.epoch_seconds empty "
                            "to use the log's")
        notes.append(f"the log was simulated with epochs of {logged_d:g} s; cutting it into "
                     f"{d:g} s epochs")
        say(f"{path}: warning: {notes[-1]}")
    return notes


def _check_ground_truth(path: str, cfg: Config, domain, gt: dict, rirl_meta: dict) -> None:
    """The log's ground truth must be of the config's domain: its kind, state indices and
    names, action indices. Raises ``UserError`` otherwise."""
    kind = rirl_meta.get("kind")
    if kind and kind != cfg.domain.kind:
        raise UserError(f"{path}: the log was simulated in a {kind} domain, the config describes "
                        f"a {cfg.domain.kind} domain (domain.kind)")
    names = domain.mdp.state_names
    bad = [g for g in gt.values()
           if not all(0 <= g[k] < len(names) for k in ("state", "next_state"))
           or g["state_name"] is not None and names[g["state"]] != g["state_name"]]
    bad_actions = [g for g in gt.values() if not 0 <= g["action"] < domain.mdp.num_actions]
    if bad_actions and not bad:
        raise UserError(f"{path}: {len(bad_actions)} ground-truth actions are not actions of the "
                        f"config's domain (e.g. action {bad_actions[0]['action']})")
    if bad:
        raise UserError(
            f"{path}: {len(bad)} ground-truth states do not match the config's domain (e.g. state "
            f"{bad[0]['state']} is {bad[0]['state_name']!r} in the log); ingest with the config "
            "it was simulated with"
        )


def _ground_truth_columns(gt: dict, n_epochs: int) -> dict[str, np.ndarray]:
    """``true_state, true_action, true_next_state`` ``(n_epochs,)``, -1 where an epoch has
    no ground truth."""
    return {k: np.array([gt[e][key] if e in gt else -1 for e in range(n_epochs)])
            for k, key in (("true_state", "state"), ("true_action", "action"),
                           ("true_next_state", "next_state"))}


def _with_column(values: np.ndarray, column: np.ndarray) -> np.ndarray:
    """``values (n,)`` and ``column (n,)`` side by side, ``(n, 2)`` float64."""
    if column.shape != values.shape:
        raise RuntimeError(f"{column.size} audio full-scale counts for {values.size} chunks")
    return np.column_stack([values, column.astype(np.float64)])


def _split_full_scale(sound: ep.Stream, audio: bool) -> tuple[ep.Stream, np.ndarray | None]:
    """A cleaned stream whose second column is each chunk's samples at full scale -> the
    stream of readings ``(n, 1)`` and those counts ``(n,)`` int64 (``audio`` False: as is)."""
    if not audio:
        return sound, None
    full = sound.values[:, 1].astype(np.int64)
    return sound._replace(values=np.ascontiguousarray(sound.values[:, :1])), full


def _sound_health(sound: ep.Stream, full: np.ndarray | None, n_epochs: int, source: str
                  ) -> tuple[np.ndarray, dict]:
    """The kept readings' flags ``(n,)`` uint8 and the log's ``sound_health`` record
    (:mod:`logs.sound_health`)."""
    y = sound.values[:, 0]
    flags = sound_health.sample_flags(y, full)
    return flags, sound_health.health_record(sound.epoch, y, flags, full, n_epochs, source)


def _log_meta(src: dict, report, col: LogCollector, grid: _EpochGrid, sources: tuple[str, str],
              sound: ep.Stream, rng: ep.Stream, fits: list, reasons: Counter, off: np.ndarray,
              notes: list[str]) -> dict:
    """The log's entry of ``meta["sources"]``: the file, its health, what was read from it
    (``sources``: the sound and range sources used) and what was left out, the epoch grid,
    the fits by outcome."""
    sound_source, range_source = sources
    return {
        **src,
        "header": report.header,
        "health": {"healthy": report.healthy, "problems": report.problems(),
                   "truncated": report.truncated, "messages_read": report.messages,
                   "messages_lost": report.lost_messages, "bad_chunks": len(report.bad_chunks)},
        "topics_used": {role: rec for role, rec in col.used.items()},
        "sound_source": sound_source, "audio_flavour": col.audio_kind or None,
        "range_source": range_source,
        "skipped_channels": col.skipped,
        "undecodable_messages": dict(col.undecodable),
        "out_of_order_messages": dict(col.out_of_order),
        "sound_samples": {**sound.counts, "non_positive_kept": ep.nonpositive(sound)},
        "range_sightings": rng.counts,
        "scans": ({"read": col.scans.scans, "beam_count_mismatch": col.scans.mismatched,
                   "range_max": sorted([v, n] for v, n in col.scans.range_max.items()),
                   "range_max_invalid": col.scans.range_max_invalid}
                  if range_source == "scan" else None),
        "epochs": grid.n, "start_rule": grid.rule, "t0_ns": grid.t0, "epoch_seconds": grid.d,
        "fits": {"ok": sum(f.ok for f in fits), "no_fit": dict(sorted(reasons.items()))},
        "epochs_without_sound": int((np.diff(off) == 0).sum()),
        # a state mismatch is an error (_check_ground_truth): none gets this far
        "ground_truth_epochs": len(col.gt), "ground_truth_state_mismatches": 0,
        "log_metadata": {m["name"]: m["data"] for m in report.metadata},
        "notes": notes,
        "pooled_noise_std_log": _finite(pooled_noise_std(fits)),
    }


def _finite(x: float):
    return float(x) if np.isfinite(x) else None


def _true_reward(metas: list[dict]):
    for m in metas:
        data = m["log_metadata"].get("rirl")
        if data and "reward" in data:
            try:
                return json.loads(data["reward"])
            except ValueError:
                return None
    return None


def _run(sources: list[dict], cfg: Config, out: Path, say, pool=None, jobs: int = 1) -> None:
    from ..logs.occupancy import log_map_config

    cfg = log_map_config(cfg, [s["path"] for s in sources])  # no map named: the logs' /map
    views = _ViewRange(cfg, build_domain(cfg.domain))
    frames, metas, all_fits = [], [], []
    s_tau, s_val, s_flags, s_n, r_tau, r_xy, r_n = [], [], [], [], [], [], []
    for i, src in enumerate(sources):
        df, meta, extra = _read_one(i, src, cfg, views, say, pool, jobs)
        frames.append(df)
        metas.append(meta)
        all_fits.extend(extra["fits"])
        sound, off = extra["sound"]
        s_tau.append(sound.tau)
        s_val.append(sound.values[:, 0])
        s_flags.append(extra["sound_flags"])
        s_n.append(np.diff(off))
        rng, roff = extra["range"]
        r_tau.append(rng.tau)
        r_xy.append(rng.values[:, :2].reshape(-1, 2))
        r_n.append(np.diff(roff))
    durations = sorted({m["epoch_seconds"] for m in metas})
    if len(durations) > 1:
        raise UserError("the logs have different epoch durations "
                        f"({', '.join(f'{x:g} s' for x in durations)}); ingest them separately")
    table = pd.concat(frames, ignore_index=True)
    if any("true_state" in f for f in frames):
        for c in ("true_state", "true_action", "true_next_state"):
            table[c] = table[c].fillna(-1).astype(np.int64)
    table.to_csv(out / "epochs.csv", index=False)
    def cat(parts):  # one log: no copy
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    save_npz(
        out / "samples.npz",
        sound_offsets=np.concatenate([[0], np.cumsum(np.concatenate(s_n))]).astype(np.int64),
        sound_tau=cat(s_tau), sound_intensity=cat(s_val), sound_flags=cat(s_flags),
        range_offsets=np.concatenate([[0], np.cumsum(np.concatenate(r_n))]).astype(np.int64),
        range_tau=np.concatenate(r_tau), range_xy=np.concatenate(r_xy).reshape(-1, 2),
    )
    pooled = pooled_noise_std(all_fits)
    meta = {
        "stage": STAGE, "version": code_version(__name__), "rirl_version": __version__,
        "sources": metas,
        "sound_health": sound_health.overall_record([m["sound_health"] for m in metas]),
        "epochs": len(table),
        "windows": int(table.groupby(["log", "window"]).ngroups) if len(table) else 0,
        "epoch_seconds": durations[0], "window": cfg.ingest.window,
        "pooled_noise_std": _finite(pooled),
        "fit_loudness": cfg.sound.k_move,
        "true_reward": _true_reward(metas),
        "domain": to_mapping(views.resolved().domain),  # the view range the sightings met
        "view_range": views.record(),
        "listener": [float(v) for v in views.base.geometry.listener],
        "config": config_part(cfg),
    }
    (out / "meta.json").write_text(
        json.dumps(meta, indent=2, sort_keys=True, default=json_default) + "\n")
