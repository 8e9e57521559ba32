"""The paper's two domains, built from a config into a ``Domain``: MDP, true reward, geometry.

``base`` holds the ``Domain`` record; ``grid`` the map; ``occupancy`` ROS occupancy grids and
their resampling to the patrol's cells; ``corridor`` and ``patrol`` build the two MDPs;
``penetration`` is the attack's math on a built patrol domain.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .base import (
    Domain,
    Geometry,
    Motion,
    greedy_route,
    motion_kinds,
    reward_vector,
    slip_transitions,
)
from .corridor import build_corridor
from .patrol import build_patrol

if TYPE_CHECKING:
    from ..settings import DomainConfig


def build_domain(cfg: DomainConfig) -> Domain:
    """Build the domain a config describes."""
    if cfg.kind == "corridor":
        return build_corridor(cfg)
    return build_patrol(cfg)


__all__ = ["Domain", "Geometry", "Motion", "build_domain", "greedy_route", "motion_kinds",
           "reward_vector", "slip_transitions"]
