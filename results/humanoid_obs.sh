#!/usr/bin/env bash
# Humanoid TD3: does the ROS-observable observation (qpos/qvel/actuator forces only, the profile's env_kwargs)
# explain the slow learning? The same run (seed 0, same settings) on Gymnasium's full observation (com
# inertia, com velocity, contact forces), 300k steps, then the two runs' evaluations side by side at equal
# steps. Resumable: rerun to continue. The ROS-observable run is runs/results/Humanoid-v5/td3-s0, made with the
# Humanoid profile as it was before the full observation became servable (observation_extras); to make it
# again: results/train.sh td3 Humanoid-v5 0 --set 'env_kwargs={include_cinert_in_observation: false,
#   include_cvel_in_observation: false, include_cfrc_ext_in_observation: false}'
# The full-observation run was then continued to 2M steps as the Humanoid row of RESULTS.md:
#   RUN_NAME=td3-fullobs-s0 results/train.sh td3 Humanoid-v5 0 --set total_steps=2000000
# Usage: nohup results/humanoid_obs.sh >> runs/results/humanoid_td3_fullobs_s0.log 2>&1 &
#        results/humanoid_obs.sh --compare      (only print the comparison, from the committed logs)
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" != "--compare" ]; then
  RUN_NAME=td3-fullobs-s0 results/train.sh td3 Humanoid-v5 0 --set 'env_kwargs={}' --set total_steps=300000 || true
  # the small evaluation logs are committed (results/humanoid_obs/<run>/evals.csv); the runs themselves are not.
  # --compare reads the committed ones only, so it leaves the tree as it is
  for run in td3-s0 td3-fullobs-s0; do
    if [ -f "runs/results/Humanoid-v5/$run/evals.csv" ]; then
      mkdir -p "results/humanoid_obs/$run" && cp "runs/results/Humanoid-v5/$run/evals.csv" "results/humanoid_obs/$run/"
    fi
  done
fi
.venv/bin/python - <<'PY'
import csv
def evals(run):
    with open('results/humanoid_obs/%s/evals.csv' % run) as f:
        return {int(r['step']): float(r['mean']) for r in csv.DictReader(f)}
ros, full = evals('td3-s0'), evals('td3-fullobs-s0')
steps = sorted(set(ros) & set(full))
print('step     ROS-observable obs   full obs (10 episodes each, deterministic)')
for s in steps:
    if s % 25000 == 0:
        print('%7d  %10.1f          %10.1f' % (s, ros[s], full[s]))
for lo, hi in ((100000, 200000), (200000, 300000)):
    a = [ros[s] for s in steps if lo < s <= hi]
    b = [full[s] for s in steps if lo < s <= hi]
    if a:
        print('mean of the evaluations in (%dk, %dk]: %.1f vs %.1f (%d each)' % (lo // 1000, hi // 1000,
              sum(a) / len(a), sum(b) / len(b), len(a)))
PY
