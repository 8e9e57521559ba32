"""How a learn result (``result.json``) is labelled in tables and plots."""

from __future__ import annotations

import math
from typing import NamedTuple


class NoiseLabel(NamedTuple):
    """The sound noise std a result is shown under.

    Attributes:
        value: the simulator's noise as the log records it; else the ingest's pooled
            estimate rounded to 2 significant digits (so that logs of one robot group
            together); NaN when the result carries neither.
        estimated: the value is an estimate from the log, not a recorded setting.
    """

    value: float
    estimated: bool

    def text(self) -> str:
        """``"0.05"``, ``"≈0.02 (estimated)"``, or ``"-"``."""
        if not math.isfinite(self.value):
            return "-"
        return f"≈{self.value:.2g} (estimated)" if self.estimated else f"{self.value:.4g}"


def result_noise(r: dict) -> NoiseLabel:
    """The ``NoiseLabel`` of a learn result: its ``noise_std_log`` (results of this release),
    else, for results written before it, its config's ``noise_std_config`` (what those
    were labelled with), else its ingest estimate."""
    if "noise_std_log" in r:
        value = r.get("noise_std_log")
        if value is None:
            return NoiseLabel(math.nan, True)
        if r.get("noise_std_source") == "estimated":
            return NoiseLabel(_two_digits(float(value)), True)
        return NoiseLabel(float(value), False)
    if r.get("noise_std_config") is not None:
        return NoiseLabel(float(r["noise_std_config"]), False)
    est = r.get("noise_std_estimated")
    return NoiseLabel(math.nan, True) if est is None else NoiseLabel(_two_digits(est), True)


def _two_digits(x: float) -> float:
    return float(f"{x:.2g}") if math.isfinite(x) and x != 0 else x
