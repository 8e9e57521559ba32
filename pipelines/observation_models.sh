#!/usr/bin/env bash
# Robust-IRL's observation models against sound noise: sound with the exact samples
# likelihood, sound with the paper's params likelihood, range only, and fused sound + range
# (patrol; the corridor has no range finder, so there: both sound likelihoods).
#   pipelines/observation_models.sh [--jobs N] [--fast] [--out DIR] [--cache-dir DIR]
. "$(dirname "$0")/common.sh"
parse_args observation_models "$@"

if [ "$FAST" = 1 ]; then
  NOISES=(0.001 0.5); SEEDS=2; EPOCHS=60; WINDOW=20
else
  NOISES=(0.001 0.1 0.2 0.5 1.0); SEEDS=10; EPOCHS=400; WINDOW=40
fi
points="$OUT/observation_models.points"
: > "$points"
for noise in "${NOISES[@]}"; do
  for seed in $(seq 0 $((SEEDS - 1))); do
    for model in "sound samples" "sound params" "range samples" "fused samples"; do
      echo "patrol $noise $seed exact $model 0.01 $EPOCHS $WINDOW robust mlt" >> "$points"
    done
    for model in "sound samples" "sound params"; do
      echo "corridor $noise $seed exact $model 0.01 $EPOCHS $WINDOW robust mlt" >> "$points"
    done
  done
done
run_points "$points"
[ "${NO_REPORT:-0}" = 1 ] || report
