"""The sound stream's health: clipping at full scale, digital silence, non-positive readings and
the ambient floor, per sample and per log (pure functions over arrays; never silent: the
ingest writes :func:`health_record` into ``meta.json`` and says :func:`notable` aloud).

Rules (one place for each):

* **Full scale.** A PCM sample is at full scale when it lies within one LSB of it:
  int16 ``|x| >= 32767`` (so 32767 and -32767, -32768), int8 and offset-binary uint8
  ``|x - offset| >= 127``, int24 ``|x| >= 2**23 - 1``, int32 ``|x| >= 2**31 - 1``, float
  ``|x| >= 1 - 1e-6`` (:data:`FULL_SCALE`, as fractions of full scale of the samples scaled to
  ``[-1, 1]`` the way the ingest scales them; exact in float64 for every integer width).
* **Clipped chunk.** A chunk is clipped when at least :data:`CLIP_MIN_SAMPLES` (1) of its
  samples are at full scale: one sample on the rail means the converter saturated, so the
  chunk's mean square is a lower bound of the true power (censored), not a reading of it.
* **Digital silence.** A chunk whose samples are all zero: its mean square is exactly 0,
  below the quantisation floor of any converter (a dropout or a muted input, not a level).
* **Non-positive.** A reading ``<= 0``: impossible for a power, legitimate only under the
  simulator's additive-noise model. For audio the only non-positive readings are the silent
  chunks, so the noise law looks at the non-positive readings that are not digital silence.
* **The floor** ``n0``: the :data:`FLOOR_QUANTILE` (5th percentile, numpy's linear rule) of
  the usable readings (neither clipped nor silent) of the log's quiet stretches: the
  :data:`QUIET_SHARE` (10 %, at least one) of the epochs with readings whose median reading
  is lowest (ties: the earlier epoch). Where the source is far in those epochs this is the
  ambient power plus the source's smallest contribution, so it estimates ``n0`` from above.
* **Noise law:** ``power`` when no reading (other than digital silence) is non-positive,
  ``additive`` when at least :data:`ADDITIVE_SHARE` (1 %) are, ``unclear`` in between.

Per-sample flags are a bit field (``uint8``): :data:`CLIPPED`, :data:`SILENT`,
:data:`NON_POSITIVE`.
"""

from __future__ import annotations

import math

import numpy as np

CLIPPED, SILENT, NON_POSITIVE = 1, 2, 4  # per-sample flag bits
CLIP_MIN_SAMPLES = 1  # samples at full scale that make a chunk clipped
FLOAT_FULL_SCALE = 1.0 - 1e-6
# the first non-empty typed array's name -> full scale as a fraction of [-1, 1] (one LSB below)
FULL_SCALE = {"float32_data": FLOAT_FULL_SCALE, "int32_data": (2 ** 31 - 1) / 2 ** 31,
              "int24_data": (2 ** 23 - 1) / 2 ** 23, "int16_data": (2 ** 15 - 1) / 2 ** 15,
              "int8_data": (2 ** 7 - 1) / 2 ** 7, "uint8_data": 127 / 128}
# the same in the arrays' own integer codes (uint8: after removing its offset of 128)
FULL_SCALE_CODES = {"int32_data": 2 ** 31 - 1, "int24_data": 2 ** 23 - 1,
                    "int16_data": 2 ** 15 - 1, "int8_data": 2 ** 7 - 1, "uint8_data": 127}
FLOOR_QUANTILE = 0.05
QUIET_SHARE = 0.10
ADDITIVE_SHARE = 0.01
NOTABLE_FLOOR_SHARE = 0.01  # a floor above this share of the median epoch reading is said


def full_scale_count(x: np.ndarray, name: str) -> int:
    """How many samples of ``x`` ``(n,)`` (float64, scaled to ``[-1, 1]`` as the ingest scales
    typed array ``name``, or ``int16_data`` for raw S16LE) are at full scale."""
    return int(np.count_nonzero(np.abs(x) >= FULL_SCALE[name]))


