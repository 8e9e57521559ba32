"""The gains' global scale, searched over decades before any local step (docs/design.md,
"Sensor gains learned with the reward").

EM in the gains has local maxima, and a start wrong by a large factor explains loud
epochs by the wrong motions. The gains' overall scale is therefore searched first: each
factor ``c`` is scored by ``log P(o)`` at ``c * gains`` under the uniform policy (one
forward pass each), on a coarse grid of whole decades, then on a fine grid of
eighth-decades around each of the ``basins`` best coarse factors; the best fine factor of
each basin is a start for the alternation, whose final objective decides. The uniform
policy's likelihood is bumpy in the scale (on a patrol log twice as loud as configured,
factors near 40 and 100 outscore the true 2, which lies in the second-best decade), so it
chooses basins, not the answer. A best factor on the coarse grid's edge means the truth
may lie beyond it: the search says so (``on_edge``), and the caller warns.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

COARSE_DECADES = tuple(range(-6, 7))  # 1e-6 .. 1e6
FINE_STEPS = 8  # points per decade in the refinement, one decade each side


class ScaleSearch(NamedTuple):
    """Where the gains' scale was looked for, and what was found.

    Attributes:
        factors: ``(F,)`` every factor scored, coarse then fine.
        scores: ``(F,)`` ``log P(o)`` of each.
        starts: the best factor of each basin searched, best basin first.
        on_edge: the best coarse factor was the grid's first or last.
    """

    factors: np.ndarray
    scores: np.ndarray
    starts: tuple[float, ...]
    on_edge: bool


def search_scale(score: Callable[[float], float],
                 decades: tuple[int, ...] = COARSE_DECADES,
                 fine_steps: int = FINE_STEPS, basins: int = 2) -> ScaleSearch:
    """``score(c)`` on ``10^d`` for each ``d`` in ``decades``, then on
    ``c_b * 10^(j / fine_steps)`` for ``j`` in ``-fine_steps..fine_steps`` (without 0)
    around each of the ``basins`` best coarse factors ``c_b``."""
    cache: dict[float, float] = {}

    def scored(c: float) -> float:
        key = round(float(np.log10(c)) * fine_steps) / fine_steps
        if key not in cache:
            value = score(10.0 ** key)
            cache[key] = value if np.isfinite(value) else -np.inf
        return cache[key]

    coarse = np.array([scored(10.0 ** d) for d in decades])
    order = np.argsort(-coarse, kind="stable")[:max(1, basins)]
    starts = []
    for b in order:
        around = [decades[b] + j / fine_steps for j in range(-fine_steps, fine_steps + 1)]
        values = [scored(10.0 ** e) for e in around]
        starts.append(float(10.0 ** around[int(np.argmax(values))]))
    keys = sorted(cache)
    return ScaleSearch(10.0 ** np.array(keys), np.array([cache[k] for k in keys]),
                       tuple(starts), int(order[0]) in (0, len(decades) - 1))
