"""``rirl domain CONFIG``: what the config's domain is, and its optimal patrol under the true
reward."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from ..core.planning import value_iteration
from ..domains import Domain, build_domain, greedy_route
from ..errors import ConfigError
from .common import (
    ConfigAliasArg,
    ConfigOption,
    JsonOption,
    SetOption,
    pick_config,
    print_json,
    user_errors,
    warn_ignored,
)


def _load(config: Path, overrides: list[str] | None):
    """The config with its ``map_file`` (if any) read, relative to the config's folder, and
    the map file's occupancy grid (None without one) for the plot."""
    from ..logs.mapfile import load_map
    from ..settings import load_config

    with user_errors():
        cfg = load_config(config, overrides or ())
        try:
            cfg, occupancy = load_map(cfg, Path(config).parent)
            return cfg, occupancy, build_domain(cfg.domain)
        except ConfigError as exc:
            raise ConfigError(f"{config}: {exc}") from None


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
        **_grid_info(domain),
        "listener_m": [float(x) for x in domain.geometry.listener],
        "optimal_policy_action_counts": {
            n: int(c) for n, c in zip(mdp.action_names, counts)
        },
        "optimal_value_mean": float(sol.v.mean()),
        "route_start": mdp.state_names[prefix[0][0] if prefix else cycle[0][0]],
        "route_prefix": [[mdp.state_names[s], mdp.action_names[a]] for s, a in prefix],
        "route_cycle": [[mdp.state_names[s], mdp.action_names[a]] for s, a in cycle],
    }


def _grid_info(domain: Domain) -> dict:
    if domain.grid is None:
        return {}
    rows, cols = domain.grid.shape
    return {"grid": {"rows": rows, "cols": cols, "cell_size_m": domain.cell_size,
                     "hallway_cells": int(domain.grid.walkable.sum()),
                     "origin": [float(v) for v in domain.grid.origin]}}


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
        *_grid_lines(info),
        f"optimal policy       {counts} (states per greedy action)",
        f"patrol route         a cycle of {len(info['route_cycle'])} epochs, "
        f"entered after {len(info['route_prefix'])} from {info['route_start']}",
        f"  non-forward steps  {', '.join(turns) if turns else 'none'}",
        f"  cycle              {route}",
    ]
    return "\n".join(lines)


def _grid_lines(info: dict) -> list[str]:
    g = info.get("grid")
    if g is None:
        return []
    x, y, yaw = g["origin"]
    lines = [f"grid                 {g['rows']} x {g['cols']} cells of {g['cell_size_m']:g} m, "
             f"{g['hallway_cells']} hallway; lower-left corner at ({x:g}, {y:g}) m, "
             f"yaw {yaw:g} rad"]
    m = info.get("map_image")
    if m is not None:
        lines.append(f"map image            {m['width']} x {m['height']} pixels of "
                     f"{m['resolution_m']:g} m")
    return lines


def domain(
    config: ConfigAliasArg = None,
    config_opt: ConfigOption = None,
    set_: SetOption = None,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", metavar="FILE", show_default=False,
                     help="Draw the map and the optimal route to this file "
                     "(.png, .svg or .pdf)."),
    ] = None,
    json_: JsonOption = False,
) -> None:
    """Print a domain's sizes, its true reward's optimal policy and patrol route; optionally
    plot the map."""
    from .overrides import SECTION_USE

    config = pick_config(config, config_opt)
    _, occupancy, dom = _load(config, set_)
    warn_ignored(set_, set(SECTION_USE["domain"]), "domain",
                 lambda m: typer.echo(f"domain: {m}", err=True),
                 {"*": "rirl domain reads only the domain section"})
    with user_errors():
        info = describe(dom)
        if occupancy is not None:
            h, w = occupancy.data.shape
            info["map_image"] = {"width": w, "height": h, "resolution_m": occupancy.resolution}
        if plot is not None:
            from ..plots import save_figure
            from ..plots.domain_map import plot_domain

            route = [(s, a) for s, a in _route_pairs(dom, info)]
            save_figure(plot_domain(dom, route, occupancy), plot)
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
