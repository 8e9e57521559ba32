"""Log-emissions kept per distinct motion, read as the support form.

An epoch's observation depends on the action only through the motion ``s -> s'`` it
makes (``sensors.observation``), so the support form ``log e (W, L, nnz)`` repeats each
motion's value at every support entry ``j`` with ``index[j] = m``. ``MotionLogEmissions``
keeps the ``(W, L, M)`` values alone: ``M / nnz`` of the memory (44,312 of 177,248 on the
60 m x 30 m benchmark floor at 0.5 m cells, a quarter; 0.47 on the bundled patrol).

It reads as the support-form array it stands for, ``e[..., j] == e.per_motion[..., e.index[j]]``:

* ``e[windows]`` (a slice or index array) is the same form for those windows;
* ``e[windows, epochs]`` and ``e[w, i, j]`` (any numpy indices) are support-form arrays;
* ``np.asarray(e)`` materialises the whole ``(W, L, nnz)`` array (the sampled E-steps do;
  the exact E-step, the Viterbi decoder and the baseline never do).

The exact E-step's kernels exponentiate an epoch's ``M`` values and spread them onto the
support (``kernels``), so the factors are the support form's to the last bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class MotionLogEmissions:
    """``log e`` on the transition support, stored per distinct motion.

    Attributes:
        per_motion: ``(W, L, M)`` float64 or float32, ``log e_i`` of each motion.
        index: ``(nnz,)`` int64, the motion of each support entry (``mdp.support()``
            order); every motion is the motion of some entry.
    """

    per_motion: np.ndarray
    index: np.ndarray

    def __post_init__(self) -> None:
        per_motion, index = self.per_motion, self.index
        if not isinstance(per_motion, np.ndarray) or per_motion.ndim != 3:
            raise ValueError("per_motion: expected a (W, L, M) array, got "
                             f"{getattr(per_motion, 'shape', type(per_motion).__name__)}")
        if per_motion.dtype not in (np.float32, np.float64):
            raise ValueError(f"per_motion: expected float32 or float64, got {per_motion.dtype}")
        index = np.asarray(index)
        if index.ndim != 1 or not np.issubdtype(index.dtype, np.integer):
            raise ValueError(f"index: expected (nnz,) integers, got {index.dtype} {index.shape}")
        m_count = per_motion.shape[2]
        if index.size and (index.min() < 0 or index.max() >= m_count):
            raise ValueError(f"index: motions must lie in [0, {m_count})")
        if np.count_nonzero(np.bincount(index, minlength=m_count)) != m_count:
            # an unused motion would set an epoch's shift without being on the support
            raise ValueError("index: every motion must be the motion of some support entry")
        object.__setattr__(self, "index", index.astype(np.int64, copy=False))

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(W, L, nnz)``: the support form's shape."""
        w_count, length, _ = self.per_motion.shape
        return (w_count, length, len(self.index))

    @property
    def ndim(self) -> int:
        return 3

    @property
    def dtype(self) -> np.dtype:
        return self.per_motion.dtype

    @property
    def motions(self) -> int:
        """M, the number of distinct motions."""
        return self.per_motion.shape[2]

    def __len__(self) -> int:
        return self.per_motion.shape[0]

    def __getitem__(self, key):
        if not isinstance(key, tuple):
            if isinstance(key, (int, np.integer)):
                return self.per_motion[key][:, self.index]  # one window, (L, nnz)
            return MotionLogEmissions(self.per_motion[key], self.index)
        if len(key) <= 2:
            return self.per_motion[key][..., self.index]
        if len(key) == 3:
            windows, epochs, entries = key
            if isinstance(entries, slice):
                return self[windows, epochs][..., entries]
            return self.per_motion[windows, epochs, self.index[entries]]
        raise IndexError(f"too many indices for (W, L, nnz) log-emissions: {len(key)}")

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        out = self.per_motion[..., self.index]
        return out if dtype is None else out.astype(dtype, copy=False)

    def epoch_max(self) -> np.ndarray:
        """``max_j log e_i[j]`` per window and epoch, ``(W, L)`` float64: the maximum over
        the motions, since every motion is on the support."""
        return np.max(self.per_motion, axis=2).astype(np.float64)

    def observed(self) -> np.ndarray:
        """``(W, L)`` bool: whether an epoch's row is not all zeros (an observation)."""
        return np.any(self.per_motion != 0.0, axis=2)


def observed_epochs(log_e) -> np.ndarray:
    """``(W, L)`` bool for support-form ``(W, L, nnz)`` or ``MotionLogEmissions``: the epochs
    whose log-emission row is not all zeros."""
    if isinstance(log_e, MotionLogEmissions):
        return log_e.observed()
    return np.any(np.asarray(log_e) != 0.0, axis=2)
