"""How sure the learned reward is: a bootstrap over windows (docs/design.md, "How sure is
the learned reward?").

The W windows are resampled with replacement ``resamples`` times and the method refitted on
each resample, warm-started at the estimate. From the refits: intervals for each weight
``theta_k`` and for the direction ``theta_k / |theta|`` (Student t intervals from the refits'
spread by default, or their percentiles: ``BootstrapOptions.interval``; for a near-deterministic
expert the scale of theta is set by the ridge, not by the data; the direction and the
policy are what the data carry), and the policy stability: the share of refits whose
greedy policy equals the estimate's in every state.

A refit that stops at its iteration limit makes the interval too narrow (it stays near the
warm start): such refits are counted (``unconverged``) and kept, so the caller can say so.
Resamples are drawn from one ``numpy.random.default_rng(seed)`` up front and each refit's
result (and its policy's agreement with the estimate's) lands in its own row, so the output
is the same for any number of threads or worker processes (``core.parallel.ordered_map``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from ..core.parallel import ordered_map


@dataclass(frozen=True)
class BootstrapOptions:
    """Attributes:
        resamples: refits (B); 0 means no bootstrap.
        level: the intervals' coverage, in (0, 1).
        seed: seeds the resampling.
        threads: refits run in this many threads (same result for any number).
        jobs: refits run in this many forked worker processes when ``threads`` is 1 (same
            result for any number; ``core.parallel``).
        interval: ``"t"`` (the default): ``estimate -+ t_{W-1} sd sqrt(W / (W - 1))``, the
            refits' standard deviation ``sd`` widened by the bootstrap's known shrinkage of a
            mean over W windows and a Student quantile (``t_interval``); ``"percentile"``: the
            refits' quantiles. Calibration where the model is right (100 datasets of 20
            windows, 100 refits each): the t interval covered the truth in 94 and 95 of 100,
            the percentile one in 89 and 91 (``benchmarks/bootstrap_calibration.py``).
    """

    resamples: int = 100
    level: float = 0.95
    seed: int = 0
    threads: int = 1
    interval: Literal["t", "percentile"] = "t"
    jobs: int = 1

    def __post_init__(self) -> None:
        if self.interval not in ("t", "percentile"):
            raise ValueError(f"interval: expected 't' or 'percentile', got {self.interval!r}")
        if self.resamples < 0 or self.threads < 1 or self.jobs < 1:
            raise ValueError(f"resamples must be >= 0, threads and jobs >= 1, got "
                             f"{self.resamples}, {self.threads} and {self.jobs}")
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
        seconds: wall time of all refits (and their greedy policies).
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
        greedy: ``theta -> greedy policy (S,)`` for the stability (run beside each refit).
        estimate: the fit on all windows ``(K,)``.
    """
    if options.resamples < 1:
        raise ValueError("bootstrap: resamples must be >= 1")
    rows = resample_windows(w_count, options.resamples, options.seed)
    t0 = time.perf_counter()
    base = np.asarray(greedy(estimate))

    def one(b: int) -> tuple[np.ndarray, bool, bool]:
        """Refit ``b``: its theta, whether it converged, whether its policy is the base's."""
        theta, ok = refit(rows[b])
        theta = np.asarray(theta, dtype=np.float64)
        return theta, bool(ok), bool(np.array_equal(greedy(theta), base))

    if options.threads > 1:
        with ThreadPoolExecutor(options.threads) as pool:
            fits = list(pool.map(one, range(len(rows))))
    else:
        fits = ordered_map(one, range(len(rows)), options.jobs)
    seconds = time.perf_counter() - t0
    draws = np.stack([theta for theta, _, _ in fits])
    unit = directions(draws)
    if options.interval == "t":
        lo, hi = t_interval(estimate, draws, w_count, options.level)
        dlo, dhi = t_interval(directions(estimate), unit, w_count, options.level, bound=1.0)
    else:
        lo, hi = percentile_interval(draws, options.level)
        dlo, dhi = percentile_interval(unit, options.level)
    stable = float(np.mean([same for _, _, same in fits]))
    unconverged = int(sum(not ok for _, ok, _ in fits))
    return BootstrapResult(draws, unit, lo, hi, dlo, dhi, stable, unconverged,
                           options.level, seconds)


def percentile_interval(draws: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """The refits' ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles per column of
    ``draws (B, K)`` (NaN rows skipped; NaN where a column has none)."""
    tail = (1.0 - level) / 2
    if not np.isfinite(draws).any():
        return (np.full(draws.shape[1], np.nan),) * 2
    lo, hi = np.nanquantile(draws, [tail, 1.0 - tail], axis=0)
    return lo, hi


def t_interval(estimate: np.ndarray, draws: np.ndarray, w_count: int, level: float,
               bound: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``estimate -+ t_{W-1, (1+level)/2} sd sqrt(W / (W - 1))`` per entry of ``estimate (K,)``,
    ``sd`` the standard deviation of ``draws (B, K)`` (NaN rows skipped).

    Resampling W windows gives a mean over them ``(W - 1) / W`` of its variance, and with
    few windows the estimate's spread is a Student's t with ``W - 1`` degrees of freedom
    rather than a normal: both widen the refits' spread. ``bound``: clip to
    ``[-bound, bound]`` (a direction's entries lie in [-1, 1]). NaN with fewer than 2 windows
    or 2 finite draws."""
    from scipy.stats import t as student

    estimate = np.asarray(estimate, dtype=np.float64)
    finite = draws[np.all(np.isfinite(draws), axis=1)]
    if w_count < 2 or len(finite) < 2 or not np.all(np.isfinite(estimate)):
        return (np.full(estimate.shape, np.nan),) * 2
    half = (student.ppf((1.0 + level) / 2, w_count - 1) * finite.std(axis=0, ddof=1)
            * np.sqrt(w_count / (w_count - 1)))
    lo, hi = estimate - half, estimate + half
    if bound is not None:
        lo, hi = np.maximum(lo, -bound), np.minimum(hi, bound)
    return lo, hi


def covers(result: BootstrapResult, truth: np.ndarray) -> np.ndarray:
    """Whether each weight's interval holds ``truth (K,)``: ``(K,)`` bool."""
    truth = np.asarray(truth, dtype=np.float64)
    return (result.theta_low <= truth) & (truth <= result.theta_high)