def full_scale_counts(codes: np.ndarray, name: str) -> np.ndarray:
    """Per row of ``codes`` ``(k, n)`` (typed array ``name``'s own values: integer codes, or
    float32 samples), how many are at full scale: ``(k,)`` int64, the same counts as
    :func:`full_scale_count` of the scaled rows. Vectorised over the rows (the bulk path):
    each row's extremes first, then an exact count only in the rows that reach full scale."""
    if codes.ndim != 2:
        raise ValueError("codes must be (k, n)")
    out = np.zeros(codes.shape[0], np.int64)
    if codes.shape[0] == 0 or codes.shape[1] == 0:
        return out
    if name == "float32_data":
        # float32 extremes (NaN ignored) pick the rows; the count is in float64, as scaled
        near = np.fmax.reduce(np.abs(codes), axis=1) >= np.float32(FLOAT_FULL_SCALE - 1e-6)
        rows = np.flatnonzero(near)
        if rows.size:
            out[rows] = np.count_nonzero(
                np.abs(codes[rows].astype(np.float64)) >= FLOAT_FULL_SCALE, axis=1)
        return out
    thr = FULL_SCALE_CODES[name]
    x = codes.astype(np.int16) - 128 if name == "uint8_data" else codes
    rows = np.flatnonzero((x.max(axis=1) >= thr) | (x.min(axis=1) <= -thr))
    if rows.size:
        xr = x[rows]
        out[rows] = np.count_nonzero((xr >= thr) | (xr <= -thr), axis=1)
    return out


def sample_flags(values: np.ndarray, full_scale: np.ndarray | None) -> np.ndarray:
    """Flags ``(n,)`` uint8 of readings ``values`` ``(n,)``: :data:`NON_POSITIVE` where
    ``<= 0``; for audio (``full_scale (n,)``, each chunk's samples at full scale, given)
    also :data:`CLIPPED` (at least :data:`CLIP_MIN_SAMPLES`) and :data:`SILENT` (a mean square
    of exactly 0)."""
    values = np.asarray(values, dtype=np.float64)
    flags = np.where(values <= 0, np.uint8(NON_POSITIVE), np.uint8(0)).astype(np.uint8)
    if full_scale is not None:
        flags |= np.where(np.asarray(full_scale) >= CLIP_MIN_SAMPLES, np.uint8(CLIPPED),
                          np.uint8(0)).astype(np.uint8)
        flags |= np.where(values == 0, np.uint8(SILENT), np.uint8(0)).astype(np.uint8)
    return flags


