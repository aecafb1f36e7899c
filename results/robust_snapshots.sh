#!/usr/bin/env bash
# Candidate robust actors from running domain-randomised runs: each new periodic checkpoint (checkpoints/latest,
# every 10k steps in results/train.sh) is kept as <run>/stopped-<env steps> (results/snapshot.sh), and every
# EVERY-th 10k-step bucket's (default 3; EVERY=1: all) gets its robustness matrix at seeds 1000..1004
# (results/candidate_matrix.sh) in $ROOT/matrices/ -- seeds apart from the 0..4 the shipped matrix reports, so that choosing among the
# candidates (results/robust_pick.py) does not fit the reported episodes. LIVE=1 (TD7 runs): also the policy the
# run acts with, <run>/live-<env steps> (results/live_policy.py), where it serves its checkpoint policy.
# Runs until killed.
# Usage: RUNS_ROOT=$HOME/detctl-runs nohup results/robust_snapshots.sh Hopper-v5/td3-drhist-s0 ... &
set -u
cd "$(dirname "$0")/.."
ROOT=${RUNS_ROOT:-runs/results}
EVERY=${EVERY:-3}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
matrix() {  # checkpoint, name: its matrix unless there is one
  [ ! -f "$ROOT/matrices/$2.csv" ] || return 0
  results/candidate_matrix.sh "$1" "$2" > /dev/null 2>&1 && echo "$(date -u +%H:%M) matrix $2"
}
while true; do
  for run in "$@"; do
    s=$(.venv/bin/python results/env_steps.py "$ROOT/$run/checkpoints/latest" 2>/dev/null) || continue
    [ -d "$ROOT/$run/stopped-$s" ] || results/snapshot.sh "$ROOT/$run" > /dev/null || continue
    for d in "$ROOT/$run"/stopped-*/; do
      d=${d%/}; s=${d##*stopped-}; name=${run//\//-}-$s
      [[ $s =~ ^[0-9]+$ ]] || continue   # e.g. a copy an interrupted snapshot left
      [ $(( (s / 10000) % EVERY )) -eq 0 ] || continue
      matrix "$d" "$name"
      if [ -n "${LIVE:-}" ]; then
        live=$ROOT/$run/live-$s
        [ -d "$live" ] || .venv/bin/python results/live_policy.py "$d" "$live" > /dev/null || continue
        matrix "$live" "${run//\//-}-live-$s"
      fi
    done
  done
  sleep 30
done
