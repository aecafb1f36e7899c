#!/usr/bin/env bash
# The Atari rows of RESULTS.md on this CPU's budget: DDDQN (double + dueling DQN) with the Nature/zoo settings
# of policies/configs/dqn/default.yaml except a short budget (learning from 10k steps, epsilon 1 -> 0.01
# over the first 20 % of the run), one game after another, each resumable (results/train.sh): rerun this
# script to continue where it stopped. Budgets are agent steps (x4 frames). Runs: runs/results/<game>/dddqn-s0.
# Usage: nohup results/atari.sh [GAME...] >> runs/results/atari.log 2>&1 &   (GAME...: only these, e.g. to run
#        two games side by side on two cores: results/atari.sh PongNoFrameskip-v4 & results/atari.sh BoxingNoFrameskip-v4)
set -u
cd "$(dirname "$0")/.."
only=" $* "
SHORT=(--set learning_starts=10000 --set eps_fraction=0.2 --set eval_episodes=5 --set tensorboard=false)
run() {  # game steps [extra detctl train args...]
  local game=$1 steps=$2; shift 2
  [ "$only" = "  " ] || [[ $only == *" $game "* ]] || return 0
  local final=runs/results/$game/dddqn-s0/final/manifest.json
  if [ -e "$final" ]; then
    local done_steps
    done_steps=$(.venv/bin/python results/env_steps.py "${final%/manifest.json}")
    if [ "$done_steps" -ge "$steps" ]; then
      echo "== $game: done ($(date -u +%H:%M))"; return
    fi
    # a shorter earlier run (e.g. the 100k ones): keep it beside, start the longer one afresh
    echo "== $game: final has $done_steps < $steps steps: moving it to dddqn-s0-${done_steps}"
    mv "runs/results/$game/dddqn-s0" "runs/results/$game/dddqn-s0-${done_steps}" || return 1
  fi
  echo "== $game: $steps agent steps ($(date -u +%H:%M))"
  results/train.sh dddqn "$game" 0 --set total_steps="$steps" --set eval_every=$((steps / 5)) \
    --set checkpoint_every=$((steps / 20)) "${SHORT[@]}" "$@"
}
run VideoPinballNoFrameskip-v4 100000    # RAM observations (MLP 512-256-256, as the seed)
# Boxing and Breakout: 100k steps (the first runs) left both below the seed, so 400k (1.6M frames)
run BoxingNoFrameskip-v4 400000 --set save_replay=true
run BreakoutNoFrameskip-v4 400000 --set save_replay=true
# epsilon down over 100k steps (400k frames); replay kept in checkpoints (0.66 GiB) so a resume is exact
run PongNoFrameskip-v4 1000000 --set eps_fraction=0.1 --set save_replay=true
