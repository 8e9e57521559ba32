"""The posterior over the expert's position through time, recomputed from a learn result.

A learn cache entry records (in its manifest) the config it used and the ingest entry it
read; with the learned soft policy and start distribution (``policy.npz``) the exact
smoother gives ``P(cell_i | o)`` for every epoch, to draw against the true path.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..core.planning import value_iteration
from ..domains import build_domain, greedy_route
from ..errors import UserError
from ..inference.smoothing import smooth
from .cache import Cache


class PositionPosterior(NamedTuple):
    """Attributes:
        probs: ``(T, C)`` posterior probability of each place at each epoch.
        true_place: ``(T,)`` the true place index per epoch (-1 if unknown).
        place_labels: ``(C,)`` names of the places (cells), ordered along the patrol route.
        domain: the domain's name.
        method: the learn method whose policy was used.
    """

    probs: np.ndarray
    true_place: np.ndarray
    place_labels: list[str]
    domain: str
    method: str


def position_posterior(learn_entry: str | Path, max_windows: int = 3) -> PositionPosterior:
    """Recompute the smoothed position posterior of the first windows of a learn entry."""
    from ..settings import config_from_mapping
    from .ingest import load_ingest
    from .learn import learning_data

    entry = Path(learn_entry)
    cache, manifest = Cache.of_entry(entry)
    ingest_dir = cache.lookup("ingest", manifest["inputs"][0])
    if ingest_dir is None:
        raise UserError(f"{entry}: its ingest entry {manifest['inputs'][0][:12]} is not in "
                        f"the cache {cache.root} (or fails its checksums)")
    part = manifest["config"]
    cfg = config_from_mapping({"domain": part["domain"], "sound": part["sound"],
                               "range": part["range"],
                               "learn": part["learn"] | {"methods": ["robust"]}})
    domain = build_domain(cfg.domain)
    ing = load_ingest(ingest_dir)
    observation = part["learn"].get("observation", "fused")
    data = learning_data(domain, ing, cfg, observation)
    with np.load(entry / "policy.npz", allow_pickle=False) as z:
        soft = z["soft"]
        initial = z["initial"] if "initial" in z.files else None
    w = min(max_windows, data.log_emissions.shape[0])
    post = smooth(domain.mdp, soft, data.log_emissions[:w], initial)
    state_probs = post.marginals.sum(axis=-1).reshape(-1, domain.mdp.num_states)  # (T, S)
    order, labels = _places(domain)
    place_of_state = order[_cell_ids(domain)]
    probs = np.zeros((state_probs.shape[0], len(labels)))
    np.add.at(probs.T, place_of_state, state_probs.T)
    true_place = -np.ones(state_probs.shape[0], dtype=np.int64)
    if data.truth is not None:
        true_place = place_of_state[data.truth[0][:w, :-1].ravel()]
    return PositionPosterior(probs, true_place, labels, domain.name, manifest["config"]["method"])


def _cell_ids(domain) -> np.ndarray:
    """``(S,)`` index of each state's cell among the distinct cells (row-major)."""
    _, ids = np.unique(domain.cells[:, 0] * 10_000 + domain.cells[:, 1], return_inverse=True)
    return ids.ravel()


def _places(domain):
    """Cells ordered along the true reward's patrol route (cells off the route last)."""
    cell_keys, first = np.unique(domain.cells[:, 0] * 10_000 + domain.cells[:, 1],
                                 return_index=True)
    sol = value_iteration(domain.mdp, domain.theta_true, domain.discount)
    _, cycle = greedy_route(domain, sol.policy)
    ids = _cell_ids(domain)
    seq = []
    for s, _ in cycle:
        if ids[s] not in seq:
            seq.append(int(ids[s]))
    seq += [i for i in range(len(cell_keys)) if i not in seq]
    order = np.empty(len(cell_keys), dtype=np.int64)
    order[seq] = np.arange(len(seq))
    labels = [None] * len(seq)
    for rank, i in enumerate(seq):
        r, c = domain.cells[first[i]]
        labels[rank] = f"r{r}c{c}" if domain.kind == "patrol" else f"x={c}"
    return order, labels
