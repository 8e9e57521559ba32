"""robust-irl: learn a robot's reward from noisy sensor logs (Robust-IRL).

The Python API, math first (pure functions over numpy arrays):

* ``TabularMDP``: the known MDP (sparse transitions, features, start distribution).
* planning: ``value_iteration``, ``policy_evaluation``, ``soft_backup``, ``occupancy``,
  ``expected_features``.
* ``maxent_irl``: the M-step (maximum causal entropy IRL).
* E-step: ``smooth`` (exact forward-backward), ``forward_messages``, ``prepare_emissions``,
  ``gibbs_feature_expectations`` (the paper's sampler), ``ffbs_feature_expectations``
  (blocked forward-filter backward-sample).
* Robust-IRL: ``robust_irl(mdp, log_emissions, FitOptions(...))`` (L-BFGS on the marginal
  likelihood, or EM).
* ``metrics``: ``ile``, ``normalized_ile``, ``evd``, ``policy_agreement``, ``score``.
* domains: ``load_config`` then ``build_domain(config.domain)``.
* from a log: ``learning_inputs(log, config)`` (the MDP, the ``(W, L, nnz)``
  log-emissions kept per motion as ``MotionLogEmissions``, the true reward and
  trajectories where known; ingested through the cache)
  and ``fit_options(config)`` (the config's ``FitOptions``); the bundled examples from any
  directory: ``example_log(name)`` and ``example_config(name)``.
* ``calibrate_gains``: the microphone's loudness per motion kind learned with the reward.
* the attack (``attack``): ``plan_route``, ``exposure``, ``forward_filter``,
  ``unseen_probability`` (the exact probability of reaching the goal unseen).

Names are imported on first use, so that ``rirl`` starts quickly.
"""

from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    "Config": "settings", "load_config": "settings",
    "Domain": "domains", "Geometry": "domains", "build_domain": "domains",
    "MaxEntResult": "irl.maxent", "maxent_irl": "irl.maxent",
    "TabularMDP": "core.mdp",
    "evd": "core.metrics", "ile": "core.metrics", "normalized_ile": "core.metrics",
    "policy_agreement": "core.metrics", "score": "core.metrics",
    "expected_features": "core.planning", "occupancy": "core.planning",
    "policy_evaluation": "core.planning", "soft_backup": "core.planning",
    "value_iteration": "core.planning",
    "smooth": "inference.smoothing", "forward_messages": "inference.smoothing",
    "gibbs_feature_expectations": "inference.gibbs",
    "ffbs_feature_expectations": "inference.ffbs",
    "robust_irl": "irl.fit", "FitOptions": "irl.options",
    "prepare_emissions": "inference.smoothing",
    "MotionLogEmissions": "inference.motion_form",
    "learning_inputs": "stages.inputs", "LearningInputs": "stages.inputs",
    "fit_options": "stages.learn",
    "example_config": "stages.examples", "example_log": "stages.examples",
    "calibrate_gains": "irl.calibrate",
    "plan_route": "domains.penetration", "exposure": "domains.penetration",
    "forward_filter": "domains.penetration", "unseen_probability": "domains.penetration",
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
