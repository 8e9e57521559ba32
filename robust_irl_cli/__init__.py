"""robust-irl: learn a robot's reward from noisy sensor logs (Robust-IRL).

The Python API, math first (pure functions over numpy arrays):

* ``TabularMDP``: the known MDP (sparse transitions, features, start distribution).
* planning: ``value_iteration``, ``policy_evaluation``, ``soft_backup``, ``occupancy``,
  ``expected_features``.
* ``maxent_irl``: the M-step (maximum causal entropy IRL).
* E-step and EM: ``smooth`` (exact forward-backward), ``forward_messages``,
  ``gibbs_feature_expectations`` (the paper's sampler), ``ffbs_feature_expectations``
  (blocked forward-filter backward-sample), ``robust_irl``.
* ``metrics``: ``ile``, ``normalized_ile``, ``evd``, ``policy_agreement``, ``score``.
* domains: ``load_config`` then ``build_domain(config.domain)``.
* the attack (``attack``): ``plan_route``, ``exposure``, ``forward_filter``,
  ``unseen_probability`` (the exact probability of reaching the goal unseen).

Names are imported on first use, so that ``rirl`` starts quickly.
"""

from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    "Config": "config", "load_config": "config",
    "Domain": "domains", "Geometry": "domains", "build_domain": "domains",
    "MaxEntResult": "maxent", "maxent_irl": "maxent",
    "TabularMDP": "mdp",
    "evd": "metrics", "ile": "metrics", "normalized_ile": "metrics",
    "policy_agreement": "metrics", "score": "metrics",
    "expected_features": "planning", "occupancy": "planning", "policy_evaluation": "planning",
    "soft_backup": "planning", "value_iteration": "planning",
    "smooth": "estep", "gibbs_feature_expectations": "gibbs", "robust_irl": "em",
    "ffbs_feature_expectations": "ffbs", "forward_messages": "estep",
    "plan_route": "attack", "exposure": "attack", "forward_filter": "attack",
    "unseen_probability": "attack",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return __all__
