#!/usr/bin/env bash
# Keep the weights a run's checkpoints/latest holds now as <run>/stopped-<env steps> (manifest + weights, and
# train_state.json where there is one -- TD7's init_from reads its value-clipping range there; no replay, no
# optimiser), so `detctl eval` can measure them after the run has been resumed and has overwritten
# checkpoints/latest. Prints the copy's path.
# Usage: results/snapshot.sh runs/results/PongNoFrameskip-v4/dddqn-fast-s0
#   then .venv/bin/detctl eval <printed path> --episodes 10
set -euo pipefail
cd "$(dirname "$0")/.."
run=${1:?usage: results/snapshot.sh RUN_DIR}
src=$run/checkpoints/latest
[ -f "$src/manifest.json" ] && [ -f "$src/weights.safetensors" ] || { echo "no checkpoint in $src" >&2; exit 1; }
steps=$(.venv/bin/python results/env_steps.py "$src")
dst=$run/stopped-$steps
tmp=$run/.stopped-$steps.tmp.$$   # not matched by stopped-* while it is being written
rm -rf "$tmp"; mkdir -p "$tmp"
cp "$src/manifest.json" "$src/weights.safetensors" "$tmp/"
[ ! -f "$src/train_state.json" ] || cp "$src/train_state.json" "$tmp/"
# a running training may replace checkpoints/latest between the two copies: the manifest's sha256 tells
if ! .venv/bin/python -c '
import hashlib, json, sys
import os
d = sys.argv[1]
m = json.load(open(d + "/manifest.json"))
digest = lambda name: hashlib.sha256(open(os.path.join(d, name), "rb").read()).hexdigest()
same = digest("weights.safetensors") == m["weights_sha256"]
if os.path.exists(os.path.join(d, "train_state.json")):
    same = same and digest("train_state.json") == (m.get("files") or {}).get("train_state.json")
sys.exit(not same)' "$tmp"; then
  rm -rf "$tmp"; echo "checkpoint $src changed while copying; run again" >&2; exit 1
fi
rm -rf "$dst"; mv "$tmp" "$dst"   # whole or not at all
echo "$dst"
