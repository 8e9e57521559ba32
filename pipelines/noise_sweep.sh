#!/usr/bin/env bash
# The paper's ILE-against-noise figures: both domains, sound noise from negligible to where
# the baseline fails, robust-IRL (exact and Gibbs E-steps), the most likely trajectory
# baseline and the oracle, at least 10 seeds per point. The grid is noise_sweep.yaml; this
# runs `rirl sweep pipelines/noise_sweep.yaml` (other arguments go to rirl sweep).
#   pipelines/noise_sweep.sh [--jobs N] [--fast] [--out DIR] [--cache-dir DIR]
. "$(dirname "$0")/common.sh"
sweep noise_sweep "$@"
