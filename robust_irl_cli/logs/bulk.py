"""Messages a chunk at a time: the :class:`Batch` that :mod:`mcap_read` hands a channel's
bulk handler, and numpy decoders of the CDR payloads whose layout is fixed by our
definitions (``std_msgs/Float32`` and ``Float64``, ``sensor_msgs/LaserScan``, mgonzs13's
``audio_common_msgs/AudioStamped``; see :mod:`ros2`).

A decoder takes a batch and returns, per message, whether it decodes (exactly the
messages the per-message decoders of :mod:`ros2` accept) and the decoded fields; it reads
only the bytes of the messages that are still valid at each step, so a damaged length
field can never make it read outside its payload.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .sound_health import full_scale_counts

# AudioData's typed arrays in wire order: (name, numpy dtype, element size)
AUDIO_ARRAYS = (("float32_data", "<f4", 4), ("int32_data", "<i4", 4), ("int24_data", "<i4", 4),
                ("int16_data", "<i2", 2), ("int8_data", "i1", 1), ("uint8_data", "u1", 1))


class Batch(NamedTuple):
    """Messages of one channel from one chunk, in file order: payload ``i`` is
    ``data[start[i]:end[i]]``."""

    data: bytes  # the chunk's records
    u8: np.ndarray  # the same bytes as uint8
    log_time: np.ndarray  # (k,) int64 or uint64 nanoseconds
    publish_time: np.ndarray  # (k,)
    start: np.ndarray  # (k,) int64
    end: np.ndarray  # (k,) int64

    @property
    def size(self) -> int:
        """How many messages."""
        return int(self.start.size)

    def take(self, sel: np.ndarray) -> Batch:
        """The messages ``sel`` (a mask or indices) of the batch."""
        return Batch(self.data, self.u8, self.log_time[sel], self.publish_time[sel],
                     self.start[sel], self.end[sel])

    def payload(self, i: int) -> memoryview:
        return memoryview(self.data)[int(self.start[i]):int(self.end[i])]


def rows(u8: np.ndarray, at: np.ndarray, nbytes: int, dtype) -> np.ndarray:
    """``(k, nbytes / itemsize)`` values of ``dtype`` from the ``nbytes`` bytes at each byte
    offset ``at`` ``(k,)`` (each run must lie inside ``u8``); a copy."""
    at = np.asarray(at, dtype=np.int64)
    dt = np.dtype(dtype)
    if at.size == 0 or nbytes == 0:
        return np.zeros((at.size, nbytes // dt.itemsize), dt)
    windows = np.ndarray((u8.size - nbytes + 1, nbytes), np.uint8, buffer=u8, strides=(1, 1))
    return windows[at].view(dt)


def values_at(u8: np.ndarray, at: np.ndarray, dtype) -> np.ndarray:
    """``(k,)`` values of ``dtype`` at the byte offsets ``at``."""
    dt = np.dtype(dtype)
    return rows(u8, at, dt.itemsize, dt).reshape(-1)


def _field(u8: np.ndarray, at: np.ndarray, ok: np.ndarray, dtype) -> np.ndarray:
    """``values_at`` where ``ok``, 0 elsewhere (nothing is read there)."""
    out = np.zeros(at.size, np.dtype(dtype).newbyteorder("="))
    idx = np.flatnonzero(ok)
    out[idx] = values_at(u8, at[idx], dtype)
    return out


def _little_endian_cdr(b: Batch, min_size: int) -> np.ndarray:
    """Which payloads are at least ``min_size`` (>= 2) bytes and start with the
    little-endian CDR header ``00 01``."""
    ok = (b.end - b.start) >= min_size
    idx = np.flatnonzero(ok)
    s = b.start[idx]
    ok[idx] = (b.u8[s] == 0) & (b.u8[s + 1] == 1)
    return ok


def float_payloads(b: Batch, dtype: str) -> tuple[np.ndarray, np.ndarray]:
    """``std_msgs/Float32`` (``dtype`` ``"<f"``) or ``Float64`` (``"<d"``): which payloads the
    fast path reads (little-endian, long enough) ``(k,)`` and their values ``(k,)`` float64
    (0 where not read)."""
    dt = np.dtype(dtype)
    ok = _little_endian_cdr(b, 4 + dt.itemsize)
    return ok, _field(b.u8, b.start + 4, ok, dt).astype(np.float64)


class Scans(NamedTuple):
    """Decoded LaserScan fields, ``(k,)`` each; only rows where ``ok`` mean anything."""

    ok: np.ndarray
    stamp: np.ndarray  # int64 ns
    angle_min: np.ndarray  # float64 (float32 values)
    angle_increment: np.ndarray
    count: np.ndarray  # beams, int64
    at: np.ndarray  # byte offset of the ranges (float32) in the chunk
    range_max: np.ndarray  # float64 (float32 values): the scanner's longest valid range


def _header(b: Batch, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``header.stamp`` (ns, int64) and the payload-relative position just after
    ``header.frame_id`` (int64) of the rows ``ok`` (which must have 16 bytes)."""
    u8, s = b.u8, b.start
    sec = _field(u8, s + 4, ok, "<i4").astype(np.int64)
    nsec = _field(u8, s + 8, ok, "<u4").astype(np.int64)
    n_id = _field(u8, s + 12, ok, "<u4").astype(np.int64)
    return sec * 1_000_000_000 + nsec, 16 + n_id


