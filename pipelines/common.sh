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

# _flags NAME MODE ARGS...: the scripts' flags into JOBS, FAST, OUT and CACHE (OUT defaults
# to runs/NAME[-fast]; the caller defaults CACHE to OUT/cache). MODE strict: any other
# argument is an error (exit 2); MODE pass: other arguments are kept in EXTRA, in order.
_flags() {
  local name=$1 mode=$2
  shift 2
  EXTRA=()
  while [ $# -gt 0 ]; do
    case "$1" in
      --jobs) JOBS=$2; shift 2 ;;
      --jobs=*) JOBS=${1#*=}; shift ;;
      --fast) FAST=1; shift ;;
      --out) OUT=$2; shift 2 ;;
      --cache-dir) CACHE=$2; shift 2 ;;
      -h|--help) usage
                 [ "$mode" = pass ] &&
                   echo "  other arguments go to rirl sweep (see rirl sweep --help)" >&2
                 exit 0 ;;
      *) if [ "$mode" = pass ]; then EXTRA+=("$1"); shift
         else echo "$(basename "$0"): unknown argument $1" >&2; usage; exit 2; fi ;;
    esac
  done
  case "$JOBS" in ''|*[!0-9]*|0) echo "$(basename "$0"): --jobs needs a positive integer" >&2; exit 2 ;; esac
  if [ -z "$OUT" ]; then
    OUT="$ROOT/runs/$name"
    [ "$FAST" = 1 ] && OUT="$OUT-fast"
  fi
  return 0
}

# parse_args NAME ARGS...: the flags (strict), then OUT made and absolute, the files a killed
# run was still writing removed (complete ones were renamed into place), all exported.
parse_args() {
  local sweep=$1
  shift
  _flags "$sweep" strict "$@"
  mkdir -p "$OUT/logs" "$OUT/results"
  OUT=$(cd "$OUT" && pwd)
  [ -n "$CACHE" ] || CACHE="$OUT/cache"
  find "$OUT/logs" "$OUT/results" -name '*.tmp.*' -delete
  export OUT CACHE FAST ROOT
}

# sweep NAME ARGS...: rirl sweep pipelines/NAME.yaml with the scripts' flags (--jobs, --fast,
# --out, --cache-dir; the cache defaults to OUT/cache, as it always did here). Any other
# argument goes to rirl sweep as it is, e.g. --scheduler tcp://10.0.0.5:8786 or -q.
sweep() {
  local name=$1
  shift
  _flags "$name" pass "$@"
  [ -n "$CACHE" ] || CACHE="$OUT/cache"
  local args=("$ROOT/pipelines/$name.yaml" --jobs "$JOBS" --out "$OUT" --cache-dir "$CACHE")
  [ "$FAST" = 1 ] && args+=(--fast)
  run_rirl sweep "${args[@]}" ${EXTRA[@]+"${EXTRA[@]}"}
}

report() {
  run_rirl report "$OUT/results" --out "$OUT/report" "$@"
}
