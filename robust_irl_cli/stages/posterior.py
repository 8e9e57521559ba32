"""The posterior over the expert's position through time, recomputed from a learn result.

A learn cache entry records (in its manifest) the config it used and the ingest entry it
read; with the learned soft policy and start distribution (``policy.npz``) the exact
smoother gives ``P(cell_i | o)`` for every epoch, to draw against the true path (where the
log has one), and the share of the log spent in each cell, against the share the learned
policy predicts.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..core.planning import occupancy
from ..domains import Domain, build_domain, greedy_route
from ..errors import UserError
from ..inference.smoothing import smooth
from .cache import Cache


class PositionPosterior(NamedTuple):
    """Attributes:
        probs: ``(T, C)`` posterior probability of each place at each epoch shown.
        true_place: ``(T,)`` the true place index per epoch (-1 if unknown).
        place_labels: ``(C,)`` names of the places: ``r<row>c<col>`` is the map's cell in
            that row (0 at the top) and column (0 at the left), ``x=<i>`` a corridor cell;
            ordered along the learned policy's patrol route (cells off it last).
        domain: the domain's name.
        method: the learn method whose policy was used.
        epochs_shown: T, the epochs in ``probs`` (the first windows of the log).
        epochs_total: the epochs of all the log's complete windows.
        visits_posterior: ``(C,)`` the share of the log's epochs spent in each place, by the
            posterior (all windows).
        visits_policy: ``(C,)`` the same share expected under the learned soft policy from
            the learned start distribution.
        start_state: the posterior's most probable state at the log's first epoch
            (``posterior_start``).
        route: the learned greedy policy's patrol route from ``start_state``
            (``greedy_route``'s lead-in, then its cycle), ``[(state, action)]``.
        on_route: the share of the log's epochs the posterior puts on the states (cell and
            heading) of the route's cycle.
    """

    probs: np.ndarray
    true_place: np.ndarray
    place_labels: list[str]
    domain: str
    method: str
    epochs_shown: int
    epochs_total: int
    visits_posterior: np.ndarray
    visits_policy: np.ndarray
    start_state: int
    route: list[tuple[int, int]]
    on_route: float


class LearnedModel(NamedTuple):
    """A learn entry's domain and learned policies (``policy.npz``)."""

    domain: Domain
    greedy: np.ndarray  # (S,) action per state
    soft: np.ndarray  # (L, S, A)
    initial: np.ndarray | None  # (S,)
    method: str


def learned_model(learn_entry: str | Path) -> LearnedModel:
    """The domain a learn entry used (from its manifest) and its learned policies."""
    from ..settings import config_from_mapping

    entry = Path(learn_entry)
    _, manifest = Cache.of_entry(entry)
    domain = build_domain(config_from_mapping({"domain": manifest["config"]["domain"]}).domain)
    with np.load(entry / "policy.npz", allow_pickle=False) as z:
        initial = z["initial"] if "initial" in z.files else None
        return LearnedModel(domain, z["greedy"], z["soft"], initial, manifest["config"]["method"])


def learned_route(learn_entry: str | Path, start: int | None = None
                  ) -> tuple[Domain, list[tuple[int, int]]]:
    """The learned greedy policy's patrol route (``greedy_route``'s cycle, its lead-in
    first) from ``start`` (default: the posterior's most probable state at the log's first
    epoch, ``position_posterior``'s ``start_state``), and the domain."""
    if start is None:
        return learned_model(learn_entry).domain, position_posterior(learn_entry).route
    model = learned_model(learn_entry)
    prefix, cycle = greedy_route(model.domain, model.greedy, start)
    return model.domain, prefix + cycle


def posterior_start(state_probs: np.ndarray) -> int:
    """Where the posterior puts the patroller at the log's first epoch: ``argmax`` of
    ``P(s_0 = s | o)``, ``state_probs (W * L, S)``'s first row (the first window's start).
    A greedy route from there starts where the patroller did; from state 0 (or the most
    probable start of a window on average) it may run a patrol loop the other way round."""
    return int(np.argmax(state_probs[0]))


