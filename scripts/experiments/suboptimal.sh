#!/usr/bin/env bash
# pegmarl vs dm2 from suboptimal personalized demonstrations (docs/RESULTS.md): collects one
# suboptimal BFS set per scenario (`pegmarl demos collect --quality suboptimal`), trains every
# (seed, scenario, mode) through the real system, then plots mean ± std across seeds.
# Seed-major order, so an interrupted sweep still has balanced seeds.
#
# Usage: scripts/experiments/suboptimal.sh OUT_DIR "SCENARIOS" "MODES" "SEEDS" [STEPS] [ACTORS]
#   e.g. scripts/experiments/suboptimal.sh runs/suboptimal "lava-4 door-hard" "pegmarl dm2" "1 2 3" 5000000 2
set -euo pipefail
out=${1:?usage: suboptimal.sh OUT_DIR SCENARIOS MODES SEEDS [STEPS] [ACTORS]}
scenarios=${2:?}
modes=${3:?}
seeds=${4:?}
steps=${5:-5000000}
actors=${6:-2}
pegmarl=${PEGMARL:-target/release/pegmarl}
export PEGMARL="$pegmarl"
export RUST_BACKTRACE=0
here=$(dirname "$0")
mkdir -p "$out/demos"
for scenario in $scenarios; do
    demos="$out/demos/$scenario-suboptimal"
    if [ ! -f "$demos/manifest.json" ]; then
        "$pegmarl" demos collect --scenario "$scenario" --source bfs --quality suboptimal \
            --episodes 200 --seed 1 --out "$demos" 2> "$demos.log"
    fi
done
for seed in $seeds; do
    for scenario in $scenarios; do
        for mode in $modes; do
            "$here/train_run.sh" "$out" "$scenario" "$mode" "$seed" "$steps" "$actors" \
                "$out/demos/$scenario-suboptimal"
        done
    done
done
for scenario in $scenarios; do
    "$here/plot_scenario.sh" "$out" "$scenario" "$scenario, suboptimal demos"
done
