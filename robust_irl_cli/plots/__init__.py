"""Plots (matplotlib, Agg backend). Every writer here produces byte-stable files."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from ..errors import UserError

FORMATS = ("png", "svg", "pdf")


def save_figure(fig, path: str | Path) -> Path:
    """Save with metadata that carries no dates or random ids, so reruns give the same bytes."""
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise UserError(f"{path}: unsupported plot format {fmt!r} (use .png, .svg or .pdf)")
    if not path.parent.exists():
        raise UserError(f"{path.parent}: output directory does not exist")
    no_dates = {"png": {"Software": None}, "svg": {"Date": None}, "pdf": {"CreationDate": None}}
    metadata = no_dates[fmt]
    with plt.rc_context({"svg.hashsalt": "rirl", "svg.fonttype": "none"}):
        fig.savefig(path, format=fmt, metadata=metadata, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path
