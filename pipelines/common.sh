# Shared by the scripts in pipelines/: argument parsing and the call of rirl.
# noise_sweep.sh, threshold_sweep.sh, observation_models.sh and paper.sh are thin wrappers over
# `rirl sweep pipelines/<name>.yaml` (function sweep below): the points run in-process on a Dask
# cluster, through rirl's cache, so a killed sweep resumes where it stopped and recomputes only
# what is missing. penetration.sh runs `rirl attack` per point (parse_args, report).
# RIRL is the command that runs rirl (default: rirl on PATH), a shell-quoted command line such
# as RIRL="python -m robust_irl_cli" or RIRL="'/opt/my env/bin/python' -m robust_irl_cli".
set -euo pipefail

RIRL=${RIRL:-rirl}
export RIRL

# run_rirl ARGS...: $RIRL ARGS... (a function the scripts share)
run_rirl() {
  eval "$RIRL" '"$@"'
}
export -f run_rirl

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
JOBS=1
FAST=0
OUT=""
CACHE=""

usage() {
  echo "usage: $(basename "$0") [--jobs N] [--fast] [--out DIR] [--cache-dir DIR]" >&2
  echo "  --jobs N      run N points at once (worker processes)" >&2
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

# sweep NAME ARGS...: rirl sweep pipelines/NAME.yaml with the scripts' flags (--jobs, --fast,
# --out, --cache-dir; the cache defaults to OUT/cache, as it always did here). Any other
# argument goes to rirl sweep as it is, e.g. --scheduler tcp://10.0.0.5:8786 or -q.
sweep() {
  local name=$1 extra=()
  shift
  while [ $# -gt 0 ]; do
    case "$1" in
      --jobs) JOBS=$2; shift 2 ;;
      --jobs=*) JOBS=${1#*=}; shift ;;
      --fast) FAST=1; shift ;;
      --out) OUT=$2; shift 2 ;;
      --cache-dir) CACHE=$2; shift 2 ;;
      -h|--help) usage; echo "  other arguments go to rirl sweep (see rirl sweep --help)" >&2
                 exit 0 ;;
      *) extra+=("$1"); shift ;;
    esac
  done
  case "$JOBS" in ''|*[!0-9]*|0) echo "$(basename "$0"): --jobs needs a positive integer" >&2; exit 2 ;; esac
  if [ -z "$OUT" ]; then
    OUT="$ROOT/runs/$name"
    [ "$FAST" = 1 ] && OUT="$OUT-fast"
  fi
  [ -n "$CACHE" ] || CACHE="$OUT/cache"
  local args=("$ROOT/pipelines/$name.yaml" --jobs "$JOBS" --out "$OUT" --cache-dir "$CACHE")
  [ "$FAST" = 1 ] && args+=(--fast)
  run_rirl sweep "${args[@]}" "${extra[@]}"
}

report() {
  run_rirl report "$OUT/results" --out "$OUT/report" "$@"
}
