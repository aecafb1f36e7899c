#!/usr/bin/env bash
# Pong >= +18 within hours on a 2-core CPU: DDDQN with the `fast` profile
# (policies/configs/dqn/PongNoFrameskip-v4.fast.yaml: small data-efficient-Rainbow network, an update after
# every agent step, 3-step returns). One torch thread, so two variants can run side by side on two cores.
# Resumable like results/train.sh (rerun the same command to continue from the last checkpoint).
# Usage: nohup results/pong_fast.sh >> runs/results/pong_fast.log 2>&1 &
#   a variant: RUN_NAME=dddqn-fast-half-s0 results/pong_fast.sh --set cnn_channels=[16,32,32] ...
# Then:  .venv/bin/detctl eval runs/results/PongNoFrameskip-v4/dddqn-fast-s0/final --episodes 10
#   (of a stopped run: .venv/bin/detctl eval "$(results/snapshot.sh runs/results/PongNoFrameskip-v4/dddqn-fast-s0)" --episodes 10)
set -eu
cd "$(dirname "$0")/.."
RUN_NAME=${RUN_NAME:-dddqn-fast-s0} exec results/train.sh dddqn PongNoFrameskip-v4 0 --config fast \
  --set threads=1 --set checkpoint_every=25000 "$@"
