"""An ingest entry, loaded (the artifacts' formats: ``stages.ingest``)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import UserError
from ..logs.sound_health import CLIPPED, NON_POSITIVE, SILENT
from .cache import Cache

__all__ = ["CLIPPED", "NON_POSITIVE", "SILENT", "IngestResult", "load_ingest"]


@dataclass(frozen=True, eq=False)
class IngestResult:
    """An ingest entry, loaded.

    Attributes:
        path: the entry's directory.
        epochs: the table (``epochs.csv``), one row per epoch.
        sound_offsets, sound_tau, sound_intensity: row i's samples are
            ``sound_tau[sound_offsets[i]:sound_offsets[i+1]]`` (and the intensities alike).
        range_offsets, range_tau, range_xy: the sightings alike (``range_xy (m, 2)``).
        meta: ``meta.json``.
        sound_flag_bits: ``(N,)`` uint8, each reading's flags (bits :data:`CLIPPED` = 1: an
            audio chunk with a sample at full scale, its mean square a lower bound;
            :data:`SILENT` = 2: digital silence; :data:`NON_POSITIVE` = 4: ``<= 0``), aligned
            with ``sound_intensity``; all 0 for entries written before the flags
            (:mod:`logs.sound_health` has the rules).
    """

    path: Path
    epochs: pd.DataFrame
    sound_offsets: np.ndarray
    sound_tau: np.ndarray
    sound_intensity: np.ndarray
    range_offsets: np.ndarray
    range_tau: np.ndarray
    range_xy: np.ndarray
    meta: dict
    sound_flag_bits: np.ndarray | None = None

    def __post_init__(self):
        if self.sound_flag_bits is None:  # an entry from before the flags: all clean
            object.__setattr__(self, "sound_flag_bits",
                               np.zeros(self.sound_intensity.shape, np.uint8))

    def sound(self, row: int) -> tuple[np.ndarray, np.ndarray]:
        """``(tau, intensity)`` of table row ``row``."""
        lo, hi = self.sound_offsets[row], self.sound_offsets[row + 1]
        return self.sound_tau[lo:hi], self.sound_intensity[lo:hi]

    def sound_flags(self, row: int) -> np.ndarray:
        """``(n,)`` uint8 flags of table row ``row``'s readings (aligned with
        :meth:`sound`; bits :data:`CLIPPED`, :data:`SILENT`, :data:`NON_POSITIVE`)."""
        lo, hi = self.sound_offsets[row], self.sound_offsets[row + 1]
        return self.sound_flag_bits[lo:hi]

    def sound_usable(self, row: int, drop: int = CLIPPED | SILENT) -> np.ndarray:
        """``(n,)`` bool: which of table row ``row``'s readings carry none of the flags
        ``drop`` (by default: not clipped and not digital silence, i.e. readings of the power
        that a likelihood can use as they are; clipped ones are lower bounds, to censor or
        leave out)."""
        return (self.sound_flags(row) & drop) == 0

    def sightings(self, row: int) -> tuple[np.ndarray, np.ndarray]:
        """``(tau, xy (m, 2))`` of table row ``row``."""
        lo, hi = self.range_offsets[row], self.range_offsets[row + 1]
        return self.range_tau[lo:hi], self.range_xy[lo:hi]

    @property
    def has_ground_truth(self) -> bool:
        return "true_state" in self.epochs.columns

    def windows(self):
        """``[(log, window, row indices)]`` in table order."""
        return [(int(k[0]), int(k[1]), np.asarray(v)) for k, v in
                self.epochs.groupby(["log", "window"], sort=True).indices.items()]


def load_ingest(path: str | Path) -> IngestResult:
    """Load an ingest entry (a cache entry or a ``--out`` copy). Raises ``UserError``."""
    p = Path(path)
    need = ("epochs.csv", "samples.npz", "meta.json")
    missing = [n for n in need if not (p / n).is_file()]
    if missing:
        raise UserError(f"{p}: not an ingest result (missing {', '.join(missing)})")
    if (p / "manifest.json").is_file():  # a cache entry or a copy of one: its checksums must hold
        bad = Cache(p.parent).verify(p)
        if bad:
            raise UserError(f"{p}: {', '.join(bad)} edited or truncated since it was written "
                            "(checksums in manifest.json differ); ingest the logs again")
    df = pd.read_csv(p / "epochs.csv")
    with np.load(p / "samples.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads((p / "meta.json").read_text())
    return IngestResult(p, df, arrays["sound_offsets"], arrays["sound_tau"],
                        arrays["sound_intensity"], arrays["range_offsets"], arrays["range_tau"],
                        arrays["range_xy"], meta, arrays.get("sound_flags"))
