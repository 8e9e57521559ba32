"""The ``domain`` config section: which MDP, its dynamics, the true reward, the geometry.

The map's contents (walls, hallway, ``G``, ``H``) are checked where the domain is built
(``domains.build_domain``), which names the key ``domain.patrol.map`` in its errors.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from ..errors import ConfigError
from .schema import spec

DEFAULT_PATROL_MAP = """\
###############
#......G......#
#.###########.#
#.#         #.#
#.###########.#
#.............H
###############
"""


@dataclass(frozen=True)
class CorridorConfig:
    """The drone corridor: a straight line of cells along x at y = 0."""

    length: int = spec(20, help="number of cells in the corridor", min=2)
    listener: tuple[float, float] = spec(
        (-1.0, 1.0),
        help="listener position (x, y) in metres; cell i is centred at x=(i+0.5)*cell_size",
    )


@dataclass(frozen=True)
class PatrolConfig:
    """The hallway patrol: an ASCII map. Legend: '#' or ' ' wall, '.' hallway,
    'G' goal (a hallway cell), 'H' the learner's hiding spot (not walkable by the
    patroller). North is up; row 0 is the top line."""

    map: str = spec(DEFAULT_PATROL_MAP, help="ASCII map (see the legend above)")
    view_range: float = spec(
        5.0, help="range finder reach in metres from the hiding spot", min_exclusive=0
    )


@dataclass(frozen=True)
class DomainConfig:
    """The expert's MDP: kind, dynamics, true reward, evaluation discount."""

    kind: Literal["corridor", "patrol"] = spec(help="which domain to build")
    name: str = spec("", help="a label for tables and plots (defaults to kind)")
    cell_size: float = spec(1.0, help="cell edge length in metres", min_exclusive=0)
    slip: float = spec(
        0.1, help="probability that another action than the intended one happens, "
        "shared equally among the others", min=0, max=1,
    )
    discount: float = spec(
        0.95, help="discount gamma for evaluation (ILE, EVD)", min=0, max=0.999999
    )
    reward: dict[str, float] = spec(
        {}, help="true reward weights by feature name (features missing here weigh 0)"
    )
    start: Literal["uniform"] = spec("uniform", help="start distribution over states")
    corridor: CorridorConfig | None = spec(None, help="corridor geometry (kind: corridor)")
    patrol: PatrolConfig | None = spec(None, help="patrol map (kind: patrol)")

    def check(self, path: str) -> None:
        p = f"{path}." if path else ""
        if self.kind == "corridor" and self.corridor is None:
            object.__setattr__(self, "corridor", CorridorConfig())
        if self.kind == "patrol" and self.patrol is None:
            object.__setattr__(self, "patrol", PatrolConfig())
        other = "patrol" if self.kind == "corridor" else "corridor"
        if getattr(self, other) is not None:
            raise ConfigError(f"{p}{other}: given, but domain.kind is {self.kind!r}")

    @property
    def label(self) -> str:
        return self.name or self.kind
