#!/usr/bin/env bash
# The paper's penetration experiment (Table 1), in simulation: per sound-noise level, RUNS
# fresh patrols; on each the learner observes, learns with every method and attacks
# (rirl attack). Every (run, method) outcome is cached, so a killed sweep resumes where it
# stopped; --jobs runs that many patrols at once (the outcomes do not depend on it).
#   pipelines/penetration.sh [--jobs N] [--fast] [--out DIR] [--cache-dir DIR]
. "$(dirname "$0")/common.sh"
parse_args penetration "$@"

CONFIG="$ROOT/configs/patrol.yaml"
if [ "$FAST" = 1 ]; then
  NOISES=(0.02 1.0); RUNS=3
  SETS=(--set attack.budget_seconds=240 --set attack.observe_seconds=100 --set learn.max_iter=15)
else
  NOISES=(0.02 0.2 0.5 1.0 2.0); RUNS=${RUNS:-200}
  SETS=()
fi
for noise in "${NOISES[@]}"; do
  dest="$OUT/results/noise$noise"
  if [ -s "$dest/attack.json" ]; then
    echo "penetration: noise $noise done" >&2
    continue
  fi
  t0=$(date +%s)
  rirl attack "$CONFIG" --runs "$RUNS" --jobs "$JOBS" --seed 0 --set "sound.noise_std=$noise" \
    "${SETS[@]}" --cache-dir "$CACHE" --out "$dest" -q > "$OUT/results/noise$noise.txt"
  echo "penetration: noise $noise: $RUNS runs in $(( $(date +%s) - t0 )) s" >&2
done
[ "${NO_REPORT:-0}" = 1 ] || report
