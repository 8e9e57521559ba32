"""robust-irl: learn a robot's reward from noisy sensor logs (Robust-IRL).

The Python API, math first (pure functions over numpy arrays):

* ``TabularMDP``: the known MDP (sparse transitions, features, start distribution).
* planning: ``value_iteration``, ``policy_evaluation``, ``soft_backup``, ``occupancy``,
  ``expected_features``.
* ``maxent_irl``: the M-step (maximum causal entropy IRL).
* ``metrics``: ``ile``, ``normalized_ile``, ``evd``, ``policy_agreement``, ``score``.
* domains: ``load_config`` then ``build_domain(config.domain)``.
"""

from .config import Config, load_config
from .domains import Domain, Geometry, build_domain
from .maxent import MaxEntResult, maxent_irl
from .mdp import TabularMDP
from .metrics import evd, ile, normalized_ile, policy_agreement, score
from .planning import (
    expected_features,
    occupancy,
    policy_evaluation,
    soft_backup,
    value_iteration,
)

__version__ = "0.1.0"

__all__ = [
    "Config",
    "Domain",
    "Geometry",
    "MaxEntResult",
    "TabularMDP",
    "__version__",
    "build_domain",
    "evd",
    "expected_features",
    "ile",
    "load_config",
    "maxent_irl",
    "normalized_ile",
    "occupancy",
    "policy_agreement",
    "policy_evaluation",
    "score",
    "soft_backup",
    "value_iteration",
]
