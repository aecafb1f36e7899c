#!/usr/bin/env bash
# The seed report's ablations, rerun with the trick flags at >= 300k env steps, seed 0, in order of
# cost; each run resumable (results/train.sh; rerun this script to continue). Runs: runs/results/<env>/<name>.
#   Table 4:  DDPG (seed profile) on Hopper, hard target sync every C=10 vs C=50
#   Table 5:  DDPG vs delayed DDPG + target smoothing (noise 0.01) on HalfCheetah and Humanoid
#   Figure 4: critic weight decay 0.0002 / 0.001 / 0.005 on HalfCheetah (delayed DDPG + smoothing)
#   Sec. 5:   A3C on Hopper with the same budget as DDPG/TD3
# Usage: nohup results/ablations.sh >> runs/results/ablations.log 2>&1 &
set -u
cd "$(dirname "$0")/.."
STEPS=${STEPS:-300000}
COMMON=(--set total_steps="$STEPS" --set eval_every=10000 --set checkpoint_every=20000 --set tensorboard=false)
run() {  # name algo env [args...]
  local name=$1 algo=$2 env=$3; shift 3
  if [ -e "runs/results/$env/$name/final/manifest.json" ]; then echo "== $env $name: done"; return; fi
  echo "== $env $name ($(date -u +%H:%M))"
  RUN_NAME=$name results/train.sh "$algo" "$env" 0 "$@" "${COMMON[@]}"
}
# Table 4
run ddpg-seed-C10-s0 ddpg Hopper-v5 --config seed --set hard_sync_every=10
run ddpg-seed-C50-s0 ddpg Hopper-v5 --config seed --set hard_sync_every=50
# Table 5 (HalfCheetah): plain DDPG (no delay, no smoothing) vs the seed's best profile
run ddpg-seed-plain-s0 ddpg HalfCheetah-v5 --config seed --set policy_delay=1 --set target_smoothing=false
run ddpg-seed-delayed-smooth-s0 ddpg HalfCheetah-v5 --config seed
# Figure 4: critic weight decay
run ddpg-seed-wd0.0002-s0 ddpg HalfCheetah-v5 --config seed --set critic_weight_decay=0.0002
run ddpg-seed-wd0.001-s0 ddpg HalfCheetah-v5 --config seed --set critic_weight_decay=0.001
# Section 5: A3C on Hopper, same budget
run a3c-s0 a3c Hopper-v5
# Table 5 (Humanoid): the same pair with the seed's Humanoid profile (full 348-value observation)
run ddpg-seed-plain-s0 ddpg Humanoid-v5 --config seed --set policy_delay=1 --set target_smoothing=false
run ddpg-seed-delayed-smooth-s0 ddpg Humanoid-v5 --config seed
