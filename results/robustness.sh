#!/usr/bin/env bash
# Robustness matrix of every shipped actor (results/actors/*): observation noise, action delay, mass and
# friction scaling, 5 episodes per row (seeds 0..4), into results/robustness/<name>.{csv,md,png,obs_std.json},
# then results/robustness/summary.md (% of nominal side by side).
# Usage: results/robustness.sh [--realtime]   (--realtime adds the rows over topics, 0 and 2 busy cores;
#        wall-clock: about 5 minutes per actor with --realtime, HalfCheetah and Ant 50 s per episode)
set -euo pipefail
cd "$(dirname "$0")/.."
for actor in results/actors/*/; do   # <env>/ and any <env>-<variant>/ beside it, each under its own name
  name=$(basename "$actor")
  nice -n 10 .venv/bin/detctl robustness "${actor%/}" --episodes 5 --out results/robustness --name "$name" "$@"
done
shopt -s nullglob
tables=()
for env in Hopper HalfCheetah Ant Humanoid; do   # each env's default actor, then those beside it
  tables+=(results/robustness/$env-v5.csv results/robustness/$env-v5-*.csv)
done
.venv/bin/python -m policies.robustness summary "${tables[@]}" > results/robustness/summary.md
cat results/robustness/summary.md