def position_posterior(learn_entry: str | Path, max_epochs: int = 400) -> PositionPosterior:
    """The smoothed position posterior of a learn entry's log under its learned policy, at
    the emissions it learned from (the calibrated sound when it calibrated): every window
    for the visit frequencies and the start state, the first ``max_epochs`` epochs for the
    picture (``epochs_shown``). Places are ordered along the learned route from where the
    posterior puts the patroller at the log's first epoch (``posterior_start``)."""
    entry = Path(learn_entry)
    model = learned_model(entry)
    domain = model.domain
    state_probs, truth = _state_posterior(entry, model)
    start = posterior_start(state_probs)
    prefix, cycle = greedy_route(domain, model.greedy, start)
    order, labels = _places(domain, cycle)
    place_of_state = order[_cell_ids(domain)]
    probs = np.zeros((state_probs.shape[0], len(labels)))
    np.add.at(probs.T, place_of_state, state_probs.T)
    true_place = -np.ones(state_probs.shape[0], dtype=np.int64)
    if truth is not None:
        true_place = place_of_state[truth[0][:, :-1].ravel()]
    expected = occupancy(domain.mdp, model.soft, model.initial).sum(axis=-1).mean(axis=0)
    visits_policy = np.zeros(len(labels))
    np.add.at(visits_policy, place_of_state, expected)
    loop = sorted({s for s, _ in cycle})
    on_route = float(state_probs[:, loop].sum(axis=1).mean())
    shown = min(max_epochs, probs.shape[0])
    return PositionPosterior(probs[:shown], true_place[:shown], labels, domain.name,
                             model.method, shown, probs.shape[0], probs.mean(axis=0),
                             visits_policy, start, prefix + cycle, on_route)


def _state_posterior(entry: Path, model: LearnedModel):
    """``(P(s_t | o) (W * L, S), truth or None)`` of a learn entry's log under its learned
    soft policy and start distribution, at the emissions the entry learned from."""
    from ..settings import config_from_mapping
    from .ingest import load_ingest
    from .learn import learning_data

    cache, manifest = Cache.of_entry(entry)
    ingest_dir = cache.lookup("ingest", manifest["inputs"][0])
    if ingest_dir is None:
        raise UserError(f"{entry}: its ingest entry {manifest['inputs'][0][:12]} is not in "
                        f"the cache {cache.root} (or fails its checksums)")
    part = manifest["config"]
    cfg = config_from_mapping({"domain": part["domain"], "sound": part["sound"],
                               "range": part["range"],
                               "learn": part["learn"] | {"methods": ["robust"]}})
    ing = load_ingest(ingest_dir)
    observation = part["learn"].get("observation", "fused")
    data = learning_data(model.domain, ing, cfg, observation, log_emissions=_learned_emissions(
        entry, model.domain, ing, cfg, observation))
    post = smooth(model.domain.mdp, model.soft, data.log_emissions, model.initial,
                  transition_counts=False)
    return post.marginals.sum(axis=-1).reshape(-1, model.domain.mdp.num_states), data.truth


def _learned_emissions(entry: Path, domain, ing, cfg, observation: str):
    """The emissions the entry learned from: at its calibrated sound when it calibrated
    (``calibration.recorded_emissions``), else None (the config's)."""
    import json

    from .calibration import recorded_emissions
    from .learn import _full_windows, _range_motion_part

    result = json.loads((entry / "result.json").read_text())
    full, _, _ = _full_windows(ing, cfg, None)
    rows = np.concatenate(full)
    return recorded_emissions(domain, ing, cfg, observation, rows, len(full),
                              lambda m: _range_motion_part(domain, ing, cfg, rows, m), result)


def _cell_ids(domain) -> np.ndarray:
    """``(S,)`` index of each state's cell among the distinct cells (row-major)."""
    _, ids = np.unique(domain.cells[:, 0] * 10_000 + domain.cells[:, 1], return_inverse=True)
    return ids.ravel()


def _places(domain, cycle: list[tuple[int, int]]):
    """Cells ordered along ``cycle``, a greedy policy's route (cells off it last)."""
    cell_keys, first = np.unique(domain.cells[:, 0] * 10_000 + domain.cells[:, 1],
                                 return_index=True)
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
