# Shared by the sweeps in pipelines/: argument parsing, one experiment point, parallel runs.
# A sweep lists its points as lines "DOMAIN NOISE SEED ESTEP OBSERVATION LIKELIHOOD THRESHOLD",
# and every point calls $RIRL: simulate (skipped when the log exists), learn (cached), and
# writes its results atomically to $OUT/results/<point>.json, so a killed sweep resumes
# where it stopped and recomputes only what is missing.
# RIRL is the command that runs rirl (default: rirl on PATH), a shell-quoted command line such
# as RIRL="python -m robust_irl_cli" or RIRL="'/opt/my env/bin/python' -m robust_irl_cli".
set -euo pipefail

RIRL=${RIRL:-rirl}
export RIRL

# run_rirl ARGS...: $RIRL ARGS... (a function so exported run_point and the sweeps share it)
run_rirl() {
  eval "$RIRL" '"$@"'
}
export -f run_rirl

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
JOBS=1
FAST=0
OUT=""
CACHE=""
METHODS=(robust mlt oracle)

usage() {
  echo "usage: $(basename "$0") [--jobs N] [--fast] [--out DIR] [--cache-dir DIR]" >&2
  echo "  --jobs N      run N points in parallel (xargs -P)" >&2
  echo "  --fast        a minutes-long smoke version (what CI runs)" >&2
  echo "  --out DIR     where logs, results and the report go (default: runs/<sweep>[-fast])" >&2
  echo "  --cache-dir   rirl's cache (default: DIR/cache)" >&2
}

parse_args() {
  local sweep=$1
  shift
  while [ $# -gt 0 ]; do
    case "$1" in
      --jobs) JOBS=$2; shift 2 ;;
      --jobs=*) JOBS=${1#*=}; shift ;;
      --fast) FAST=1; shift ;;
      --out) OUT=$2; shift 2 ;;
      --cache-dir) CACHE=$2; shift 2 ;;
      -h|--help) usage; exit 0 ;;
      *) echo "$(basename "$0"): unknown argument $1" >&2; usage; exit 2 ;;
    esac
  done
  case "$JOBS" in ''|*[!0-9]*|0) echo "$(basename "$0"): --jobs needs a positive integer" >&2; exit 2 ;; esac
  if [ -z "$OUT" ]; then
    OUT="$ROOT/runs/$sweep"
    [ "$FAST" = 1 ] && OUT="$OUT-fast"
  fi
  mkdir -p "$OUT/logs" "$OUT/results"
  OUT=$(cd "$OUT" && pwd)
  [ -n "$CACHE" ] || CACHE="$OUT/cache"
  # files a killed run was still writing (complete ones were renamed into place)
  find "$OUT/logs" "$OUT/results" -name '*.tmp.*' -delete
  export OUT CACHE FAST ROOT
}

# run_point DOMAIN NOISE SEED ESTEP OBSERVATION LIKELIHOOD THRESHOLD EPOCHS WINDOW METHODS...
run_point() {
  set -euo pipefail  # exported functions run in a fresh bash, without the caller's options
  local domain=$1 noise=$2 seed=$3 estep=$4 obs=$5 lik=$6 thr=$7 epochs=$8 window=$9
  shift 9
  local config="$ROOT/configs/$domain.yaml"
  local sets=(--set "sound.noise_std=$noise" --set "sound.likelihood=$lik" --set "ingest.window=$window"
              --set "simulate.epochs=$epochs" --set "learn.gibbs_threshold=$thr")
  local log="$OUT/logs/$domain-noise$noise-seed$seed.mcap"
  local name="$domain-noise$noise-seed$seed-$estep-$obs-$lik-eps$thr"
  local result="$OUT/results/$name.json"
  [ -s "$result" ] && return 0
  if [ ! -s "$log" ]; then
    if ! run_rirl simulate "$config" --seed "$seed" --out "$log.tmp.$$" "${sets[@]}" -q \
        >/dev/null; then
      rm -f "$log.tmp.$$"
      echo "failed $name (simulate)" >&2
      return 1
    fi
    mv -f "$log.tmp.$$" "$log"
  fi
  local methods=()
  for m in "$@"; do methods+=(--method "$m"); done
  # no bootstrap intervals per point: the sweeps' intervals are over seeds (rirl report)
  if ! run_rirl learn "$log" --config "$config" "${sets[@]}" --set learn.bootstrap=0 \
      --estep "$estep" --observation "$obs" "${methods[@]}" --cache-dir "$CACHE" --json -q \
      > "$result.tmp.$$"; then
    rm -f "$result.tmp.$$"
    echo "failed $name (learn)" >&2
    return 1
  fi
  mv -f "$result.tmp.$$" "$result"
  echo "done $name" >&2
}
export -f run_point

# run_points FILE: every line of FILE is the arguments of one run_point, JOBS at a time
run_points() {
  local n
  n=$(wc -l < "$1")
  echo "$(basename "$0"): $n points, $JOBS at a time, results in $OUT/results" >&2
  xargs -P "$JOBS" -L 1 bash -c 'run_point "$@"' _ < "$1"
}

report() {
  run_rirl report "$OUT/results" --out "$OUT/report" "$@"
}
