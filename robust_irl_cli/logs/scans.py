"""LaserScan -> sightings as the scans stream past (the ingest's ``range_source: scan``).

:class:`ScanSightings` takes scans one at a time (:meth:`~ScanSightings.add_raw`) or a
chunk's at once (:meth:`~ScanSightings.add_batch`, the ranges still in the chunk's bytes);
either way the scans are compared with the background in the same batches of ``BATCH``
accepted scans, so the sightings do not depend on how the scans arrived. Each scan comes with
its frame (an index of :class:`frames.FrameIds`): a scan in the map frame (or an empty one) is
taken from a scanner at the listener facing ``range.scan_yaw_deg``; a scan in another frame
gives sightings in that frame (scanner at its origin facing x), which :mod:`frames` carries
into the map frame afterwards; every sighting's frame is recorded beside it. The scans'
``range_max`` values are counted (:meth:`~ScanSightings.range_max_used`): the learner's view
range follows the scanner's unless the config sets it (``stages.ingest``).
"""

from __future__ import annotations

import math
from array import array
from collections import Counter, deque

import numpy as np

from ..domains import Domain
from ..settings import Config
from .bulk import rows
from .frames import EMPTY, MAP

BATCH = 256  # scans compared with the background at once (and per extraction task)


def extract_batch(batch, background, origin, yaw, params) -> tuple[np.ndarray, np.ndarray]:
    """Sightings of a batch ``(t (B,), ranges (B, n), angle_min (B,), angle_increment (B,))`` of
    scans: their times ``(m,)`` int64 and points ``(m, 2)``, in scan order (a module-level
    function so that a process pool can run it)."""
    from ..sensors.rangefinder import extract_sightings_batch

    t, ranges, angle_min, angle_inc = batch
    scan, xy = extract_sightings_batch(ranges, background, angle_min, angle_inc, origin, yaw,
                                       **params)
    return np.asarray(t, dtype=np.int64)[scan], xy


def _extend(out: array, values: np.ndarray) -> None:
    """Append ``values`` to ``out`` (an ``array`` of typecode ``q`` or ``d``)."""
    out.frombytes(np.ascontiguousarray(values, dtype="=i8" if out.typecode == "q" else "=f8")
                  .tobytes())


