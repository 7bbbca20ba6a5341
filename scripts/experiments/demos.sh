#!/usr/bin/env bash
# Collects the personalized demonstration sets of docs/RESULTS.md (demonstrations table) and
# prints one inspect line per set.
#   scripts/experiments/demos.sh OUT_DIR [EPISODES] [SEED]
# BFS sets for the gridworlds, PPO sets for every scenario (coopnav-wall only has PPO), each
# optimal and suboptimal. Needs `cargo build --release -p pegmarl`.
set -euo pipefail
out=${1:?usage: demos.sh OUT_DIR [EPISODES] [SEED]}
episodes=${2:-200}
seed=${3:-1}
bin=${PEGMARL:-./target/release/pegmarl}
mkdir -p "$out"
for scenario in lava-2 lava-3 lava-4 door-easy door-hard coopnav-wall; do
  sources="bfs ppo"
  [ "$scenario" = coopnav-wall ] && sources="ppo"
  for source in $sources; do
    for quality in optimal suboptimal; do
      dir="$out/$scenario-$source-$quality"
      if [ ! -f "$dir/manifest.json" ]; then
        rm -rf "$dir"
        "$bin" demos collect --scenario "$scenario" --source "$source" --quality "$quality" \
          --episodes "$episodes" --seed "$seed" --out "$dir" > /dev/null 2> "$dir.log" \
          || { echo "failed: $dir (see $dir.log)" >&2; continue; }
      fi
      echo "$scenario $source $quality $("$bin" demos inspect "$dir" --json)"
    done
  done
done
