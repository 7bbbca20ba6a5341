#!/usr/bin/env bash
# Learning runs for docs/RESULTS.md: every (scenario, mode, seed) through the real system
# (`pegmarl train`: discriminator service + learner + actors as processes), then one plot per
# scenario with mean ± std across seeds.
#
# Usage: scripts/experiments/learning.sh OUT_DIR "SCENARIOS" "MODES" "SEEDS" [STEPS] [ACTORS]
#   e.g. scripts/experiments/learning.sh runs/results "lava-2 door-easy" "pegmarl mappo" "1 2 3 4 5" 2000000 2
set -euo pipefail
out=${1:?usage: learning.sh OUT_DIR SCENARIOS MODES SEEDS [STEPS] [ACTORS]}
scenarios=${2:?}
modes=${3:?}
seeds=${4:?}
steps=${5:-2000000}
actors=${6:-2}
pegmarl=${PEGMARL:-target/release/pegmarl}
export RUST_BACKTRACE=0
mkdir -p "$out"
for scenario in $scenarios; do
    for mode in $modes; do
        for seed in $seeds; do
            dir="$out/$scenario/$mode/seed$seed"
            if grep -qs '"interrupted": false' "$dir/summary.json"; then
                echo "done already: $dir"
                continue
            fi
            echo "training $scenario $mode seed $seed -> $dir"
            # An unfinished or interrupted run starts over: its metrics would be appended to.
            rm -rf "$dir"
            mkdir -p "$(dirname "$dir")"
            "$pegmarl" train --scenario "$scenario" --mode "$mode" --seed "$seed" --steps "$steps" \
                --actors "$actors" --run-dir "$dir" --no-progress > "$dir.out" 2> "$dir.err" || {
                echo "failed: $dir (see $dir.err)" >&2
                continue
            }
        done
    done
    "$pegmarl" plot "$out/$scenario"/*/seed*/ --metric mean_return --out "$out/$scenario-return.png" --title "$scenario: mean return"
    "$pegmarl" plot "$out/$scenario"/*/seed*/ --metric success_rate --out "$out/$scenario-success.png" --title "$scenario: success rate"
done
