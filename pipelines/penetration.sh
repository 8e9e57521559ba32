#!/usr/bin/env bash
# The paper's penetration experiment (Table 1), in simulation: per observation model (fused
# sound + range, and sound only) and sound-noise level, RUNS fresh patrols (default 200); on
# each the learner observes, learns with every method and attacks (rirl attack). Every (run, method) outcome is cached, so a killed sweep resumes where it
# stopped; --jobs runs that many patrols at once (the outcomes do not depend on it).
#   pipelines/penetration.sh [--jobs N] [--fast] [--out DIR] [--cache-dir DIR]
# Environment: RUNS (default 200), OBSERVATIONS (default "fused sound"), NOISES (default
# "0.02 0.5 1.0 2.0") narrow the full sweep, e.g. OBSERVATIONS=sound RUNS=30.
. "$(dirname "$0")/common.sh"
parse_args penetration "$@"

CONFIG="$ROOT/configs/patrol.yaml"
if [ "$FAST" = 1 ]; then
  NOISES=(0.02 1.0); OBSERVATIONS=(fused); RUNS=3
  SETS=(--set attack.budget_seconds=240 --set attack.observe_seconds=100 --set learn.max_iter=15)
else
  read -r -a NOISES <<< "${NOISES:-0.02 0.5 1.0 2.0}"
  read -r -a OBSERVATIONS <<< "${OBSERVATIONS:-fused sound}"
  RUNS=${RUNS:-200}
  SETS=()
fi
for obs in "${OBSERVATIONS[@]}"; do
  for noise in "${NOISES[@]}"; do
    name="$obs-noise$noise-runs$RUNS"
    dest="$OUT/results/$name"
    if [ -s "$dest/attack.json" ]; then
      echo "penetration: $name done" >&2
      continue
    fi
    t0=$(date +%s)
    run_rirl attack "$CONFIG" --runs "$RUNS" --jobs "$JOBS" --seed 0 \
      --set "sound.noise_std=$noise" --set "learn.observation=$obs" "${SETS[@]}" \
      --cache-dir "$CACHE" --out "$dest" -q \
      > "$OUT/results/$name.txt"
    echo "penetration: $name: $RUNS runs in $(( $(date +%s) - t0 )) s" >&2
  done
done
[ "${NO_REPORT:-0}" = 1 ] || report
