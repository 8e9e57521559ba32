"""M-step: maximum (causal) entropy IRL as the convex dual over reward weights.

``minimise_theta  log Z(theta) - theta . target + l2/2 |theta|^2``, whose gradient
is ``E_theta[sum_{i<H} phi(s_i, a_i)] - target + l2 theta`` (``planning.dual_and_gradient``).
At the optimum with ``l2 = 0`` the model's feature expectation equals the target
(moment matching).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.optimize as opt

from ..core.mdp import TabularMDP
from ..core.planning import dual_and_gradient

Method = Literal["lbfgs", "expgrad"]


@dataclass(frozen=True)
class MaxEntResult:
    """Outcome of ``maxent_irl``.

    Attributes:
        theta: learned weights ``(K,)``.
        feature_gap: ``E_theta[sum phi] - target`` at ``theta``, ``(K,)`` (with l2 > 0
            it equals ``-l2 theta`` at the optimum, not 0).
        gradient_norm: max-norm of the dual's gradient at ``theta``.
        dual: the dual objective at ``theta``.
        iterations: optimiser iterations.
        evaluations: dual/gradient evaluations (each a soft backup + forward pass).
        converged: whether ``gradient_norm <= tol * max(1, max|target|)``.
    """

    theta: np.ndarray
    feature_gap: np.ndarray
    gradient_norm: float
    dual: float
    iterations: int
    evaluations: int
    converged: bool


def maxent_irl(
    mdp: TabularMDP,
    target_features: np.ndarray,
    horizon: int,
    *,
    l2: float = 0.0,
    method: Method = "lbfgs",
    initial: np.ndarray | None = None,
    start_distribution: np.ndarray | None = None,
    tol: float = 1e-8,
    max_iter: int = 500,
    step_size: float = 0.5,
) -> MaxEntResult:
    """Fit reward weights whose soft-optimal policy matches ``target_features``.

    Args:
        mdp: the known MDP (its ``initial`` is the start distribution unless
            ``start_distribution`` is given).
        target_features: expected feature counts summed over ``horizon`` epochs, ``(K,)``.
        horizon: H, the window length the counts were summed over.
        l2: ridge weight; keeps theta finite when the target lies on the boundary of
            what any policy can produce (a deterministic expert).
        method: ``"lbfgs"`` (L-BFGS-B with the exact gradient) or ``"expgrad"``
            (the paper's exponentiated gradient, in its signed EG+- form).
        initial: warm start ``theta (K,)``; zeros if omitted.
        tol: convergence threshold on the gradient's max-norm, relative to the feature
            scale ``max(1, max|target|)``.
        step_size: expgrad's base step (scaled by 1/sqrt(t) and the feature scale).
    """
    target = np.asarray(target_features, dtype=np.float64)
    k = mdp.num_features
    if target.shape != (k,):
        raise ValueError(f"target_features: expected shape ({k},), got {target.shape}")
    if not np.all(np.isfinite(target)):
        raise ValueError("target_features: contains NaN or infinity")
    if l2 < 0:
        raise ValueError(f"l2: must be >= 0, got {l2}")
    theta0 = np.zeros(k) if initial is None else np.asarray(initial, dtype=np.float64).copy()
    if theta0.shape != (k,) or not np.all(np.isfinite(theta0)):
        raise ValueError(f"initial: expected finite theta of shape ({k},)")
    evaluations = 0
    gtol = tol * max(1.0, float(np.max(np.abs(target), initial=0.0)))

    def fun(theta: np.ndarray) -> tuple[float, np.ndarray]:
        nonlocal evaluations
        evaluations += 1
        dual, grad, _ = dual_and_gradient(mdp, theta, target, horizon, start_distribution, l2)
        return dual, grad

    if method == "lbfgs":
        res = opt.minimize(
            fun, theta0, jac=True, method="L-BFGS-B",
            options={"maxiter": max_iter, "gtol": gtol, "ftol": 0.0, "maxcor": 20},
        )
        theta, iterations = res.x, int(res.nit)
        theta = _newton_polish(fun, theta, gtol)
    elif method == "expgrad":
        theta, iterations = _expgrad(fun, theta0, horizon, gtol, max_iter, step_size)
    else:
        raise ValueError(f"method: expected 'lbfgs' or 'expgrad', got {method!r}")
    dual, grad, feats = dual_and_gradient(mdp, theta, target, horizon, start_distribution, l2)
    gnorm = float(np.max(np.abs(grad))) if k else 0.0
    return MaxEntResult(
        theta=theta,
        feature_gap=feats - target,
        gradient_norm=gnorm,
        dual=dual,
        iterations=iterations,
        evaluations=evaluations + 1,
        converged=gnorm <= gtol,
    )


def _newton_polish(fun, theta: np.ndarray, gtol: float, max_steps: int = 6) -> np.ndarray:
    """Finish with Newton steps on the gradient when L-BFGS stalls above ``gtol``.

    Near the optimum the dual's decrease falls below float precision, so a line search on
    it cannot tell progress from noise; the gradient still can. The Hessian comes from
    central differences of the exact gradient (2K evaluations, K small), and a step is
    kept only if it shrinks the gradient's norm.
    """
    k = theta.size
    if k == 0 or k > 64:
        return theta
    grad = fun(theta)[1]
    for _ in range(max_steps):
        gnorm = np.max(np.abs(grad))
        if gnorm <= gtol:
            break
        h = 1e-5 * max(1.0, float(np.max(np.abs(theta))))
        hess = np.empty((k, k))
        for j in range(k):
            e = np.zeros(k)
            e[j] = h
            hess[:, j] = (fun(theta + e)[1] - fun(theta - e)[1]) / (2 * h)
        hess = 0.5 * (hess + hess.T)
        try:
            step = np.linalg.lstsq(hess, grad, rcond=1e-10)[0]
        except np.linalg.LinAlgError:
            break
        candidate = theta - step
        cand_grad = fun(candidate)[1]
        if not np.max(np.abs(cand_grad)) < gnorm:
            break
        theta, grad = candidate, cand_grad
    return theta


def _expgrad(fun, theta0, horizon, tol, max_iter, step_size):
    """Signed exponentiated gradient (EG+-): ``theta = u - w`` with ``u, w > 0``,
    ``u <- u exp(-eta g)``, ``w <- w exp(+eta g)``, ``eta_t = step / (H sqrt(t))``.

    Feature counts scale with H, so the step is divided by H to keep it unit-free.
    """
    u = np.maximum(theta0, 0.0) + 1.0
    w = np.maximum(-theta0, 0.0) + 1.0
    theta = u - w
    for t in range(1, max_iter + 1):
        _, g = fun(theta)
        if np.max(np.abs(g), initial=0.0) <= tol:
            return theta, t - 1
        eta = step_size / (horizon * np.sqrt(t))
        step = np.clip(eta * g, -5.0, 5.0)
        u = u * np.exp(-step)
        w = w * np.exp(step)
        theta = u - w
    return theta, max_iter
