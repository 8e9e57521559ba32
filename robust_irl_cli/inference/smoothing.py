"""Exact E-step: forward-backward smoothing over the hidden chain ``z_i = (s_i, a_i)``.

The model (docs/design.md, "E-step: the hidden chain"), for one window of L epochs::

    P(z, o) = p0(s_0) pi_0(a_0|s_0)
              prod_{i<L-1} T(s_{i+1}|s_i,a_i) e_i(s_i,a_i,s_{i+1}) pi_{i+1}(a_{i+1}|s_{i+1})
              * f_{L-1}(s_{L-1}, a_{L-1}),
    f_{L-1}(s, a) = sum_{s'} T(s'|s,a) e_{L-1}(s,a,s'),

with ``e_i(s,a,s') = P(o_i | s_i=s, a_i=a, s_{i+1}=s')``. The final state ``s_L`` is
summed out (it is not part of the chain, but the last emission depends on it).

Log-emissions come in *support form*, ``(L, nnz)`` for one window or ``(W, L, nnz)``
for W windows of equal length, entry ``j`` belonging to the transition
``(s[j], a[j], s'[j]) = mdp.support()[.][j]``; or dense ``(L, S, A, S)`` /
``(W, L, S, A, S)`` for small problems (entries off the support are ignored). A row
of zeros means "no observation" in that epoch.

Messages live in probability space with per-(window, epoch) emission shifts
(``estep_kernels``): each epoch's log-emissions are shifted by their maximum and
exponentiated (once, or once per pass if all epochs' factors would exceed
``estep_kernels.STORE_BYTES``), and each step is one block-diagonal sparse product over
all windows, so long windows (L = 10,000) neither underflow nor overflow. A window
where that scaling cannot vouch for the result (the observations favour, by more than
~575 nats, motions the filter gives almost no probability to) is recomputed in log
space. The only approximation in either: within one epoch, transition mass below
about ``1e-308`` relative to that epoch's normaliser is dropped (it would not change
any double-precision result by more than that relative amount).

Cost per window: O(L * nnz + L * S * A) time; memory O(L * S * A) for the stored
forward messages (the marginals have that size anyway) plus O(nnz), and the emission
factors O(L * nnz) when they are kept (at most ``STORE_BYTES`` for all windows).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, NamedTuple

import numpy as np

from ..core.mdp import TabularMDP
from ..core.planning import check_initial
from . import kernels
from .motion_form import MotionLogEmissions

__all__ = ["Emissions", "Posterior", "prepare_emissions", "check_initial",
           "expected_feature_counts", "forward_messages", "last_epoch_log_factor",
           "log_likelihood", "pair_marginals", "policy_per_epoch", "smooth", "start_marginal",
           "support_log_emissions"]

Implementation = Literal["scaled", "log"]
"""How the messages are computed: ``"scaled"`` (the default) in probability space with
per-epoch shifts, redoing in log space only the windows it cannot vouch for; ``"log"``
every window in log space (the reference the tests compare against; slower)."""


class Posterior(NamedTuple):
    """Exact posterior of the hidden chain given the observations.

    Shapes below are for batched input ``(W, L, nnz)``; for a single window
    ``(L, nnz)`` the leading W axis is dropped.

    Attributes:
        marginals: ``gamma_i(s, a) = P(s_i=s, a_i=a | o_0..o_{L-1})``, ``(W, L, S, A)``;
            each ``marginals[w, i]`` sums to 1.
        log_likelihood: ``log P(o_0..o_{L-1})`` per window, ``(W,)`` (a float for one
            window), the sum of the log scaling factors of the forward pass.
        transition_counts: expected transition counts on the support,
            ``sum_{i<L} P(s_i=s[j], a_i=a[j], s_{i+1}=s'[j] | o)``, ``(W, nnz)``
            (the last epoch's ``s_L`` included); each row sums to L. None when
            ``smooth(..., transition_counts=False)``.
    """

    marginals: np.ndarray
    log_likelihood: np.ndarray | float
    transition_counts: np.ndarray | None


class Emissions(NamedTuple):
    """Log-emissions checked once, with the probability-space factors of every epoch, for
    many E-steps under different policies (a fit). Pass it wherever ``log_emissions`` goes.

    Attributes:
        log_e: ``(W, L, nnz)`` support form.
        batched: whether the input had a window axis.
        shift: ``(W, L)`` each epoch's maximum (``kernels.epoch_shifts``).
        factors: ``(L, W, nnz)`` ``T exp(log_e - shift)`` per epoch, or None when larger
            than ``kernels.STORE_BYTES`` (then computed in each pass).
        blocks: the block-diagonal work matrices (``kernels.blocks``).
    """

    log_e: np.ndarray
    batched: bool
    shift: np.ndarray
    factors: np.ndarray | None
    blocks: kernels.Blocks


def prepare_emissions(mdp: TabularMDP, log_emissions: np.ndarray | Emissions,
                      store_bytes: int | None = None) -> Emissions:
    """``log_emissions`` (any form ``smooth`` takes) checked and factored once: the factors
    ``(L, W, nnz)`` are kept when they fit ``store_bytes`` (default ``kernels.STORE_BYTES``;
    a fit passes ``kernels.factor_budget()``). The same values either way."""
    if isinstance(log_emissions, Emissions):
        return log_emissions
    le, batched, shift = _support_form(mdp, log_emissions)
    b = kernels.blocks(mdp, le.shape[0])
    return Emissions(le, batched, shift, kernels.factors(b, le, shift, store_bytes), b)


class _Prepared(NamedTuple):
    """Checked inputs in batched support form (internal)."""

    log_e: np.ndarray  # (W, L, nnz), float64 or float32
    shift: np.ndarray  # (W, L) float64, kernels.epoch_shifts(log_e)
    pi: np.ndarray  # (L, S, A), rows summing to 1 (a broadcast view if stationary)
    p0: np.ndarray  # (S,), summing to 1
    batched: bool
    emissions: Emissions | None  # prepared factors, if the caller passed them
    store_bytes: int | None = None  # bound on computed factors (None: kernels.STORE_BYTES)


def _scaled_then_log(
    w_count: int,
    implementation: Implementation,
    scaled: Callable[[], tuple[np.ndarray, np.ndarray]],
    in_log_space: Callable[[np.ndarray], np.ndarray],
) -> np.ndarray:
    """The one driver of the E-step's passes: ``scaled()`` returns ``(log P(o) (W,), ok (W,))``
    for all windows; each window it cannot vouch for (``ok`` False), or every window when
    ``implementation == "log"``, is redone by ``in_log_space(redo)``, which writes its
    outputs for the windows ``redo`` and returns their ``log P(o)``. Returns ``(W,)``."""
    if implementation not in ("scaled", "log"):
        raise ValueError(f"implementation: expected 'scaled' or 'log', got {implementation!r}")
    if implementation == "scaled":
        loglik, ok = scaled()
    else:
        loglik, ok = np.zeros(w_count), np.zeros(w_count, dtype=bool)
    redo = np.flatnonzero(~ok)
    if redo.size:
        loglik[redo] = in_log_space(redo)
    return loglik


def support_log_emissions(mdp: TabularMDP, log_emissions, *,
                          motion_form: bool = False) -> tuple[np.ndarray, bool]:
    """Log-emissions as a batched support-form array ``(W, L, nnz)``, and whether the
    input was batched (``(W, L, nnz)`` or ``(W, L, S, A, S)``) rather than one window.

    Dense input ``(..., S, A, S)`` is read on the transition's support only.
    ``MotionLogEmissions`` is materialised, or kept as it is with ``motion_form`` (for
    callers that read it by epoch or window only).
    """
    if isinstance(log_emissions, MotionLogEmissions):
        le = _checked_motion_form(mdp, log_emissions)[0]
        return (le if motion_form else np.asarray(le, dtype=np.float64)), True
    le, batched = _support_array(mdp, np.asarray(log_emissions, dtype=np.float64))
    if not np.max(le) < np.inf:  # one pass, no temporary: max is NaN or +inf if any entry is
        raise ValueError("log_emissions: contains NaN or +infinity")
    return le, batched


def _checked_motion_form(mdp: TabularMDP, le: MotionLogEmissions
                         ) -> tuple[MotionLogEmissions, np.ndarray]:
    """``le`` checked against ``mdp``, with its shifts ``(W, L)`` (as ``_support_form``)."""
    if len(le.index) != mdp.nnz:
        raise ValueError(f"log_emissions: the motion index has {len(le.index)} entries, "
                         f"the transition support nnz={mdp.nnz}")
    if le.shape[0] < 1 or le.shape[1] < 1:
        raise ValueError(f"log_emissions: need at least one window and one epoch, got {le.shape}")
    return le, _checked_shift(le.epoch_max())


def _support_form(mdp: TabularMDP, log_emissions) -> tuple[np.ndarray, bool, np.ndarray]:
    """``support_log_emissions`` for the E-step: float32 input is kept as it is (no float64
    copy; the kernels compute in float64 epoch by epoch), ``MotionLogEmissions`` too, and
    the check rides on the one pass that finds each epoch's shift. Returns
    ``(le (W, L, nnz), batched, shift (W, L))``."""
    if isinstance(log_emissions, MotionLogEmissions):
        le, shift = _checked_motion_form(mdp, log_emissions)
        return le, True, shift
    le = np.asarray(log_emissions)
    if le.dtype not in (np.float32, np.float64):
        le = le.astype(np.float64)
    le, batched = _support_array(mdp, le)
    return le, batched, _checked_shift(np.max(le, axis=2).astype(np.float64))


def _checked_shift(shift: np.ndarray) -> np.ndarray:
    """Each epoch's maximum log-emission ``(W, L)``, which is NaN or +inf if any entry is:
    refused then; an all ``-inf`` epoch gets 0 (as ``kernels.epoch_shifts``)."""
    if not np.max(shift) < np.inf:
        raise ValueError("log_emissions: contains NaN or +infinity")
    shift[~np.isfinite(shift)] = 0.0
    return shift


def _support_array(mdp: TabularMDP, le: np.ndarray) -> tuple[np.ndarray, bool]:
    """The shape handling of ``support_log_emissions`` (no value checks)."""
    s_count, a_count, nnz = mdp.num_states, mdp.num_actions, mdp.nnz
    if le.ndim in (4, 5) and le.shape[-3:] == (s_count, a_count, s_count):
        s, a, s_next = mdp.support()
        le = le[..., s, a, s_next]
    elif le.ndim not in (2, 3) or le.shape[-1] != nnz:
        raise ValueError(
            f"log_emissions: expected (L, nnz) or (W, L, nnz) with nnz={nnz}, or dense "
            f"(L, S, A, S) / (W, L, S, A, S) with S={s_count}, A={a_count}; got {le.shape}"
        )
    batched = le.ndim == 3
    if not batched:
        le = le[None]
    if le.shape[1] < 1 or le.shape[0] < 1:
        raise ValueError(f"log_emissions: need at least one window and one epoch, got {le.shape}")
    return le, batched


def policy_per_epoch(mdp: TabularMDP, policy: np.ndarray, length: int) -> np.ndarray:
    """``pi_i(a|s)`` for epochs ``i < length`` as ``(length, S, A)``.

    ``policy`` is time-varying ``(length, S, A)`` or stationary ``(S, A)`` (broadcast,
    read-only view). Rows must be distributions.
    """
    pi = np.asarray(policy, dtype=np.float64)
    s_count, a_count = mdp.num_states, mdp.num_actions
    if pi.shape == (s_count, a_count):
        pi = np.broadcast_to(pi, (length, s_count, a_count))
    elif pi.shape != (length, s_count, a_count):
        raise ValueError(
            f"policy: expected (L, S, A) = ({length}, {s_count}, {a_count}) or (S, A), "
            f"got {pi.shape}"
        )
    if not np.all(np.isfinite(pi)) or np.any(pi < 0):
        raise ValueError("policy: must be finite and nonnegative")
    if np.max(np.abs(pi.sum(axis=-1) - 1.0)) > 1e-8:
        raise ValueError("policy: each pi_i(.|s) must sum to 1")
    return pi


def _prepare(mdp, policy, log_emissions, initial) -> _Prepared:
    prepared = log_emissions if isinstance(log_emissions, Emissions) else None
    if prepared is not None:
        le, batched, shift = prepared.log_e, prepared.batched, prepared.shift
    else:
        le, batched, shift = _support_form(mdp, log_emissions)
    pi = policy_per_epoch(mdp, policy, le.shape[1])
    p0 = check_initial(mdp, initial)
    # exact distributions (inputs are checked to 1e-8), so forward normalisers are plain sums
    if pi.strides[0] == 0:  # stationary: normalise once, keep the view
        pi = np.broadcast_to(pi[0] / pi[0].sum(axis=-1, keepdims=True), pi.shape)
    elif np.max(np.abs(pi.sum(axis=-1) - 1.0)) > 1e-13:  # a soft backup's are exact: no copy
        pi = pi / pi.sum(axis=-1, keepdims=True)
    return _Prepared(le, shift, pi, p0 / p0.sum(), batched, prepared)


def _scaled_inputs(mdp: TabularMDP, prep: _Prepared) -> tuple:
    """``(blocks, shift, factors)`` of the probability-space path: the prepared ones, or
    computed now."""
    if prep.emissions is not None:
        e = prep.emissions
        return e.blocks, e.shift, e.factors
    b = kernels.blocks(mdp, prep.log_e.shape[0])
    return b, prep.shift, kernels.factors(b, prep.log_e, prep.shift, prep.store_bytes)


def _log_inputs(prep: _Prepared) -> tuple[np.ndarray, np.ndarray]:
    """``(log pi (L, S, A), log p0 (S,))`` for the log-space path."""
    if prep.pi.strides[0] == 0:
        return (np.broadcast_to(kernels.log_nonneg(prep.pi[0]), prep.pi.shape),
                kernels.log_nonneg(prep.p0))
    return kernels.log_nonneg(prep.pi), kernels.log_nonneg(prep.p0)


def last_epoch_log_factor(mdp: TabularMDP, log_e_last: np.ndarray) -> np.ndarray:
    """``log f_{L-1}(s,a) = log sum_s' T(s'|s,a) e_{L-1}(s,a,s')`` as ``(W, S*A)``
    from ``log_e_last (W, nnz)`` (any leading shape: ``(..., nnz) -> (..., S*A)``)."""
    sup = kernels.support(mdp)
    return kernels.row_logsumexp(sup, sup.log_t + log_e_last)


def smooth(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray,
    initial: np.ndarray | None = None,
    *,
    transition_counts: bool = True,
    implementation: Implementation = "scaled",
) -> Posterior:
    """Exact posterior marginals and log-likelihood of the hidden chain (forward-backward).

    Args:
        mdp: the known MDP (transitions and sizes).
        policy: ``pi_i(a|s)``, time-varying ``(L, S, A)`` or stationary ``(S, A)``.
        log_emissions: ``log e_i`` in support form ``(L, nnz)`` / ``(W, L, nnz)`` or dense
            ``(L, S, A, S)`` / ``(W, L, S, A, S)``; see the module docstring.
        initial: ``p0 (S,)``; defaults to ``mdp.initial``.
        transition_counts: also compute ``Posterior.transition_counts`` (else None; it
            costs about a third more time).
        implementation: ``"scaled"`` or ``"log"`` (see ``Implementation``).
    Returns:
        ``Posterior`` (batched if the input was batched).

    Forward: ``alpha_0(s,a) = p0(s) pi_0(a|s)``,
    ``alpha_{i+1}(s',a') ∝ sum_{s,a} alpha_i(s,a) T(s'|s,a) e_i(s,a,s') pi_{i+1}(a'|s')``
    with normaliser ``c_{i+1}``, and ``c_L = sum_z alpha_{L-1}(z) f_{L-1}(z)``;
    ``log P(o) = sum_i log c_i``. Backward: ``beta_{L-1} ∝ f_{L-1}``,
    ``beta_i(s,a) ∝ sum_{s'} T(s'|s,a) e_i(s,a,s') sum_{a'} pi_{i+1}(a'|s') beta_{i+1}(s',a')``;
    ``gamma_i ∝ alpha_i beta_i``. Windows are computed in probability space and, where
    that cannot vouch for the result, again in log space (``estep_kernels``).
    """
    prep = _prepare(mdp, policy, log_emissions, initial)
    w_count, length, nnz = prep.log_e.shape
    s_count, a_count = mdp.num_states, mdp.num_actions
    marg = np.empty((w_count, length, s_count * a_count))
    counts = np.zeros((w_count, nnz)) if transition_counts else None
    loglik = _smooth_prepared(mdp, prep, marg, counts, implementation)
    marg = marg.reshape(w_count, length, s_count, a_count)
    if not prep.batched:
        return Posterior(marg[0], float(loglik[0]), None if counts is None else counts[0])
    return Posterior(marg, loglik, counts)


def _smooth_prepared(mdp: TabularMDP, prep: _Prepared, marg: np.ndarray,
                     counts: np.ndarray | None, implementation: Implementation) -> np.ndarray:
    """``smooth``'s passes on checked inputs: writes ``gamma`` into ``marg (W, L, S*A)`` and
    adds the transition counts to ``counts (W, nnz)`` (zeros, or None for none); returns
    ``log P(o^w) (W,)``."""
    le = prep.log_e

    def scaled():
        b, shift, stored = _scaled_inputs(mdp, prep)
        loglik, ok = kernels.prob_forward(b, le, shift, prep.pi, prep.p0, marg, stored)
        kernels.prob_backward(b, le, shift, prep.pi, marg, ok, counts, stored)
        return loglik, ok

    def in_log_space(redo):
        log_pi, log_p0 = _log_inputs(prep)
        m, ll, c = kernels.log_smooth(kernels.support(mdp), le[redo], log_pi, log_p0, redo,
                                      counts is not None,
                                      per_epoch=counts is not None and counts.ndim == 3)
        marg[redo] = m
        if counts is not None:
            counts[redo] = c
        return ll

    return _scaled_then_log(le.shape[0], implementation, scaled, in_log_space)


def pair_marginals(mdp: TabularMDP, policy: np.ndarray, log_emissions: np.ndarray,
                   initial: np.ndarray | None = None, *,
                   implementation: Implementation = "scaled") -> tuple[np.ndarray, np.ndarray]:
    """The pairwise posterior of every epoch on the transition support, with ``log P(o)``.

    ``xi_i(j) = P(s_i = s[j], a_i = a[j], s_{i+1} = s'[j] | o)`` for the support entries
    ``j`` (``mdp.support()`` order), the quantity whose sum over epochs is
    ``Posterior.transition_counts``. Arguments as ``smooth``. Returns
    ``(xi (W, L, nnz), log P(o^w) (W,))`` (batched even for one window); each ``xi[w, i]``
    sums to 1. Memory: ``(W, L, nnz)`` float64 beside ``smooth``'s marginals, so this is
    for statistics that vary by epoch (the sensor gains' M-step), not for a fit's E-step.
    """
    prep = _prepare(mdp, policy, log_emissions, initial)
    w_count, length, nnz = prep.log_e.shape
    marg = np.empty((w_count, length, mdp.num_states * mdp.num_actions))
    xi = np.zeros((w_count, length, nnz))
    loglik = _smooth_prepared(mdp, prep, marg, xi, implementation)
    return xi, loglik


def log_likelihood(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray,
    initial: np.ndarray | None = None,
    *,
    implementation: Implementation = "scaled",
) -> np.ndarray | float:
    """``log P(o_0..o_{L-1})`` per window ``(W,)`` (a float for one window): the forward
    pass of ``smooth`` alone (same arguments)."""
    prep = _prepare(mdp, policy, log_emissions, initial)
    le = prep.log_e

    def scaled():
        if prep.emissions is None:  # one pass: factors computed as it goes
            return kernels.prob_forward(kernels.blocks(mdp, le.shape[0]), le, prep.shift,
                                        prep.pi, prep.p0)
        b, shift, stored = _scaled_inputs(mdp, prep)
        return kernels.prob_forward(b, le, shift, prep.pi, prep.p0, stored=stored)

    def in_log_space(redo):
        log_pi, log_p0 = _log_inputs(prep)
        return kernels.log_forward(kernels.support(mdp), le[redo], log_pi, log_p0, redo,
                                   store=False)[1]

    loglik = _scaled_then_log(le.shape[0], implementation, scaled, in_log_space)
    return loglik if prep.batched else float(loglik[0])


def forward_messages(
    mdp: TabularMDP,
    policy: np.ndarray,
    log_emissions: np.ndarray,
    initial: np.ndarray | None = None,
    *,
    implementation: Implementation = "scaled",
) -> tuple[np.ndarray, np.ndarray | float]:
    """The forward pass of ``smooth`` (same arguments), keeping its messages.

    Returns ``(alpha, log P(o))``: the normalised predictive messages
    ``alpha_i(s, a) = P(s_i=s, a_i=a | o_0..o_{i-1})``, ``(W, L, S, A)`` (``(L, S, A)`` for
    one window), each summing to 1, and ``log_likelihood``'s value.
    """
    prep = _prepare(mdp, policy, log_emissions, initial)
    le = prep.log_e
    w_count, length, _ = le.shape
    alpha = np.empty((w_count, length, mdp.num_states * mdp.num_actions))

    def scaled():
        if prep.emissions is None:
            return kernels.prob_forward(kernels.blocks(mdp, w_count), le, prep.shift, prep.pi,
                                        prep.p0, alpha)
        b, shift, stored = _scaled_inputs(mdp, prep)
        return kernels.prob_forward(b, le, shift, prep.pi, prep.p0, alpha, stored)

    def in_log_space(redo):
        log_pi, log_p0 = _log_inputs(prep)
        log_alpha, ll = kernels.log_forward(kernels.support(mdp), le[redo], log_pi, log_p0, redo)
        alpha[redo] = np.exp(log_alpha)
        return ll

    loglik = _scaled_then_log(w_count, implementation, scaled, in_log_space)
    alpha = alpha.reshape(w_count, length, mdp.num_states, mdp.num_actions)
    return (alpha, loglik) if prep.batched else (alpha[0], float(loglik[0]))


def expected_feature_counts(mdp: TabularMDP, posterior: Posterior) -> np.ndarray:
    """``mean_w sum_i E[phi(s_i, a_i) | o^w]``, shape ``(K,)``: the M-step's target."""
    marg = np.asarray(posterior.marginals)
    if marg.ndim == 3:
        marg = marg[None]
    return np.einsum("sa,sak->k", marg.sum(axis=1).mean(axis=0), mdp.features)


def start_marginal(posterior: Posterior) -> np.ndarray:
    """``mean_w P(s_0 = s | o^w)``, shape ``(S,)``: the re-estimated start distribution."""
    marg = np.asarray(posterior.marginals)
    if marg.ndim == 3:
        marg = marg[None]
    p0 = marg[:, 0].sum(axis=-1).mean(axis=0)
    return p0 / p0.sum()
