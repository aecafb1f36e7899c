#!/usr/bin/env bash
# One candidate's robustness matrix, the protocol every candidate is ranked on: 5 episodes at seeds
# 1000..1004 (apart from the 0..4 a shipped actor's matrix reports), written as $ROOT/matrices/NAME.csv.
# Usage: RUNS_ROOT=$HOME/detctl-runs results/candidate_matrix.sh CHECKPOINT NAME
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${RUNS_ROOT:-runs/results}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec nice -n 10 .venv/bin/detctl robustness "${1:?a checkpoint}" --episodes 5 --seed 1000 --out "$ROOT/matrices" \
  --name "${2:?a name}"
