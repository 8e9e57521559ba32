"""``rirl domain CONFIG``: what the config's domain is, and its optimal patrol under the true
reward."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from ..core.planning import value_iteration
from ..domains import Domain, build_domain, greedy_route
from .common import ConfigArg, JsonOption, SetOption, load, print_json, user_errors


def describe(domain: Domain) -> dict:
    """A JSON-ready summary: sizes, true reward, optimal policy and its route."""
    mdp = domain.mdp
    sol = value_iteration(mdp, domain.theta_true, domain.discount)
    counts = np.bincount(sol.policy, minlength=mdp.num_actions)
    prefix, cycle = greedy_route(domain, sol.policy)
    return {
        "domain": domain.name,
        "kind": domain.kind,
        "states": mdp.num_states,
        "actions": list(mdp.action_names),
        "features": list(mdp.feature_names),
        "transition_nonzeros": mdp.nnz,
        "discount": domain.discount,
        "true_reward": {n: float(w) for n, w in zip(mdp.feature_names, domain.theta_true)},
        "states_in_view": int(domain.geometry.in_view.sum()),
        "listener_m": [float(x) for x in domain.geometry.listener],
        "optimal_policy_action_counts": {
            n: int(c) for n, c in zip(mdp.action_names, counts)
        },
        "optimal_value_mean": float(sol.v.mean()),
        "route_start": mdp.state_names[prefix[0][0] if prefix else cycle[0][0]],
        "route_prefix": [[mdp.state_names[s], mdp.action_names[a]] for s, a in prefix],
        "route_cycle": [[mdp.state_names[s], mdp.action_names[a]] for s, a in cycle],
    }


def _text(info: dict) -> str:
    counts = ", ".join(f"{a} {c}" for a, c in info["optimal_policy_action_counts"].items())
    reward = ", ".join(f"{k}={v:g}" for k, v in info["true_reward"].items())
    route = " -> ".join(f"{s}:{a}" for s, a in info["route_cycle"])
    turns = [f"{s}:{a}" for s, a in info["route_cycle"] if a != "forward"]
    lines = [
        f"domain               {info['domain']} ({info['kind']})",
        f"states               {info['states']}",
        f"actions              {len(info['actions'])} ({', '.join(info['actions'])})",
        f"features             {len(info['features'])} ({', '.join(info['features'])})",
        f"nonzeros of T        {info['transition_nonzeros']}",
        f"true reward          {reward}",
        f"discount             {info['discount']:g}",
        f"states in view       {info['states_in_view']}",
        f"optimal policy       {counts} (states per greedy action)",
        f"patrol route         a cycle of {len(info['route_cycle'])} epochs, "
        f"entered after {len(info['route_prefix'])} from {info['route_start']}",
        f"  non-forward steps  {', '.join(turns) if turns else 'none'}",
        f"  cycle              {route}",
    ]
    return "\n".join(lines)


def domain(
    config: ConfigArg,
    set_: SetOption = None,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", help="Draw the map and the optimal route to this file "
                     "(.png, .svg or .pdf)."),
    ] = None,
    json_: JsonOption = False,
) -> None:
    """Print a domain's sizes, its true reward's optimal policy and patrol route; optionally
    plot the map."""
    cfg = load(config, set_)
    with user_errors():
        dom = build_domain(cfg.domain)
        info = describe(dom)
        if plot is not None:
            from ..plots import save_figure
            from ..plots.domain_map import plot_domain

            route = [(s, a) for s, a in _route_pairs(dom, info)]
            save_figure(plot_domain(dom, route), plot)
            info["plot"] = str(plot)
    if json_:
        print_json(info)
    else:
        typer.echo(_text(info))
        if plot is not None:
            typer.echo(f"plot                 {plot}")


def _route_pairs(dom: Domain, info: dict):
    names = {n: i for i, n in enumerate(dom.mdp.state_names)}
    actions = {n: i for i, n in enumerate(dom.mdp.action_names)}
    return [(names[s], actions[a]) for s, a in info["route_cycle"]]
