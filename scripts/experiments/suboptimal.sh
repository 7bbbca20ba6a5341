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
export RUST_BACKTRACE=0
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
            dir="$out/$scenario/$mode/seed$seed"
            if grep -qs '"interrupted": false' "$dir/summary.json"; then
                echo "done already: $dir"
                continue
            fi
            echo "training $scenario $mode seed $seed -> $dir"
            rm -rf "$dir"
            mkdir -p "$(dirname "$dir")"
            "$pegmarl" train --scenario "$scenario" --mode "$mode" --seed "$seed" --steps "$steps" \
                --actors "$actors" --demos "$out/demos/$scenario-suboptimal" --run-dir "$dir" \
                --no-progress > "$dir.out" 2> "$dir.err" || {
                echo "failed: $dir (see $dir.err)" >&2
                continue
            }
        done
    done
done
for scenario in $scenarios; do
    "$pegmarl" plot "$out/$scenario"/*/seed*/ --metric mean_return --out "$out/$scenario-return.png" \
        --title "$scenario, suboptimal demos: mean return"
    "$pegmarl" plot "$out/$scenario"/*/seed*/ --metric success_rate --out "$out/$scenario-success.png" \
        --title "$scenario, suboptimal demos: success rate"
done