def _align(pos: np.ndarray, size) -> np.ndarray:
    """``pos`` (relative to the payload) aligned to ``size`` after the 4-byte CDR header."""
    return pos + (-(pos - 4)) % size


def laser_scans(b: Batch) -> Scans:
    """``sensor_msgs/LaserScan`` with the layout of ``ros2.DEFINITIONS[LASER_SCAN]``: the rows
    that :func:`ros2.decode_laser_scan_fast` decodes, and their fields."""
    ok = _little_endian_cdr(b, 16)
    stamp, pos = _header(b, ok)
    pos = _align(pos, 4)
    n = b.end - b.start
    ok &= pos + 32 <= n
    at = b.start + pos
    idx = np.flatnonzero(ok)
    floats = np.zeros((b.start.size, 7), np.float32)
    floats[idx] = rows(b.u8, at[idx], 28, "<f4")
    count = _field(b.u8, at + 28, ok, "<u4").astype(np.int64)
    ok &= pos + 32 + 4 * count <= n
    return Scans(ok, stamp, floats[:, 0].astype(np.float64), floats[:, 2].astype(np.float64),
                 count, at + 32, floats[:, 6].astype(np.float64))


class Audio(NamedTuple):
    """Decoded AudioStamped fields, ``(k,)`` each; only rows where ``ok`` mean anything."""

    ok: np.ndarray
    stamp: np.ndarray  # int64 ns
    kind: np.ndarray  # index into AUDIO_ARRAYS of the first non-empty array, -1: none
    count: np.ndarray  # its samples
    at: np.ndarray  # its byte offset in the chunk
    channels: np.ndarray  # int64
    rate: np.ndarray  # int64


def audio_stamped(b: Batch) -> Audio:
    """mgonzs13's ``AudioStamped`` with the layout of ``ros2.DEFINITIONS[AUDIO_STAMPED]``: the
    rows that :func:`ros2.decode_audio_stamped_fast` decodes, and their fields."""
    ok = _little_endian_cdr(b, 16)
    stamp, pos = _header(b, ok)
    n = b.end - b.start
    k = b.start.size
    kind, count, at = np.full(k, -1, np.int64), np.zeros(k, np.int64), np.zeros(k, np.int64)
    for j, (_, _, size) in enumerate(AUDIO_ARRAYS):
        pos = _align(pos, 4)
        ok &= pos + 4 <= n
        cnt = _field(b.u8, b.start + pos, ok, "<u4").astype(np.int64)
        pos = pos + 4
        pos = np.where(cnt > 0, _align(pos, size), pos)
        ok &= pos + cnt * size <= n
        first = ok & (kind < 0) & (cnt > 0)
        kind[first], count[first], at[first] = j, cnt[first], (b.start + pos)[first]
        pos = pos + cnt * size
    pos = _align(pos, 4)
    ok &= pos + 16 <= n
    info = np.zeros((k, 4), np.int32)
    idx = np.flatnonzero(ok)
    info[idx] = rows(b.u8, (b.start + pos)[idx], 16, "<i4")
    return Audio(ok, stamp, kind, count, at, info[:, 1].astype(np.int64),
                 info[:, 2].astype(np.int64))


# Typed arrays whose sums of squares are exact in float64 (integers of at most 16 bits):
# kind -> (offset, scale); the samples are (x - offset) / scale.
EXACT_SQUARES = {3: (0, 2.0 ** 15), 4: (0, 2.0 ** 7), 5: (128, 128.0)}
SCALES = (1.0, 2.0 ** 31, 2.0 ** 23, 2.0 ** 15, 2.0 ** 7, 128.0)


def mean_squares(u8: np.ndarray, kind: int, count: int, at: np.ndarray) -> np.ndarray:
    """``np.dot(x, x) / x.size`` of the samples ``x`` (scaled to ``[-1, 1]`` as the ingest
    scales them) of ``count`` samples of array ``kind`` at each offset ``at`` ``(m,)``,
    bitwise as :func:`np.dot` gives it. For 8- and 16-bit samples every product and partial
    sum is a multiple of ``scale**-2`` below ``2**53`` of them, so the sum is exact in any
    order and is computed at once in integers; others go through ``np.dot`` row by row."""
    return audio_levels(u8, kind, count, at)[0]


def audio_levels(u8: np.ndarray, kind: int, count: int, at: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mean_squares` ``(m,)`` and each chunk's samples at full scale ``(m,)`` int64
    (:func:`sound_health.full_scale_counts`), from one read of the samples."""
    name, dtype, size = AUDIO_ARRAYS[kind]
    x = rows(u8, at, count * size, dtype)
    full = full_scale_counts(x, name)
    if kind in EXACT_SQUARES and count < 2 ** 22:
        offset, scale = EXACT_SQUARES[kind]
        xi = x.astype(np.int64) - offset
        sums = np.einsum("ij,ij->i", xi, xi)
        return sums.astype(np.float64) / (scale * scale) / count, full
    out = np.empty(x.shape[0])
    scale = SCALES[kind]
    for i in range(x.shape[0]):
        xf = (x[i].astype(np.float64) - 128.0) / 128.0 if kind == 5 else x[i].astype(
            np.float64) / scale
        out[i] = np.dot(xf, xf) / xf.size
    return out, full
