#!/usr/bin/env bash
# Long training runs for RESULTS.md (MuJoCo and Atari), resumable: rerunning the same command continues from
# the last periodic checkpoint (taken at an episode boundary). Runs live in ${RUNS_ROOT:-runs/results}/<env>/<algo>-s<seed>/.
# Usage:
#   results/train.sh ALGO ENV SEED [extra detctl train args...]
# Rerunning resumes; a finished run continues from its final state when given more steps.
# e.g. results/train.sh td3 Hopper-v5 0
#      results/train.sh dddqn PongNoFrameskip-v4 0 --set total_steps=300000
set -euo pipefail
cd "$(dirname "$0")/.."
algo=$1 env=$2 seed=$3; shift 3
run=${RUNS_ROOT:-runs/results}/$env/${RUN_NAME:-$algo-s$seed}   # RUN_NAME: variants; RUNS_ROOT: outside the checkout
args=(--algo "$algo" --seed "$seed" --run-dir "$run" --no-progress --set checkpoint_every=10000 "$@")
# Resume from the newer of the last periodic checkpoint and a finished run's final state, by their manifests'
# env_steps (a finished run is extended by rerunning with a larger --set total_steps=...).
latest=$(.venv/bin/python results/env_steps.py --newest-resumable "$run/checkpoints/latest" "$run/final")
if [ -n "$latest" ]; then
  exec .venv/bin/detctl train "${args[@]}" --resume "$latest"
else
  exec .venv/bin/detctl train "${args[@]}" --env "$env"
fi
