#!/usr/bin/env bash
# The paper's ILE-against-noise figures: both domains, sound noise from negligible to where
# the baseline fails, robust-IRL (exact and Gibbs E-steps), the most likely trajectory
# baseline and the oracle, at least 10 seeds per point.
#   pipelines/noise_sweep.sh [--jobs N] [--fast] [--out DIR] [--cache-dir DIR]
. "$(dirname "$0")/common.sh"
parse_args noise_sweep "$@"

if [ "$FAST" = 1 ]; then
  NOISES=(0.001 0.5); SEEDS=2; EPOCHS=60; WINDOW=20; ESTEPS=(exact gibbs)
else
  NOISES=(0.001 0.05 0.1 0.2 0.5 1.0); SEEDS=10; EPOCHS=400; WINDOW=40; ESTEPS=(exact gibbs)
fi
points="$OUT/noise_sweep.points"
: > "$points"
for domain in corridor patrol; do
  obs=sound
  [ "$domain" = patrol ] && obs=fused
  for noise in "${NOISES[@]}"; do
    for seed in $(seq 0 $((SEEDS - 1))); do
      for estep in "${ESTEPS[@]}"; do
        echo "$domain $noise $seed $estep $obs samples 0.01 $EPOCHS $WINDOW robust mlt oracle" >> "$points"
      done
    done
  done
done
run_points "$points"
[ "${NO_REPORT:-0}" = 1 ] || report
