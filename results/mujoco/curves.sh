#!/usr/bin/env bash
# Learning curves of the results runs: copies each run's small CSV logs and config from runs/results/ (git-
# ignored: checkpoints and replay live there) into results/mujoco/data/<env>/<run>/, then plots every env's
# runs into results/mujoco/<env>.png (`detctl plot`: training returns and deterministic evaluations by step).
# Usage: results/mujoco/curves.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
for run in runs/results/*/*/; do
  env=$(basename "$(dirname "$run")") name=$(basename "$run")
  [ -f "$run/evals.csv" ] || continue
  out=results/mujoco/data/$env/$name
  mkdir -p "$out"
  cp "$run"/config.yaml "$run"/evals.csv "$run"/episodes.csv "$run"/losses.csv "$out"/
done
for d in results/mujoco/data/*/; do
  env=$(basename "$d")
  .venv/bin/detctl plot "$d"*/ --out "results/mujoco/$env.png" --title "$env: TD3 (deterministic evals and training returns)"
done
