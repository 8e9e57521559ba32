#!/usr/bin/env bash
# Robust-IRL's observation models against sound noise: sound with the exact samples
# likelihood, sound with the paper's params likelihood, range only, and fused sound + range
# (patrol; the corridor has no range finder, so there: both sound likelihoods).
# The grid is observation_models.yaml; this runs `rirl sweep pipelines/observation_models.yaml`.
#   pipelines/observation_models.sh [--jobs N] [--fast] [--out DIR] [--cache-dir DIR]
. "$(dirname "$0")/common.sh"
sweep observation_models "$@"
