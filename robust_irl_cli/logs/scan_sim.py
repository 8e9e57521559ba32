"""``rirl simulate``'s LaserScan: what a scanner at the listener would return while the
expert walks the map (``sensor_msgs/msg/LaserScan``)."""

from __future__ import annotations

import numpy as np

from ..domains import Domain
from ..domains.grid import map_to_grid
from ..settings import Config
from . import ros2


class ScanSetup:
    """LaserScan simulation: the static walls cast once; per scan only the beams that can
    meet the expert's body are re-cast with it."""

    def __init__(self, domain: Domain, cfg: Config):
        from ..sensors.rangefinder import cast_scan

        self.cast = cast_scan
        r = cfg.range
        self.cfg = r
        # the scanner sits at the listener facing scan_yaw_deg, in either frame (logs.simulate)
        sim = cfg.simulate
        self.frame = sim.sensor_frame if sim.sensor_frames else sim.frame_id
        self.opaque = domain.grid.opaque()
        self.cell = domain.cell_size
        self.origin = np.asarray(domain.geometry.listener, dtype=np.float64)
        self.yaw = float(np.deg2rad(r.scan_yaw_deg))
        # walls are cast in the grid's own frame; the listener, the bodies and the beams'
        # yaw are in the map frame
        self.local = lambda xy, o=domain.grid.origin: map_to_grid(np.asarray(xy, float), o)
        self.cast_at, self.cast_yaw = self.local(self.origin), self.yaw - domain.grid.origin[2]
        fov = float(np.deg2rad(r.scan_fov_deg))
        self.n = r.scan_beams
        full = r.scan_fov_deg >= 360.0
        self.inc = fov / self.n if full else fov / max(self.n - 1, 1)
        self.angle_min = -fov / 2.0
        self.angle_max = self.angle_min + self.inc * (self.n - 1)
        self.base = cast_scan(self.opaque, self.cell, self.cast_at, self.cast_yaw,
                              self.angle_min, self.inc, self.n, r.scan_range_min,
                              r.scan_range_max)
        self.scan_time = 1.0 / r.rate_hz

    def ranges(self, x: float, y: float) -> np.ndarray:
        r = self.cfg
        out = self.base.copy()
        dx, dy = x - self.origin[0], y - self.origin[1]
        dist = float(np.hypot(dx, dy))
        rad = r.body_radius
        if dist - rad > r.scan_range_max:
            return out
        half = np.pi if dist <= rad else float(np.arcsin(min(1.0, rad / dist)))
        centre = float(np.arctan2(dy, dx)) - self.yaw - self.angle_min
        lo = int(np.floor((centre - half) / self.inc)) - 1
        hi = int(np.ceil((centre + half) / self.inc)) + 1
        idx = np.arange(lo, hi + 1)
        if self.cfg.scan_fov_deg >= 360.0:
            idx = np.unique(idx % self.n)
        else:
            idx = idx[(idx >= 0) & (idx < self.n)]
        if idx.size == 0:
            return out
        # Cast contiguous runs of beams (a run may wrap round on a full circle).
        breaks = np.flatnonzero(np.diff(idx) != 1) + 1
        for run in np.split(idx, breaks):
            part = self.cast(self.opaque, self.cell, self.cast_at, self.cast_yaw,
                             self.angle_min + run[0] * self.inc, self.inc, run.size,
                             r.scan_range_min, r.scan_range_max,
                             bodies=[(*self.local((x, y)), rad)])
            out[run] = part
        return out

    def message(self, t: int, x: float, y: float, rng: np.random.Generator) -> bytes:
        r = self.cfg
        ranges = self.ranges(x, y).astype(np.float64)
        fin = np.isfinite(ranges)
        if r.scan_noise_std > 0:
            ranges[fin] += rng.normal(0.0, r.scan_noise_std, size=int(fin.sum()))
        return ros2.encode_laser_scan(
            t, self.frame, self.angle_min, self.angle_max, self.inc, self.scan_time / self.n,
            self.scan_time, r.scan_range_min, r.scan_range_max, ranges.astype(np.float32),
        )
