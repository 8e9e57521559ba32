#!/usr/bin/env bash
# The paper's "ILE against the Gibbs convergence threshold": robust-IRL with the Gibbs
# E-step at several thresholds (and the exact E-step as the limit), both domains, one noise.
# The grid is threshold_sweep.yaml; this runs `rirl sweep pipelines/threshold_sweep.yaml`.
#   pipelines/threshold_sweep.sh [--jobs N] [--fast] [--out DIR] [--cache-dir DIR]
. "$(dirname "$0")/common.sh"
sweep threshold_sweep "$@"
