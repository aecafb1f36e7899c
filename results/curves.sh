#!/usr/bin/env bash
# Learning curves of the results runs: copies each run's small CSV logs and config from ${RUNS_ROOT:-runs/results}/
# (git-ignored or outside the checkout: checkpoints and replay live there) into results/curves/data/<env>/<run>/, then plots every env's
# runs into results/curves/<env>.png (`detctl plot`: training returns and evaluations by step; the legend says how each run evaluates).
# Usage: results/curves.sh
set -euo pipefail
cd "$(dirname "$0")/.."
for run in "${RUNS_ROOT:-runs/results}"/*/*/; do
  env=$(basename "$(dirname "$run")") name=$(basename "$run")
  [ -f "$run/evals.csv" ] && [ -f "$run/losses.csv" ] || continue   # not yet updating: nothing to plot
  # the ablation variants: results/ablations_plot.sh (no<component>: TD7 without one, results/td7.sh; dr: domain-randomised, dr-seeing: that reading its last observation too, dr-seeing-finetuned: that started from the dr run, dr-finetuned(-seeing|-assessed|-telling): randomised from another run's networks (and reading the last observation, or with policy checkpoints assessed on many episodes, or reading two commands and the last observation), delay1-finetuned: that with every episode 1 step late, drhist: that with the action history, drhist-sticky: that with friction moved up, friction1.3: trained on friction x 1.3 only, drhist-finetuned(-sticky|-wide|-seeing): randomised from another run's networks, results/robust.sh; fullobs: Humanoid's full-observation run, the table's; n3: Pong's 3-step-return run; ls10k: Hopper with 10k random steps; paper: --config paper); fast, fast-half: Pong's --config fast runs (results/pong_fast.sh)
  [[ $name =~ ^[a-z0-9]+(-fullobs|-dr(-seeing(-finetuned)?|-finetuned(-seeing|-assessed|-telling)?)?|-delay1-finetuned|-drhist(-finetuned)?(-sticky|-wide|-seeing)?|-friction[0-9.]+|-n[0-9]+|-ls[0-9]+k|-paper|-fast(-half)?|-no(sale|lap|ckpt|clip))?-s[0-9]+$ ]] || continue
  out=results/curves/data/$env/$name
  mkdir -p "$out"
  cp "$run"/config.yaml "$run"/evals.csv "$run"/episodes.csv "$run"/losses.csv "$out"/
done
for d in results/curves/data/*/; do
  env=$(basename "$d")
  .venv/bin/detctl plot "$d"*/ --out "results/curves/$env.png" --title "$env (evaluations and training returns)"
done
