#!/usr/bin/env bash
# Curves of the seed's ablations (results/ablations.sh): copies each ablation run's small CSV logs and config
# from runs/results/ (git-ignored) into results/ablations/data/<env>/<run>/ and plots one figure per table
# with `detctl plot` (deterministic evaluations, training returns, losses). Works on unfinished runs too.
# Usage: results/ablations_plot.sh
set -euo pipefail
cd "$(dirname "$0")/.."
copy() {  # env run
  local src=runs/results/$1/$2 out=results/ablations/data/$1/$2
  [ -f "$src/evals.csv" ] || return 0
  mkdir -p "$out"
  cp "$src"/config.yaml "$src"/evals.csv "$src"/episodes.csv "$src"/losses.csv "$out"/
}
plot() {  # out title env run...
  local out=$1 title=$2 env=$3; shift 3
  local dirs=()
  for r in "$@"; do copy "$env" "$r"; [ -d "results/ablations/data/$env/$r" ] && dirs+=("results/ablations/data/$env/$r"); done
  [ ${#dirs[@]} -gt 0 ] || return 0
  .venv/bin/detctl plot "${dirs[@]}" --out "results/ablations/$out" --title "$title"
}
plot table4_hopper_hard_sync.png "Table 4: DDPG (seed profile) on Hopper-v5, hard target sync C=10 vs C=50" \
  Hopper-v5 ddpg-seed-C10-s0 ddpg-seed-C50-s0
plot table5_halfcheetah_delay_smoothing.png "Table 5: DDPG vs delayed DDPG + smoothing on HalfCheetah-v5" \
  HalfCheetah-v5 ddpg-seed-plain-s0 ddpg-seed-delayed-smooth-s0
plot table5_humanoid_delay_smoothing.png "Table 5: DDPG vs delayed DDPG + smoothing on Humanoid-v5" \
  Humanoid-v5 ddpg-seed-plain-s0 ddpg-seed-delayed-smooth-s0
plot figure4_halfcheetah_weight_decay.png "Figure 4: critic weight decay on HalfCheetah-v5 (delayed DDPG + smoothing)" \
  HalfCheetah-v5 ddpg-seed-wd0.0002-s0 ddpg-seed-wd0.001-s0 ddpg-seed-delayed-smooth-s0
plot section5_hopper_a3c.png "Section 5: A3C vs DDPG / TD3 on Hopper-v5" \
  Hopper-v5 a3c-s0 ddpg-seed-C50-s0 td3-s0
# TD7's ablation on HalfCheetah-v5 (results/td7.sh): TD7 and TD7 without one component each; results/curves.sh
# copies those runs' logs into results/curves/data
td7=()
for r in td7-s0 td7-nosale-s0 td7-nolap-s0 td7-nockpt-s0 td7-noclip-s0; do
  [ -f "results/curves/data/HalfCheetah-v5/$r/evals.csv" ] && td7+=("results/curves/data/HalfCheetah-v5/$r")
done
[ ${#td7[@]} -lt 2 ] || .venv/bin/detctl plot "${td7[@]}" --out results/ablations/td7_halfcheetah.png \
  --title "TD7 on HalfCheetah-v5, and without SALE / LAP / policy checkpoints / value clipping"
