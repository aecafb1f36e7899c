#!/usr/bin/env bash
# Pong to +18 on this CPU's budget: DDDQN (double + dueling) with 3-step returns, sized for a few hours
# of wall-clock. Differences from the 1M-step results/atari.sh Pong run (-6.9 at 500k): n_step 3, batch 64 (the
# update's cost here is mostly per-update memory traffic of the 2 x 1.6M-weight FC layers, so 64 samples cost
# ~1.5x 32), bf16 autocast updates where the CPU has AMX (amp_bf16=auto; the 500k run had them), two torch
# threads, epsilon 1 -> 0.01 over the first 100k steps; it stops early once a periodic 5-game evaluation
# (epsilon 0.05) reaches 19. Resumable like results/train.sh (rerun
# to continue; without the replay in its checkpoints a resume refills the buffer from 10k fresh steps).
# Usage: nohup results/pong_nstep.sh >> runs/results/pong_nstep.log 2>&1 &
# Longer: results/pong_nstep.sh --set total_steps=1000000   (continues a finished run from its final state)
# Then:  .venv/bin/detctl eval runs/results/PongNoFrameskip-v4/dddqn-n3-s0/final --episodes 10
set -eu
cd "$(dirname "$0")/.."
RUN_NAME=dddqn-n3-s0 exec results/train.sh dddqn PongNoFrameskip-v4 0 \
  --set total_steps=500000 --set eps_fraction=0.2 --set learning_starts=10000 \
  --set n_step=3 --set batch_size=64 --set train_every=4 --set amp_bf16=auto --set threads=2 \
  --set eval_every=50000 --set eval_episodes=5 --set stop_return=19 --set checkpoint_every=25000 \
  --set tensorboard=false "$@"
