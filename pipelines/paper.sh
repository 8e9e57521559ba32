#!/usr/bin/env bash
# Everything behind the README's figures: the three sweeps sharing one cache, then one
# report over all their results.
#   pipelines/paper.sh [--jobs N] [--fast] [--out DIR]
. "$(dirname "$0")/common.sh"
parse_args paper "$@"
args=(--jobs "$JOBS" --cache-dir "$CACHE")
[ "$FAST" = 1 ] && args+=(--fast)
here=$(dirname "$0")
start=$(date +%s)
for sweep in noise_sweep threshold_sweep observation_models; do
  t0=$(date +%s)
  NO_REPORT=1 "$here/$sweep.sh" "${args[@]}" --out "$OUT/$sweep"
  echo "paper: $sweep took $(( $(date +%s) - t0 )) s" >&2
done
run_rirl report "$OUT/noise_sweep/results" "$OUT/threshold_sweep/results" \
  "$OUT/observation_models/results" --out "$OUT/report"
echo "paper: all done in $(( $(date +%s) - start )) s; report in $OUT/report" >&2