def _epoch_medians(epoch: np.ndarray, values: np.ndarray, n_epochs: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The epochs with readings ``(m,)`` and their median reading ``(m,)``, from ``epoch,
    values`` ``(n,)`` (``epoch`` sorted, as a cleaned stream's is). Each epoch's readings
    are sorted in a row of a padded ``(m, max count)`` array when that is at most a few times
    the readings, else all at once by (epoch, value); the medians are the same."""
    off = np.searchsorted(epoch, np.arange(n_epochs + 1), side="left")
    counts = np.diff(off)
    have = np.flatnonzero(counts > 0)
    c = counts[have]
    width = int(c.max())
    if have.size * width <= 4 * values.size + 1024:
        rows = np.full((have.size, width), np.inf)
        slot = np.arange(values.size) - np.repeat(off[have], c)
        rows[np.repeat(np.arange(have.size), c), slot] = values
        rows.sort(axis=1)
        i = np.arange(have.size)
        return have, (rows[i, (c - 1) // 2] + rows[i, c // 2]) / 2.0
    v = values[np.lexsort((values, epoch))]
    return have, (v[off[have] + (c - 1) // 2] + v[off[have] + c // 2]) / 2.0


def floor_estimate(epoch: np.ndarray, values: np.ndarray, usable: np.ndarray,
                   n_epochs: int) -> dict:
    """The ambient floor ``n0`` (see the module docstring) of readings ``values`` ``(n,)`` in
    epochs ``epoch`` ``(n,)`` (int, in ``[0, n_epochs)``), using those where ``usable``
    ``(n,)`` bool; with the counts it came from and its share of the median epoch reading
    (the median over epochs of each epoch's median). ``n0`` is None without usable readings."""
    e = np.asarray(epoch, dtype=np.int64)[usable]
    v = np.asarray(values, dtype=np.float64)[usable]
    if e.size > 1 and np.any(e[1:] < e[:-1]):
        order = np.argsort(e, kind="stable")
        e, v = e[order], v[order]
    rec = {"n0": None, "quantile": FLOOR_QUANTILE, "quiet_share": QUIET_SHARE,
           "quiet_epochs": 0, "epochs_with_readings": 0, "samples": 0,
           "median_epoch_reading": None, "share_of_median": None}
    if not v.size:
        return rec
    have, med = _epoch_medians(e, v, n_epochs)
    k = max(1, math.ceil(QUIET_SHARE * have.size))
    quiet = np.zeros(n_epochs, dtype=bool)
    quiet[have[np.argsort(med, kind="stable")[:k]]] = True
    sel = v[quiet[e]]
    n0 = float(np.quantile(sel, FLOOR_QUANTILE))
    median = float(np.median(med))
    rec.update(n0=n0, quiet_epochs=int(k), epochs_with_readings=int(have.size),
               samples=int(sel.size), median_epoch_reading=median,
               share_of_median=n0 / median if median > 0 else None)
    return rec


def noise_law(non_positive: int, samples: int) -> str:
    """``power``, ``additive`` or ``unclear`` from the non-positive readings that are not
    digital silence (see the module docstring)."""
    if non_positive == 0:
        return "power"
    return "additive" if non_positive >= ADDITIVE_SHARE * max(samples, 1) else "unclear"


def _share(n: int, of: int) -> float | None:
    return n / of if of else None


def health_record(epoch: np.ndarray, values: np.ndarray, flags: np.ndarray,
                  full_scale: np.ndarray | None, n_epochs: int, source: str) -> dict:
    """A log's ``sound_health`` record from its kept readings ``values`` ``(n,)`` in epochs
    ``epoch`` ``(n,)``, their :func:`sample_flags` ``(n,)`` and, for audio, each chunk's
    samples at full scale ``(n,)`` (None for a Float32 intensity topic)."""
    n = int(values.size)
    audio = full_scale is not None
    non_pos = int(np.count_nonzero(flags & NON_POSITIVE))
    silent = int(np.count_nonzero(flags & SILENT))
    clipped = int(np.count_nonzero(flags & CLIPPED))
    usable = (flags & (CLIPPED | SILENT)) == 0
    law_np = non_pos - silent  # non-positive readings that are not digital silence
    return {
        "source": source, "samples": n,
        "non_positive": non_pos, "non_positive_share": _share(non_pos, n),
        "clipped": clipped if audio else None,
        "clipped_share": _share(clipped, n) if audio else None,
        "full_scale_pcm_samples": int(np.sum(full_scale)) if audio else None,
        "silent_chunks": silent if audio else None,
        "clip_rule": (f"a chunk with at least {CLIP_MIN_SAMPLES} sample(s) within one LSB of "
                      "full scale") if audio else None,
        "floor": floor_estimate(epoch, values, usable, n_epochs),
        "noise_law": noise_law(law_np, n),
    }


def notable(rec: dict) -> str:
    """One line on what is notable in a ``sound_health`` record ("" when nothing is):
    clipped chunks, non-positive readings, a floor above :data:`NOTABLE_FLOOR_SHARE` of the
    median epoch reading."""
    n = rec["samples"]
    parts = []
    if rec.get("clipped"):
        parts.append(f"{rec['clipped']} of {n} audio chunks clipped at full scale "
                     f"({rec['clipped_share']:.1%}; {rec['full_scale_pcm_samples']} samples on "
                     "the rail): their mean squares are lower bounds, flagged in samples.npz")
    silent = rec.get("silent_chunks") or 0
    if rec["non_positive"] > silent:
        k = rec["non_positive"] - silent
        law = rec["noise_law"]
        parts.append(f"{k} of {n} readings are <= 0 ({k / n:.1%}), impossible for a power"
                     + ("; the data suggest additive noise" if law == "additive" else ""))
    if silent:
        parts.append(f"{silent} of {n} audio chunks are digital silence (all samples 0)")
    fl = rec["floor"]
    if fl["share_of_median"] is not None and fl["share_of_median"] > NOTABLE_FLOOR_SHARE:
        parts.append(f"a floor n0 <= {fl['n0']:.4g} ({fl['share_of_median']:.1%} of the median "
                     f"epoch reading; the {fl['quantile']:.0%} quantile of the quietest "
                     f"{fl['quiet_epochs']} epochs' {fl['samples']} readings, which holds the "
                     "source at its quietest too)")
    return "; ".join(parts)


def overall_record(records: list[dict]) -> dict:
    """The ``sound_health`` of all logs together: the counts summed, their shares, the noise
    law of the totals, and the logs (indices into ``meta["sources"]``) with a notable record."""
    n = sum(r["samples"] for r in records)
    audio = [r for r in records if r["clipped"] is not None]
    non_pos = sum(r["non_positive"] for r in records)
    silent = sum(r["silent_chunks"] or 0 for r in records)
    clipped = sum(r["clipped"] for r in audio)
    audio_n = sum(r["samples"] for r in audio)
    return {
        "samples": n, "non_positive": non_pos, "non_positive_share": _share(non_pos, n),
        "clipped": clipped if audio else None,
        "clipped_share": _share(clipped, audio_n) if audio else None,
        "silent_chunks": silent if audio else None,
        "noise_law": noise_law(non_pos - silent, n),
        "floor_n0_by_log": [r["floor"]["n0"] for r in records],
        "notable_logs": [i for i, r in enumerate(records) if notable(r)],
    }
