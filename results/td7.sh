#!/usr/bin/env bash
# TD7's results runs at its published settings, 300k env steps each, one torch thread each, resumable
# (results/train.sh; rerun to continue, a finished run is skipped, here or, by its committed
# curves, on another machine). Two lanes, one per core, each in the
# order the runs are wanted: a first seed on every env, then the ablation on HalfCheetah (TD7 without one
# component each), then seeds 1-2 on Hopper and HalfCheetah.
# THREADS=2 puts both cores on one run (one lane at a time).
# Usage: RUNS_ROOT=$HOME/detctl-runs nohup results/td7.sh 1 >> ~/detctl-runs/logs/td7_lane1.log 2>&1 &
#        RUNS_ROOT=$HOME/detctl-runs nohup results/td7.sh 2 >> ~/detctl-runs/logs/td7_lane2.log 2>&1 &
set -u
cd "$(dirname "$0")/.."
STEPS=${STEPS:-300000}
ROOT=${RUNS_ROOT:-runs/results}
run() {  # name env seed [args...]
  local name=$1 env=$2 seed=$3; shift 3
  if [ "$(.venv/bin/python results/env_steps.py "$ROOT/$env/$name/final" 2>/dev/null)" -ge "$STEPS" ] 2>/dev/null; then
    echo "== $env $name: done"; return
  fi
  # finished on another machine: its curves are committed (results/curves.sh) up to the last evaluation
  local evals=results/curves/data/$env/$name/evals.csv
  if [ -z "${RERUN:-}" ] && [ -f "$evals" ] && [ "$(tail -n 1 "$evals" | cut -d, -f1)" -ge "$STEPS" ] 2>/dev/null; then
    echo "== $env $name: done (committed in $evals; RERUN=1 trains it again)"; return
  fi
  echo "== $env $name ($(date -u +%H:%M))"
  RUN_NAME=$name results/train.sh td7 "$env" "$seed" --set total_steps="$STEPS" --set threads="${THREADS:-1}" "$@"
  # stopped before its end (SIGTERM, pause_at): the lane stops too, instead of starting its next run
  [ -d "$ROOT/$env/$name/final" ] || { echo "== $env $name stopped before $STEPS steps: lane ends"; exit 0; }
}
case ${1:?lane 1 or 2} in
  1) run td7-s0 Hopper-v5 0
     run td7-s0 Ant-v5 0
     run td7-nosale-s0 HalfCheetah-v5 0 --set sale=false
     run td7-noclip-s0 HalfCheetah-v5 0 --set value_clipping=false
     run td7-s1 Hopper-v5 1
     run td7-s2 Hopper-v5 2 ;;
  2) run td7-s0 HalfCheetah-v5 0
     run td7-s0 Humanoid-v5 0
     run td7-nolap-s0 HalfCheetah-v5 0 --set lap=false
     run td7-nockpt-s0 HalfCheetah-v5 0 --set policy_checkpoints=false
     run td7-s1 HalfCheetah-v5 1
     run td7-s2 HalfCheetah-v5 2 ;;
  *) echo "lane must be 1 or 2" >&2; exit 2 ;;
esac
