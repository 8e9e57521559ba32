"""From a log to the arrays the API takes: what ``rirl learn`` learns from, for a notebook.

``learning_inputs(path, config)`` ingests a log (through the cache, as ``rirl learn`` does,
so a second call is a cache hit) or reads an ingest directory, and returns the MDP, the
per-window log-emissions on the transition support, the true reward and the true
trajectories where the log carries them. ``robust_irl(inputs.mdp, inputs.log_emissions)``
is then the fit ``rirl learn`` runs (with ``fit_options(config)``).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..core.mdp import TabularMDP
from ..domains import Domain, build_domain
from ..settings import Config, load_config
from .cache import Cache
from .calibration import calibrates, gains_record
from .learn import calibrated_learning_data, learning_data, resolve_input


class LearningInputs(NamedTuple):
    """What learning reads from one input.

    Attributes:
        mdp: the known MDP (``TabularMDP``: transitions ``(S*A, S)``, features
            ``(S, A, K)``, start distribution ``(S,)``).
        log_emissions: ``log P(o_i | s_i, a_i, s_{i+1})`` on the support, ``(W, L, nnz)``, one
            row per complete window of ``ingest.window`` epochs.
        theta_true: the true reward ``(K,)`` if the log records one, else None.
        trajectories: the true ``(states (W, L+1), actions (W, L))`` if the log carries
            ground truth, else None.
        domain: the domain (map, geometry, discount) the MDP belongs to.
        info: counts (windows, epochs used and skipped, the pooled sound noise estimate);
            with ``sound.calibrate``, the calibrated ``sound_gains`` and ``sound_calibration``
            (the emissions are then at those gains, as ``rirl learn``'s are).
    """

    mdp: TabularMDP
    log_emissions: np.ndarray
    theta_true: np.ndarray | None
    trajectories: tuple[np.ndarray, np.ndarray] | None
    domain: Domain
    info: dict


def learning_inputs(path: str | Path | list, config: str | Path | Config, *,
                    observation: str | None = None,
                    cache_dir: str | Path | None = None) -> LearningInputs:
    """The arrays ``rirl learn`` learns from.

    Args:
        path: an MCAP log, a list of logs, or an ingest directory.
        config: a config file (relative paths in it are the file's) or a loaded ``Config``.
        observation: ``sound``, ``range`` or ``fused`` (default: the config's
            ``learn.observation``).
        cache_dir: the cache (default: ``$RIRL_CACHE_DIR``, else ``./.rirl-cache``).
    """
    from ..logs.occupancy import domain_from_ingest

    cfg = config if isinstance(config, Config) else load_with_map(config)
    cache = Cache(cache_dir) if cache_dir is not None else Cache()
    ing, _ = resolve_input(path, cfg, cache)
    cfg = domain_from_ingest(cfg, ing.meta)
    domain = build_domain(cfg.domain)
    observation = observation or cfg.learn.observation
    if calibrates(cfg, observation):  # as rirl learn does
        data, run = calibrated_learning_data(domain, ing, _observing(cfg, observation))
        data = data._replace(info={**data.info, **gains_record(cfg, run)})
    else:
        data = learning_data(domain, ing, cfg, observation)
    return LearningInputs(domain.mdp, data.log_emissions, data.theta_true, data.truth, domain,
                          data.info)


def _observing(cfg: Config, observation: str) -> Config:
    from dataclasses import replace

    return replace(cfg, learn=replace(cfg.learn, observation=observation))


def load_with_map(config: str | Path) -> Config:
    """A config file with its ``map_file`` (if any) read, as the CLI loads it."""
    from ..logs.mapfile import resolve_map_file

    return resolve_map_file(load_config(config), Path(config).parent)
