#!/usr/bin/env bash
# Learning parity of the TD3 update paths on Hopper-v5: fast_path=bf16 vs the plain fp32 autograd
# update (fast_path=off), seeds 0 and 1, 300k env steps each, TD3 defaults otherwise, one thread.
#
# Resumable and shareable: the four runs advance round-robin in chunks (pause_at = 40k, 60k, ..., 300k);
# each chunk resumes from the run's checkpoints/latest (exact resume: optimiser, RNGs, replay), so killing
# this script loses at most the chunk in progress since its last checkpoint (checkpoint_every below).
# Start in the background:   nohup results/parity/run_parity.sh > results/parity/run_parity.log 2>&1 &
# Stop between chunks:       touch results/parity/STOP
# Plot:                      .venv/bin/python results/parity/plot_parity.py
set -u
cd "$(dirname "$0")/../.."
PY=${PY:-.venv/bin/python}
RUNS=${RUNS:-runs/parity}            # checkpoints + replay (large, git-ignored)
DATA=results/parity/data             # the CSVs that get committed
TOTAL=${TOTAL:-300000}
PATHS=${PATHS:-"bf16 off"}
SEEDS=${SEEDS:-"0 1"}
# RUNLIST ("path:seed ..."), if set, replaces the PATHS x SEEDS grid (e.g. to skip a run already done elsewhere)
RUNLIST=${RUNLIST:-$(for S in $SEEDS; do for FP in $PATHS; do printf '%s:%s ' "$FP" "$S"; done; done)}
COMMON=(--set eval_every=10000 --set eval_episodes=5 --set checkpoint_every=10000 --set tensorboard=false
        --set threads=1 --set log_every=2000)
mkdir -p "$RUNS" "$DATA"
steps_of() {  # env steps of a run's latest checkpoint (0 if none)
  "$PY" -c "import json,sys; print(json.load(open(sys.argv[1]))['env_steps'])" "$1/checkpoints/latest/manifest.json" 2>/dev/null || echo 0
}
for P in $(seq 40000 20000 "$TOTAL"); do
  for R in $RUNLIST; do
    FP=${R%%:*}; S=${R##*:}
    {
      [ -e results/parity/STOP ] && { echo "STOP file: stopping before $FP s$S -> $P"; exit 0; }
      D="$RUNS/td3-$FP-s$S"
      [ -e "$D/final/manifest.json" ] && continue
      have=$(steps_of "$D")
      [ "$have" -ge "$P" ] && continue
      PAUSE=$P; [ "$P" -ge "$TOTAL" ] && PAUSE=0
      if [ "$have" -gt 0 ]; then
        CMD=("$PY" -m detctl_ros.cli train --algo td3 --resume "$D/checkpoints/latest" --no-progress
             --set pause_at=$PAUSE)
      else
        CMD=("$PY" -m detctl_ros.cli train --algo td3 --env Hopper-v5 --seed "$S" --total-steps "$TOTAL"
             --run-dir "$D" --no-progress "${COMMON[@]}" --set fast_path="$FP" --set pause_at=$PAUSE)
      fi
      echo "$(date -u +%FT%TZ) $FP s$S: $have -> $P :: ${CMD[*]}"
      OMP_NUM_THREADS=1 "${CMD[@]}" || { echo "run failed: $FP s$S"; exit 1; }
      mkdir -p "$DATA/td3-$FP-s$S"
      cp "$D"/episodes.csv "$D"/evals.csv "$D"/losses.csv "$D"/config.yaml "$DATA/td3-$FP-s$S/" 2>/dev/null
    }
  done
done
echo "$(date -u +%FT%TZ) all runs reached $TOTAL"
