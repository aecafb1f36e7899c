#!/usr/bin/env bash
# Long training runs for RESULTS.md (MuJoCo and Atari), resumable: rerunning the same command continues from
# the last periodic checkpoint (taken at an episode boundary). Runs live in runs/results/<env>/<algo>-s<seed>/.
# Usage:
#   results/train.sh ALGO ENV SEED [extra detctl train args...]
# e.g. results/train.sh td3 Hopper-v5 0
#      results/train.sh dddqn PongNoFrameskip-v4 0 --set total_steps=300000
set -euo pipefail
cd "$(dirname "$0")/.."
algo=$1 env=$2 seed=$3; shift 3
run=runs/results/$env/${RUN_NAME:-$algo-s$seed}      # RUN_NAME=...: several variants of one algo/env/seed
latest=$run/checkpoints/latest
args=(--algo "$algo" --seed "$seed" --run-dir "$run" --no-progress --set checkpoint_every=10000 "$@")
if [ -f "$latest/manifest.json" ]; then
  exec .venv/bin/detctl train "${args[@]}" --resume "$latest"
else
  exec .venv/bin/detctl train "${args[@]}" --env "$env"
fi
