#!/usr/bin/env bash
# Everything behind the README's figures: the three sweeps (noise_sweep, threshold_sweep,
# observation_models) as one `rirl sweep pipelines/paper.yaml`: one cluster, one cache, the
# logs shared; each grid's results in OUT/<grid>/results, one report in OUT/report.
#   pipelines/paper.sh [--jobs N] [--fast] [--out DIR] [--cache-dir DIR]
. "$(dirname "$0")/common.sh"
sweep paper "$@"
