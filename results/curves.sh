#!/usr/bin/env bash
# Learning curves of the results runs: copies each run's small CSV logs and config from ${RUNS_ROOT:-runs/results}/
# (git-ignored or outside the checkout: checkpoints and replay live there) into results/curves/data/<env>/<run>/,
# then plots every env's runs into results/curves/<env>.png (`detctl plot`: training returns and evaluations by
# step; the legend says how each run evaluates).
# Usage: results/curves.sh
set -euo pipefail
cd "$(dirname "$0")/.."
# The runs kept, by name: <algo>-s<seed> (the defaults) or <algo>-<variant>-s<seed> with a variant below; any
# other name is a scratch run.
variants=(
  paper                     # --config paper (the TD3 paper's settings)
  ls10k                     # Hopper with 10k random steps
  fullobs                   # Humanoid's full-observation run
  n3                        # Pong's 3-step return
  fast fast-half            # Pong's --config fast runs (results/pong_fast.sh)
  nosale nolap nockpt noclip  # TD7 without one component (results/td7.sh)
  # domain-randomised runs (results/robust.sh):
  dr                        # randomised from the start
  dr-seeing                 # ... reading its last observation too
  dr-seeing-finetuned       # ... started from the dr run
  drhist drhist-sticky      # ... reading its last commands; with friction moved up
  friction1.3 friction1.3-finetuned  # trained on friction x 1.3 only; from another run's networks
  dr-finetuned drhist-finetuned  # randomised from another run's networks (init_from)
  dr-finetuned-seeing drhist-finetuned-seeing  # ... reading the last observation too
  drhist-finetuned-sticky dr-finetuned-sticky drhist-finetuned-wide  # ... with friction moved up; widened
  dr-finetuned-assessed     # ... policy checkpoints assessed on many episodes
  dr-finetuned-telling      # ... reading two commands and the last observation
  delay1-finetuned          # ... every episode one step late
)
kept() {  # run name: whether its curves are kept
  [[ $1 =~ ^[a-z0-9]+(-(.+))?-s[0-9]+$ ]] || return 1
  [ -z "${BASH_REMATCH[2]}" ] || [[ " ${variants[*]} " == *" ${BASH_REMATCH[2]} "* ]]
}
for run in "${RUNS_ROOT:-runs/results}"/*/*/; do
  env=$(basename "$(dirname "$run")") name=$(basename "$run")
  [ -f "$run/evals.csv" ] && [ -f "$run/losses.csv" ] || continue   # not yet updating: nothing to plot
  kept "$name" || continue
  out=results/curves/data/$env/$name
  mkdir -p "$out"
  cp "$run"/config.yaml "$run"/evals.csv "$run"/episodes.csv "$run"/losses.csv "$out"/
done
for d in results/curves/data/*/; do
  env=$(basename "$d")
  .venv/bin/detctl plot "$d"*/ --out "results/curves/$env.png" --title "$env (evaluations and training returns)"
done
