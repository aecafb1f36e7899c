#!/usr/bin/env bash
# Weight averages ("soups": `detctl ship` of several checkpoints) of a run's neighbouring periodic checkpoints
# (<run>/stopped-*, kept by results/robust_snapshots.sh): for each LEN, every window of LEN consecutive ones
# from FROM env steps on is shipped as $ROOT/soups/<run>-avg<LEN>-<first>-<last> and gets its robustness
# matrix (results/candidate_matrix.sh) in $ROOT/matrices/, beside the single checkpoints' (results/robust_pick.py
# ranks both). Windows already measured are skipped, so a rerun after more checkpoints adds the new ones.
# Usage: RUNS_ROOT=$HOME/detctl-runs results/robust_soups.sh Hopper-v5/td3-shipped-drhist-finetuned-sticky-s0 130000 3 5 8
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${RUNS_ROOT:-runs/results}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
run=${1:?a run under \$RUNS_ROOT, e.g. Hopper-v5/td3-drhist-s0}
from=${2:?the first env steps to average from}
shift 2
[[ $from =~ ^[0-9]+$ ]] || { echo "FROM must be env steps (an integer), not '$from'" >&2; exit 2; }
[ $# -gt 0 ] || { echo "name at least one window length LEN" >&2; exit 2; }
for len in "$@"; do
  [[ $len =~ ^[1-9][0-9]*$ ]] || { echo "LEN must be a positive integer, not '$len'" >&2; exit 2; }
done
mapfile -t steps < <(for d in "$ROOT/$run"/stopped-*/; do d=${d%/}; s=${d##*stopped-}
                     [[ $s =~ ^[0-9]+$ ]] && [ "$s" -ge "$from" ] && echo "$s"; done | sort -n)
mkdir -p "$ROOT/soups" "$ROOT/matrices"
failed=0
for len in "$@"; do
  for ((i = 0; i + len <= ${#steps[@]}; i++)); do
    window=("${steps[@]:i:len}")
    name=${run//\//-}-avg$len-${window[0]}-${window[-1]}
    [ ! -f "$ROOT/matrices/$name.csv" ] || continue
    sources=()
    for s in "${window[@]}"; do sources+=("$ROOT/$run/stopped-$s"); done
    .venv/bin/detctl ship "${sources[@]}" "$ROOT/soups/$name" > /dev/null
    if results/candidate_matrix.sh "$ROOT/soups/$name" "$name" > "$ROOT/soups/$name.log" 2>&1; then
      echo "$(date -u +%H:%M) matrix $name"
    else
      echo "$(date -u +%H:%M) matrix $name FAILED, see $ROOT/soups/$name.log" >&2
      failed=1
    fi
  done
done
exit $failed
