"""The public way from a log to the API's arrays: the same fit as rirl learn, through the
cache."""

import json

import numpy as np
from paths import CONFIGS, DATA

from robust_irl_cli import fit_options, learning_inputs, load_config, robust_irl
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.learn import learn


def test_learning_inputs_gives_what_rirl_learn_fits(tmp_path):
    config = CONFIGS / "patrol_noisy.yaml"
    cfg = load_config(config, ["learn.bootstrap=0"])
    inputs = learning_inputs(DATA / "patrol_noisy.mcap", config, cache_dir=tmp_path)
    w = inputs.info["windows"]
    assert inputs.log_emissions.shape == (w, 40, inputs.mdp.nnz) and w == 5
    np.testing.assert_array_equal(inputs.theta_true, [1.0, -0.5])
    states, actions = inputs.trajectories
    assert states.shape == (w, 41) and actions.shape == (w, 40)
    fit = robust_irl(inputs.mdp, inputs.log_emissions, fit_options(cfg))
    [(result, _, hit)] = learn(DATA / "patrol_noisy.mcap", cfg, ["robust"], Cache(tmp_path))
    assert not hit
    assert list(result["theta"].values()) == fit.theta.tolist()  # the very same fit
    ingests = list((tmp_path / "ingest").iterdir())
    assert len(ingests) == 1  # learning_inputs' ingest was a cache entry learn reused
    again = learning_inputs(ingests[0], config, observation="sound")
    assert again.log_emissions.shape == inputs.log_emissions.shape
    assert not np.array_equal(again.log_emissions, inputs.log_emissions)  # sound only
    manifest = json.loads((ingests[0] / "manifest.json").read_text())
    assert manifest["stage"] == "ingest"
