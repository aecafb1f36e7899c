#!/usr/bin/env bash
# Candidate robust actors from running domain-randomised runs: every new `best` and every periodic checkpoint
# (checkpoints/latest, every 10k steps in results/train.sh) is shipped, actor only, to
# $SNAP/<env>-<run>/<env_steps>/, and every third 10k-step bucket's gets its robustness matrix at seeds
# 1000..1004 in $SNAP/matrices/ -- seeds apart from the 0..4 the shipped matrix reports, so that choosing
# among the candidates (results/robust_pick.py) does not fit the reported episodes. Runs until killed.
# Usage: RUNS_ROOT=$HOME/detctl-runs nohup results/robust_snapshots.sh Hopper-v5/td3-drhist-s0 ... &
set -u
cd "$(dirname "$0")/.."
ROOT=${RUNS_ROOT:-runs/results}
SNAP=${SNAP:-$ROOT/snap}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
mkdir -p "$SNAP/matrices"
steps_of() { .venv/bin/python -c 'import json, sys; print(json.load(open(sys.argv[1]))["env_steps"])' "$1" 2>/dev/null; }
while true; do
  for run in "$@"; do
    for src in best checkpoints/latest; do
      m=$ROOT/$run/$src/manifest.json
      [ -f "$m" ] || continue
      s=$(steps_of "$m") || continue
      d=$SNAP/${run//\//-}/$s
      [ -d "$d" ] && continue
      sleep 5   # a checkpoint being written settles
      .venv/bin/detctl ship "$ROOT/$run/$src" "$d" > /dev/null 2>&1 && echo "$(date -u +%H:%M) shipped $run $src $s"
    done
    for d in "$SNAP/${run//\//-}"/*/; do
      d=${d%/}; s=$(basename "$d"); name=${run//\//-}-$s
      [ $(( (s / 10000) % 3 )) -eq 0 ] || continue
      [ -f "$SNAP/matrices/$name.csv" ] && continue
      nice -n 10 .venv/bin/detctl robustness "$d" --episodes 5 --seed 1000 --out "$SNAP/matrices" --name "$name" \
        > /dev/null 2>&1 && echo "$(date -u +%H:%M) matrix $name"
    done
  done
  sleep 30
done
