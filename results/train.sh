#!/usr/bin/env bash
# Long training runs for RESULTS.md (MuJoCo and Atari), resumable: rerunning the same command continues from
# the last periodic checkpoint (taken at an episode boundary). Runs live in runs/results/<env>/<algo>-s<seed>/.
# Usage:
#   results/train.sh ALGO ENV SEED [extra detctl train args...]
# Rerunning resumes; a finished run continues from its final state when given more steps.
# e.g. results/train.sh td3 Hopper-v5 0
#      results/train.sh dddqn PongNoFrameskip-v4 0 --set total_steps=300000
set -euo pipefail
cd "$(dirname "$0")/.."
algo=$1 env=$2 seed=$3; shift 3
run=runs/results/$env/${RUN_NAME:-$algo-s$seed}      # RUN_NAME=...: several variants of one algo/env/seed
args=(--algo "$algo" --seed "$seed" --run-dir "$run" --no-progress --set checkpoint_every=10000 "$@")
# Resume from the newer of the last periodic checkpoint and a finished run's final state (a finished run is
# extended by rerunning with a larger --set total_steps=...).
step_of() {  # a checkpoint's env step, -1 when there is none
  local s=""
  if [ -f "$1/manifest.json" ] && [ -f "$1/train_state.json" ]; then
    s=$(sed -n 's/.*"step": *\([0-9][0-9]*\).*/\1/p' "$1/train_state.json" | head -1)
  fi
  echo "${s:--1}"
}
latest=$run/checkpoints/latest
if [ "$(step_of "$run/final")" -gt "$(step_of "$latest")" ]; then
  latest=$run/final
fi
if [ -f "$latest/manifest.json" ]; then
  exec .venv/bin/detctl train "${args[@]}" --resume "$latest"
else
  exec .venv/bin/detctl train "${args[@]}" --env "$env"
fi
