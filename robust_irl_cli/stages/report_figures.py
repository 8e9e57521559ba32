"""The report's figures of learned policies on the map: for every method, the patrol route
its learned greedy policy follows from the states the posterior says the patroller used;
for robust-IRL also the position posterior and the time per cell.

Each method's route is rolled out from the state where the posterior under that method's
own learned policy, at the emissions it learned from (the calibrated sound when it
calibrated; ``stages.posterior.position_posterior``), puts the patroller at the log's first
epoch, never from state 0: a patrol loop walked from an arbitrary state may run the other
way round. The title says
where it starts and how much of the log the posterior spends on its loop, so that the
methods' routes can be compared on a log without ground truth.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..errors import UserError
from ..plots.labels import result_noise

METHOD_ORDER = ("robust", "mlt", "viterbi", "oracle")
METHOD_NAMES = {"robust": "robust-IRL", "mlt": "most likely trajectory",
                "viterbi": "Viterbi hard-EM", "oracle": "oracle (true trajectories)"}


def route_name(method: str) -> str:
    """The figure's name (before ``_<domain>.<fmt>``): ``route`` for robust-IRL (as ever),
    ``route_<method>`` for the others."""
    return "route" if method == "robust" else f"route_{method}"


def learned_figures(results: list[dict], domain: str) -> list[tuple[str, object]]:
    """``[(name, figure)]`` for ``domain``: per method, from one of its results at its
    median noise whose cache entry (and that entry's ingest) can be found, the learned
    route (``route_name``); from robust-IRL's also the position posterior and the visit
    frequencies. A method without such a result draws nothing."""
    from ..plots import report_plots as rp
    from .posterior import position_posterior

    methods = sorted({r["method"] for r in results if r.get("domain") == domain},
                     key=lambda m: (METHOD_ORDER.index(m) if m in METHOD_ORDER else 99, m))
    figures = []
    for method in methods:
        pick = _pick(results, domain, method)
        if pick is None:
            continue
        try:
            post = position_posterior(pick["entry"])
        except UserError:
            continue
        label = result_noise(pick).text()
        if method == "robust":
            figures += [("posterior", rp.position_posterior(post, label)),
                        ("visits", rp.visit_frequencies(post))]
        figures.append((route_name(method), route_figure(pick["entry"], post, label)))
    return figures


def _pick(results: list[dict], domain: str, method: str) -> dict | None:
    """The method's result at the median noise (the first by E-step, log seeds and entry)
    whose cache entry is there, or None."""
    runs = [r for r in results if r.get("domain") == domain and r["method"] == method
            and r.get("entry") and (Path(r["entry"]) / "manifest.json").is_file()]
    if not runs:
        return None
    noises = sorted({_noise_value(r) for r in runs})
    mid = noises[len(noises) // 2]
    return sorted((r for r in runs if _noise_value(r) == mid),
                  key=lambda r: (str(r.get("estep")), str(r.get("log_seeds")),
                                 str(r["entry"])))[0]


def _noise_value(r: dict) -> float:
    value = result_noise(r).value
    return value if math.isfinite(value) else 0.0


def route_figure(entry: str | Path, post, noise: str):
    """The learned route of ``post`` (``position_posterior`` of ``entry``) on the map."""
    from ..plots.domain_map import plot_domain
    from .posterior import learned_model

    model = learned_model(entry)
    dom = model.domain
    name = METHOD_NAMES.get(model.method, model.method)
    start = dom.mdp.state_names[post.start_state]
    title = (f"{dom.name}: the learned patrol route ({name}'s greedy policy, noise {noise})\n"
             f"from {start}, where the posterior puts the patroller at the log's start; the "
             f"posterior spends {post.on_route:.0%} of the epochs on its loop's states")
    return plot_domain(dom, post.route, route_label=f"{name}: learned patrol route",
                       title=title)
