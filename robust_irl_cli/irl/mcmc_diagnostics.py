"""Convergence diagnostics of a Markov chain Monte Carlo sample: split R-hat and the
effective sample size from the integrated autocorrelation time.

Chains are arrays ``(N, C)``: N steps of C chains (an ensemble sampler's walkers count as
chains, as emcee and ArviZ treat them).

* ``split_rhat`` (Gelman et al., Bayesian Data Analysis 3rd ed., sec. 11.4): each chain cut
  in two halves, ``R = sqrt(((n-1)/n W + B/n) / W)`` with W the mean within-half variance and
  B/n the variance of the half means; 1 when the halves agree, larger when they do not.
* ``integrated_time`` (Sokal 1997; as emcee's ``autocorr.integrated_time``): the
  autocorrelation function averaged over chains, summed up to the first window ``M`` with
  ``M >= c tau(M)`` (c = 5). ``effective_sample_size = N C / tau``.
"""

from __future__ import annotations

import numpy as np

SOKAL_WINDOW = 5.0


def split_rhat(chains: np.ndarray) -> float:
    """Split R-hat of ``chains (N, C)``; ``nan`` when fewer than 4 steps. A chain that does
    not move (zero variance in every half) gives 1 if all halves agree, else ``inf``."""
    chains = np.asarray(chains, dtype=np.float64)
    n = chains.shape[0] // 2
    if n < 2:
        return float("nan")
    halves = np.concatenate([chains[:n], chains[chains.shape[0] - n:]], axis=1)  # (n, 2C)
    within = float(np.mean(np.var(halves, axis=0, ddof=1)))
    between_over_n = float(np.var(np.mean(halves, axis=0), ddof=1))
    if within == 0:
        return 1.0 if between_over_n == 0 else float("inf")
    return float(np.sqrt(((n - 1) / n * within + between_over_n) / within))


def autocorrelation(chains: np.ndarray) -> np.ndarray:
    """The normalised autocorrelation function ``rho(t) (N,)`` of ``chains (N, C)``, each
    chain's by FFT about its own mean, averaged over chains (``rho(0) = 1``)."""
    chains = np.asarray(chains, dtype=np.float64)
    n = chains.shape[0]
    x = chains - chains.mean(axis=0)
    size = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(x, n=size, axis=0)
    acov = np.fft.irfft(f * np.conj(f), n=size, axis=0)[:n].mean(axis=1)
    return acov / acov[0] if acov[0] > 0 else np.r_[1.0, np.zeros(n - 1)]


def integrated_time(chains: np.ndarray, c: float = SOKAL_WINDOW) -> float:
    """``tau = 1 + 2 sum_{t=1}^{M} rho(t)`` at the first ``M >= c tau(M)`` (Sokal's automatic
    window); when no window qualifies (a chain too short for its correlation) the last one's
    tau, which then underestimates it: ``N / tau < c`` shows that."""
    rho = autocorrelation(chains)
    taus = 2.0 * np.cumsum(rho) - 1.0  # tau(M) for M = 0..N-1
    ok = np.arange(len(taus)) >= c * taus
    m = int(np.argmax(ok)) if ok.any() else len(taus) - 1
    return float(max(taus[m], 1e-12))


def effective_sample_size(chains: np.ndarray) -> float:
    """``N C / tau`` for ``chains (N, C)`` (``integrated_time``)."""
    chains = np.asarray(chains, dtype=np.float64)
    return float(chains.shape[0] * chains.shape[1] / integrated_time(chains))