class ScanSightings:
    """LaserScan -> sightings, streaming: the background is the high quantile of the first
    ``range.background_scans`` scans (buffered), then scans are compared with it in batches
    of ``BATCH``. A scan in the map frame is taken from a scanner at the listener facing
    ``range.scan_yaw_deg``, one in another frame from a scanner at that frame's origin.
    Scans with fewer foreground beams than a sighting needs are dropped; the others go to
    ``extract_sightings_batch``, in a process pool when one is given (results kept in order,
    at most a few batches in flight, so memory stays bounded)."""

    def __init__(self, cfg: Config, domain: Domain, out_t: array, out_xy: array, executor=None,
                 jobs=1, out_frame: array | None = None):
        self.r = cfg.range
        self.origin = np.asarray(domain.geometry.listener, dtype=np.float64)
        self.yaw = float(np.deg2rad(cfg.range.scan_yaw_deg))
        self.buffer: list = []
        self.background = None
        self.out_t, self.out_xy = out_t, out_xy
        self.out_frame = out_frame if out_frame is not None else array("q")  # per sighting
        self.scans = 0
        self.mismatched = 0
        self.range_max: Counter = Counter()  # scans by their range_max (finite, > 0), metres
        self.range_max_invalid = 0  # scans whose range_max is not finite or not positive
        self.disabled = False
        # blocks (t (m,), ranges (m, n), angle_min (m,), angle_increment (m,), frame (m,)) not
        # yet compared
        self.pending: list = []
        self.pending_n = 0
        self.executor = executor
        self.jobs = max(int(jobs), 1)
        self.futures: deque = deque()
        self.params = dict(min_gap=self.r.scan_min_gap, min_beams=self.r.scan_min_beams,
                           max_cluster_gap=self.r.scan_cluster_gap, body_radius=self.r.body_radius)

    def add(self, t: int, msg: dict, frame: int = MAP) -> None:
        rmax = msg.get("range_max")
        self.add_raw(t, msg["ranges"], float(msg["angle_min"]), float(msg["angle_increment"]),
                     frame, None if rmax is None else float(rmax))

    def add_raw(self, t: int, ranges, angle_min: float, angle_inc: float,
                frame: int = MAP, range_max: float | None = None) -> None:
        self.scans += 1
        if range_max is not None:
            self._count_range_max(np.array([range_max], dtype=np.float64))
        if self.background is None:
            self.buffer.append((t, np.asarray(ranges, dtype=np.float64), angle_min, angle_inc,
                                frame))
            if len(self.buffer) >= self.r.background_scans:
                self._flush()
            return
        if len(ranges) != self.background.size:
            self.mismatched += 1
            return
        self._add_block(np.array([t], dtype=np.int64), np.array(ranges)[None, :],
                        np.array([angle_min]), np.array([angle_inc]),
                        np.array([frame], dtype=np.int64))

    def add_batch(self, u8: np.ndarray, t: np.ndarray, count: np.ndarray, at: np.ndarray,
                  angle_min: np.ndarray, angle_inc: np.ndarray,
                  frame: np.ndarray | None = None, range_max: np.ndarray | None = None) -> None:
        """Scans ``(k,)`` whose ``count[i]`` float32 ranges lie at byte ``at[i]`` of ``u8``,
        taken at ``t`` (ns) in frames ``frame`` ``(k,)`` (None: the map frame) by a scanner
        of ``range_max`` ``(k,)`` (None: not known); the same as :meth:`add_raw` of each in
        turn."""
        i, k = 0, t.size
        frame = np.zeros(k, np.int64) if frame is None else np.asarray(frame, dtype=np.int64)
        while i < k and self.background is None:  # the background's scans: one by one
            self.add_raw(int(t[i]), rows(u8, at[i:i + 1], 4 * int(count[i]), "<f4")[0],
                         float(angle_min[i]), float(angle_inc[i]), int(frame[i]),
                         None if range_max is None else float(range_max[i]))
            i += 1
        if i == k:
            return
        self.scans += k - i
        if range_max is not None:
            self._count_range_max(np.asarray(range_max[i:], dtype=np.float64))
        n = self.background.size
        same = i + np.flatnonzero(count[i:] == n)
        self.mismatched += (k - i) - same.size
        if same.size:
            self._add_block(t[same].astype(np.int64), rows(u8, at[same], 4 * n, "<f4"),
                            angle_min[same].astype(np.float64), angle_inc[same].astype(np.float64),
                            frame[same])

    def _count_range_max(self, values: np.ndarray) -> None:
        """Count the scans' ``range_max`` ``(k,)``: each finite positive value, and the rest."""
        good = np.isfinite(values) & (values > 0)
        self.range_max_invalid += int(values.size - np.count_nonzero(good))
        found, n = np.unique(values[good], return_counts=True)
        for v, c in zip(found.tolist(), n.tolist()):
            self.range_max[v] += c

    def range_max_used(self) -> float | None:
        """The scanner's ``range_max`` the view range follows: the largest finite positive
        value of the scans read (None: no scan carried one)."""
        return max(self.range_max) if self.range_max else None

    def range_max_note(self) -> str:
        """What a user should know about the scans' ``range_max``: that it varies (the view
        range follows the largest), or that some scans carry none usable ("" if neither)."""
        parts = []
        if len(self.range_max) > 1:
            seen = ", ".join(f"{v:g} m in {n} scans" for v, n in sorted(self.range_max.items()))
            parts.append(f"the LaserScans' range_max varies ({seen}); the view range follows "
                         f"the largest, {self.range_max_used():g} m")
        if self.range_max_invalid:
            parts.append(f"{self.range_max_invalid} LaserScans have a range_max that is not a "
                         "positive number")
        return "; ".join(parts)

    def _add_block(self, t, ranges, angle_min, angle_inc, frame) -> None:
        """Queue scans for comparison; every ``BATCH`` of them are compared at once."""
        self.pending.append((t, ranges, angle_min, angle_inc, frame))
        self.pending_n += t.size
        while self.pending_n >= BATCH:
            self._compare(BATCH)

    def _take(self, m: int | None) -> tuple[np.ndarray, ...]:
        """The first ``m`` (None: all) pending scans, removed from the queue, as one block."""
        blocks, self.pending = self.pending, []
        parts = [np.concatenate([b[j] for b in blocks]) for j in range(5)]
        if m is not None and m < parts[0].size:
            self.pending = [tuple(p[m:] for p in parts)]
            parts = [p[:m] for p in parts]
        self.pending_n = sum(b[0].size for b in self.pending)
        return tuple(parts)

    def _flush(self) -> None:
        from ..sensors.rangefinder import background_ranges

        if not self.buffer:
            return
        n = self.buffer[0][1].size
        same = [b for b in self.buffer if b[1].size == n]
        self.background = background_ranges(np.stack([b[1] for b in same]))
        self._threshold = self.background - self.r.scan_min_gap
        items, self.buffer = self.buffer, []
        self.mismatched += len(items) - len(same)
        if same:
            self.pending.append((np.array([b[0] for b in same], dtype=np.int64),
                                 np.stack([b[1] for b in same]),
                                 np.array([b[2] for b in same], dtype=np.float64),
                                 np.array([b[3] for b in same], dtype=np.float64),
                                 np.array([b[4] for b in same], dtype=np.int64)))
            self.pending_n += len(same)
        self._compare(None)

    def _compare(self, m: int | None) -> None:
        """The first ``m`` (None: all) pending scans: those with enough foreground beams for a
        sighting go to extraction."""
        if not self.pending_n:
            return
        t, ranges, amin, inc, frame = self._take(m)
        ranges = ranges.astype(np.float64, copy=False)
        with np.errstate(invalid="ignore"):
            n_fg = np.count_nonzero(ranges < self._threshold, axis=1)  # inf, NaN compare False
        sel = np.flatnonzero(n_fg >= self.r.scan_min_beams)
        if sel.size == 0:
            return
        n = ranges.shape[1]
        inc = inc[sel]
        # A full circle whose increment was rounded to float32 in the message: restore it,
        # or a body on the seam (last beam -> first) would be split in two sightings.
        if n:
            seam = np.abs(np.abs(inc) * n - 2 * math.pi) < 1e-4
            inc = np.where(seam, np.copysign(2 * math.pi / n, inc), inc)
        self._submit((t[sel], ranges[sel], amin[sel], inc), frame[sel])

    def _pose(self, frame: int) -> tuple[np.ndarray, float]:
        """The scanner's origin ``(2,)`` and yaw in the frame its sightings are given in."""
        if frame in (MAP, EMPTY):
            return self.origin, self.yaw
        return np.zeros(2), 0.0

    def _submit(self, batch, frame: np.ndarray) -> None:
        """Extract the batch's sightings, each frame's scans with its scanner pose."""
        if np.all(frame == frame[0]):
            groups = [(int(frame[0]), batch)]
        else:
            groups = [(int(f), tuple(a[frame == f] for a in batch)) for f in np.unique(frame)]
        for f, part in groups:
            origin, yaw = self._pose(f)
            if self.executor is None:
                self._collect(extract_batch(part, self.background, origin, yaw, self.params), f)
                continue
            self.futures.append((self.executor.submit(
                extract_batch, part, self.background, origin, yaw, self.params), f))
            while len(self.futures) > 2 * self.jobs:
                future, g = self.futures.popleft()
                self._collect(future.result(), g)

    def _collect(self, found, frame: int) -> None:
        t, xy = found
        _extend(self.out_t, t)
        _extend(self.out_xy, xy.ravel())
        _extend(self.out_frame, np.full(t.size, frame, dtype=np.int64))

    def finish(self) -> None:
        if self.background is None:
            self._flush()
        self._compare(None)
        while self.futures:
            future, frame = self.futures.popleft()
            self._collect(future.result(), frame)
