"""The words the report, its page and the CLI's tables share, written once.

``NO_TRUTH`` is what a metric that needs the true reward (ILE, EVD, policy agreement) says
on a log without one, in the Markdown tables, ``index.html``, and ``rirl report`` /
``rirl learn`` / ``rirl run`` on stdout; ``ILE_MEANING`` explains ILE, said only where
some result has ground truth.
"""

from __future__ import annotations

import math

NO_TRUTH = "no ground truth"
ONE_SEED = "one seed"  # where an interval over seeds would be, for one seed
MISSING = "-"
ILE_MEANING = ("ILE: how much worse the patroller would do following the learned reward's "
               "optimal policy than its own (0: the same patrol; summed over states)")


def missing_cells(n_seeds, no_truth) -> list[str]:
    """What each row's empty cells say: ``NO_TRUTH`` where ``no_truth`` (bool per row) is
    True, else ``ONE_SEED`` where the row has one seed (``n_seeds``: counts per row, or
    None), else ``MISSING``."""
    n = len(no_truth)
    seeds = list(n_seeds) if n_seeds is not None else [math.nan] * n
    return [NO_TRUTH if flag else (ONE_SEED if s == 1 else MISSING)
            for flag, s in zip(no_truth, seeds)]


def has_truth(results) -> bool:
    """Whether any learn result carries the true reward (ILE and the rest are computed)."""
    return any(r.get("theta_true") is not None for r in results)
