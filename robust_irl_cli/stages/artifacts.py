"""Writing a stage's artifacts byte-stably: the same arrays and records give the same
bytes, so an entry's checksums depend on its contents alone."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np


def save_npz(path: Path, **arrays: np.ndarray) -> None:
    """Like ``np.savez`` but byte-stable: fixed zip timestamps, sorted names, no pickle."""
    import zipfile

    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.ascontiguousarray(arrays[name]),
                                          allow_pickle=False)


def json_default(o):
    """``json.dumps``'s ``default``: numpy scalars as numbers, a ``Counter`` as a dict."""
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, Counter):
        return dict(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
