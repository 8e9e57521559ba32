#!/usr/bin/env bash
# The paper's "ILE against the Gibbs convergence threshold": robust-IRL with the Gibbs
# E-step at several thresholds (and the exact E-step as the limit), both domains, one noise.
#   pipelines/threshold_sweep.sh [--jobs N] [--fast] [--out DIR] [--cache-dir DIR]
. "$(dirname "$0")/common.sh"
parse_args threshold_sweep "$@"

if [ "$FAST" = 1 ]; then
  THRESHOLDS=(0.1 0.01); SEEDS=2; EPOCHS=60; WINDOW=20; NOISE=0.2
else
  THRESHOLDS=(0.1 0.03 0.01 0.003 0.001); SEEDS=10; EPOCHS=400; WINDOW=40; NOISE=0.5
fi
points="$OUT/threshold_sweep.points"
: > "$points"
for domain in corridor patrol; do
  obs=sound
  [ "$domain" = patrol ] && obs=fused
  for seed in $(seq 0 $((SEEDS - 1))); do
    echo "$domain $NOISE $seed exact $obs samples 0.01 $EPOCHS $WINDOW robust" >> "$points"
    for thr in "${THRESHOLDS[@]}"; do
      echo "$domain $NOISE $seed gibbs $obs samples $thr $EPOCHS $WINDOW robust" >> "$points"
    done
  done
done
run_points "$points"
[ "${NO_REPORT:-0}" = 1 ] || report
