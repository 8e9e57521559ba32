"""The mixture-weight problem behind the best start distribution (``start_profile.best_start``).

Given ``b (W, n)``, ``b_w(j) >= 0`` (window ``w``'s likelihood from start ``j``), find

    p* = argmax_{p in simplex} f(p),    f(p) = sum_w log r_w,    r = B p,

the Kiefer-Wolfowitz NPMLE of mixing weights on a fixed grid. ``f`` is concave, with
gradient ``W g`` where ``g_j = mean_w b_w(j) / r_w``, and ``sum_j p_j g_j = 1`` for every
``p``. KKT: ``g_j = 1`` where ``p_j > 0`` and ``g_j <= 1`` where ``p_j = 0``. Jensen gives a
bound on the distance to the maximum from any ``p``: for every ``q`` on the simplex,

    f(q) - f(p) = sum_w log (b_w.q / r_w) <= W log mean_w (b_w.q / r_w) = W log (q.g)
                <= W log max_j g_j,

so ``gap(p) = W log max_j g_j`` (>= 0) certifies ``f(p*) - f(p) <= gap(p)``.

Two solvers: ``sqp_weights`` (sequential quadratic programming, the default, as in mixSQP:
Kim, Carbonetto, Stephens and Anitescu 2020, and Wang's 2007 constrained Newton method) and
``squarem_weights`` (the accelerated EM fixed point it replaced, kept for comparison:
near an optimum with many zero weights EM approaches the boundary sublinearly and took
thousands of steps).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls


def mixture_value(b: np.ndarray, p: np.ndarray) -> float:
    """``f(p) = sum_w log (b_w . p)`` for ``b (W, n)``, ``p (n,)`` (``-inf`` if some
    ``b_w . p`` is 0)."""
    with np.errstate(divide="ignore"):
        return float(np.sum(np.log(b @ p)))


def certified_gap(b: np.ndarray, p: np.ndarray) -> float:
    """``W log max_j g_j`` (module docstring): ``f(p*) - f(p)`` is at most this. ``p`` must
    explain every window (``b @ p > 0``)."""
    g = (b / (b @ p)[:, None]).mean(axis=0)
    return b.shape[0] * float(np.log(g.max()))


def sqp_weights(b: np.ndarray, p: np.ndarray, tol: float = 1e-10,
                max_iter: int = 5_000) -> np.ndarray:
    """``argmax`` of ``f`` on the simplex from ``p (n,)`` (``b @ p > 0``), ``b (W, n)``.

    Each step maximises the quadratic model of ``f`` at ``p`` over the simplex. With
    ``A = diag(1/r) B`` (so ``A p = 1``), the model ``f(p + d) ~ f(p) + 1^T A d -
    |A d|^2 / 2`` is, in ``y = p + d``, ``const - |A y - 2|^2 / 2``: a least-squares problem
    on the simplex. For ``y >= 0``, ``sum y = 1`` it equals ``|C y|^2`` with ``C = A - 2``
    (entrywise), and ``min_{y >= 0} |C y|^2 + (1^T y - 1)^2`` is solved by ``y* / (1 +
    |C y*|^2)``, so one non-negative least squares (Lawson-Hanson) on ``[C; 1^T]`` gives
    it after normalising. Then a backtracking (Armijo) line search on ``p + t (y - p)``,
    ``t = 1, 1/2, ...``: the step sets weights to exactly 0 and revives them as the model
    says, many at a time; near the maximum it is Newton's step on the support (quadratic
    convergence). Stops when ``certified_gap <= tol`` (the result within ``tol`` nats of
    the maximum), or when a step gains nothing (rounding) or cannot be computed: then,
    if the gap is still above ``tol``, ``squarem_weights`` takes over from there.
    Returns ``(n,)``."""
    w_count, n = b.shape
    rhs = np.zeros(w_count + 1)
    rhs[-1] = 1.0
    for _ in range(max_iter):
        r = b @ p
        a = b / r[:, None]
        g = a.mean(axis=0)
        if w_count * np.log(g.max()) <= tol:
            return p
        try:
            y = nnls(np.vstack([a - 2.0, np.ones((1, n))]), rhs, maxiter=20 * n)[0]
        except RuntimeError:  # Lawson-Hanson out of iterations (not seen)
            break
        if not y.sum() > 0:
            break
        y /= y.sum()
        d = y - p
        d -= d.sum() * p  # sum d = 0 to rounding's rounding: the slope is second order
        t = _backtrack(b @ d / r, w_count * float(g @ d))
        if t == 0.0:
            break
        p = (1.0 - t) * p + t * y  # p + t d up to rounding, with y's zeros when t = 1
        p /= p.sum()
    if certified_gap(b, p) > tol:
        return squarem_weights(b, p, tol, max_iter)
    return p


def _backtrack(rel: np.ndarray, slope: float) -> float:
    """The first ``t = 1, 1/2, ..., 2^-40`` whose gain ``f(p + t d) - f(p) = sum_w log(1 +
    t rel_w)`` (``rel = B d / r (W,)``, computed so, not as a difference of objectives that
    rounding would hide near the maximum) is at least ``1e-4 t slope`` (``slope = W g.d``,
    the directional derivative); 0 if none gains or ``slope <= 0``."""
    t = 1.0
    for _ in range(41):
        if not slope > 0:
            break
        with np.errstate(divide="ignore", invalid="ignore"):
            gain = float(np.sum(np.log1p(t * rel)))
        if gain >= 1e-4 * t * slope:
            return t
        t *= 0.5
    return 0.0


def squarem_weights(b: np.ndarray, p: np.ndarray, tol: float = 1e-10,
                    max_iter: int = 5_000) -> np.ndarray:
    """The EM fixed point ``p <- p * mean_w b_w / (p . b_w)`` (monotone), accelerated by
    SQUAREM (Varadhan and Roland 2008: two fixed-point steps, an extrapolation along them,
    one more step; kept only where it does not lower the objective), from ``p (n,)``
    (``b @ p > 0``), until a step gains less than ``tol`` nats; then the zero weights whose
    gradient ``g_j`` exceeds ``1 + 1e-9`` (the fixed point cannot leave a zero) are set to
    ``1e-6`` and it runs again, at most ``n + 1`` times. ``b (W, n)``; returns ``(n,)``."""
    p = p / p.sum()
    for _ in range(b.shape[1] + 1):
        p = _squarem(b, p, tol, max_iter)
        grow = (p == 0) & ((b / (b @ p)[:, None]).mean(axis=0) > 1 + 1e-9)
        if not grow.any():
            break
        p = np.where(grow, 1e-6, p)
        p /= p.sum()
    return p


def _squarem(b: np.ndarray, p: np.ndarray, tol: float, max_iter: int) -> np.ndarray:
    """SQUAREM on the mixture-weight fixed point (see ``squarem_weights``); ``b (W, n)``."""

    def step(q):
        q = q * (b / (b @ q)[:, None]).mean(axis=0)
        q[q < 1e-250] = 0.0  # no subnormals: a weight this small is zero for good
        return q / q.sum()

    def value(q):
        return float(np.sum(np.log(b @ q)))

    f = value(p)
    for _ in range(max_iter):
        p1 = step(p)
        p2 = step(p1)
        r, v = p1 - p, p2 - 2 * p1 + p
        norm_v = np.linalg.norm(v)
        q, fq = p2, value(p2)
        if norm_v > 0:
            a = min(-np.linalg.norm(r) / norm_v, -1.0)
            jump = np.maximum(p - 2 * a * r + a * a * v, 0.0)
            if np.all(b @ jump > 0):  # clipping may zero every start of some window
                jump = step(jump / jump.sum())
                if (fj := value(jump)) > fq:
                    q, fq = jump, fj
        if fq - f < tol:
            return q if fq >= f else p
        p, f = q, fq
    return p
