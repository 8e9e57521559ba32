"""How sure the learned reward is: a bootstrap over windows (docs/design.md, "How sure is
the learned reward?").

The W windows are resampled with replacement ``resamples`` times and the method refitted on
each resample, warm-started at the estimate. From the refits: percentile intervals for each
weight ``theta_k`` and for the direction ``theta_k / |theta|`` (for a near-deterministic
expert the scale of theta is set by the ridge, not by the data; the direction and the
policy are what the data carry), and the policy stability: the share of refits whose
greedy policy equals the estimate's in every state.

A refit that stops at its iteration limit makes the interval too narrow (it stays near the
warm start): such refits are counted (``unconverged``) and kept, so the caller can say so.
Resamples are drawn from one ``numpy.random.default_rng(seed)`` up front and each refit's
result lands in its own row, so the output is the same for any number of threads.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


@dataclass(frozen=True)
class BootstrapOptions:
    """Attributes:
        resamples: refits (B); 0 means no bootstrap.
        level: the intervals' coverage, in (0, 1).
        seed: seeds the resampling.
        threads: refits run in this many threads (same result for any number).
    """

    resamples: int = 100
    level: float = 0.95
    seed: int = 0
    threads: int = 1

    def __post_init__(self) -> None:
        if self.resamples < 0 or self.threads < 1:
            raise ValueError(f"resamples must be >= 0 and threads >= 1, got "
                             f"{self.resamples} and {self.threads}")
        if not 0 < self.level < 1:
            raise ValueError(f"level: must be in (0, 1), got {self.level}")


class BootstrapResult(NamedTuple):
    """The refits and what they say.

    Attributes:
        theta_draws: refitted weights ``(B, K)``.
        direction_draws: ``theta / |theta|`` per refit ``(B, K)`` (NaN rows where
            ``theta = 0``).
        theta_low, theta_high: percentile interval per weight ``(K,)``.
        direction_low, direction_high: percentile interval per direction entry ``(K,)``.
        stability: share of refits whose greedy policy equals the estimate's.
        unconverged: refits that stopped at their iteration limit.
        level: the intervals' coverage.
        seconds: wall time of all refits.
    """

    theta_draws: np.ndarray
    direction_draws: np.ndarray
    theta_low: np.ndarray
    theta_high: np.ndarray
    direction_low: np.ndarray
    direction_high: np.ndarray
    stability: float
    unconverged: int
    level: float
    seconds: float


Refit = Callable[[np.ndarray], tuple[np.ndarray, bool]]
"""``refit(windows (W,) int) -> (theta (K,), converged)``: the method on those windows."""


def resample_windows(w_count: int, resamples: int, seed: int) -> np.ndarray:
    """``(B, W)`` window indices, each row drawn with replacement from ``range(W)``."""
    if w_count < 1:
        raise ValueError("resample_windows: need at least one window")
    return np.random.default_rng(seed).integers(0, w_count, size=(resamples, w_count))


def directions(theta: np.ndarray) -> np.ndarray:
    """``theta / |theta|`` along the last axis (NaN where ``|theta| = 0``)."""
    theta = np.asarray(theta, dtype=np.float64)
    norm = np.linalg.norm(theta, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 0, theta / norm, np.nan)


def bootstrap(refit: Refit, w_count: int, greedy: Callable[[np.ndarray], np.ndarray],
              estimate: np.ndarray, options: BootstrapOptions) -> BootstrapResult:
    """Refit on ``options.resamples`` resamples of the ``w_count`` windows (module docstring).

    Args:
        refit: the method on a resample (``Refit``), warm-started at ``estimate``.
        greedy: ``theta -> greedy policy (S,)`` for the stability.
        estimate: the fit on all windows ``(K,)``.
    """
    if options.resamples < 1:
        raise ValueError("bootstrap: resamples must be >= 1")
    rows = resample_windows(w_count, options.resamples, options.seed)
    t0 = time.perf_counter()
    if options.threads > 1:
        with ThreadPoolExecutor(options.threads) as pool:
            fits = list(pool.map(refit, rows))
    else:
        fits = [refit(r) for r in rows]
    seconds = time.perf_counter() - t0
    draws = np.stack([np.asarray(theta, dtype=np.float64) for theta, _ in fits])
    unit = directions(draws)
    tail = (1.0 - options.level) / 2
    lo, hi = np.quantile(draws, [tail, 1.0 - tail], axis=0)
    dlo, dhi = np.nanquantile(unit, [tail, 1.0 - tail], axis=0) if np.isfinite(unit).any() \
        else (np.full(draws.shape[1], np.nan),) * 2
    base = np.asarray(greedy(estimate))
    stable = float(np.mean([np.array_equal(greedy(theta), base) for theta in draws]))
    unconverged = int(sum(not ok for _, ok in fits))
    return BootstrapResult(draws, unit, lo, hi, dlo, dhi, stable, unconverged,
                           options.level, seconds)


def covers(result: BootstrapResult, truth: np.ndarray) -> np.ndarray:
    """Whether each weight's interval holds ``truth (K,)``: ``(K,)`` bool."""
    truth = np.asarray(truth, dtype=np.float64)
    return (result.theta_low <= truth) & (truth <= result.theta_high)
